"""The CPU backend's code-generation target (harness.frames.backend.pinned_llvm_target): the gate
and the digest records compile for a generic x86-64 level, so their bits hold on every CPU."""

from __future__ import annotations

import numpy as np
import pytest

from harness.errors import HarnessError
from harness.frames import backend, synthetic
from ssct import METHODS

pytestmark = pytest.mark.usefixtures("llvm_kernels")


def test_the_target_is_pinned_inside_the_block_and_restored_after():
    before = backend.llvm_target()
    with backend.pinned_llvm_target("x86-64-v3") as name:
        assert name == "x86-64-v3"
        cpu, features, width = backend.llvm_target()
        assert (cpu, width) == ("haswell", 8) and "-avx512f" in features
    assert backend.llvm_target() == before


def test_the_target_is_restored_when_the_block_raises():
    before = backend.llvm_target()
    with pytest.raises(RuntimeError), backend.pinned_llvm_target("x86-64-v3"):
        raise RuntimeError("inside")
    assert backend.llvm_target() == before


def test_unknown_or_unrunnable_targets_are_refused(monkeypatch):
    with pytest.raises(HarnessError, match="unknown LLVM target 'x86-64-v9'"), backend.pinned_llvm_target("x86-64-v9"):
        pass
    monkeypatch.setattr(backend, "cpu_flags", lambda: frozenset({"sse2", "avx"}))
    with pytest.raises(HarnessError, match="cannot execute LLVM target x86-64-v3"):
        with backend.pinned_llvm_target("x86-64-v3"):
            pass
    assert backend.runnable_llvm_targets() == []


def test_a_pinned_kernel_gives_the_same_output_as_the_native_one_up_to_rounding():
    """The same method on the same frame under the AVX2 level and under the host's target: the
    same image to float32 rounding (the two ISAs differ in last bits, not in what they compute)."""
    frame = synthetic.floor_and_wall(48, 32, roughness=0.2).frame()
    native = METHODS["hzct"](frame)
    with backend.pinned_llvm_target("x86-64-v3"):
        pinned = METHODS["hzct"](frame)
    np.testing.assert_allclose(pinned.radiance, native.radiance, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(pinned.coverage, native.coverage, rtol=1e-4, atol=1e-5)
