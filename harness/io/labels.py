"""The one way a case's roughness is named: a GGX alpha, or the scene's own materials.

A case's roughness is a float (every glossy surface of the scene gets that GGX alpha) or
:data:`SCENE_ROUGHNESS`, the string ``"scene"`` (``--roughness scene``): every material keeps
the alpha its scene gives it, textures included. The frames stage passes the latter on as None
(:func:`roughness_alpha`), which a scene file and a built-in scene read as "as the scene has it".
:func:`roughness_label` is the text every label, message, cache folder, export folder and page
name uses (``0.1``, ``0``, ``scene``); results.json holds the float or ``"scene"``.
"""

from __future__ import annotations

__all__ = ["SCENE_ROUGHNESS", "is_scene_roughness", "roughness_alpha", "roughness_label"]

#: The roughness of a case scored with its scene's own materials.
SCENE_ROUGHNESS = "scene"


def is_scene_roughness(r) -> bool:
    """True for the scene's own roughness: ``"scene"`` (a case) or None (the frames stage)."""
    return r is None or (isinstance(r, str) and r == SCENE_ROUGHNESS)


def roughness_alpha(r) -> float | None:
    """The GGX alpha override of a case's roughness: a float, or None for the scene's own."""
    return None if is_scene_roughness(r) else float(r)


def roughness_label(r) -> str:
    """``"scene"`` for the scene's own roughness, else the GGX alpha as ``%g`` (``0.1``, ``0``)."""
    return SCENE_ROUGHNESS if is_scene_roughness(r) else f"{float(r):g}"
