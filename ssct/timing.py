"""Per-pass timing from Dr.Jit's kernel history.

Each pass ends with ``dr.eval`` of its outputs, so the kernels launched inside
``timer.section(name)`` are exactly that pass's kernels. The execution time
they report (JIT kernels and Dr.Jit's built-in memset / compress / reduction
launches alike) is the CPU/GPU time of the kernels alone (the nearest thing on the
CPU to the paper's GPU timer queries); LLVM/NVRTC compile time is kept apart,
so a cold first run does not pollute the pass times.
"""

from __future__ import annotations

import contextlib
import time

import drjit as dr


class PassTimer:
    """Collects, per pass: kernel execution ms, compile ms, wall ms, kernel count."""

    def __init__(self):
        self.exec_ms: dict[str, float] = {}
        self.compile_ms: dict[str, float] = {}
        self.wall_ms: dict[str, float] = {}
        self.kernels: dict[str, int] = {}
        self.ran: list[str] = []

    @contextlib.contextmanager
    def section(self, name: str):
        dr.set_flag(dr.JitFlag.KernelHistory, True)
        dr.sync_thread()
        dr.kernel_history()  # drop whatever ran before this pass
        t0 = time.perf_counter()
        yield
        dr.sync_thread()
        wall = (time.perf_counter() - t0) * 1e3
        # every launch counts: JIT kernels and Dr.Jit's own (memset, compress,
        # reductions), so a pass cannot hide work in a dr.compress or a fill
        hist = dr.kernel_history()
        self.exec_ms[name] = self.exec_ms.get(name, 0.0) + sum(h.get("execution_time", 0.0) for h in hist)
        self.compile_ms[name] = self.compile_ms.get(name, 0.0) + sum(
            h.get("backend_time", 0.0) + h.get("codegen_time", 0.0) for h in hist
        )
        self.wall_ms[name] = self.wall_ms.get(name, 0.0) + wall
        self.kernels[name] = self.kernels.get(name, 0) + len(hist)
        if name not in self.ran:
            self.ran.append(name)
