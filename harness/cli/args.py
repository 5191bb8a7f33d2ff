"""The CLI's shared arguments: one ``add_*`` per flag that several commands take (one help text
each), and the checks that need argparse or the reference spp bound.

The bounds and list parsers themselves live in :mod:`harness.scoring.limits` (pure validation, so
that scoring, frames and suites use them without importing the CLI); they are imported here so that
commands take everything argument-shaped from one module. Each raises HarnessError naming the bad value.
"""

from __future__ import annotations

import argparse

from harness.errors import HarnessError
from harness.frames import cache, cluster
from harness.frames.render import MAX_SPP
from harness.scoring.plugins import DEFAULT_PLUGIN_TIMEOUT

__all__ = [
    "CACHE_DIR_HELP",
    "check_spp",
    "add_backend",
    "add_cache_dir",
    "add_force_references",
    "add_scenes",
    "add_scene_file",
    "add_probe",
    "add_resolution",
    "add_roughness",
    "add_case_roughness",
    "add_spp",
    "add_methods",
    "add_out",
    "add_wide",
    "add_cluster_args",
    "with_cluster",
]


def check_spp(value, flag: str = "--spp") -> int:
    """An spp in [1, MAX_SPP]."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise HarnessError(f"{flag} must be an integer in [1, {MAX_SPP}], got {value!r}")
    if value < 1:
        raise HarnessError(f"{flag} must be >= 1, got {value}")
    if value > MAX_SPP:
        raise HarnessError(f"{flag} must be at most {MAX_SPP}, got {value}")
    return value


#: The one help text of --cache-dir (harness.frames.cache.cache_root decides the folder).
CACHE_DIR_HELP = "reference cache folder (default: $SSCT_CACHE_DIR, else <repo>/references/cache)"


def add_backend(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--backend",
        choices=["cpu", "cuda", "auto"],
        default="cpu",
        help="Dr.Jit/Mitsuba backend: cpu (LLVM, default), cuda, or auto (CUDA when it works)",
    )


def add_cache_dir(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cache-dir", default=None, help=CACHE_DIR_HELP)


def add_force_references(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force-references", action="store_true", help="render the references again even when cached")


def add_scenes(
    p: argparse.ArgumentParser,
    default: str | None = "all",
    *,
    known: str = "built-in scenes",
    default_help: str | None = None,
    files_verb: str | None = None,
) -> None:
    """--scenes: ``known`` names what the names are checked against; ``files_verb`` (e.g. 'compares')
    documents 'none' together with --scene-file."""
    text = f"comma-separated {known}, or 'all' (default: {default_help or default})"
    if files_verb:
        text += f"; 'none' with --scene-file {files_verb} only the files"
    p.add_argument("--scenes", default=default, help=text)


def add_scene_file(p: argparse.ArgumentParser, verb: str) -> None:
    """--scene-file, repeatable; ``verb`` says what the command does with it (e.g. 'compare')."""
    p.add_argument(
        "--scene-file",
        action="append",
        default=[],
        metavar="PATH",
        help=f"also {verb} a Mitsuba XML scene file (repeatable); checked before anything renders",
    )


def add_probe(p: argparse.ArgumentParser) -> None:
    """--probe: a reflection probe Mitsuba renders for every case (a method's fallback='probe')."""
    p.add_argument(
        "--probe",
        default=None,
        metavar="X,Y,Z",
        help="render a reflection probe at this world position ('camera': each case's camera) for "
        "the methods' fallback='probe' (cached beside the references); default: none",
    )


def add_resolution(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument("--resolution", default=default, help=f"WIDTHxHEIGHT (default: {default})")


def add_roughness(
    p: argparse.ArgumentParser, default: str | None, *, default_help: str | None = None, one: bool = False
) -> None:
    """--roughness: comma-separated GGX alphas in [0, 1] and 'scene' (each material as the scene has
    it, textures included), or a single one (``one``)."""
    what = (
        "GGX alpha in [0, 1], or 'scene' (every material as the scene has it)"
        if one
        else "comma-separated GGX alphas in [0, 1] and 'scene' (every material as the scene has it, "
        "textures included), e.g. 0,0.1,scene"
    )
    p.add_argument("--roughness", default=default, help=f"{what} (default: {default_help or default})")


def add_case_roughness(p: argparse.ArgumentParser, default: str) -> None:
    """--roughness of the commands that score or export built-in scenes case by case: left out, each
    built-in scene with its own materials (``materials``) is taken at 'scene' and every other scene
    and scene file at ``default`` (kept as ``args.roughness_default``); given, it applies to all."""
    add_roughness(p, None, default_help=f"{default}; 'scene' for a built-in scene with its own materials (materials)")
    p.set_defaults(roughness_default=default)


def add_spp(p: argparse.ArgumentParser, default: int | None = None) -> None:
    """--spp of the references' lobe renders; None: harness.frames.cache.DEFAULT_SPP."""
    shown = f"{cache.DEFAULT_SPP}, harness.frames.cache.DEFAULT_SPP" if default is None else default
    p.add_argument(
        "--spp",
        type=int,
        default=default,
        help=f"reference lobe samples per pixel, in [1, {MAX_SPP}] (default: {shown})",
    )


def add_methods(
    p: argparse.ArgumentParser,
    default: str = "all",
    *,
    known: str = "method names",
    plugins: bool = True,
    default_help: str | None = None,
    plugin_timeout: bool = True,
) -> None:
    """--methods: ``known`` names what the names are checked against; ``plugins``: module.path:NAME
    allowed; ``plugin_timeout``: also --plugin-timeout (harness.scoring.plugins.set_plugin_timeout)."""
    text = f"comma-separated {known}"
    if plugins:
        text += " (module.path:NAME for a plugin: an ssct.Method or a callable f(frame, settings) -> Reflection)"
    text += "; name[knob=value,...] runs one at other settings, e.g. 'ssct[cone_steps=3],sslr'"
    p.add_argument("--methods", default=default, help=f"{text}, or 'all' (default: {default_help or default})")
    if plugin_timeout:
        p.add_argument(
            "--plugin-timeout",
            type=float,
            default=None,
            metavar="SECONDS",
            help="seconds one call of a plugin method may take before it is reported as hung, exit 2 "
            f"(default: $SSCT_PLUGIN_TIMEOUT, else {DEFAULT_PLUGIN_TIMEOUT:g})",
        )


def add_out(p: argparse.ArgumentParser, default: str | None = None, *, what: str = "output folder") -> None:
    """--out, an output folder (checked with harness.io.atomic.check_out_dir); no default: required."""
    if default is None:
        p.add_argument("--out", required=True, help=f"{what} (required)")
    else:
        p.add_argument("--out", default=default, help=f"{what} (default: {default})")


def add_wide(p: argparse.ArgumentParser) -> None:
    """--wide: the terminal summary as the full table (a row per case, a column per method) instead
    of the default that fits 120 columns (harness.report.summary_text)."""
    p.add_argument(
        "--wide",
        action="store_true",
        help="print the summary as the full table, one row per case (lines of several hundred characters); "
        "default: a block per case within 120 columns",
    )


def add_cluster_args(p) -> None:
    """``--workers N`` and ``--scheduler ADDRESS`` (exclusive; neither: render in this process)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="render the references on a Dask LocalCluster of N processes on this machine",
    )
    g.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="render the references on an existing Dask cluster (e.g. tcp://host:8786); see docs/scale.md",
    )


def with_cluster(run):
    """Wrap a command's ``run(args)``: configure the cluster of ``--workers``/``--scheduler`` (it
    starts on the first reference that has to be rendered) and close it when the command ends."""

    def wrapped(args) -> int:
        workers, scheduler = getattr(args, "workers", None), getattr(args, "scheduler", None)
        if workers is None and scheduler is None:
            return run(args)
        cluster.configure(workers=workers, scheduler=scheduler, backend=getattr(args, "backend", "cpu"))
        try:
            return run(args)
        finally:
            cluster.shutdown()

    wrapped.__name__ = getattr(run, "__name__", "run")
    wrapped.__doc__ = run.__doc__
    return wrapped
