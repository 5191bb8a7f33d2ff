"""The GGX-alpha -> cone-angle mapping, checked against Mitsuba's own
roughconductor lobe: the cone must hold LOBE_FRACTION of the sampled lobe."""

import numpy as np
import pytest

from ssct import cone

mi = pytest.importorskip("mitsuba")
pytestmark = pytest.mark.usefixtures("cpu_backend")


def _lobe_fraction_in_cone(alpha: float, theta_i_deg: float, n: int = 200_000) -> float:
    import drjit as dr

    bsdf = mi.load_dict(
        {"type": "roughconductor", "distribution": "ggx", "alpha": alpha, "material": "none"}
    )  # perfect conductor: F = 1, the lobe alone
    ti = np.radians(theta_i_deg)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(float(np.sin(ti)), 0.0, float(np.cos(ti)))
    si.n = mi.Normal3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(si.n)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(7, n)
    bs, w = bsdf.sample(mi.BSDFContext(), si, sampler.next_1d(), sampler.next_2d())
    wo = np.stack([np.asarray(bs.wo.x), np.asarray(bs.wo.y), np.asarray(bs.wo.z)])
    weight = np.asarray(w.x) * np.asarray(bs.pdf > 0)
    mirror = np.array([-np.sin(ti), 0.0, np.cos(ti)])
    ang = np.arccos(np.clip(mirror @ wo, -1, 1))
    inside = ang <= cone.cone_half_angle(alpha)
    return float((weight * inside).sum() / weight.sum())


@pytest.mark.parametrize("alpha, tol", [(0.02, 0.02), (0.1, 0.02), (0.3, 0.08)])
def test_cone_holds_the_stated_fraction_at_normal_incidence(alpha, tol):
    """Exact for small alpha (the half vector's angle doubles at normal
    incidence); at alpha = 0.3 shadowing-masking shifts energy inwards
    (measured 0.57)."""
    frac = _lobe_fraction_in_cone(alpha, 0.0)
    assert frac == pytest.approx(cone.LOBE_FRACTION, abs=tol)


@pytest.mark.parametrize("theta_i", [30.0, 60.0, 80.0])
def test_cone_fraction_stays_near_the_target_off_normal(theta_i):
    """Away from normal incidence the GGX lobe changes shape; for the
    roughness range of the scenes the cone still holds 45-70% of it
    (measured at alpha 0.1: 0.54, 0.64, 0.64 at 30, 60, 80 degrees)."""
    frac = _lobe_fraction_in_cone(0.1, theta_i)
    assert 0.45 <= frac <= 0.70


def test_cone_angle_is_continuous_at_zero():
    assert cone.cone_half_angle(0.0) == 0.0
    assert cone.cone_half_angle(1e-6) == pytest.approx(2e-6, rel=1e-3)


def test_cone_angle_is_capped_below_ninety_degrees():
    """alpha = 1 maps to pi/2 without the cap, where float32 tan() is negative (-2.3e7):
    the blur radius went negative and the roughest surfaces came out as mirrors."""
    import drjit as dr

    from ssct import backend

    T = backend.types()
    theta = cone.cone_half_angle(T.Float([0.5, 0.9, 1.0]))
    t = dr.tan(theta).numpy()
    assert (t > 0).all() and np.isfinite(t).all()
    assert np.all(np.diff(t) >= 0)
    assert cone.cone_half_angle(1.0) == pytest.approx(cone.MAX_HALF_ANGLE)
