"""ssct-harness report: the standard report (what `make report` runs).

Renders or reuses the references of the default scenes (cylinder, window,
atrium, cornell) at 320x180, compares SSLR, HZCT and SSCT with their
error-against-time sweeps, writes reports/index.html and reports/results.json,
and prints the summary table. The first run renders the references (cached in
references/); later runs reuse them. Same options as `compare`.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from .compare import DEFAULT_SCENES, add_common, execute

DEFAULT_ROUGHNESS = "0,0.1"


def register(subparsers) -> None:
    p = subparsers.add_parser("report", help="the standard report: default scenes, all methods -> reports/index.html",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common(p, scenes=DEFAULT_SCENES, resolution="320x180", roughness=DEFAULT_ROUGHNESS, out="reports")
    from ..distributed import add_cluster_args, command
    add_cluster_args(p)
    p.set_defaults(func=command(run))


def run(args) -> int:
    from ..report import format_summary
    result, path, secs = execute(args, title="SSLR, HZCT and SSCT against Mitsuba references")
    print(format_summary(result))
    print(f"\nreport: {Path(path).resolve()}  ({secs:.1f} s)")
    return 0
