"""``cornell``: a Cornell box with a glossy floor and a glossy back wall.

Red left wall, green right wall, white ceiling (diffuse), a white glossy floor
and back wall (roughplastic, GGX alpha = roughness), a tall and a short box,
lit by an area light just below the ceiling. The box is widened to the 16:9
frame and open at the front, where the camera is, a little above mid-height
and looking slightly down.
"""

from __future__ import annotations

from .base import Scene, area_light, box, diffuse, glossy_plastic, perspective, rectangle, scene_dict

HALF_W = 1.6  # x in [-1.6, 1.6], y in [0, 2], z in [-1, 1]; Mitsuba images show world -x on the right


def build(width: int, height: int, roughness: float) -> dict:
    white = [0.72, 0.71, 0.68]
    return scene_dict(
        width,
        height,
        perspective(width, height, origin=[0.0, 1.25, -3.6], target=[0.0, 0.85, 0.0], fov=58),
        {
            "floor": rectangle([0, 0, 0], "+y", [2 * HALF_W, 2], glossy_plastic(roughness, white)),
            "back_wall": rectangle([0, 1, 1], "-z", [2 * HALF_W, 2], glossy_plastic(roughness, white)),
            "ceiling": rectangle([0, 2, 0], "-y", [2 * HALF_W, 2], diffuse(white)),
            "left_wall": rectangle([HALF_W, 1, 0], "-x", [2, 2], diffuse([0.63, 0.07, 0.05])),
            "right_wall": rectangle([-HALF_W, 1, 0], "+x", [2, 2], diffuse([0.12, 0.45, 0.09])),
            "tall_box": box([0.45, 0.6, 0.35], [0.6, 1.2, 0.6], diffuse(white), rotate_y=17),
            "short_box": box([-0.45, 0.3, -0.3], [0.6, 0.6, 0.6], diffuse(white), rotate_y=-18),
            "light": area_light([0, 1.985, 0], "-y", [0.7, 0.5], [30.0, 22.0, 9.0]),
        },
    )


SCENE = Scene("cornell", __doc__.split("\n\n", 1)[1].strip().replace("\n", " "), build)
