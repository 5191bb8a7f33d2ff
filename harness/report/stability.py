"""The stability page (``stability.html``) of a stability suite run
(:class:`harness.suites.stability.SuiteResult`): one row per case (its colour buffer, the expected
mirror image, then each method's outcome, thumbnail, note and checks), through the template
``templates/stability.html.j2``. :func:`write_stability_report` writes ``stability.json`` and
``stability.html`` as one set."""

from __future__ import annotations

import base64
import io
import json
import os
from pathlib import Path

from harness.io.atomic import write_set
from harness.report.common import asset, env, nav_html
from harness.report.hub import refresh_hub
from harness.suites.stability import StabilityResult, SuiteResult
from harness.suites.stability_checks import BRIGHTNESS_RTOL, CONTINUITY_TOL, EXACT_MIN, FOUND_MIN

__all__ = ["outcome_lines", "render_stability_page", "write_stability_report"]

#: The outcome of one case and method, as the page shows it: (css class, badge). A limitation
#: is drawn in a warning style, an inaccurate result as a failure: neither is a green cell.
OUTCOME_STYLE = {"pass": ("pass", "PASS"), "fail": ("fail", "FAIL"), "limitation": ("limit", "LIMITATION")}


def outcome_lines(suite: SuiteResult) -> list[tuple[str, bool]]:
    """What ``ssct-harness stability`` prints per result that failed, is a limitation or carries a
    note: ``(line, is_failure)``, each line led by the badge the page shows for that result (PASS,
    LIMITATION, FAIL), so the terminal and the page label every result alike."""
    out = []
    for r in suite.results:
        if r.status != "pass" or r.note:
            out.append((f"{OUTCOME_STYLE[r.status][1]:10s} {r.name} / {r.method}: {r.note}", r.status == "fail"))
    return out


def _thumb(png: bytes | None) -> dict | None:
    """A PNG thumbnail as the template's ``{"w": its width in px, "src": a data URI}``; None for none."""
    if not png:
        return None
    from PIL import Image  # deferred: PIL loads only when an image is encoded

    return {"w": Image.open(io.BytesIO(png)).width, "src": f"data:image/png;base64,{base64.b64encode(png).decode()}"}


def _check_rows(r: StabilityResult) -> list[dict]:
    """The rows of one result's checks table: each check (name, ok/FAILED, its scalar details),
    the hit statistics and the run times."""
    rows = []
    for name, c in r.checks.items():
        detail = ", ".join(
            f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
            for k, v in c.items()
            if k != "passed" and not isinstance(v, (dict, list))
        )
        rows.append(
            {
                "cls": "pass" if c.get("passed") else "fail",
                "name": name,
                "state": "ok" if c.get("passed") else "FAILED",
                "detail": detail,
            }
        )
    if r.hits:
        rows.append(
            {"cls": None, "name": "hits", "state": "", "detail": ", ".join(f"{k} {v}" for k, v in r.hits.items())}
        )
    rows.append({"cls": None, "name": "run ms", "state": "", "detail": ", ".join(f"{t:.1f}" for t in r.run_ms)})
    return rows


def _cell(r: StabilityResult | None, method: str, case: str) -> dict | None:
    """One method's cell of a case row (None: the method did not run there)."""
    if r is None:
        return None
    cls, badge = OUTCOME_STYLE[r.status]
    return {
        "cls": cls,
        "badge": badge,
        "thumb": _thumb(r.thumbnail),
        "alt": f"{method} on {case}",
        "note": r.note,
        "checks": _check_rows(r),
    }


def _case_rows(suite: SuiteResult) -> list[dict]:
    """One row per case, in the order the cases ran."""
    by_case: dict[str, dict[str, StabilityResult]] = {}
    for r in suite.results:
        by_case.setdefault(r.name, {})[r.method] = r
    rows = []
    for name, results in by_case.items():
        W, H = next(iter(results.values())).resolution
        rows.append(
            {
                "name": name,
                "W": W,
                "H": H,
                "title": suite.case_titles.get(name, ""),
                "colour": _thumb(suite.case_thumbnails.get(name)),
                "expected": _thumb(suite.expected_thumbnails.get(name)),
                "cells": [_cell(results.get(m), m, name) for m in suite.methods],
            }
        )
    return rows


def render_stability_page(suite: SuiteResult, out_dir=None) -> str:
    """The text of ``stability.html`` for `suite`; `out_dir` (where the page will live) decides
    which sibling reports the navigation bar links."""
    return (
        env()
        .get_template("stability.html.j2")
        .render(
            nav=nav_html("stability", out_dir or "."),
            verdict="all safety checks pass" if suite.passed else "SOME CHECKS FAIL",
            counts=suite.counts(),
            rows=_case_rows(suite),
            methods=suite.methods,
            wall_s=f"{suite.wall_s:.1f}",
            brightness_rtol=f"{BRIGHTNESS_RTOL:g}",
            continuity_tol=f"{CONTINUITY_TOL:g}",
            found_min=f"{100 * FOUND_MIN:g}",
            exact_min=f"{100 * EXACT_MIN:g}",
            css=asset("report.css"),
            script=asset("thumbs.js"),
        )
    )


def write_stability_report(suite: SuiteResult, out_dir: str | os.PathLike) -> tuple[Path, Path]:
    """Write ``stability.json`` (:meth:`SuiteResult.to_json`) and ``stability.html`` into
    ``out_dir`` (created if needed) as one set (:func:`harness.io.atomic.write_set`); the hub
    beside it, if there is one, is refreshed."""
    out = Path(out_dir)
    js = json.dumps(suite.to_json(), indent=1, allow_nan=False).encode()
    page = render_stability_page(suite, out).encode()
    write_set(out, {"stability.json": js, "stability.html": page})
    refresh_hub(out)
    return out / "stability.json", out / "stability.html"
