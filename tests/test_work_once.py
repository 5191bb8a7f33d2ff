"""Work the passes do once that they used to do twice, and work a frame does not need, left out:
each shortcut gives bit for bit what the long way gives.

* a frame without a glossy pixel reads each hit once (``ssct.cone.mirror``), not through the
  cone loop (``ssct.cone.trace``);
* a retrying hybrid trace hands its validation to the cone and resolve passes
  (``TraceResult.hit``), which no longer validate again;
* SSLR's glossy growth (``SSLRSettings.glossy_stride``) leaves mirror pixels alone.
"""

import drjit as dr
import numpy as np
import pyramid_numpy
import pytest

from harness.frames import synthetic
from ssct import (
    HZCTSettings,
    SSCTSettings,
    SSLRSettings,
    backend,
    cone,
    get_method,
    preconvolve,
    trace,
    validate,
)
from ssct.methods import PAPER

pytestmark = pytest.mark.usefixtures("cpu_backend")


def _traced(frame, settings, fallback):
    """The hybrid trace of `frame`'s reflective pixels as the pipeline runs it."""
    gb, cam, rays = pyramid_numpy.rays_for_frame(frame)
    pyr = trace.build_pyramid(gb, settings, fallback=fallback)
    eps = settings.fallback_epsilon if fallback else None
    tr = trace.hybrid_trace(gb, pyr, rays, settings, cam["f"], epsilon=eps, fallback=fallback)
    return gb, cam, pyr, rays, tr


def _bits(values):
    return [np.asarray(v.numpy()).tobytes() for v in values]


@pytest.mark.parametrize(
    "settings",
    [HZCTSettings(), PAPER["hzct"], PAPER["ssct"]],
    ids=["hzct", "hzct@paper", "ssct@paper (normalize, extend)"],
)
def test_the_mirror_read_is_the_cone_loop_bit_for_bit(settings):
    frame = synthetic.looking_down(48, 36, roughness=0.0).frame()
    gb, cam, pyr, rays, tr = _traced(frame, settings, fallback=False)
    hit = validate.validate(gb, rays, tr.found, tr.t, settings, cam["f"])
    chain = preconvolve.packed_level(gb.color_target, ("r", "g", "b", "m"), gb.width, gb.height)
    alpha = backend.types().Float(np.zeros(dr.width(rays.x0), np.float32))
    loop_counts, read_counts = {}, {}
    loop = cone.trace(chain, pyr, rays, hit, alpha, settings, gb, cam["f"], loop_counts)
    read = cone.mirror(chain, hit, settings, read_counts)
    assert int(np.count_nonzero(hit.valid.numpy())) > 100
    assert _bits([*loop[0], loop[1], loop[2]]) == _bits([*read[0], read[1], read[2]])
    # the same circles, one read (the packed r, g, b, m: one fetch) each: the loop's extra taps are gone
    circles = read_counts["circles"][0].numpy().sum()
    assert circles == loop_counts["circles"][0].numpy().sum()
    assert read_counts["fetches_color"][0].numpy().sum() == circles
    taps = settings.aniso_taps if settings.footprint == "gaussian" else 1
    assert loop_counts["fetches_color"][0].numpy().sum() == taps * circles


@pytest.mark.parametrize("mode", ["hiz", "linear"])
def test_the_trace_hands_over_the_validation_of_every_final_hit(mode):
    """SSCT (fallback, retry 'unfinished'): TraceResult.hit is validate.validate of the final
    (found, t), field for field; with retry 'none' there is nothing to hand over."""
    frame = synthetic.looking_down(64, 48, roughness=0.0).frame()
    settings = SSCTSettings(fallback_mode=mode)
    gb, cam, _, rays, tr = _traced(frame, settings, fallback=True)
    assert tr.n_facing > 0 and tr.hit is not None
    again = validate.validate(gb, rays, tr.found, tr.t, settings, cam["f"])
    fields = ("valid", "x", "y", "pixel", "weight", "distance")
    assert _bits([getattr(tr.hit, k) for k in fields]) == _bits([getattr(again, k) for k in fields])
    assert _traced(frame, SSCTSettings(fallback_retry="none"), fallback=True)[-1].hit is None


def test_sslr_glossy_growth_leaves_mirror_pixels_alone():
    """On a mirror frame the glossy stride changes nothing, bit for bit."""
    frame = synthetic.looking_down(64, 48, roughness=0.0).frame()
    a = get_method("sslr")(frame, SSLRSettings(glossy_stride=0.0))
    b = get_method("sslr")(frame)
    assert a.radiance.tobytes() == b.radiance.tobytes()
    assert a.coverage.tobytes() == b.coverage.tobytes()
