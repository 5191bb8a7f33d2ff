"""ssct-harness stability: the stiff and extreme cases through every method.

Writes ``OUT/stability.json`` (``{"cases": [{"name", "method", "passed", "status", "checks",
"worst_pixel", "note", ...}], "summary": ...}``) and ``OUT/stability.html``. Exit status 0
when every safety check passes (documented limitations included), 1 when one fails,
2 on bad arguments (then nothing is written).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import drjit as dr
import numpy as np

from harness.cli.args import add_backend, add_methods, add_out
from harness.cli.parse import parse_names
from harness.frames.backend import init_kernels_only
from harness.io.atomic import check_out_dir
from harness.scoring.plugins import resolve_methods

log = logging.getLogger("harness.suites.stability")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "stability",
        help="run the stiff and extreme cases (roughness 0/1, grazing, sky, HDR, odd sizes) through every method",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_out(p, "reports/stability")
    p.add_argument("--cases", default="all", help="comma-separated case names, or 'all' (see --list)")
    add_methods(p, "all")
    p.add_argument("--quick", action="store_true", help="leave out the expensive 1921x1081 case")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    add_backend(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from harness.suites import stability  # deferred: start-up time of the CLI
    from harness.suites.stability_cases import cases as all_cases  # deferred: start-up time of the CLI

    case_list = all_cases(big=not args.quick)
    if args.list:
        for c in case_list:
            print(f"{c.name:30s} {c.title}")
        return 0
    # Validate everything before anything is run or written.
    by_name = {c.name: c for c in all_cases(big=True)}
    wanted = parse_names(args.cases, list(by_name), "stability case")
    if args.cases.strip() != "all":
        case_list = [by_name[n] for n in by_name if n in wanted]  # keep run order (continuity partners first)
        names = {c.name for c in case_list}
        for c in list(case_list):
            if c.continuity_with and c.continuity_with not in names:  # the partner must run too
                case_list.insert(case_list.index(c), by_name[c.continuity_with])
                names.add(c.continuity_with)
    methods = resolve_methods(args.methods)
    method_names = list(methods)
    out = Path(args.out)
    check_out_dir(out, "--out")
    used = init_kernels_only(args.backend)
    log.info("stability: %d cases x %d methods on %s", len(case_list), len(method_names), used)

    progress = lambda s: log.debug("running %s", s)
    suite = stability.run_suite(case_list, methods, progress=progress)
    suite.meta.update(
        {
            "backend": used,
            "versions": {"drjit": dr.__version__, "numpy": np.__version__},
            "settings": {m: repr(methods[m].default_settings()) for m in method_names},
        }
    )
    from harness.report.stability import outcome_lines, write_stability_report  # deferred: start-up time of the CLI

    jp, hp = write_stability_report(suite, out)
    counts = suite.counts()
    for line, failed in outcome_lines(suite):  # led by the page's badge: PASS, LIMITATION, FAIL
        print(line, file=sys.stderr if failed else sys.stdout)
    print(
        f"stability: {counts['pass']} pass, {counts['limitation']} limitation, {counts['fail']} fail "
        f"in {suite.wall_s:.1f} s -> {jp}, {hp}"
    )
    return 0 if suite.passed else 1
