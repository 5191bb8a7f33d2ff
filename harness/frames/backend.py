"""Keep the Mitsuba variant and the ssct Dr.Jit backend in step.

The one place that selects a backend. ``init_backend('cpu' | 'cuda' | 'auto')``
selects ``llvm_ad_rgb`` or ``cuda_ad_rgb`` in Mitsuba and the matching backend in
:mod:`ssct.backend`, so that G-buffers rendered by Mitsuba and the kernels that
consume them live on the same device; :func:`ensure_backend` selects the CPU when
nothing is selected yet; :func:`init_kernels_only` sets the ssct kernels' backend
alone, without importing Mitsuba (commands whose frames are analytic).
``versions()`` is recorded with every render. :func:`pinned_llvm_target` compiles the CPU
backend's kernels for a generic x86-64 level instead of the host (``x86-64-v3``: AVX2, 8 lanes;
``x86-64-v4``: AVX-512, 16 lanes), so that bits recorded on one CPU hold on every CPU of that level.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import platform

import numpy as np

from harness.errors import HarnessError, deferred_interrupts

__all__ = [
    "init_backend",
    "ensure_backend",
    "init_kernels_only",
    "versions",
    "BACKENDS",
    "LLVM_TARGETS",
    "runnable_llvm_targets",
    "llvm_target",
    "pinned_llvm_target",
    "pinned_target_name",
]

log = logging.getLogger(__name__)

#: CLI name -> (Mitsuba variant, Dr.Jit backend of the ssct kernels)
BACKENDS = {"cpu": ("llvm_ad_rgb", "llvm"), "cuda": ("cuda_ad_rgb", "cuda")}

_cuda_checked: bool | None = None


def _mitsuba():
    try:
        import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later
    except ImportError as e:  # pragma: no cover - the venv has it
        raise HarnessError(f"cannot import mitsuba ({e}); run `make setup`") from None
    return mi


def _cuda_available() -> bool:
    """True when Dr.Jit can initialise its CUDA backend (probed once per process)."""
    global _cuda_checked
    if _cuda_checked is None:
        mi = _mitsuba()
        import drjit as dr  # deferred: drjit loads on first use; this module imports without it

        ok = "cuda_ad_rgb" in mi.variants()
        if ok:
            try:
                ok = bool(dr.has_backend(dr.JitBackend.CUDA))
            except Exception:  # driver problems surface as arbitrary errors
                ok = False
        _cuda_checked = ok
    return _cuda_checked


def _llvm_hint() -> str:
    path = os.environ.get("DRJIT_LIBLLVM_PATH")
    if path:
        return (
            f"DRJIT_LIBLLVM_PATH={path} did not load (Dr.Jit does not fall back when it is set); "
            "point it at libLLVM >= 16, e.g. DRJIT_LIBLLVM_PATH=$(bash scripts/find_llvm.sh)"
        )
    return "install libLLVM >= 16 (make setup) and set DRJIT_LIBLLVM_PATH=$(bash scripts/find_llvm.sh)"


def init_backend(name: str = "cpu") -> str:
    """Select the Mitsuba variant and the ssct backend; returns the variant.

    ``name`` is 'cpu' (``llvm_ad_rgb``), 'cuda' (``cuda_ad_rgb``) or 'auto'
    (CUDA when it works, else the CPU). Calling it again with the same choice
    does nothing. Raises HarnessError when CUDA is asked for and absent, or
    when the LLVM backend cannot be loaded. A Ctrl-C during the imports and the
    selection is held back until they finish (:func:`harness.errors.deferred_interrupts`).
    """
    with deferred_interrupts():
        return _init_backend(name)


def _init_backend(name: str) -> str:
    if name not in ("cpu", "cuda", "auto"):
        raise HarnessError(f"unknown backend {name!r}; use cpu, cuda or auto")
    mi = _mitsuba()
    import drjit as dr  # deferred: drjit loads on first use; this module imports without it

    from ssct import backend as ssct_backend  # deferred: ssct (and drjit) load on first use

    if name == "auto":
        name = "cuda" if _cuda_available() else "cpu"
        log.debug("backend auto -> %s", name)
    if name == "cuda" and not _cuda_available():
        raise HarnessError(
            "--backend cuda was asked for, but CUDA is not available here (no NVIDIA GPU/driver "
            "that Dr.Jit can initialise, or Mitsuba without cuda_ad_rgb); use --backend cpu or auto"
        )
    if name == "cpu" and not dr.has_backend(dr.JitBackend.LLVM):
        raise HarnessError("the Dr.Jit LLVM (CPU) backend is not available: " + _llvm_hint())
    variant, jit = BACKENDS[name]
    if mi.variant() != variant:
        try:
            mi.set_variant(variant)
        except (ImportError, AttributeError, RuntimeError) as e:
            raise HarnessError(f"cannot select the Mitsuba variant {variant}: {e}") from None
    try:
        ssct_backend.set_backend(jit)
    except RuntimeError as e:
        raise HarnessError(str(e)) from None
    return variant


def ensure_backend() -> None:
    """``init_backend('cpu')`` unless a Mitsuba variant is selected already."""
    mi = _mitsuba()
    if mi.variant() is None:
        init_backend("cpu")


def init_kernels_only(name: str = "cpu") -> str:
    """Select the ssct kernels' Dr.Jit backend without Mitsuba; returns it ('llvm' or 'cuda').

    ``name`` is 'cpu', 'cuda' or 'auto' (CUDA when Dr.Jit has it, else the CPU). Raises
    HarnessError for another name or when the backend cannot be selected.
    """
    with deferred_interrupts():
        return _init_kernels_only(name)


def _init_kernels_only(name: str) -> str:
    import drjit as dr  # deferred: drjit loads on first use; this module imports without it

    from ssct import backend as ssct_backend  # deferred: ssct (and drjit) load on first use

    if name == "auto":
        name = "cuda" if dr.has_backend(dr.JitBackend.CUDA) else "cpu"
    if name not in BACKENDS:
        raise HarnessError(f"unknown backend {name!r}; use cpu, cuda or auto")
    jit = BACKENDS[name][1]
    try:
        ssct_backend.set_backend(jit)
    except (RuntimeError, ValueError) as e:
        raise HarnessError(str(e)) from None
    return jit


def versions() -> dict:
    """Versions of everything that shapes a render: stored in every cache entry's meta.json."""
    import drjit as dr  # deferred: drjit loads on first use; this module imports without it

    mi = _mitsuba()
    from ssct import backend as ssct_backend  # deferred: ssct (and drjit) load on first use

    try:
        llvm = ".".join(str(v) for v in dr.detail.llvm_version())
    except Exception:
        llvm = None
    return {
        "mitsuba": mi.__version__,
        "drjit": dr.__version__,
        "numpy": np.__version__,
        "llvm": llvm,
        "variant": mi.variant(),
        "backend": ssct_backend.active(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


# -- the CPU backend's code-generation target ------------------------------------------------------

#: Common features of the generic x86-64 levels: what LLVM may use on every machine of the level.
_X86_64_V3 = (
    "+64bit,+avx,+avx2,+bmi,+bmi2,+cmov,+cx16,+cx8,+f16c,+fma,+fsgsbase,+fxsr,+invpcid,+lzcnt,+mmx,"
    "+movbe,+pclmul,+popcnt,+rdrnd,+sahf,+sse,+sse2,+sse3,+sse4.1,+sse4.2,+ssse3,+xsave,+xsaveopt"
)
#: Named LLVM targets: name -> (LLVM CPU, feature string, vector width in lanes, CPU flags needed).
#: ``x86-64-v3`` is every AVX2 machine (8 float lanes), ``x86-64-v4`` every AVX-512 one (16 lanes).
LLVM_TARGETS = {
    "x86-64-v3": ("haswell", _X86_64_V3 + ",-avx512f", 8, ("avx2", "fma", "bmi2")),
    "x86-64-v4": (
        "skylake-avx512",
        _X86_64_V3 + ",+avx512f,+avx512bw,+avx512cd,+avx512dq,+avx512vl,+evex512",
        16,
        ("avx2", "fma", "bmi2", "avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"),
    ),
}


def cpu_flags() -> frozenset:
    """The host CPU's feature flags (``/proc/cpuinfo``); empty where it cannot be read."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


def runnable_llvm_targets() -> list[str]:
    """The names of :data:`LLVM_TARGETS` this CPU can execute, lowest level first."""
    if platform.machine() not in ("x86_64", "AMD64"):
        return []
    flags = cpu_flags()
    return [name for name, t in LLVM_TARGETS.items() if all(f in flags for f in t[3])]


def _jit_core():
    """libdrjit-core with the three target functions of drjit 1.5 typed (no Python binding exists:
    the C++ symbols ``jit_llvm_set_target``, ``jit_llvm_target_cpu``, ``jit_llvm_target_features``,
    ``jit_llvm_vector_width``)."""
    import drjit as dr  # deferred: drjit loads on first use; this module imports without it

    core = ctypes.CDLL(os.path.join(os.path.dirname(dr.__file__), "libdrjit-core.so"))
    try:
        set_target = core._Z19jit_llvm_set_targetPKcS0_j
        get_cpu = core._Z19jit_llvm_target_cpuv
        get_features = core._Z24jit_llvm_target_featuresv
        get_width = core._Z21jit_llvm_vector_widthv
    except AttributeError as e:
        raise HarnessError(f"this Dr.Jit ({dr.__version__}) does not export the LLVM target functions ({e})") from None
    set_target.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint32]
    set_target.restype = None
    get_cpu.restype = get_features.restype = ctypes.c_char_p
    get_width.restype = ctypes.c_uint32
    return set_target, get_cpu, get_features, get_width


def llvm_target() -> tuple[str, str, int]:
    """(CPU, features, vector width) the LLVM backend compiles kernels for now."""
    import drjit as dr  # deferred: drjit loads on first use; this module imports without it

    if not dr.has_backend(dr.JitBackend.LLVM):
        raise HarnessError("the Dr.Jit LLVM (CPU) backend is not available: " + _llvm_hint())
    import drjit.llvm  # deferred: drjit loads on first use; this module imports without it

    dr.eval(drjit.llvm.Float(0) + 1)  # the backend reads the host's target when it first compiles
    _, get_cpu, get_features, get_width = _jit_core()
    return get_cpu().decode(), get_features().decode(), int(get_width())


@contextlib.contextmanager
def pinned_llvm_target(name: str):
    """Compile every LLVM kernel (the ssct kernels and Mitsuba's) for the generic target ``name``
    of :data:`LLVM_TARGETS` inside the block, and for the previous target after it.

    The LLVM backend compiles for the host by default: 8 float lanes with AVX2 and 16 with AVX-512,
    and some operations (reciprocals, rounding) differ in their last bits between the two, so the
    same kernel on the same input gives other bits on another CPU. Pinned to a generic level, the
    code and its results are the same on every CPU of that level and above (Dr.Jit keys its kernel
    caches by the target, so nothing compiled for another target is reused). Raises HarnessError
    when ``name`` is unknown or this CPU cannot execute it."""
    if name not in LLVM_TARGETS:
        raise HarnessError(f"unknown LLVM target {name!r}; known: {', '.join(LLVM_TARGETS)}")
    if name not in runnable_llvm_targets():
        need = ", ".join(LLVM_TARGETS[name][3])
        raise HarnessError(f"this CPU cannot execute LLVM target {name} (it needs {need})")
    from ssct.backend import forget_recordings  # deferred: ssct (and drjit) load on first use

    before, outer = llvm_target(), _PINNED[0]
    set_target = _jit_core()[0]
    cpu, features, width, _ = LLVM_TARGETS[name]
    forget_recordings()  # the frozen passes' kernels are the old target's
    set_target(cpu.encode(), features.encode(), width)
    _PINNED[0] = name
    try:
        yield name
    finally:
        forget_recordings()
        set_target(before[0].encode(), before[1].encode(), before[2])
        _PINNED[0] = outer


_PINNED: list = [None]


def pinned_target_name() -> str | None:
    """The :data:`LLVM_TARGETS` name :func:`pinned_llvm_target` holds now, or None (the host's)."""
    return _PINNED[0]
