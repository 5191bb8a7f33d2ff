"""``window``: a room with a window, seen looking steeply down at a glossy floor.

An upper-storey room (glossy floor, glossy front wall: roughplastic, GGX alpha =
roughness; diffuse side walls, back wall and ceiling, a dim ceiling lamp) has a
tall window opening in the front wall, the wall the camera faces. Outside, a
sun (directional light) lights a street far below and the facades of the
buildings across it. The camera looks down about 50 degrees, so most floor
reflections travel towards the camera in view space (negative view z) and hit
the front wall and the window, whose lower part is on screen; the upper part
of the window and what the reflections see through it are off screen.
"""

from __future__ import annotations

import math

from .base import (
    Scene,
    area_light,
    box,
    checker,
    diffuse,
    directional_light,
    glossy_plastic,
    perspective,
    rectangle,
    scene_dict,
)

ROOM_X, ROOM_Y, BACK_Z, FRONT_Z, WALL_T = 2.5, 2.6, -2.0, 1.6, 0.2
WIN_X, WIN_Y0, WIN_Y1 = 1.1, 0.15, 2.0
STREET_Y = -3.0
TILT_DEG = 50.0


def build(width: int, height: int, roughness: float) -> dict:
    eye = [0.0, 1.6, -0.5]
    t = math.radians(TILT_DEG)
    target = [eye[0], eye[1] - math.sin(t), eye[2] + math.cos(t)]
    wall = glossy_plastic(roughness, [0.78, 0.76, 0.72])
    zc, zt = FRONT_Z + WALL_T / 2, WALL_T
    objs = {
        "floor": rectangle(
            [0, 0, (BACK_Z + FRONT_Z) / 2],
            "+y",
            [2 * ROOM_X, FRONT_Z - BACK_Z],
            glossy_plastic(roughness, checker([0.36, 0.24, 0.14], [0.26, 0.16, 0.09], 10, 7)),
        ),
        # front wall: four boxes around the opening (its reveals are glossy too)
        "front_left": box([-(ROOM_X + WIN_X) / 2, ROOM_Y / 2, zc], [ROOM_X - WIN_X, ROOM_Y, zt], wall),
        "front_right": box([(ROOM_X + WIN_X) / 2, ROOM_Y / 2, zc], [ROOM_X - WIN_X, ROOM_Y, zt], wall),
        "front_below": box([0, WIN_Y0 / 2, zc], [2 * WIN_X, WIN_Y0, zt], wall),
        "front_above": box([0, (WIN_Y1 + ROOM_Y) / 2, zc], [2 * WIN_X, ROOM_Y - WIN_Y1, zt], wall),
        "left_wall": rectangle(
            [-ROOM_X, ROOM_Y / 2, (BACK_Z + FRONT_Z) / 2], "+x", [FRONT_Z - BACK_Z, ROOM_Y], diffuse([0.6, 0.62, 0.7])
        ),
        "right_wall": rectangle(
            [ROOM_X, ROOM_Y / 2, (BACK_Z + FRONT_Z) / 2], "-x", [FRONT_Z - BACK_Z, ROOM_Y], diffuse([0.6, 0.62, 0.7])
        ),
        "back_wall": rectangle([0, ROOM_Y / 2, BACK_Z], "+z", [2 * ROOM_X, ROOM_Y], diffuse([0.6, 0.62, 0.7])),
        "ceiling": rectangle(
            [0, ROOM_Y, (BACK_Z + FRONT_Z) / 2], "-y", [2 * ROOM_X, FRONT_Z - BACK_Z], diffuse([0.8, 0.8, 0.8])
        ),
        "lamp": area_light([0, ROOM_Y - 0.02, -0.6], "-y", [1.2, 0.6], [4.0, 3.8, 3.4]),
        # outside: the building's own facade below the room, the street, the buildings across it
        "facade": box([0, (STREET_Y + 0) / 2, zc], [2 * ROOM_X + 0.4, -STREET_Y, zt], diffuse([0.5, 0.45, 0.4])),
        "street": rectangle(
            [0, STREET_Y, 20], "+y", [80, 36], diffuse(checker([0.55, 0.55, 0.52], [0.35, 0.36, 0.38], 40, 18))
        ),
    }
    houses = [
        (-9.0, 6.0, 9.0, [0.75, 0.35, 0.25]),
        (-3.2, 5.0, 13.0, [0.85, 0.78, 0.55]),
        (2.4, 5.5, 10.5, [0.55, 0.65, 0.8]),
        (8.5, 6.5, 8.0, [0.8, 0.55, 0.45]),
        (0.0, 30.0, 4.0, [0.6, 0.6, 0.55]),
    ]
    for k, (x, w, h, c) in enumerate(houses):
        z0 = 9.0 if k < 4 else 16.0
        objs[f"house{k}"] = box(
            [x, STREET_Y + h / 2, z0 + 2.5], [w, h, 5.0], diffuse(checker(c, [0.12, 0.12, 0.16], 6, 8))
        )
    objs["sun"] = directional_light([0.15, -0.75, 0.65], [12.0, 11.4, 10.2])
    return scene_dict(width, height, perspective(width, height, eye, target, fov=85, far=100), objs)


SCENE = Scene("window", __doc__.split("\n\n", 1)[1].strip().replace("\n", " "), build)
