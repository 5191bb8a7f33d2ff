"""ssct-harness baseline: rewrite the CI baselines on purpose.

``baseline update`` runs the CI case set of thresholds.toml through the methods at their default
settings and rewrites references/baselines/<scene>_<method>.npz (radiance and coverage,
compressed), printing per file what changed ("new", "unchanged", or the largest absolute and
relative differences). The files are written as one set (harness.io.atomic.write_set: a temporary
sibling folder swapped in with one rename), and only after the whole run succeeded: a failed or
killed run leaves the old baselines whole (or the new ones whole), never a mix. Commit the files.

``baseline thresholds`` runs the same set, also scores every method against the second-seed
reference, and prints (or writes with --out) a draft thresholds.toml: every bound with its
measured value and the reason for its margin. Review it before committing.
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from harness.cli.commands.check import add_ci_args, execute
from harness.errors import HarnessError
from harness.io.atomic import check_out_dir, check_out_file, write_atomically
from harness.suites import gate

log = logging.getLogger("harness.baseline")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "baseline",
        help="rewrite the CI baselines (update) or draft thresholds.toml",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    u = sub.add_parser("update", help="rewrite references/baselines/*.npz and print what changed")
    add_ci_args(u)
    u.set_defaults(func=run_update)
    t = sub.add_parser("thresholds", help="print a draft thresholds.toml measured on the CI set")
    add_ci_args(t)
    t.add_argument("--out", default=None, metavar="PATH", help="write the draft here instead of printing it")
    t.set_defaults(func=run_thresholds)


def run_update(args) -> int:
    t0 = time.perf_counter()
    out = Path(args.baselines)
    check_out_dir(out, "--baselines")  # a folder, writable, before anything runs
    args.overrides = []
    _, ci_run, target = execute(args)  # raises before anything is written if any method fails
    if target is None:
        raise HarnessError("baseline update records the CPU kernels' bits: run it with --backend cpu")
    changes = gate.update_baselines(ci_run, out, llvm_target=target)
    for path, change in changes:
        print(f"{path}: {change}")
    n = sum(c != "unchanged" for _, c in changes)
    print(f"baseline update: {len(changes)} file(s), {n} new or changed, in {time.perf_counter() - t0:.1f} s")
    return 0


def run_thresholds(args) -> int:
    if args.out:
        check_out_file(Path(args.out), "--out")
    args.overrides = []
    th, ci_run, _ = execute(args, seed2=True)
    text = gate.propose_thresholds(ci_run, th.ci, command="ssct-harness baseline thresholds")
    if args.out:
        write_atomically(Path(args.out), text)
        print(f"wrote {args.out}")
    else:
        print(text, end="")
    return 0
