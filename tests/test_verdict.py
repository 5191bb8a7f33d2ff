"""The verdict (harness.scoring.verdict): one target, classes that add up, intervals, ties."""

import types

import numpy as np
import pytest
from report_fakes import fake_case, fake_method

from harness.scoring import compare as C
from harness.scoring import verdict as V

H, W = 64, 96


def _refs(truth, noise, seed=0, visible=None):
    """Two independent noisy renders of `truth` (relative noise `noise`), with a visible weight."""
    rng = np.random.default_rng(seed)
    r1 = truth * (1 + noise * rng.standard_normal(truth.shape))
    r2 = truth * (1 + noise * rng.standard_normal(truth.shape))
    albedo = np.full(truth.shape, 0.5, np.float32)
    vis = albedo if visible is None else albedo * visible[..., None]
    return types.SimpleNamespace(
        reflection=np.clip(r1, 0, None).astype(np.float32),
        reflection_seed2=np.clip(r2, 0, None).astype(np.float32),
        specular_albedo=albedo,
        visible_weight=vis.astype(np.float32),
    )


def _truth_image(seed=1):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:H, 0:W]
    base = 0.4 + 0.3 * np.sin(x / 9.0)[..., None] * np.cos(y / 7.0)[..., None]
    return (base * (0.8 + 0.4 * rng.random((H, W, 3)))).astype(np.float64)


def test_the_cross_term_relmse_recovers_a_known_error_within_its_interval():
    """Synthetic truth, a test with a known error, two noisy references: the cross term finds
    the error against the truth; the one-seed relMSE is inflated by the reference's noise."""
    truth = _truth_image()
    mask = np.ones((H, W), bool)
    rng = np.random.default_rng(7)
    test = truth * (1 + 0.05 * rng.standard_normal(truth.shape))
    known = float(((test - truth) ** 2 / (truth**2 + 0.01)).mean())
    refs = _refs(truth, noise=0.08, seed=3)
    s = V.score_output(test.astype(np.float32), V.Truth.of(refs, mask), keys=V.HEADLINE)
    lo, hi = s.interval["relmse"]
    assert lo <= known <= hi
    assert abs(s.metrics["relmse"] - known) < 0.1 * known
    one_seed = float(((test - refs.reflection) ** 2 / (refs.reflection.astype(np.float64) ** 2 + 0.01)).mean())
    assert one_seed > 2 * known and not lo <= one_seed <= hi  # what the cross term removes


def test_classes_partition_the_pixels_and_reproduce_the_total():
    truth = _truth_image()
    mask = np.ones((H, W), bool)
    mask[:4] = False
    visible = np.clip(np.linspace(-0.2, 1.2, W), 0, 1)[None, :].repeat(H, 0)  # off, partial and on screen
    refs = _refs(truth, 0.02, visible=visible)
    t = V.Truth.of(refs, mask)
    assert sum(c.sum() for c in t.classes.values()) == mask.sum()
    s = V.score_output((truth * 0.9).astype(np.float32), t)
    for key in V.HEADLINE:
        parts = sum(c["fraction"] * c["metrics"][key] for c in s.classes.values())
        assert parts == pytest.approx(s.metrics[key], abs=1e-6)
        lo, hi = s.interval[key]
        assert lo <= s.metrics[key] <= hi
    assert s.classes["on_screen"]["fraction"] == pytest.approx((visible[4:] >= V.ON_SCREEN).mean())
    assert set(s.metrics) == set(C.metrics.METRIC_KEYS)  # the other metrics against r1


def test_where_the_lobe_leaves_the_scene_off_screen_splits_in_two():
    """With the environment's share of each lobe, off screen splits into 'leaves the scene'
    (share >= LEAVES_SCENE) and 'hidden', a partition of it; the total is the three classes'."""
    truth = _truth_image()
    mask = np.ones((H, W), bool)
    visible = np.clip(np.linspace(-0.2, 1.2, W), 0, 1)[None, :].repeat(H, 0)
    refs = _refs(truth, 0.02, visible=visible)
    share = np.linspace(0, 1, H)[:, None].repeat(W, 1)  # top rows hidden, bottom rows escape
    refs.environment_weight = (refs.specular_albedo * share[..., None]).astype(np.float32)
    t = V.Truth.of(refs, mask)
    off, leaves, hidden = (t.classes[k] for k in ("off_screen", "leaves_scene", "hidden"))
    assert leaves.any() and hidden.any() and not (leaves & hidden).any()
    assert np.array_equal(leaves | hidden, off)
    assert np.array_equal(leaves, off & (share >= V.LEAVES_SCENE))
    s = V.score_output((truth * 0.9).astype(np.float32), t)
    parts = sum(s.classes[k]["fraction"] * s.classes[k]["metrics"]["flip_hdr"] for k in V.CLASSES)
    assert parts == pytest.approx(s.metrics["flip_hdr"], abs=1e-6)
    split = sum(s.classes[k]["fraction"] * s.classes[k]["metrics"]["flip_hdr"] for k in V.OFF_SCREEN_SPLIT)
    assert split == pytest.approx(s.classes["off_screen"]["fraction"] * s.classes["off_screen"]["metrics"]["flip_hdr"])


