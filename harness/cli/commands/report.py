"""ssct-harness report: the standard report (what `make report` runs).

Renders or reuses the references of the default scenes (cylinder, window,
atrium, cornell, courtyard at roughness 0 and 0.1; materials at its own materials,
roughness 'scene') at 320x180, compares the four methods (SSLR, HZCT, SSCT, SSSR),
each as corrected and as published (sslr@paper, ...), with their error-against-time
sweeps, writes the compare report to reports/compare/ (index.html, one page per
case, results.json) and the hub reports/index.html, which links it and every other
report beside it, and prints the summary table. The first run renders the references
(cached in references/cache/, or --cache-dir); later runs reuse them. Same options
as `compare`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from harness.cli.args import add_cluster_args, with_cluster
from harness.cli.commands.compare import DEFAULT_SCENES, add_common, execute, raise_failed
from harness.io.atomic import check_out_dir

DEFAULT_ROUGHNESS = "0,0.1"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="the standard report: default scenes, all methods -> reports/compare/ + the hub reports/index.html",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_common(p, scenes=DEFAULT_SCENES, resolution="320x180", roughness=DEFAULT_ROUGHNESS, out="reports")
    add_cluster_args(p)
    p.set_defaults(func=with_cluster(run))


def run(args) -> int:
    from harness.report import format_summary, write_hub  # deferred: start-up time of the CLI

    root = Path(args.out)
    check_out_dir(root, "--out")  # the folder the user named: writable before anything renders
    args.out = str(root / "compare")
    result, path, secs = execute(args, title="Screen-space reflection methods against Mitsuba references", hub=True)
    hub = write_hub(root)
    print(format_summary(result, wide=args.wide))
    print(f"\nreport: {Path(path).resolve()}  ({secs:.1f} s)\nhub:    {hub.resolve()}")
    raise_failed(result.data, path)
    return 0
