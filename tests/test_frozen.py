"""What makes a method call cost its kernels: frozen passes (ssct.backend.frozen), the per-frame
cache (ssct.framecache) and deferred diagnostic maps (ssct.diagnostics). None of them may move a
bit: every output equals the one the same call makes with freezing off."""

import pickle

import drjit as dr
import numpy as np
import pytest

from harness.frames import synthetic
from ssct import METHODS, framecache, pipeline
from ssct.diagnostics import Diagnostics
from ssct.methods import HZCTSettings, SSLRSettings

pytestmark = pytest.mark.usefixtures("llvm_kernels")


def _frames():
    """Two frames of one size with different reflective pixels (lane counts), and another size."""
    return {
        "floor 48x32": synthetic.floor_and_wall(48, 32, roughness=0.2).frame(),
        "box 48x32": synthetic.looking_down(48, 32, roughness=0.1).frame(),
        "floor 41x27": synthetic.floor_and_wall(41, 27, roughness=0.1).frame(),
    }


def _bits(r) -> tuple:
    return r.radiance.tobytes(), r.coverage.tobytes(), repr(sorted(r.diagnostics["work"].items()))


def _unfrozen(method, frame, settings=None):
    with dr.scoped_set_flag(dr.JitFlag.KernelFreezing, False):
        return _bits(method(frame, settings))


@pytest.mark.parametrize("name", ["sslr", "hzct", "ssct", "sssr"])
def test_replays_are_the_bits_of_an_unfrozen_call_across_sizes_and_lane_counts(name):
    method, frames = METHODS[name], _frames()
    assert frames["floor 48x32"].reflective.sum() != frames["box 48x32"].reflective.sum()
    want = {k: _unfrozen(method, f) for k, f in frames.items()}
    for k in ["floor 48x32", "box 48x32", "floor 48x32", "floor 41x27", "box 48x32", "floor 41x27"]:
        assert _bits(method(frames[k])) == want[k], k


@pytest.mark.parametrize(
    "name, knob, values, frame",
    [
        ("hzct", "cone_steps", (1, 7), "box 48x32"),
        # Dr.Jit's own key replays an old recording for a Python int once it has seen it change
        ("hzct", "max_iterations", (5, 3, 9, 64, 2), "floor 48x32"),
        ("sslr", "extent_steps", (2, 16), "box 48x32"),
    ],
)
def test_a_changed_knob_records_anew_and_changes_the_output(name, knob, values, frame):
    cls = HZCTSettings if name == "hzct" else SSLRSettings
    method, frame = METHODS[name], _frames()[frame]
    settings = [cls(**{knob: v}) for v in values]
    want = [_unfrozen(method, frame, s) for s in settings]
    assert len({w[:2] for w in want}) >= min(3, len(values)), f"{knob} {values} should change the output"
    for s, w in [*zip(settings, want), *zip(settings, want)]:
        assert _bits(method(frame, s)) == w, (knob, getattr(s, knob))


def test_a_repeated_call_replays_instead_of_recording():
    frame = _frames()["box 48x32"]
    # the first calls may record more than once: an input that one call leaves unevaluated and
    # the next finds evaluated (a frame's cached arrays, a recording of an earlier test that
    # matches) is another layout; then every call replays
    for _ in range(3):
        METHODS["hzct"](frame)
    n = pipeline.cone_pass.n_recordings
    for _ in range(4):
        METHODS["hzct"](frame)
    assert pipeline.cone_pass.n_recordings == n


def test_the_frame_cache_keeps_one_gbuffer_and_lane_order_per_frame():
    a, b = _frames()["floor 48x32"], _frames()["floor 48x32"]
    assert framecache.gbuffer(a) is framecache.gbuffer(a)
    assert framecache.gbuffer(a) is not framecache.gbuffer(b)  # an equal but other frame
    idx, dev = framecache.lanes(a)
    assert not idx.flags.writeable and np.array_equal(dev.numpy(), idx)
    assert framecache.cached(a) == 2


def test_diagnostic_maps_are_made_when_first_read_and_then_kept():
    r = METHODS["hzct"](_frames()["floor 48x32"])
    d = r.diagnostics
    assert isinstance(d, Diagnostics) and sorted(d.pending()) == ["circles", "hit_px", "iterations", "path"]
    path = d["path"]
    assert path.dtype == np.int8 and path.shape == r.coverage.shape and "path" not in d.pending()
    assert d["path"] is path
    plain = dict(d)  # every value made
    assert not d.pending() and isinstance(plain["iterations"], np.ndarray)
    back = pickle.loads(pickle.dumps(METHODS["sssr"](_frames()["box 48x32"]).diagnostics))
    assert not back.pending() and back["hit_px"].shape == (32, 48, 2)


def test_diagnostics_behave_as_a_dict():
    d = Diagnostics(a=1)
    calls = []
    d.defer("m", lambda: calls.append(1) or np.ones(2))
    assert "m" in d and len(d) == 2 and not calls
    assert d.get("m").sum() == 2 and d.get("x", 5) == 5 and calls == [1]
    d.defer("n", lambda: 3)
    d.update(n=4)
    assert d["n"] == 4 and d.pending() == []
    assert {**d}["a"] == 1 and d.pop("a") == 1 and "a" not in d


def test_a_new_llvm_target_records_anew():
    """Recordings hold the kernels of the target they were made for: inside a pinned target a
    call gives that target's bits, not a replay of the host's kernels."""
    from harness.frames.backend import pinned_llvm_target

    method, frame = METHODS["hzct"], _frames()["floor 41x27"]
    method(frame)  # recorded for the host
    with pinned_llvm_target("x86-64-v3"):
        want = _unfrozen(method, frame)
        assert _bits(method(frame)) == want and _bits(method(frame)) == want
