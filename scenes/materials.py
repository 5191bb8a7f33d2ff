"""``materials``: a hall of real materials, each surface keeping its own GGX alpha.

The floor is aluminium (roughconductor) whose GGX alpha alternates between 0.02 and 0.3 from one
1 m tile to the next (a checkerboard texture on ``alpha``), so roughness seams run across the
image both near the camera (seen from above) and far down the hall (at grazing angles). A copper
panel (roughconductor, alpha 0.05) stands on the left wall (world -x: the image's right), a rough red plastic block (roughplastic,
alpha 0.3) and a smooth silver mirror (conductor) on the right, with diffuse
coloured walls, pillars and balls to reflect, lit by the sun and an area light. Scored at its own
materials (``--roughness scene``); a number overrides every glossy alpha like the other scenes.
"""

from __future__ import annotations

from .base import (
    Scene,
    area_light,
    box,
    checker,
    diffuse,
    directional_light,
    glossy_conductor,
    glossy_plastic,
    perspective,
    rectangle,
    scene_dict,
    sphere,
    textured_conductor,
)

HALF_W, LENGTH = 3.0, 12.0
#: The floor tiles' two GGX alphas and the fixed alphas of the other glossy surfaces.
TILE_ALPHAS = (0.02, 0.3)
METAL_ALPHA, PLASTIC_ALPHA = 0.05, 0.3


def build(width: int, height: int, roughness: float | None) -> dict:
    """The hall; ``roughness`` None keeps the materials above, a number sets every glossy alpha."""
    own = roughness is None
    if own:
        floor = textured_conductor(checker(TILE_ALPHAS[0], TILE_ALPHAS[1], 2 * HALF_W / 2, LENGTH / 2), "Al")
    else:
        floor = glossy_conductor(roughness, "Al")
    metal = glossy_conductor(METAL_ALPHA if own else roughness, "Cu")
    plastic = glossy_plastic(PLASTIC_ALPHA if own else roughness, [0.55, 0.08, 0.06])
    mirror = glossy_conductor(0.0 if own else roughness, "Ag")
    objs = {
        "floor": rectangle([0, 0, LENGTH / 2], "+y", [2 * HALF_W, LENGTH], floor),
        "left_wall": rectangle(
            [-HALF_W, 2.0, LENGTH / 2], "+x", [LENGTH, 4.0], diffuse(checker([0.75, 0.7, 0.6], [0.3, 0.45, 0.6], 12, 4))
        ),
        "right_wall": rectangle(
            [HALF_W, 2.0, LENGTH / 2],
            "-x",
            [LENGTH, 4.0],
            diffuse(checker([0.7, 0.72, 0.55], [0.6, 0.35, 0.25], 12, 4)),
        ),
        "mirror": rectangle([HALF_W - 0.05, 1.5, 8.5], "-x", [3.0, 2.6], mirror),
        "back_wall": rectangle([0, 2.0, LENGTH], "-z", [2 * HALF_W, 4.0], diffuse([0.6, 0.6, 0.6])),
        "copper_panel": rectangle([-HALF_W + 0.05, 1.2, 5.0], "+x", [3.0, 2.4], metal),
        "plastic_block": box([1.7, 0.6, 4.0], [1.2, 1.2, 2.0], plastic, rotate_y=20),
        "pillar_l": box([-1.4, 1.25, 8.0], [0.4, 2.5, 0.4], diffuse([0.2, 0.5, 0.25])),
        "pillar_r": box([1.4, 1.25, 8.0], [0.4, 2.5, 0.4], diffuse([0.8, 0.75, 0.3])),
        "ball_a": sphere([-0.6, 0.35, 2.6], 0.35, diffuse([0.15, 0.3, 0.8])),
        "ball_b": sphere([0.5, 0.25, 6.5], 0.25, diffuse([0.9, 0.5, 0.1])),
        "light": area_light([0, 3.95, 4.0], "-y", [1.5, 1.0], [12.0, 11.0, 9.0]),
        "sun": directional_light([0.3, -0.85, 0.45], [3.0, 2.9, 2.7]),
    }
    return scene_dict(
        width,
        height,
        perspective(width, height, origin=[0.0, 1.5, -0.8], target=[0.0, 0.7, 6.0], fov=72, far=60),
        objs,
    )


SCENE = Scene("materials", __doc__.split("\n\n", 1)[1].strip().replace("\n", " "), build, default_roughness=None)
