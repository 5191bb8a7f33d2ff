"""Built-in scenes: ``SCENES`` (name -> Scene, in display order) and ``get_scene``.

Each scene is one small module building a Mitsuba dict from primitives; see
:mod:`scenes.base` for the shared conventions (box-filtered film, GGX alpha =
roughness on the glossy surfaces, or, for ``materials``, each surface's own alpha, textured on its
floor; an environment emitter only in ``courtyard``).
"""

from __future__ import annotations

from collections import OrderedDict

from harness.errors import HarnessError

from .atrium import SCENE as _atrium
from .base import Scene
from .cornell import SCENE as _cornell
from .courtyard import SCENE as _courtyard
from .cylinder import SCENE as _cylinder
from .materials import SCENE as _materials
from .window import SCENE as _window

__all__ = ["SCENES", "Scene", "get_scene", "scene_names"]

SCENES: OrderedDict[str, Scene] = OrderedDict(
    (s.name, s) for s in (_cylinder, _window, _atrium, _cornell, _materials, _courtyard)
)


def scene_names() -> list[str]:
    return list(SCENES)


def get_scene(name: str) -> Scene:
    """The built-in scene called ``name``; HarnessError naming the known scenes otherwise."""
    try:
        return SCENES[name]
    except KeyError:
        raise HarnessError(f"unknown scene {name!r}; known scenes: {', '.join(SCENES)}") from None
