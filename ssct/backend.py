"""Which Dr.Jit backend the kernels run on.

Every kernel takes its array types from :func:`types`, so one code base runs
on the CPU (LLVM) and on CUDA. ``ssct`` never imports mitsuba; the harness
keeps the Mitsuba variant and this backend in step (``set_backend``).
"""

from __future__ import annotations

import dataclasses
import types as _pytypes

import drjit as dr

_ACTIVE = "llvm"

#: Recordings each frozen pass keeps (``dr.freeze``'s LRU limit): one per setting, frame size
#: and lane count it has met; a comparison meets a few dozen per pass.
FROZEN_RECORDINGS = 256


def set_backend(name: str) -> None:
    """'llvm' (CPU) or 'cuda'. Raises RuntimeError if CUDA is asked for but absent."""
    global _ACTIVE
    if name not in ("llvm", "cuda"):
        raise ValueError(f"unknown Dr.Jit backend {name!r}; use 'llvm' or 'cuda'")
    if name == "cuda" and not dr.has_backend(dr.JitBackend.CUDA):
        raise RuntimeError("the CUDA backend of Dr.Jit is not available on this machine")
    if name == "llvm" and not dr.has_backend(dr.JitBackend.LLVM):
        raise RuntimeError("the LLVM backend of Dr.Jit is not available (is libLLVM >= 16 installed?)")
    if name != _ACTIVE:
        forget_recordings()
    _ACTIVE = name


def active() -> str:
    return _ACTIVE


def types() -> _pytypes.ModuleType:
    """The Dr.Jit array module of the active backend (drjit.llvm or drjit.cuda)."""
    if _ACTIVE == "cuda":
        import drjit.cuda as m  # deferred: the backend module is chosen at run time (set_backend)
    else:
        import drjit.llvm as m  # deferred: the backend module is chosen at run time (set_backend)
    return m


def frozen(fn):
    """`fn` frozen (``dr.freeze``): a call whose inputs have the layout of an earlier call's
    replays the kernels that call launched, without tracing `fn` again; any other call traces
    and records it anew. The layout is :func:`input_layout`: the Python values among the
    inputs (settings, sizes, flags) and the widths of their arrays, as one string, so that a
    changed knob or size always records anew (Dr.Jit's own key lets a changed Python int
    replay an old recording once it has seen it change, and a width that reaches a kernel as a
    literal, ``dr.full(T, v, dr.width(x))``, would replay the old size). The replayed kernels
    are the recorded ones, so the outputs are the same bits, and they appear in the kernel
    history (``ssct.timing``) as any launch does. `fn` must read no array value into Python (no
    ``dr.count(...)[0]``): that cannot be replayed.

    A recording holds kernels compiled for the LLVM target of its time: whoever changes the
    target (``harness.frames.backend.pinned_llvm_target``) calls :func:`forget_recordings`."""
    # one recording per point is the design (a comparison's points differ in their settings):
    # Dr.Jit's warning about many recordings would only be noise
    out = dr.freeze(fn, state_fn=input_layout, limit=FROZEN_RECORDINGS, warn_after=2**31 - 1)
    _FROZEN.append(out)
    return out


def input_layout(*args, **kwargs) -> tuple:
    """``(text,)``: the repr of every Python value among `args` and `kwargs` (lists, tuples,
    dicts and dataclasses searched) and the type and width of every Dr.Jit array, in order."""
    out = []

    def walk(x):
        if dr.is_array_v(x):
            out.append(f"{type(x).__name__}[{dr.width(x)}]")
        elif isinstance(x, (list, tuple)):
            out.append("(")
            for v in x:
                walk(v)
            out.append(")")
        elif isinstance(x, dict):
            out.append("{")
            for k, v in x.items():
                out.append(repr(k))
                walk(v)
            out.append("}")
        elif dataclasses.is_dataclass(x) and not isinstance(x, type):
            out.append(type(x).__name__ + "(")
            for f in dataclasses.fields(x):
                walk(getattr(x, f.name))
            out.append(")")
        else:
            out.append(repr(x))

    walk(args)
    walk(kwargs)
    return (" ".join(out),)


_FROZEN: list = []  # every function frozen by frozen()


def forget_recordings() -> None:
    """Drop the recordings of every frozen function: the next call of each traces and records
    anew (for the kernels of a new LLVM target or backend)."""
    dr.sync_thread()
    for f in _FROZEN:
        f.clear()
