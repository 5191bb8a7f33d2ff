"""The cases a comparison runs: a scene at one resolution and roughness, loaded lazily.

:class:`CaseSpec` is what :func:`harness.scoring.compare.compare` takes; :func:`mitsuba_cases`
builds them from the built-in ``scenes`` and from scene files, each ``load()`` rendering (or
reading from :mod:`harness.frames.cache`) its Frame and References when its turn comes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import scenes
from harness.errors import HarnessError
from harness.frames.cache_guard import has_environment
from harness.io.labels import roughness_alpha, roughness_label

__all__ = ["CaseSpec", "mitsuba_cases"]


@dataclasses.dataclass(frozen=True)
class CaseSpec:
    """A case to load: ``load()`` returns ``(frame, references)`` (rendered or from the cache)."""

    scene: str
    roughness: float | str  #: a GGX alpha, or "scene" (its own materials, harness.io.labels)
    resolution: tuple[int, int]
    load: Callable[[], tuple[Any, Any]]
    description: str = ""
    #: the fallbacks its Frame will be able to give ("environment", "probe"); None: not known
    #: before it loads (a case built elsewhere)
    fallbacks: frozenset | None = None


def mitsuba_cases(
    scene_names: Sequence[str],
    resolution: tuple[int, int],
    roughnesses: Sequence[float | str],
    *,
    scene_files: Sequence[str] = (),
    spp: int | None = None,
    force: bool = False,
    cache_dir=None,
    progress: bool = True,
    probe=None,
) -> list[CaseSpec]:
    """CaseSpecs whose ``load()`` renders (or reuses from the cache) a scene's Frame and References;
    a roughness is a GGX alpha or ``"scene"`` (every material as the scene has it, textures included).
    `probe` (None, ``"camera"`` or a world position x, y, z): the Frame's ``probe`` too, rendered
    there or read from the cache (:mod:`harness.frames.probe_cache`)."""

    kw = {"force": force, "cache_dir": cache_dir, "progress": progress}
    if spp is not None:
        kw["spp"] = spp
    W, H = resolution
    specs = []

    def spec(name, description, scene_for):
        for r in roughnesses:
            a = roughness_alpha(r)
            sky = has_environment(scene_for(a), W, H, a)
            can = frozenset({"environment"} if sky else set()) | ({"probe"} if probe is not None else set())
            specs.append(
                CaseSpec(
                    name,
                    roughness_label(r) if a is None else a,
                    (W, H),
                    lambda a=a: _load(scene_for(a), W, H, a, kw, probe),
                    description,
                    can,
                )
            )

    if scene_names:
        for name in scene_names:
            sc = scenes.get_scene(name)
            spec(name, getattr(sc, "description", ""), lambda r, sc=sc: sc)
    for path in scene_files:
        from harness.frames.scene_file import load_scene_file  # deferred: start-up time of the CLI (its XML parser)

        try:
            first = load_scene_file(path)
        except HarnessError:
            raise
        except Exception as e:  # name the file, never a traceback
            raise HarnessError(f"cannot load scene file {str(path)!r}: {type(e).__name__}: {e}") from None
        spec(
            getattr(first, "name", Path(path).stem),
            getattr(first, "description", str(path)),
            lambda r, path=path: load_scene_file(path, roughness=r),
        )
    return specs


def _load(scene, W: int, H: int, alpha, kw: dict, probe):
    """(frame, references) of one case; with `probe`, the frame carries the scene's probe there."""
    from harness.frames import cache as R  # deferred: harness.frames.cache loads drjit

    frame, refs = R.get_references(scene, W, H, alpha, **kw)
    if probe is None:
        return frame, refs
    from harness.frames.probe_cache import get_probe  # deferred: harness.frames.probe_cache loads drjit

    env = get_probe(scene, W, H, alpha, probe, cache_dir=kw.get("cache_dir"), force=kw.get("force", False))
    return frame.replace(probe=env), refs
