"""References on Dask (harness/frames/distributed.py): the same pixels from tiles, from a LocalCluster of 2
workers and from one process; a killed worker leaves no partial entry; an unreachable scheduler
exits 2 within a bounded time.

Tiny renders (32x18, 8 spp) and one LocalCluster for the module, closed at its end.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np
import pytest

from harness.errors import HarnessError
from harness.frames import cache as R
from harness.frames import cluster as dask_cluster
from harness.frames import distributed

W, H, SPP = 32, 18, 8


pytestmark = pytest.mark.usefixtures("cpu_backend")


@pytest.fixture(scope="module")
def scene():
    from scenes import get_scene

    return get_scene("window")


@pytest.fixture(scope="module")
def local(scene, tmp_path_factory):
    """The single-process entry (the truth every split must reproduce)."""
    root = tmp_path_factory.mktemp("local")
    frame, refs = R.get_references(scene, W, H, 0.1, spp=SPP, cache_dir=root, progress=False)
    return frame, refs, Path(refs.meta["cache_path"])


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A LocalCluster of 2 workers (1 Dr.Jit thread each on 2 cores) whose scheduler lets a task
    kill one worker and be retried once (allowed-failures 1); yields a folder for :func:`_killing_task`."""
    import dask

    faults = tmp_path_factory.mktemp("faults")
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        dask_cluster.configure(workers=2)
        try:
            dask_cluster.get_session()
            yield faults
        finally:
            dask_cluster.shutdown()


def _killing_task(faults: Path):
    """A task for ``distributed.render_task`` (which the client submits): on the worker, the first
    tile of a reflection render kills its worker process when ``<faults>/kill-always`` exists, or
    when it can take ``<faults>/kill-once`` (renamed away atomically, so only one task dies);
    every other task is the real one. Defined in a function, so Dask's cloudpickle sends it by
    value: the workers need not import this test module."""
    folder = str(faults)

    def task(job, frame=None):
        import os as os_

        from harness.frames import distributed as worker_side  # the real render_task there

        if job["kind"] == "reflection" and (job.get("pixels") or (0,))[0] == 0:
            if os_.path.exists(os_.path.join(folder, "kill-always")):
                os_._exit(17)
            try:
                os_.rename(os_.path.join(folder, "kill-once"), os_.path.join(folder, f"killed-{os_.getpid()}"))
            except OSError:
                pass
            else:
                os_._exit(17)
        return worker_side.render_task(job, frame)

    return task


def _files(entry: Path) -> dict:
    return {n: (entry / n).read_bytes() for n in R.ENTRY_FILES}


def _no_partial(root: Path) -> None:
    left = [p.name for p in root.iterdir()] if root.exists() else []
    assert not [n for n in left if not n.startswith(".probe")], left


# -- tiles, in this process -------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["white", "reflection", "oracle"])
def test_tiles_stitch_bit_for_bit(scene, local, mode):
    from harness.frames.integrators import make_integrator, render_pixel_centres

    frame = local[0]
    m = scene.load(W, H, 0.1)
    integ = make_integrator(mode, frame=frame) if mode == "oracle" else make_integrator(mode)
    P = W * H
    for lanes in (1 << 21, 3 * P):  # one batch of 8 spp; batches of 3, 3, 2 spp
        whole = render_pixel_centres(m, integ, SPP, 5, batch_lanes=lanes).reshape(P, 3)
        two = np.concatenate(
            [render_pixel_centres(m, integ, SPP, 5, batch_lanes=lanes, pixels=t) for t in distributed.tile_ranges(P, 2)]
        )
        odd = np.concatenate(
            [
                render_pixel_centres(m, integ, SPP, 5, batch_lanes=lanes, pixels=t)
                for t in [(0, 1), (1, 200), (200, 201), (201, P)]
            ]
        )
        assert whole.tobytes() == two.tobytes() == odd.tobytes()


def test_tile_ranges_cover_the_image():
    for P, n in [(576, 1), (576, 4), (576, 7), (5, 9), (2073600, 16)]:
        t = distributed.tile_ranges(P, n)
        assert t[0][0] == 0 and t[-1][1] == P and all(a < b for a, b in t)
        assert all(t[i][1] == t[i + 1][0] for i in range(len(t) - 1))
        assert max(b - a for a, b in t) - min(b - a for a, b in t) <= 1


# -- a LocalCluster of 2 workers --------------------------------------------------------------


