"""Fixtures shared by the test files.

* ``cli``: runs ``harness.cli.main.main(argv)`` in-process and returns :class:`CliRun` (exit status,
  captured stdout and stderr); argparse's own usage errors (``SystemExit``) count as an exit status.
* ``snapshot``: :func:`snapshot_tree`, a record of every file's bytes under folders, to compare a
  tree before and after a run that must leave it as it was.
* ``cpu_backend``: the Mitsuba variant ``llvm_ad_rgb`` and the ssct LLVM backend
  (``harness.frames.backend.init_backend('cpu')``), once per module.
* ``llvm_kernels``: the ssct kernels on the LLVM backend without Mitsuba
  (``ssct.backend.set_backend('llvm')``), once per module.

A module that needs a backend for every test says ``pytestmark = pytest.mark.usefixtures("cpu_backend")``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path
from typing import NamedTuple

import pytest


class CliRun(NamedTuple):
    """One in-process CLI run."""

    rc: int
    out: str
    err: str


@pytest.fixture
def cli(capsys):
    """``cli(argv) -> CliRun``: the arguments are passed through ``str``."""
    from harness.cli.main import main

    def run(argv) -> CliRun:
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else 1
        cap = capsys.readouterr()
        return CliRun(rc, cap.out, cap.err)

    return run


def snapshot_tree(*dirs) -> dict:
    """Every file under the folders: path -> (sha256, size, mtime_ns); every folder: its sorted
    subfolders; a folder that does not exist: None."""
    out = {}
    for d in map(Path, dirs):
        if not d.exists():
            out[str(d)] = None
            continue
        for root, subdirs, files in os.walk(d):
            out[root] = sorted(subdirs)
            for name in files:
                p = Path(root) / name
                st = p.stat()
                out[str(p)] = (hashlib.sha256(p.read_bytes()).hexdigest(), st.st_size, st.st_mtime_ns)
    return out


@pytest.fixture
def snapshot():
    """:func:`snapshot_tree`."""
    return snapshot_tree


@pytest.fixture(scope="module")
def cpu_backend() -> str:
    """Mitsuba's llvm_ad_rgb and the ssct LLVM backend; returns the variant."""
    from harness.frames.backend import init_backend

    return init_backend("cpu")


@pytest.fixture(scope="module")
def llvm_kernels() -> None:
    """The ssct kernels on Dr.Jit's LLVM backend (no Mitsuba)."""
    from ssct import backend

    backend.set_backend("llvm")


# -- the fault suites' cache entry (test_faults, test_faults_control, test_faults_inputs) ------------


@pytest.fixture
def own_default_cache(tmp_path, monkeypatch):
    """A run's own environment: the default cache in a private folder, no plugin time limit from outside."""
    monkeypatch.setenv("SSCT_CACHE_DIR", str(tmp_path / "default-cache"))
    monkeypatch.delenv("SSCT_PLUGIN_TIMEOUT", raising=False)


@pytest.fixture(scope="module")
def fixture_entry(request, tmp_path_factory) -> Path:
    """One real cache entry of the cylinder at the requesting module's ``RES`` (resolution and spp
    flags), rendered once per module; tests work on copies (:func:`cache`)."""
    from harness.cli.main import main

    folder = tmp_path_factory.mktemp("entry") / "cache"
    argv = ["references", "--scenes", "cylinder", *request.module.RES, "--no-progress", "--cache-dir", str(folder)]
    assert main(argv) == 0
    (entry,) = [p for p in folder.iterdir() if not p.name.startswith(".")]
    return entry


@pytest.fixture
def cache(fixture_entry, tmp_path) -> Path:
    """A private copy of the fixture cache (its one entry). Replaces pytest's own ``cache`` fixture,
    which no test here uses."""
    dest = tmp_path / "cache"
    shutil.copytree(fixture_entry.parent, dest)
    return dest
