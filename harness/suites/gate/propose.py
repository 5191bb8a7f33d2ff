"""The threshold proposer: a draft ``thresholds.toml`` from a CI run (``ssct-harness baseline
thresholds``), every bound the measured value plus a margin, with the reason in its comment."""

from __future__ import annotations

import datetime
import json
import math
import re

from harness.scoring import metrics
from harness.suites.gate.run import CIRun
from harness.suites.gate.thresholds import GATED, CIConfig, format_value, metric_config_digest

#: Margins of :func:`propose_bound`: relative (of the measured value; for ssim of 1 - ssim), an
#: absolute floor, and the multiple of the second-seed spread that the margin must at least cover.
MARGINS = {
    "relmse": (0.15, 1e-4),
    "flip_hdr": (0.05, 0.003),
    "flip_ldr": (0.05, 0.003),
    "delta_e_itp": (0.10, 0.05),
    "ssim": (0.10, 0.003),
    "psnr": (0.0, 0.5),
    "coverage": (0.03, 0.01),
}
SEED_SPREAD_K = 3.0


def propose_bound(metric: str, measured: float, seed2: float | None = None) -> tuple[float, str]:
    """A threshold for one metric from its measured value (and the second-seed value).

    Margin = max(relative share of the value, absolute floor, 3 x |measured - seed2|): the
    methods are deterministic, so what moves a metric between runs is the reference's noise (a
    reference rendered with another seed, or on another backend) plus harmless method changes.
    Returns (bound, reason for the comment).
    """
    kind = GATED[metric]
    if metric == "nonfinite":
        return 0.0, "no NaN/Inf/negative pixel is ever allowed"
    rel, floor = MARGINS[metric]
    spread = abs(measured - seed2) if seed2 is not None and math.isfinite(seed2) and math.isfinite(measured) else 0.0
    base = (1.0 - measured) if metric == "ssim" else abs(measured)
    parts = {
        f"{rel * 100:g} %": rel * base,
        f"floor {floor:g}": floor,
        f"{SEED_SPREAD_K:g} x seed spread": SEED_SPREAD_K * spread,
    }
    why, margin = max(parts.items(), key=lambda kv: kv[1])
    if not math.isfinite(measured):
        return (measured, "infinite (identical images)")
    bound = measured + margin if kind == "max" else measured - margin
    if metric == "coverage":
        bound = max(0.0, bound)
    if metric == "ssim":
        bound = min(bound, 1.0)
    return bound, f"margin {why} = {margin:.3g}" + (f" (seed spread {spread:.2g})" if seed2 is not None else "")


def _round_bound(v: float, kind: str) -> float:
    """Round a bound to 3 significant digits, outwards (up for max, down for min)."""
    if v == 0 or not math.isfinite(v):
        return v
    e = math.floor(math.log10(abs(v))) - 2
    q = 10.0**e
    r = (math.ceil(v / q) if kind == "max" else math.floor(v / q)) * q
    return float(f"{r:.6g}")


def _toml_key(name: str) -> str:
    """A TOML key for a method name: bare where TOML allows it, else quoted (``"hzct@paper"``)."""
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else '"' + name.replace('"', '\\"') + '"'


def propose_thresholds(run: CIRun, ci: CIConfig, *, command: str = "") -> str:
    """A draft ``thresholds.toml`` from a CI run (with ``seed2=True``): every bound with the
    measured value and the margin's reason in its comment. Review before committing."""
    date = datetime.date.today().isoformat()
    out = [
        "# CI regression thresholds for `ssct-harness check` (harness/suites/gate/).",
        "#",
        "# Per scene and method: the allowed maximum of each error metric (minimum for ssim, psnr and",
        "# coverage) against the Mitsuba reference, on the [ci] case set. [defaults] is merged under",
        "# [scene], which is merged under [scene.method]; a (scene, method) that runs without its own",
        "# table, or a name the harness does not know, fails the check.",
        "#",
        "# The methods are deterministic: what moves a metric between machines is the reference's",
        "# Monte-Carlo noise (a re-render with another seed or backend) and harmless method changes.",
        "# Each bound = measured value + margin, margin = max(relative share, absolute floor,",
        f"# {SEED_SPREAD_K:g} x |value against reference seed 1 - value against seed 2|); relative shares: "
        + ", ".join(f"{k} {v[0] * 100:g} %" for k, v in MARGINS.items() if v[0])
        + ";",
        "# psnr uses a 0.5 dB floor, ssim's share is of (1 - ssim). Bounds are rounded outwards to 3 digits.",
        "# Tighten or loosen only in a reviewed commit whose message states the new measurement.",
        f"# Measured {date}" + (f" with `{command}`" if command else "") + ".",
        "",
        "[ci]",
        f"scenes = [{', '.join(json.dumps(s) for s in ci.scenes)}]",
        f"methods = [{', '.join(json.dumps(m) for m in ci.methods)}]",
        f"resolution = [{ci.resolution[0]}, {ci.resolution[1]}]",
        f"roughness = {ci.roughness!r}",
    ]
    if ci.spp is not None:
        out.append(f"spp = {ci.spp}    # reference samples per pixel")
    d = metrics.metric_config()
    out.append(
        f'metric_config = "{metric_config_digest()}"    # harness.scoring.metrics config digest: display '
        f"{d['display']['exposure_ev']:+g} EV, FLIP {d['flip_ldr']['ppd']:g} ppd, HDR-FLIP "
        f"{d['flip_hdr']['start_exposure']:+g}..{d['flip_hdr']['stop_exposure']:+g} EV"
    )
    out.append(
        f"fetches_tolerance = {ci.fetches_tolerance!r}    # work gate: texel fetches may exceed the baseline's by this fraction"
    )
    out += ["", "[defaults]", "nonfinite = { max = 0 }    # a NaN, Inf or negative pixel fails the run anyway"]
    for case in run.cases:
        n = case.reference_noise or {}
        out += [
            "",
            f"# {case.scene}: reference noise (second seed against the first): "
            f"relmse {format_value(n.get('relmse'))}, flip_ldr {format_value(n.get('flip_ldr'))}, "
            f"flip_hdr {format_value(n.get('flip_hdr'))}",
        ]
        for name, r in case.methods.items():
            out.append(f"[{case.scene}.{_toml_key(name)}]")
            for metric, kind in GATED.items():
                if metric == "nonfinite":
                    continue
                v = r.metrics.get(metric)
                if v is None:
                    continue
                s2 = (r.metrics_seed2 or {}).get(metric)
                bound, why = propose_bound(metric, float(v), None if s2 is None else float(s2))
                if not math.isfinite(bound):
                    continue
                bound = _round_bound(bound, kind)
                cmt = f"measured {format_value(v)}" + (
                    f" (seed 2: {format_value(s2)})" if s2 is not None and metric != "coverage" else ""
                )
                cmt += f"; {why}"
                out.append(f"{metric + ' =':14s} {{ {kind} = {bound!r} }}".ljust(40) + f"# {cmt}")
    return "\n".join(out) + "\n"
