"""Keep the Mitsuba variant and the ssct Dr.Jit backend in step.

The one place that selects a backend. ``init_backend('cpu' | 'cuda' | 'auto')``
selects ``llvm_ad_rgb`` or ``cuda_ad_rgb`` in Mitsuba and the matching backend in
:mod:`ssct.backend`, so that G-buffers rendered by Mitsuba and the kernels that
consume them live on the same device; :func:`ensure_backend` selects the CPU when
nothing is selected yet; :func:`init_kernels_only` sets the ssct kernels' backend
alone, without importing Mitsuba (commands whose frames are analytic).
``versions()`` is recorded with every render.
"""

from __future__ import annotations

import logging
import os
import platform

from harness.errors import HarnessError, deferred_interrupts

__all__ = ["init_backend", "ensure_backend", "init_kernels_only", "versions", "BACKENDS"]

log = logging.getLogger(__name__)

#: CLI name -> (Mitsuba variant, Dr.Jit backend of the ssct kernels)
BACKENDS = {"cpu": ("llvm_ad_rgb", "llvm"), "cuda": ("cuda_ad_rgb", "cuda")}

_cuda_checked: bool | None = None


def _mitsuba():
    try:
        import mitsuba as mi
    except ImportError as e:  # pragma: no cover - the venv has it
        raise HarnessError(f"cannot import mitsuba ({e}); run `make setup`") from None
    return mi


def _cuda_available() -> bool:
    """True when Dr.Jit can initialise its CUDA backend (probed once per process)."""
    global _cuda_checked
    if _cuda_checked is None:
        mi = _mitsuba()
        import drjit as dr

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
    import drjit as dr

    from ssct import backend as ssct_backend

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
    import drjit as dr

    from ssct import backend as ssct_backend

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
    import drjit as dr
    import numpy as np

    mi = _mitsuba()
    from ssct import backend as ssct_backend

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
