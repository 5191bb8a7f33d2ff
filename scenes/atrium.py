"""``atrium``: a Sponza-like atrium built from primitives.

A long courtyard with a glossy stone floor (roughplastic checkerboard, GGX
alpha = roughness) between two colonnades: round columns on the ground floor,
square piers on the upper gallery, box lintels and gallery slabs standing in
for the arches, glossy stone side walls behind them, an end wall, and no roof.
One directional light (the sun) lights it, so half the floor lies in the
colonnades' shadow. The camera stands at one end, looking down the atrium.
"""

from __future__ import annotations

from .base import (
    Scene,
    box,
    checker,
    cylinder,
    diffuse,
    directional_light,
    glossy_plastic,
    perspective,
    rectangle,
    scene_dict,
)

HALF_W, COL_X, LENGTH, N_BAYS = 4.5, 3.0, 22.0, 8
STOREY, GALLERY = 3.0, 2.4


def build(width: int, height: int, roughness: float) -> dict:
    stone = [0.70, 0.62, 0.50]
    floor_tex = checker([0.72, 0.66, 0.56], [0.45, 0.40, 0.34], 9, 22)  # 1 m slabs
    wall = glossy_plastic(roughness, checker(stone, [0.62, 0.52, 0.40], 22, 7))
    column = diffuse([0.78, 0.72, 0.62])
    objs = {
        "floor": rectangle([0, 0, LENGTH / 2], "+y", [2 * HALF_W, LENGTH], glossy_plastic(roughness, floor_tex)),
        "left_wall": rectangle([-HALF_W, 3.5, LENGTH / 2], "+x", [LENGTH, 7.0], wall),
        "right_wall": rectangle([HALF_W, 3.5, LENGTH / 2], "-x", [LENGTH, 7.0], wall),
        "end_wall": rectangle([0, 3.5, LENGTH], "-z", [2 * HALF_W, 7.0], wall),
    }
    bay = LENGTH / N_BAYS
    for side, sx in (("l", -1.0), ("r", 1.0)):
        x = sx * COL_X
        for i in range(N_BAYS + 1):
            z = i * bay
            objs[f"col_{side}{i}"] = cylinder([x, 0, z], [x, STOREY, z], 0.22, column)
            objs[f"pier_{side}{i}"] = box([x, STOREY + 0.45 + GALLERY / 2, z], [0.4, GALLERY, 0.4], column)
        # lintels ("arches") over each storey and the gallery floor / roof slabs behind them
        objs[f"lintel_{side}"] = box([x, STOREY + 0.2, LENGTH / 2], [0.5, 0.4, LENGTH + 0.4], column)
        objs[f"gallery_{side}"] = box(
            [sx * (COL_X + HALF_W) / 2, STOREY + 0.32, LENGTH / 2], [HALF_W - COL_X, 0.25, LENGTH], diffuse(stone)
        )
        objs[f"cornice_{side}"] = box([x, STOREY + 0.45 + GALLERY + 0.2, LENGTH / 2], [0.55, 0.4, LENGTH + 0.4], column)
    objs["sun"] = directional_light([0.35, -0.9, 0.25], [5.0, 4.7, 4.2])
    return scene_dict(
        width,
        height,
        perspective(width, height, origin=[0.0, 1.7, -1.2], target=[0.0, 1.1, 10.0], fov=70, far=100),
        objs,
    )


SCENE = Scene("atrium", __doc__.split("\n\n", 1)[1].strip().replace("\n", " "), build)