def test_two_outputs_inside_the_noise_tie_and_a_real_difference_does_not():
    truth = _truth_image()
    mask = np.ones((H, W), bool)
    t = V.Truth.of(_refs(truth, 0.02), mask)
    rng = np.random.default_rng(11)
    a = truth * (1 + 0.10 * rng.standard_normal(truth.shape))
    b = truth * (1 + 0.10 * rng.standard_normal(truth.shape))  # the same error, other noise
    c = truth * 1.3 + 0.02  # clearly worse
    outputs = {"a": a, "b": b, "c": c}
    scores = {k: V.score_output(np.clip(v, 0, None).astype(np.float32), t, keys=V.HEADLINE) for k, v in outputs.items()}
    flip = {k: s.sample("flip_hdr") for k, s in scores.items()}
    assert V.tied(flip["a"], flip["b"]) is True
    assert V.tied(flip["a"], flip["c"]) is False
    ranks = V.tie_ranks({k: s.metrics["flip_hdr"] for k, s in scores.items()}, flip)
    assert ranks == {"a": 1, "b": 1, "c": 3}
    assert V.tie_ranks({"x": 0.1, "y": 0.2}, {}) == {"x": 1, "y": 2}  # no samples: no tie


def test_results_json_has_classes_intervals_and_one_target(tmp_path):
    spec, scene = fake_case("floor", 64, 48)
    methods = {"good": fake_method("good", 1.0, scenes={(48, 64): scene}), "poor": fake_method("poor", 0.3)}
    comp = C.compare([spec], methods, sweep=True, runs=1, progress=False)
    doc = comp.data
    for e in doc["results"] + doc["sweep"]:
        assert set(e["classes"]) == set(V.CLASSES)
        for key in V.HEADLINE:
            total = sum(c["fraction"] * c["metrics"][key] for c in e["classes"].values() if c["metrics"])
            assert total == pytest.approx(e["metrics"][key], abs=1e-6)
            lo, hi = e["interval"][key]
            assert lo <= e["metrics"][key] <= hi
        assert not {"own", "limit", "below_limit", "metrics_vs_oracle", "rank_own"} & set(e)
    ranks = {e["method"]: (e["rank"], e["rank_on_screen"]) for e in doc["results"]}
    assert ranks["good"][0] == 1 and ranks["poor"][0] == 2
    (n,) = doc["reference_noise"]
    assert n["metrics"]["target"] == C.NOISE_TARGET and n["metrics"]["converged"] is (n["metrics"]["relmse"] <= 1e-3)
    for row in doc["budget"]["time"]["rows"]:
        if row["method"] is not None and row["next"] is not None:
            assert row["separated"] in (True, False) and len(row["difference"]) == 2
    # one HDR-FLIP map per distinct output and reference seed: the fake methods' sweep points
    # and the oracles are all different images, the diagnostics included
    fe = doc["config"]["flip_evaluations"]
    scored = len(doc["results"]) + len(doc["sweep"]) + len(doc["oracle"]) + len(doc["ratio_oracle"])
    scored -= sum(
        1
        for e in doc["results"]
        if any(s["settings"] == e["settings"] for s in doc["sweep"] if s["method"] == e["method"])
    )
    assert fe["outputs_scored"] == scored
    assert fe["hdr_maps"] == 2 * fe["distinct_outputs"] and fe["distinct_outputs"] <= fe["outputs_scored"]


def test_the_allocation_meets_its_aim_in_steps_and_within_its_cap():
    """harness.frames.adaptive.allocate: never fewer samples than a pixel has, in STEP multiples,
    at most MAX_FACTOR x spp, and the noise it predicts from the smoothed map is AIM x the target."""
    from harness.frames import adaptive as A

    rng = np.random.default_rng(5)
    mask = np.ones((40, 60), bool)
    mask[:, :5] = False
    noise = np.where(mask, rng.gamma(0.5, 0.02, mask.shape), 0.0)  # mean 0.01: 10x the target
    counts = np.where(mask, 512, 0)
    want = A.allocate(noise, counts, mask, 512, A.NOISE_TARGET)
    assert (want >= counts).all() and (want[~mask] == 0).all()
    assert (want[mask] % A.STEP == 0).all() and want.max() <= A.MAX_FACTOR * 512
    from scipy.ndimage import uniform_filter  # the box mean over the reflective pixels, as a reference

    m = mask.astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (uniform_filter(noise * m, A.SMOOTH, mode="constant") / uniform_filter(m, A.SMOOTH, mode="constant"))[mask]
    predicted = float(np.mean(s * counts[mask] / want[mask]))
    assert predicted == pytest.approx(A.AIM * A.NOISE_TARGET, rel=0.02)
    assert (A.allocate(noise * 0, counts, mask, 512, A.NOISE_TARGET) == counts).all()  # no noise: nothing added
