"""``cylinder``: the paper's Fig. 1 set-up.

A wooden cylinder (striped brown diffuse, with a cap) stands on a glossy,
checkerboard-tiled floor (roughplastic, GGX alpha = roughness); a plastered
back wall, a red ball and a blue box give the floor more to reflect. The camera
looks down at the floor (about 30 degrees). Lit by a sun (directional) and a
rectangular area light above the scene.
"""

from __future__ import annotations

from .base import (
    Scene,
    area_light,
    box,
    checker,
    cylinder,
    diffuse,
    directional_light,
    disk,
    glossy_plastic,
    perspective,
    rectangle,
    scene_dict,
    sphere,
)


def build(width: int, height: int, roughness: float) -> dict:
    wood = checker([0.42, 0.24, 0.10], [0.28, 0.14, 0.05], 24, 1)  # vertical grain stripes
    floor_tiles = checker([0.75, 0.72, 0.66], [0.10, 0.09, 0.08], 16)  # 0.75 m tiles on a 12 m floor
    return scene_dict(
        width,
        height,
        perspective(width, height, origin=[0.0, 2.6, -3.4], target=[0.0, 0.45, 0.9], fov=60),
        {
            "floor": rectangle([0, 0, 0], "+y", [12, 12], glossy_plastic(roughness, floor_tiles)),
            "back_wall": rectangle(
                [0, 2.0, 3.2], "-z", [12, 4], diffuse(checker([0.85, 0.8, 0.7], [0.55, 0.6, 0.7], 12, 1))
            ),
            "log": cylinder([0, 0, 0.6], [0, 1.5, 0.6], 0.45, diffuse(wood)),
            "log_cap": disk([0, 1.5, 0.6], "+y", 0.45, diffuse([0.55, 0.36, 0.18])),
            "ball": sphere([-1.3, 0.4, 1.4], 0.4, diffuse([0.8, 0.12, 0.1])),
            "crate": box([1.35, 0.35, 1.7], [0.7, 0.7, 0.7], diffuse([0.15, 0.3, 0.75]), rotate_y=25),
            "sun": directional_light([-0.35, -0.8, 0.5], [2.2, 2.1, 1.9]),
            "lamp": area_light([0.8, 3.2, -0.6], "-y", [1.2, 1.2], [3.0, 3.0, 3.0]),
        },
    )


SCENE = Scene("cylinder", __doc__.split("\n\n", 1)[1].strip().replace("\n", " "), build)
