"""Which Dr.Jit backend the kernels run on.

Every kernel takes its array types from :func:`types`, so one code base runs
on the CPU (LLVM) and on CUDA. ``ssct`` never imports mitsuba; the harness
keeps the Mitsuba variant and this backend in step (``set_backend``).
"""

from __future__ import annotations

import types as _pytypes

import drjit as dr

_ACTIVE = "llvm"


def set_backend(name: str) -> None:
    """'llvm' (CPU) or 'cuda'. Raises RuntimeError if CUDA is asked for but absent."""
    global _ACTIVE
    if name not in ("llvm", "cuda"):
        raise ValueError(f"unknown Dr.Jit backend {name!r}; use 'llvm' or 'cuda'")
    if name == "cuda" and not dr.has_backend(dr.JitBackend.CUDA):
        raise RuntimeError("the CUDA backend of Dr.Jit is not available on this machine")
    if name == "llvm" and not dr.has_backend(dr.JitBackend.LLVM):
        raise RuntimeError("the LLVM backend of Dr.Jit is not available (is libLLVM >= 16 installed?)")
    _ACTIVE = name


def active() -> str:
    return _ACTIVE


def types() -> _pytypes.ModuleType:
    """The Dr.Jit array module of the active backend (drjit.llvm or drjit.cuda)."""
    if _ACTIVE == "cuda":
        import drjit.cuda as m
    else:
        import drjit.llvm as m
    return m
