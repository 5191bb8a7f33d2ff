"""The lanes run in tile order (``ssct.output.tile_order``), and that order moves no output bit.

* ``tile_order`` against a plain loop over the tiles, partial tiles at the borders included;
* its errors name what is wrong;
* every built-in method gives the same images, paths, iteration counts and work counters in
  tile order as in row order (a tile side of 1), on frames whose sides are not multiples of the
  tile, mirror and glossy pixels side by side.
"""

import numpy as np
import pytest

from harness.frames import synthetic
from ssct import METHODS, output


def _loop_order(mask, tile):
    """The True pixels of `mask`, tile by tile (left to right, top to bottom), each tile row by row."""
    H, W = mask.shape
    out = []
    for ty in range(0, H, tile):
        for tx in range(0, W, tile):
            for y in range(ty, min(ty + tile, H)):
                out += [y * W + x for x in range(tx, min(tx + tile, W)) if mask[y, x]]
    return np.array(out, np.uint32)


@pytest.mark.parametrize("shape, tile", [((37, 70), 32), ((37, 70), 8), ((5, 3), 4), ((64, 64), 32), ((9, 11), 1)])
def test_tile_order_is_the_loop_over_tiles(shape, tile):
    mask = np.random.default_rng(7).random(shape) < 0.6
    got = output.tile_order(mask, tile)
    assert got.dtype == np.uint32
    np.testing.assert_array_equal(got, _loop_order(mask, tile))


def test_a_tile_of_one_pixel_is_row_order():
    mask = np.random.default_rng(3).random((13, 29)) < 0.5
    np.testing.assert_array_equal(output.tile_order(mask, 1), np.flatnonzero(mask.ravel()))


@pytest.mark.parametrize(
    "mask, tile, message",
    [(np.ones(5, bool), 32, r"must be \(H, W\), got shape \(5,\)"), (np.ones((4, 4), bool), 0, "at least 1, got 0")],
)
def test_tile_order_names_bad_input(mask, tile, message):
    with pytest.raises(ValueError, match=message):
        output.tile_order(mask, tile)


@pytest.fixture(scope="module")
def frames(cpu_backend):
    mirror = synthetic.floor_and_wall(75, 41, roughness=0.0).frame()
    return {
        "floor_wall_mixed": synthetic.roughness_halves(mirror, 0.0, 0.15),
        "looking_down_r0.1": synthetic.looking_down(70, 37, roughness=0.1).frame(),
    }


def _run(method, frame):
    out = method(frame, method.default_settings())
    d = out.diagnostics
    return out, {k: d[k] for k in ("path", "iterations", "hit_px") if k in d}, d["work"]


@pytest.mark.parametrize("name", sorted(METHODS))
def test_outputs_do_not_depend_on_the_lane_order(name, frames, monkeypatch):
    method = METHODS[name]
    for label, frame in frames.items():
        tiled, tiled_diag, tiled_work = _run(method, frame)
        with monkeypatch.context() as m:
            m.setattr(output, "LANE_TILE", 1)
            rows, rows_diag, rows_work = _run(method, frame)
        assert np.array_equal(tiled.radiance, rows.radiance), f"{name} on {label}: radiance"
        assert np.array_equal(tiled.coverage, rows.coverage), f"{name} on {label}: coverage"
        for key, value in tiled_diag.items():
            assert np.array_equal(value, rows_diag[key], equal_nan=True), f"{name} on {label}: diagnostics {key}"
        assert tiled_work == rows_work, f"{name} on {label}: work counters"
