"""The stability suite: its cases, its checks (against stand-in methods with known faults),
its CLI, and the real methods through every case.

The real-method tests run the same cases as ``ssct-harness stability`` (the 1921x1081
case included) and fail on any failed safety check; documented limitations pass.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from harness.cli.main import main
from harness.report.stability import write_stability_report
from harness.suites import stability, stability_checks
from harness.suites.stability_cases import HZCT_FACING, StabilityCase, cases, get_case
from ssct import Frame, Reflection
from ssct.methods import METHODS, Method

QUICK = cases(big=False)
#: exact mirror hits of a few cases (for stand-ins that report hit points)
_SCENES_HITS = {"roughness_0": get_case("roughness_0").build().mirror_hits}


# -- stand-in methods ---------------------------------------------------------------------------------


def standin(frame: Frame, settings=None) -> Reflection:
    """A trivially safe 'method': the pixel's own colour on reflective pixels."""
    r = frame.reflective
    return Reflection(np.where(r[..., None], frame.color, 0.0).astype(np.float32), r.astype(np.float32))


def _with(frame, fn):
    out = standin(frame)
    fn(frame, out)
    return out


def nan_at_centre(frame, settings=None):
    def f(fr, o):
        o.radiance[fr.shape[0] // 2, fr.shape[1] // 2, 1] = np.nan

    return _with(frame, f)


def too_bright_at(ij):
    def method(frame, settings=None):
        def f(fr, o):
            i, j = min(ij[0], fr.shape[0] - 1), min(ij[1], fr.shape[1] - 1)
            o.radiance[i, j] = 1.01 * fr.max_radiance() + 1e-3

        return _with(frame, f)

    return method


def coverage_over_one(frame, settings=None):
    def f(fr, o):
        o.coverage[0, 0] = 1.5

    return _with(frame, f)


class Flaky:
    """Differs between runs at one pixel by one ulp."""

    def __init__(self):
        self.calls = 0

    def __call__(self, frame, settings=None):
        self.calls += 1
        o = standin(frame)
        if self.calls % 2 == 0:
            o.radiance[-1, -1, 0] = np.nextafter(o.radiance[-1, -1, 0], np.float32(1))
        return o


def discontinuous(frame, settings=None):
    """Switches to something else as soon as roughness > 0."""
    o = standin(frame)
    if (frame.roughness[frame.reflective] > 0).any():
        o.radiance *= 0.5
    return o


def drops_facing(frame, settings=None):
    """Like HZCT: no coverage on camera-facing rays."""
    o = standin(frame)
    facing = stability_checks.mirror_directions(frame)[..., 2] <= 0
    o.coverage[facing] = 0.0
    o.radiance[facing] = 0.0
    return o


def raises(frame, settings=None):
    raise RuntimeError("kernel exploded")


# -- the cases themselves -----------------------------------------------------------------------------


def test_case_names_unique_and_partners_precede():
    names = [c.name for c in cases(big=True)]
    assert len(names) == len(set(names))
    for k, c in enumerate(cases(big=True)):
        if c.continuity_with:
            assert c.continuity_with in names[:k]
    assert "res_1921x1081" in names and "res_1921x1081" not in [c.name for c in QUICK]


@pytest.mark.parametrize("case", QUICK, ids=lambda c: c.name)
def test_case_builds_a_valid_frame(case: StabilityCase):
    b = case.build()
    assert isinstance(b.frame, Frame)  # validated on construction
    assert b.frame.max_radiance() > 0


def test_cases_have_the_property_they_claim():
    by = {c.name: c.build() for c in QUICK}
    for name, r in (
        ("roughness_0", 0.0),
        ("roughness_1e-6", 1e-6),
        ("roughness_0.001", 1e-3),
        ("roughness_0.5", 0.5),
        ("roughness_1", 1.0),
    ):
        f = by[name].frame
        assert np.allclose(f.roughness[f.reflective], np.float32(r))
    # resolutions (W, H)
    for name, (w, h) in (("res_1x1", (1, 1)), ("res_1x64", (1, 64)), ("res_64x1", (64, 1)), ("res_3x5", (3, 5))):
        f = by[name].frame
        assert (f.camera.width, f.camera.height) == (w, h) and f.reflective.any()
    # grazing: the view axis is 1 degree below the horizon, the camera just above the floor
    f = by["grazing_1deg"].frame
    fwd = f.camera.world_to_view[2, :3]
    assert math.degrees(math.asin(-fwd[1])) == pytest.approx(1.0)
    # the mirror facing the camera: camera-facing rays whose hit is on screen
    for name in ("mirror_facing_camera", "parallel_to_image_plane"):
        b = by[name]
        rz = stability_checks.mirror_directions(b.frame)[..., 2]
        _, vis, _ = b.mirror_hits
        assert (b.frame.reflective & vis & (rz <= 0)).sum() > 30
    # parallel: some reflected rays have r_z = 0 exactly (to float64 rounding)
    b = by["parallel_to_image_plane"]
    rz = stability_checks.mirror_directions(b.frame)[..., 2]
    assert (b.frame.reflective & (np.abs(rz) < 1e-7)).sum() >= 10
    # zero-length: the centre pixel reflects straight back along the view axis
    f = by["zero_length_rays"].frame
    c = stability_checks.mirror_directions(f)[f.shape[0] // 2, f.shape[1] // 2]
    assert np.allclose(c, (0, 0, -1), atol=1e-7) and f.reflective[f.shape[0] // 2, f.shape[1] // 2]
    # near plane: every mirror ray heads back towards the camera and its hit lies in front of the mirror,
    # some behind the near plane or the camera itself
    b = by["near_plane_crossing"]
    rz = stability_checks.mirror_directions(b.frame)[..., 2]
    _, _, hit_z = b.mirror_hits
    m = b.frame.reflective
    assert m.sum() > 100 and (rz[m] < 0).all() and (hit_z[m] < b.frame.camera.near).sum() > 50
    # sky
    assert by["sky_only"].frame.sky.all() and not by["sky_only"].frame.reflective.any()
    f = by["hits_on_sky"].frame
    hit_px, _, _ = by["hits_on_sky"].mirror_hits
    assert (f.reflective & np.isnan(hit_px[..., 0])).sum() > 100 and f.sky.any()
    # depth ranges
    for name, near, far in (("depth_near1e-3_far1e5", 1e-3, 1e5), ("depth_near1e-4_far1e6", 1e-4, 1e6)):
        f = by[name].frame
        geo = np.isfinite(f.depth)
        assert (f.camera.near, f.camera.far) == (near, far)
        assert f.depth[geo].min() < 10 * near and f.depth[geo].max() > 0.4 * far
    # HDR
    assert by["hdr_sun"].frame.max_radiance() == pytest.approx(1e6)
    assert by["hdr_sun_glossy"].frame.max_radiance() == pytest.approx(1e6)
    # thin poles: at least one pole is narrower than a pixel
    assert len(by["thin_poles"].scene.rects) == 7


def test_big_case_is_1921x1081():
    assert get_case("res_1921x1081").big
    with pytest.raises(KeyError, match="unknown stability case"):
        get_case("nope")


# -- the checks, against stand-ins with known faults --------------------------------------------------


def _one(case_name, method, name="m"):
    return stability.run_suite([get_case(case_name)], {name: method}, thumbnails=False).results[0]


def test_standin_passes_every_quick_case():
    suite = stability.run_suite(QUICK, {"standin": standin}, thumbnails=False)
    bad = [(r.name, r.note) for r in suite.results if r.status != "pass"]
    assert not bad
    assert suite.passed and suite.counts() == {"pass": len(QUICK), "fail": 0, "limitation": 0}


def test_nan_is_caught_with_its_pixel():
    r = _one("roughness_0", nan_at_centre)
    assert not r.passed and r.status == "fail"
    assert r.checks["finite"]["passed"] is False and r.checks["finite"]["bad_pixels"] == 1
    assert r.worst_pixel["check"] == "finite" and r.worst_pixel["pixel"] == [16, 24]
    assert math.isnan(r.worst_pixel["value"]["radiance"][1])
    js = json.dumps(r.to_json(), allow_nan=False)  # strict JSON: NaN written as null (harness.io.jsonable)
    assert json.loads(js)["worst_pixel"]["value"]["radiance"][1] is None


def test_too_bright_is_caught_with_its_pixel():
    r = _one("hdr_sun", too_bright_at((3, 7)))
    assert r.checks["brightness"]["passed"] is False
    assert r.worst_pixel == {
        "check": "brightness",
        "pixel": [3, 7],
        "value": r.worst_pixel["value"],
        "limit": pytest.approx(1e6),
    }
    assert r.worst_pixel["value"][0] > 1e6


def test_brightness_has_only_a_tiny_tolerance():
    def just_over(frame, settings=None):
        o = standin(frame)
        o.radiance[0, 0] = frame.max_radiance() * (1 + 20 * stability_checks.BRIGHTNESS_RTOL)
        return o

    def within(frame, settings=None):
        o = standin(frame)
        o.radiance[0, 0] = frame.max_radiance() * (1 + 0.1 * stability_checks.BRIGHTNESS_RTOL)
        return o

    assert not _one("roughness_0", just_over).checks["brightness"]["passed"]
    assert _one("roughness_0", within).checks["brightness"]["passed"]


def test_coverage_out_of_range_is_caught():
    r = _one("res_3x5", coverage_over_one)
    assert r.checks["coverage_range"]["passed"] is False and r.worst_pixel["pixel"] == [0, 0]
    assert r.worst_pixel["value"] == 1.5


def test_radiance_where_nothing_was_found_is_caught():
    def glows(frame, settings=None):
        o = standin(frame)
        o.coverage[2, 1] = 0.0
        o.radiance[2, 1] = 0.25
        return o

    r = _one("res_3x5", glows)
    assert r.checks["miss_is_black"]["passed"] is False and r.worst_pixel["pixel"] == [2, 1]


def test_nondeterminism_is_caught_to_the_bit():
    r = _one("roughness_0", Flaky())
    assert r.checks["deterministic"]["passed"] is False
    assert r.worst_pixel["check"] == "deterministic" and r.worst_pixel["pixel"] == [31, 47]
    assert r.checks["deterministic"]["bad_pixels"] == 1


def test_discontinuity_at_roughness_zero_is_caught():
    suite = stability.run_suite(
        [get_case("roughness_0"), get_case("roughness_1e-6")], {"d": discontinuous}, thumbnails=False
    )
    r0, r1 = suite.results
    assert r0.passed and "continuity" not in r0.checks
    assert r1.checks["continuity"]["passed"] is False and r1.worst_pixel["check"] == "continuity"
    ok = stability.run_suite([get_case("roughness_0"), get_case("roughness_1e-6")], {"s": standin}, thumbnails=False)
    assert ok.results[1].checks["continuity"]["passed"]


def test_continuity_without_its_partner_fails_loudly():
    r = _one("roughness_1e-6", standin)
    assert r.checks["continuity"]["passed"] is False and "partner" in r.checks["continuity"]["error"]


def test_documented_limitation_is_marked_not_hidden():
    r = _one("mirror_facing_camera", drops_facing, name="hzct")
    assert r.passed and r.status == "limitation"
    assert r.note.startswith("limitation: " + HZCT_FACING)
    n, nv = r.hits["camera_facing"], r.hits["camera_facing_visible"]
    assert (
        n > nv > 0
        and f"coverage > 0 on 0 of {n} camera-facing reflective pixels, 0 of the {nv} whose mirror hit is on screen"
        in r.note
    )
    # the same method under another name has no documented limitation: its misses fail
    other = _one("mirror_facing_camera", drops_facing, name="other")
    assert not other.passed and other.status == "fail" and other.note.startswith("inaccurate: found ")
    assert other.checks["found"]["passed"] is False and other.checks["found"]["measured"] < 0.5
    # a limitation does not excuse a failed safety check
    r = _one("mirror_facing_camera", nan_at_centre, name="hzct")
    assert not r.passed and r.status == "fail"


def test_missed_hits_fail_the_accuracy_check():
    """A method that stays finite but finds nothing is a failure, not a green cell."""

    def finds_nothing(frame, settings=None):
        return Reflection(np.zeros(frame.color.shape, np.float32), np.zeros(frame.shape, np.float32))

    r = _one("roughness_0", finds_nothing)
    assert not r.passed and r.status == "fail"
    n = r.checks["found"]["reachable"]
    assert n > 500 and r.note == f"inaccurate: found 0 of {n} reachable on-screen mirror hits (0%, min 90%)"
    assert all(r.checks[k]["passed"] for k in ("finite", "brightness", "deterministic"))
    assert _one("roughness_0", standin).status == "pass"


def test_hits_off_by_more_than_a_pixel_fail_the_exact_check():
    def one_px_off(frame, settings=None):
        o = standin(frame)
        hp, _, _ = _SCENES_HITS["roughness_0"]
        o.diagnostics = {"hit_px": hp + np.array([1.5, 0.0])}
        return o

    r = _one("roughness_0", one_px_off)
    assert r.checks["found"]["passed"] and not r.checks["exact"]["passed"] and r.status == "fail"
    assert r.checks["exact"]["measured"] == 0.0


def test_back_face_hits_are_not_reachable():
    """mirror_facing_camera: the mirror sees the back of the thin pole, which the colour
    buffer does not hold; those pixels are left out of the accuracy checks."""
    b = get_case("mirror_facing_camera").build()
    _, visible, _ = b.mirror_hits
    reach = stability_checks.reachable_hits(b)
    assert reach.sum() < (visible & b.frame.reflective).sum()
    assert (reach <= (visible & b.frame.reflective)).all()


def test_a_raising_method_fails_its_cases_but_not_the_suite():
    suite = stability.run_suite(
        [get_case("res_1x1"), get_case("res_3x5")], {"boom": raises, "s": standin}, thumbnails=False
    )
    by = {(r.name, r.method): r for r in suite.results}
    assert by[("res_1x1", "boom")].status == "fail"
    assert "kernel exploded" in by[("res_1x1", "boom")].checks["runs"]["error"]
    assert by[("res_3x5", "s")].status == "pass"


def test_wrong_shapes_are_a_failed_run():
    def wrong(frame, settings=None):
        return Reflection(np.zeros((1, 1, 3), np.float32), np.zeros((1, 1), np.float32))

    r = _one("res_3x5", wrong)
    assert r.checks["runs"]["passed"] is False and "shape" in r.checks["runs"]["error"]


def test_report_files(tmp_path):
    suite = stability.run_suite([get_case("res_1x1"), get_case("hdr_sun")], {"s": standin, "nan": nan_at_centre})
    jp, hp = write_stability_report(suite, tmp_path / "out")
    data = json.loads(jp.read_text())
    assert {"name", "method", "passed", "checks", "worst_pixel", "note"} <= set(data["cases"][0])
    assert len(data["cases"]) == 4 and data["passed"] is False
    page = hp.read_text()
    assert page.startswith("<!DOCTYPE html>") and "FAIL" in page and "PASS" in page
    expected = page.count("<figcaption>expected mirror</figcaption>")  # analytic cases show their mirror image
    assert expected == len(suite.expected_thumbnails)
    assert page.count("data:image/png;base64,") == 2 + expected + 4  # colour buffers, mirror images, outputs
    assert 'class="cell fail"' in page and '<table class="checks">' in page  # failures in red, checks as tables
    assert "http" not in page.replace("http-equiv", "")  # self-contained
    assert len(page) < 200_000
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]  # no temp files left


# -- the CLI (stand-in methods put into the registry) -------------------------------------------------


@pytest.fixture
def standin_registry(monkeypatch):
    for name in list(METHODS):
        monkeypatch.setitem(
            METHODS,
            name,
            Method(name, name, METHODS[name].settings_cls, lambda f, s: standin(f), METHODS[name].sweep_fn),
        )


def test_cli_writes_json_and_html(tmp_path, standin_registry, capsys):
    out = tmp_path / "stab"
    rc = main(["stability", "--out", str(out), "--cases", "res_1x1,roughness_1e-6", "--quick"])
    assert rc == 0
    data = json.loads((out / "stability.json").read_text())
    got = {(c["name"], c["method"]) for c in data["cases"]}
    # the continuity partner roughness_0 was added and ran first
    assert got == {(n, m) for n in ("roughness_0", "roughness_1e-6", "res_1x1") for m in METHODS}
    assert [c["name"] for c in data["cases"]][0] == "roughness_0"
    assert (out / "stability.html").is_file()
    assert "stability: " in capsys.readouterr().out


def test_cli_exit_code_is_1_on_a_failed_check(tmp_path, monkeypatch):
    m = METHODS["sslr"]
    monkeypatch.setitem(
        METHODS, "sslr", Method("sslr", "SSLR", m.settings_cls, lambda f, s: nan_at_centre(f), m.sweep_fn)
    )
    rc = main(["stability", "--out", str(tmp_path), "--cases", "res_3x5", "--methods", "sslr"])
    assert rc == 1
    data = json.loads((tmp_path / "stability.json").read_text())
    assert data["cases"][0]["passed"] is False and data["cases"][0]["worst_pixel"]["check"] == "finite"


def test_cli_list(capsys):
    assert main(["stability", "--list"]) == 0
    out = capsys.readouterr().out
    assert "res_1921x1081" in out and "grazing_1deg" in out


# -- the real methods ---------------------------------------------------------------------------------


def _pipeline_missing() -> str | None:
    try:
        import ssct.pipeline  # noqa: F401
    except ImportError as e:
        return f"the ssct kernels are not there yet ({e})"
    return None


def test_cli_with_the_real_methods(tmp_path):
    why = _pipeline_missing()
    if why:
        pytest.skip(why)
    rc = main(["stability", "--out", str(tmp_path), "--cases", "res_3x5,sky_only,zero_length_rays"])
    data = json.loads((tmp_path / "stability.json").read_text())
    assert rc == (0 if data["passed"] else 1)
    assert {(c["name"], c["method"]) for c in data["cases"]} == {
        (n, m) for n in ("res_3x5", "sky_only", "zero_length_rays") for m in METHODS
    }
    assert data["backend"] == "llvm" and all(c["passed"] for c in data["cases"])


#: (case, method) -> a precise description of a known bug in the method; xfail(strict) until fixed.
#: (The published SSLR's continuity jump on mirror_facing_camera_r1e-6 is not a bug but the preset's
#: documented limitation, harness.suites.stability_cases.SSLR_PAPER_STRIDE: it passes as a limitation.)
KNOWN_BUGS: dict[tuple[str, str], str] = {}

ALL = cases(big=True)
REAL = [(c.name, m) for c in ALL for m in METHODS]


@pytest.fixture(scope="module")
def real_suite():
    why = _pipeline_missing()
    if why:
        pytest.skip(why)
    return {(r.name, r.method): r for r in stability.run_suite(ALL, dict(METHODS), thumbnails=False).results}


@pytest.mark.parametrize(
    "case_name,method",
    [
        pytest.param(
            c, m, marks=pytest.mark.xfail(strict=True, reason=KNOWN_BUGS[(c, m)]) if (c, m) in KNOWN_BUGS else ()
        )
        for c, m in REAL
    ],
    ids=[f"{c}-{m}" for c, m in REAL],
)
def test_real_method_is_stable(real_suite, case_name, method):
    r = real_suite[(case_name, method)]
    assert r.passed, f"{case_name} / {method}: {r.note}; worst pixel {r.worst_pixel}"
    lim = get_case(case_name).limitations
    accurate = all(r.checks[k]["passed"] for k in ("found", "exact") if k in r.checks)
    if method in lim or ("*" in lim and not accurate):
        assert r.status == "limitation" and r.note.startswith("limitation: ")
    elif "@paper" in method:
        # a published preset may miss an accuracy threshold: shown as a limitation, never as a pass
        assert r.status == ("pass" if accurate else "limitation")
    else:
        assert r.status == "pass", f"{case_name} / {method}: {r.note}"
