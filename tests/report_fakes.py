"""Synthetic stand-ins for the report tests: analytic frames (harness.frames.synthetic), fake
references built from their exact mirror hits, and fake methods behind the real
ssct.methods.Method interface. No Mitsuba, no kernels: a whole report in seconds."""

from __future__ import annotations

import dataclasses
import types

import numpy as np

from harness.frames import synthetic
from harness.frames.cases import CaseSpec
from ssct.frame import Reflection
from ssct.methods import Method


def mirror_lookup(scene, frame):
    """Colour-buffer radiance at every pixel's mirror hit, and where that hit is on screen."""
    px, vis, _ = scene.mirror_hits(frame)
    H, W = frame.shape
    found = np.zeros((H, W, 3), np.float32)
    ij = np.floor(np.nan_to_num(px[vis])).astype(int)
    found[vis] = frame.color[np.clip(ij[:, 1], 0, H - 1), np.clip(ij[:, 0], 0, W - 1)]
    return found, vis


def fake_case(name="floor", width=64, height=48, roughness=0.1, builder=synthetic.floor_and_wall, seed=0):
    scene = builder(width, height, roughness=roughness)
    frame = scene.frame()
    found, vis = mirror_lookup(scene, frame)
    rng = np.random.default_rng(seed)
    offscreen = np.float32(0.35)
    a = frame.specular_albedo
    reflection = a * np.where(vis[..., None], found, offscreen)
    oracle = a * found
    seed2 = np.clip(reflection * (1 + 0.02 * rng.standard_normal(reflection.shape)), 0, None).astype(np.float32)
    refs = types.SimpleNamespace(
        reflection=reflection.astype(np.float32),
        reflection_seed2=seed2,
        oracle=oracle.astype(np.float32),
        ratio_oracle=oracle.astype(np.float32),  # a mirror lobe is whole on screen or not at all
        visible_weight=(a * vis[..., None]).astype(np.float32),
        specular_albedo=a,
        full=(frame.color + reflection).astype(np.float32),
        meta={"spp": 64, "seed": 0, "synthetic": True},
    )
    return CaseSpec(
        name, float(roughness), (width, height), lambda: (frame, refs), f"synthetic {name} ({builder.__name__})"
    ), scene


@dataclasses.dataclass(frozen=True)
class FakeSettings:
    steps: int = 8
    blur: float = 0.0
    cone_steps: int = 7
    resolution_scale: float = 1.0  # the Method wrapper (ssct.rescale) reads it


def fake_method(name, quality=1.0, nan=False, scenes=None):
    """A method that finds a share of the mirror hits growing with `steps`, with fake pass times."""

    def run(frame, settings):
        scene = (scenes or {}).get(frame.shape)
        found, vis = mirror_lookup(scene, frame) if scene is not None else (frame.color * 0.5, frame.reflective)
        H, W = frame.shape
        i, j = np.indices((H, W))
        share = ((i * 7919 + j * 104729) % 997) / 997.0  # a fixed pseudo-random pattern
        keep = vis & (share < min(1.0, quality * settings.steps / 16))
        rad = np.where(keep[..., None], found, 0).astype(np.float32)
        if nan:
            rad[0, 0, 0] = np.nan
        diag = {"iterations": np.where(keep, settings.steps, 0).astype(np.int32), "passes_run": 2, "path": "linear"}
        return Reflection(
            rad,
            keep.astype(np.float32),
            {"trace": 0.1 * settings.steps, "cone": 0.01 * settings.cone_steps, "composite": 0.05},
            diag,
        )

    def sweep():
        return [FakeSettings(steps=s) for s in (2, 4, 8, 16)]

    return Method(name, name.upper(), FakeSettings, run, sweep)
