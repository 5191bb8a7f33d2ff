"""Same-run, interleaved A/B of the methods' passes between git revisions of ssct/.

    DRJIT_LIBLLVM_PATH=$(bash scripts/find_llvm.sh) .venv/bin/python scripts/ab_kernels.py \\
        --scene atrium --resolution 960x540 --methods hzct,ssct --repeats 15 --threads 1 HEAD~3 HEAD

Each revision's ssct/ is unpacked (git archive) as its own package, ssct_<n>, so all
run in one process on one Frame (rendered once, as the bench renders it). Every
method's outputs are first compared across the revisions (radiance, coverage,
iterations: "outputs identical" or a NOTE per difference). Then each round runs
every method once per revision, the order of the revisions rotating from round to
round. Per pass two clocks: kernel ms (Dr.Jit's kernel history, as the bench) and
process CPU ms (robust to preemption on a shared machine, most with --threads 1;
it includes the pass's Python tracing). Ratios are against the first revision,
of the medians and of the minima.

``--gather-cost`` instead measures what one 16-wide gather costs against an
arithmetic op and a packet gather (Array2f / Array4f) on this machine.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _unpack(revs: list[str], into: Path) -> list[str]:
    names = []
    for k, rev in enumerate(revs):
        name = f"ssct_{k}"
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "ssct"], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(into), "--transform", f"s/^ssct/{name}/"], input=tar, check=True)
        names.append(name)
    return names


def _timed_sections(pkg: str, cpu: dict) -> None:
    """Wrap the package's PassTimer sections to also record process CPU ms per pass."""
    tm = importlib.import_module(pkg + ".timing")
    orig = tm.PassTimer.section

    @contextlib.contextmanager
    def section(self, name):
        c0 = time.process_time()
        with orig(self, name):
            yield
        cpu.setdefault(name, []).append((time.process_time() - c0) * 1e3)

    tm.PassTimer.section = section


def ab(args) -> None:
    import drjit as dr

    from harness.frames.backend import init_backend
    from harness.suites.bench import load_frame

    init_backend("cpu")
    if args.threads:
        dr.set_thread_count(args.threads)
    w, h = (int(v) for v in args.resolution.lower().split("x"))
    frame = load_frame(args.scene, w, h, args.roughness, peer=False).frame
    tmp = Path(tempfile.mkdtemp(prefix="ab_kernels_"))
    pkgs = _unpack(args.revs, tmp)
    sys.path.insert(0, str(tmp))
    mods = {p: importlib.import_module(p) for p in pkgs}
    cpu: dict = {}
    for p in pkgs:
        _timed_sections(p, cpu)
    methods = args.methods.split(",")
    same = True
    for m in methods:
        ref = None
        for p in pkgs:
            r = mods[p].METHODS[m](frame)
            sig = (r.radiance.tobytes(), r.coverage.tobytes(), np.asarray(r.diagnostics["iterations"]).tobytes())
            ref = sig if ref is None else ref
            if sig != ref:
                same = False
                print(f"NOTE {m}: outputs of {args.revs[pkgs.index(p)]} differ from {args.revs[0]}")
    if same:
        print("outputs identical")
    res: dict = {}
    for i in range(args.repeats):
        order = pkgs[i % len(pkgs) :] + pkgs[: i % len(pkgs)]
        for m in methods:
            for p in order:
                cpu.clear()
                r = mods[p].METHODS[m](frame)
                row = dict(r.timings_ms)
                row["total"] = sum(r.timings_ms.values())
                for k, v in cpu.items():
                    row[k + ":cpu"] = sum(v)
                row["total:cpu"] = sum(sum(v) for v in cpu.values())
                for k, v in row.items():
                    res.setdefault((m, k), {}).setdefault(p, []).append(v)
    print(
        f"{args.scene} {args.resolution} alpha {args.roughness:g}, {args.repeats} rounds, "
        f"threads {args.threads or dr.thread_count()}; ms: median (min); ratio to {args.revs[0]}: median (min)"
    )
    for (m, k), d in sorted(res.items()):
        b = d[pkgs[0]]
        line = f"{m:11s} {k:20s} {args.revs[0]}: {statistics.median(b):8.2f} ({min(b):8.2f})"
        for p in pkgs[1:]:
            x = d[p]
            line += (
                f" | {args.revs[pkgs.index(p)]}: {statistics.median(x):8.2f} ({min(x):8.2f}) "
                f"ratio {statistics.median(x) / statistics.median(b):.3f} ({min(x) / min(b):.3f})"
            )
        print(line)


def gather_cost(args) -> None:
    import drjit as dr
    from drjit.llvm import Array2f, Array4f, Float, UInt32

    dr.set_thread_count(args.threads or 1)
    n, k = 1 << 20, 8
    rng = np.random.default_rng(0)
    tab = Float(rng.random(4096).astype(np.float32))
    idx = UInt32(rng.integers(0, 1024, n).astype(np.uint32))
    dr.eval(tab, idx)

    def body(kind):
        acc = Float(0)
        for s in range(k):
            j = (idx + s * 37) & 1023  # an L1-resident table, independent lookups
            if kind == "add":
                acc = acc + Float(j) * 1.0001
            elif kind == "gather":
                acc = acc + dr.gather(Float, tab, j)
            elif kind == "2 gathers":
                acc = acc + dr.gather(Float, tab, 2 * j) + dr.gather(Float, tab, 2 * j + 1)
            elif kind == "Array2f":
                v = dr.gather(Array2f, tab, j)
                acc = acc + v.x + v.y
            elif kind == "4 gathers":
                for c in range(4):
                    acc = acc + dr.gather(Float, tab, 4 * j + c)
            elif kind == "Array4f":
                v = dr.gather(Array4f, tab, j)
                acc = acc + v.x + v.y + v.z + v.w
        return acc

    for kind in ["add", "gather", "2 gathers", "Array2f", "4 gathers", "Array4f"]:
        ts = []
        for _ in range(9):
            dr.set_flag(dr.JitFlag.KernelHistory, True)
            dr.sync_thread()
            dr.kernel_history()
            dr.eval(body(kind))
            dr.sync_thread()
            ts.append(sum(e["execution_time"] for e in dr.kernel_history()))
        ms = statistics.median(ts)
        print(f"{kind:10s} {ms:7.2f} ms   {ms * 1e6 / (n / 16 * k):6.1f} ns per 16-lane op")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("revs", nargs="*", help="git revisions; the first is the reference")
    p.add_argument("--scene", default="atrium")
    p.add_argument("--resolution", default="960x540")
    p.add_argument("--roughness", type=float, default=0.0)
    p.add_argument("--methods", default="hzct")
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--threads", type=int, default=0, help="Dr.Jit threads (0: its default)")
    p.add_argument("--gather-cost", action="store_true")
    args = p.parse_args()
    if args.gather_cost:
        gather_cost(args)
    else:
        if len(args.revs) < 2:
            p.error("give at least two revisions")
        ab(args)


if __name__ == "__main__":
    main()
