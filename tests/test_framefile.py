"""A Frame as one .npz file (harness/io/framefile.py), the gate's stored input: every field and the
environment come back bit for bit, and a file that holds half an environment is refused."""

from __future__ import annotations

import io

import numpy as np
import pytest

from harness.errors import HarnessError
from harness.frames import synthetic
from harness.io.digest import frame_digest
from harness.io.framefile import frame_bytes, load_frame
from scenes.courtyard import sky
from ssct.frame import Environment


def _frames():
    bare = synthetic.looking_down(24, 16, roughness=0.1).frame()
    return bare, bare.replace(environment=Environment(sky(9, 16)))


def test_a_frame_and_its_environment_come_back_bit_for_bit(tmp_path):
    for frame in _frames():
        path = tmp_path / "f.npz"
        path.write_bytes(frame_bytes(frame))
        back = load_frame(path)
        for name in ("color", "depth", "normal", "roughness", "specular_albedo", "reflective"):
            assert np.array_equal(getattr(back, name), getattr(frame, name)), name
        if frame.environment is None:
            assert back.environment is None
        else:
            assert np.array_equal(back.environment.radiance, frame.environment.radiance)
            assert back.environment.source == frame.environment.source
        assert frame_digest(back) == frame_digest(frame)


def test_the_environment_enters_the_digest():
    bare, lit = _frames()
    assert frame_digest(bare) != frame_digest(lit)


def test_half_an_environment_is_refused(tmp_path):
    _, lit = _frames()
    with np.load(io.BytesIO(frame_bytes(lit))) as z:
        members = {k: z[k] for k in z.files if k != "environment_source"}
    path = tmp_path / "half.npz"
    np.savez_compressed(path, **members)
    with pytest.raises(HarnessError, match="has environment but not environment_source"):
        load_frame(path)