def test_two_workers_render_the_same_entry(scene, local, cluster, tmp_path):
    frame, refs = R.get_references(scene, W, H, 0.1, spp=SPP, cache_dir=tmp_path, progress=False)
    d = refs.meta["distributed"]
    assert d["workers"] == 2 and d["tiles"] >= 4
    entry = Path(refs.meta["cache_path"])
    assert entry.name == local[2].name
    assert _files(entry) == _files(local[2])  # every EXR and preview, byte for byte
    for k in ("reflection", "reflection_seed2", "oracle", "full"):
        assert np.array_equal(getattr(refs, k), getattr(local[1], k))
    R.load_entry(entry)  # checksums hold
    # a batch of entries: one cached, one new, in order
    out = R.get_references_many([(scene, W, H, 0.1), (scene, W, H, 0.2)], spp=SPP, cache_dir=tmp_path, progress=False)
    assert [o[1].meta["cache_hit"] for o in out] == [True, False]


def test_killed_worker_leaves_no_partial_entry_and_a_rerun_completes(scene, local, cluster, tmp_path, monkeypatch):
    monkeypatch.setattr(distributed, "render_task", _killing_task(cluster))
    (cluster / "kill-always").touch()  # every try of the task kills its worker
    try:
        with pytest.raises(HarnessError, match="killed its Dask worker"):
            R.get_references(scene, W, H, 0.1, spp=SPP, cache_dir=tmp_path, progress=False)
    finally:
        (cluster / "kill-always").unlink()
    _no_partial(tmp_path)
    (cluster / "kill-once").touch()  # one worker dies mid-run: the task is retried
    frame, refs = R.get_references(scene, W, H, 0.1, spp=SPP, cache_dir=tmp_path, progress=False)
    assert not (cluster / "kill-once").exists() and list(cluster.glob("killed-*"))
    assert _files(Path(refs.meta["cache_path"])) == _files(local[2])


# -- unreachable schedulers -------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_exits_2_quickly(tmp_path, capsys, monkeypatch):
    from harness.cli.main import main

    monkeypatch.setenv("SSCT_DASK_TIMEOUT", "3")
    addr = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.monotonic()
    rc = main(
        [
            "references",
            "--scenes",
            "cylinder",
            "--resolution",
            f"{W}x{H}",
            "--spp",
            str(SPP),
            "--cache-dir",
            str(tmp_path / "c"),
            "--scheduler",
            addr,
            "--no-progress",
        ]
    )
    assert rc == 2 and time.monotonic() - t0 < 15
    err = capsys.readouterr().err
    assert "cannot reach the Dask scheduler" in err and addr in err and err.count("\n") == 1
    assert not dask_cluster.configured()
    _no_partial(tmp_path / "c")


def test_scheduler_without_workers_exits_2(tmp_path, capsys, monkeypatch):
    from distributed import LocalCluster

    from harness.cli.main import main

    monkeypatch.setenv("SSCT_DASK_TIMEOUT", "2")
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None, scheduler_kwargs={"dashboard": False}) as c:
        t0 = time.monotonic()
        rc = main(
            [
                "references",
                "--scenes",
                "cylinder",
                "--resolution",
                f"{W}x{H}",
                "--spp",
                str(SPP),
                "--cache-dir",
                str(tmp_path / "c"),
                "--scheduler",
                c.scheduler_address,
                "--no-progress",
            ]
        )
        assert rc == 2 and time.monotonic() - t0 < 15
    assert "has no workers" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["--workers", "0"], "--workers must be an integer in [1, 256]"),
        (["--scheduler", "nohost"], "has no host:port"),
    ],
)
def test_bad_cluster_options(tmp_path, capsys, argv, msg):
    from harness.cli.main import main

    rc = main(
        [
            "references",
            "--scenes",
            "cylinder",
            "--resolution",
            f"{W}x{H}",
            "--spp",
            str(SPP),
            "--cache-dir",
            str(tmp_path),
            "--force",
            "--no-progress",
            *argv,
        ]
    )
    assert rc == 2 and msg in capsys.readouterr().err


def test_every_command_takes_the_cluster_options():
    from harness.cli.main import build_parser

    p = build_parser()
    for cmd in ("references", "compare", "report", "temporal", "check"):
        a = p.parse_args([cmd, "--workers", "3"])
        assert a.workers == 3 and a.scheduler is None
        a = p.parse_args([cmd, "--scheduler", "tcp://h:8786"])
        assert a.scheduler == "tcp://h:8786" and a.workers is None
        with pytest.raises(SystemExit):
            p.parse_args([cmd, "--workers", "2", "--scheduler", "tcp://h:8786"])
