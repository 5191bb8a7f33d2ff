"""The fault suite, control: what decides the exit status and what is written.

* plugins are contained: ``sys.exit``, a ``KeyboardInterrupt`` of their own, any other
  BaseException and a call past ``--plugin-timeout`` are exit 2 naming the plugin; compare still
  writes the other methods' results; ``check`` never passes on them;
* ``check`` refuses a ``--baselines`` path that cannot be a folder, a baseline it cannot read or of
  the wrong type and a ``[ci]`` value of the wrong type before rendering: exit 2, never 1;
* ``baseline update`` is written as a set: old baselines whole or new ones whole, nothing hidden
  left in the folder (injected failures, kills, and a SIGKILL'd process);
* Ctrl-C at any moment (a real SIGINT to a subprocess, at a spread of times) is exit 130 and one
  line, Dask workers included;
* ``--out .`` and ``--out ..`` work (the set's temporary folder beside the real folder);
  ``--out ''`` is refused;
* stability's exit status reflects defects only: the published SSLR's continuity jump is a
  documented limitation, and the terminal's labels are the page's.
"""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_faults import Killed, kill_set_write_at, one_line_error, thresholds_text

from harness.cli.main import main
from harness.errors import HarnessError, clear_interrupt, note_interrupt
from harness.frames import render
from harness.io import atomic
from harness.scoring import plugins
from harness.scoring.plugins import PluginError, call_contained
from harness.suites import gate

ROOT = Path(__file__).resolve().parents[1]
RES = ["--resolution", "12x12", "--spp", "4"]
COMPARE = ["compare", "--scenes", "cylinder", *RES, "--roughness", "0.1", "--no-sweep", "--runs", "1"]
pytestmark = pytest.mark.usefixtures("own_default_cache")


def _no_render(monkeypatch):
    def nothing(*a, **k):
        raise AssertionError("rendered although the input was refused first")

    monkeypatch.setattr(render, "render_entry", nothing)


# -- 1. plugins are contained --------------------------------------------------------------------------

PLUGINS = """
import dataclasses, sys, time
import numpy as np
from ssct import Reflection

@dataclasses.dataclass(frozen=True)
class S:
    scale: float = 1.0

def exit0(frame, settings: S):
    sys.exit(0)

def exit1(frame, settings: S):
    sys.exit(1)

def interrupt(frame, settings: S):
    raise KeyboardInterrupt

def sleeps(frame, settings: S):
    time.sleep(1000)

def hard_exit(frame, settings: S):
    import os
    os._exit(0)

def segfault(frame, settings: S):
    import ctypes
    ctypes.string_at(0)

def _fork_sleepers():
    import os, pathlib
    for _ in range(3):
        pid = os.fork()
        if pid == 0:
            time.sleep(1000)
            os._exit(0)
        with open(pathlib.Path(__file__).with_name("forked.txt"), "a") as f:
            f.write(f"{pid}\\n")

def forks(frame, settings: S):
    import os
    _fork_sleepers()
    os._exit(0)

def forks_and_returns(frame, settings: S):
    _fork_sleepers()
    r = frame.reflective
    return Reflection(np.where(r[..., None], frame.color, 0.0).astype(np.float32), r.astype(np.float32))
"""


@pytest.fixture
def plugdir(tmp_path, monkeypatch):
    d = tmp_path / "plugs"
    d.mkdir()
    (d / "ctlplug.py").write_text(PLUGINS)
    monkeypatch.syspath_prepend(str(d))
    return d


@pytest.mark.parametrize(
    "name,extra,message",
    [
        ("exit0", [], "plugin method 'ctlplug:exit0' called sys.exit(0)"),
        ("exit1", [], "plugin method 'ctlplug:exit1' called sys.exit(1)"),
        ("interrupt", [], "plugin method 'ctlplug:interrupt' raised KeyboardInterrupt (no Ctrl-C was pressed)"),
        ("sleeps", ["--plugin-timeout", "0.5"], "plugin method 'ctlplug:sleeps' is hung: no result after 0.5 s"),
        ("hard_exit", [], "plugin method 'ctlplug:hard_exit' ended its process during a call: it exited with status 0"),
        ("segfault", [], "plugin method 'ctlplug:segfault' ended its process during a call: it was killed by SIGSEGV"),
        ("forks", [], "plugin method 'ctlplug:forks' ended its process during a call: it exited with status 0"),
    ],
)
def test_a_plugin_cannot_decide_the_exit_status_and_the_others_are_written(
    name, extra, message, plugdir, cache, tmp_path, cli
):
    out = tmp_path / "out"
    t0 = time.perf_counter()
    rc, _, err = cli([*COMPARE, "--methods", f"sslr,ctlplug:{name}", *extra, "--cache-dir", cache, "--out", out])
    line = one_line_error(err, "compare")
    assert rc == 2 and message in line, err
    assert f"the other methods' results (sslr) were written to {out / 'index.html'}" in line
    doc = json.loads((out / "results.json").read_text())
    assert doc["config"]["methods"] == ["sslr"] and [r["method"] for r in doc["results"]] == ["sslr"]
    assert doc["failed"][0]["method"] == f"ctlplug:{name}" and message in doc["failed"][0]["error"]
    assert (out / "index.html").is_file()
    assert time.perf_counter() - t0 < 60
    assert _alive(_forked(plugdir)) == []


def _forked(plugdir) -> list[int]:
    """The processes the plugins forked, as they recorded them."""
    f = plugdir / "forked.txt"
    return [int(x) for x in f.read_text().split()] if f.exists() else []


def _alive(pids) -> list[int]:
    """Those of ``pids`` still running (a zombie waiting for init to reap it has ended)."""
    out = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/status").read_text().split("State:", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if state not in ("Z", "X"):
            out.append(pid)
    return out


def test_a_plugin_that_forks_leaves_no_process_behind(plugdir, cache, tmp_path, cli):
    """A plugin that forks three sleepers and returns a result: the run succeeds, and when the
    command ends its process group is gone, sleepers included (nothing holds stdout or stderr)."""
    out = tmp_path / "out"
    rc, _, err = cli([*COMPARE, "--methods", "sslr,ctlplug:forks_and_returns", "--cache-dir", cache, "--out", out])
    assert rc == 0, err
    pids = _forked(plugdir)
    assert len(pids) == 6  # three per call: the warm run and the timed one
    assert _alive(pids) == []
    doc = json.loads((out / "results.json").read_text())
    r = next(r for r in doc["results"] if r["method"] == "ctlplug:forks_and_returns")
    assert set(r["time_ms"]["passes"]) == {"call"}  # timed in its own process, the transfer left out


def test_a_plugin_that_forks_as_a_program_does_not_hold_the_output(plugdir, cache, tmp_path):
    """As a program, with stdout and stderr pipes read to their end: the command returns (a
    sleeper the plugin forked would otherwise hold the pipes open for 1000 s)."""
    env = {**os.environ, "PYTHONPATH": f"{plugdir}{os.pathsep}{ROOT}"}
    argv = [*COMPARE, "--methods", "sslr,ctlplug:forks", "--cache-dir", str(cache), "--out", str(tmp_path / "o")]
    p = subprocess.run([sys.executable, "-m", "harness", *argv], capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 2 and "'ctlplug:forks' ended its process" in p.stderr, p.stderr
    assert _alive(_forked(plugdir)) == []


def test_the_time_limit_comes_from_the_environment_and_is_checked(plugdir, cache, tmp_path, monkeypatch, cli):
    monkeypatch.setenv("SSCT_PLUGIN_TIMEOUT", "0.5")
    rc, _, err = cli([*COMPARE, "--methods", "ctlplug:sleeps", "--cache-dir", cache, "--out", tmp_path / "o"])
    line = one_line_error(err, "compare")
    assert rc == 2 and "'ctlplug:sleeps' is hung: no result after 0.5 s" in line and "nothing was written" in line
    assert not (tmp_path / "o").exists()  # no other method: nothing to write
    _no_render(monkeypatch)
    for value in ("0", "nan", "-1", "inf"):
        rc, _, err = cli([*COMPARE, "--methods", "sslr", "--plugin-timeout", value, "--out", tmp_path / "o"])
        assert rc == 2 and "--plugin-timeout must be a finite number of seconds > 0" in one_line_error(err, "compare")
    monkeypatch.setenv("SSCT_PLUGIN_TIMEOUT", "soon")
    with pytest.raises(Exception, match=r"\$SSCT_PLUGIN_TIMEOUT must be a finite number of seconds > 0, got 'soon'"):
        plugins.plugin_timeout()


def test_call_contained_turns_every_escape_into_a_plugin_error():
    def raises(e):
        def f():
            raise e

        return f

    cases = {
        SystemExit(0): "called sys.exit(0)",
        SystemExit(None): "called sys.exit(None)",
        KeyboardInterrupt(): "raised KeyboardInterrupt (no Ctrl-C was pressed)",
        GeneratorExit("x"): "failed: GeneratorExit: x",
    }
    for e, message in cases.items():
        with pytest.raises(PluginError, match=re.escape(f"plugin method 'p' {message}")):
            call_contained(raises(e), (), "'p'")
    with pytest.raises(ValueError):  # an ordinary exception is the caller's to report (stability records it)
        call_contained(raises(ValueError("v")), (), "'p'")
    assert call_contained(lambda a: a + 1, (1,), "'p'") == 2
    # a real Ctrl-C is the user's: it passes through
    note_interrupt()
    try:
        with pytest.raises(KeyboardInterrupt):
            call_contained(raises(KeyboardInterrupt()), (), "'p'")
    finally:
        clear_interrupt()
    plugins.set_plugin_timeout(0.2)
    try:
        t0 = time.perf_counter()
        with pytest.raises(PluginError, match="is hung: no result after 0.2 s"):
            call_contained(time.sleep, (30,), "'p'")
        assert time.perf_counter() - t0 < 5
    finally:
        plugins.set_plugin_timeout(None)
    assert signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None)  # the alarm's handler is put back


def test_a_plugin_that_exits_on_import_is_exit_2_naming_it(tmp_path, monkeypatch, cli):
    (tmp_path / "exitplug.py").write_text("import sys\nsys.exit(0)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    _no_render(monkeypatch)
    rc, _, err = cli([*COMPARE, "--methods", "sslr,exitplug:f", "--out", tmp_path / "o"])
    assert rc == 2 and "plugin method 'exitplug:f': importing 'exitplug' failed: SystemExit: 0" in one_line_error(
        err, "compare"
    )
    assert not (tmp_path / "o").exists()


def _plugin_thresholds(tmp_path, plugin: str) -> Path:
    text = thresholds_text(methods=f'["sslr", "{plugin}"]')
    bounds = text.split("[cylinder.sslr]\n", 1)[1]
    p = tmp_path / "th.toml"
    p.write_text(text + f'[cylinder."{plugin}"]\n' + bounds)
    return p


@pytest.mark.parametrize(
    "name, how", [("exit0", "called sys.exit"), ("exit1", "called sys.exit"), ("hard_exit", "ended its process")]
)
def test_check_never_passes_on_a_plugin_that_exits(name, how, plugdir, cache, tmp_path, cli):
    th = _plugin_thresholds(tmp_path, f"ctlplug:{name}")
    verdict = tmp_path / "v.json"
    rc, out, err = cli(["check", "--thresholds", th, "--no-baselines", "--cache-dir", cache, "--json", verdict])
    line = one_line_error(err, "check")
    assert rc == 2 and f"plugin method 'ctlplug:{name}' {how}" in line and "without a verdict" in line
    doc = json.loads(verdict.read_text())
    assert doc["passed"] is False and doc["exit_status"] == 2 and f"'ctlplug:{name}'" in doc["error"]
    assert "PASSED" not in out


# -- 2. check: exit 1 for a regression only ----------------------------------------------------------


@pytest.fixture
def loose(tmp_path) -> Path:
    p = tmp_path / "loose.toml"
    p.write_text(thresholds_text())
    return p


@pytest.mark.parametrize("layout", ["file", "under-a-file", "dev-null"])
def test_check_refuses_a_baselines_path_that_cannot_be_a_folder(layout, tmp_path, loose, cache, monkeypatch, cli):
    f = tmp_path / "file"
    f.write_text("x\n")
    b = {"file": f, "under-a-file": f / "baselines", "dev-null": Path("/dev/null")}[layout]
    _no_render(monkeypatch)
    rc, out, err = cli(["check", "--thresholds", loose, "--cache-dir", cache, "--baselines", b])
    line = one_line_error(err, "check")
    assert rc == 2 and f"--baselines {str(b)!r}" in line, err
    assert ("is a file, not a folder" if layout == "under-a-file" else "exists and is not a folder") in line
    assert out == "" and f.read_text() == "x\n"


def _write_baseline(path: Path, radiance, coverage) -> None:
    buf_r, buf_c = np.asarray(radiance), np.asarray(coverage)
    import io

    b = io.BytesIO()
    np.savez_compressed(b, radiance=buf_r, coverage=buf_c, meta=np.array(json.dumps({"format": gate.BASELINE_FORMAT})))
    path.write_bytes(b.getvalue())


@pytest.mark.parametrize(
    "kind,message",
    [
        ("corrupt", "is unreadable"),
        ("int-radiance", "radiance has dtype int32"),
        ("string-coverage", "coverage has dtype <U1"),
        ("complex-radiance", "radiance has dtype complex64"),
        ("flat-radiance", "radiance has shape (144,), expected (H, W, 3)"),
        ("folder", "is a folder"),
    ],
)
def test_check_refuses_a_bad_baseline_before_rendering(kind, message, tmp_path, loose, cache, monkeypatch, cli):
    b = tmp_path / "baselines"
    b.mkdir()
    p = b / "cylinder_sslr.npz"
    rad, cov = np.zeros((12, 12, 3), np.float32), np.zeros((12, 12), np.float32)
    if kind == "corrupt":
        p.write_bytes(b"PK\x03\x04 not a zip")
    elif kind == "folder":
        p.mkdir()
    else:
        field, dtype = kind.split("-")
        change = {
            "int": lambda a: a.astype(np.int32),
            "string": lambda a: np.full(a.shape, "x"),
            "complex": lambda a: a.astype(np.complex64),
            "flat": lambda a: a[..., 0].ravel(),
        }[field]
        _write_baseline(p, change(rad) if dtype == "radiance" else rad, change(cov) if dtype == "coverage" else cov)
    _no_render(monkeypatch)
    rc, out, err = cli(["check", "--thresholds", loose, "--cache-dir", cache, "--baselines", b])
    line = one_line_error(err, "check")
    assert rc == 2 and f"baseline {str(p)!r}" in line and message in line, err
    assert out == ""


@pytest.mark.parametrize(
    "key,value,message",
    [
        ("spp", "true", "spp = True must be an integer"),
        ("spp", "16.5", "spp = 16.5 must be an integer"),
        ("resolution", "[12.0, 12]", "resolution = [12.0, 12] must be [W, H], two integers"),
        ("resolution", "[true, 12]", "resolution = [True, 12] must be [W, H], two integers"),
        ("roughness", "true", "roughness = True must be a number"),
        ("scenes", '"cylinder"', "scenes = 'cylinder' must be a list of scene names"),
        ("methods", "[1]", "methods = [1] must be a list of method names"),
    ],
)
def test_check_refuses_a_ci_value_of_the_wrong_type(key, value, message, tmp_path, cache, monkeypatch, cli):
    th = tmp_path / "th.toml"
    th.write_text(thresholds_text(**{key: value}))
    _no_render(monkeypatch)
    rc, _, err = cli(["check", "--thresholds", th, "--cache-dir", cache, "--json", tmp_path / "v.json"])
    line = one_line_error(err, "check")
    assert rc == 2 and f"thresholds file {str(th)!r}: [ci] has a value of the wrong type: {message}" in line, err
    assert json.loads((tmp_path / "v.json").read_text())["exit_status"] == 2


@pytest.mark.slow
def test_a_missing_baseline_is_still_reported_as_missing(tmp_path, loose, cache, cli):
    b = tmp_path / "baselines"  # does not exist: every baseline is missing
    rc, out, err = cli(["check", "--thresholds", loose, "--cache-dir", cache, "--baselines", b])
    assert rc == 1 and "MISSING" in out and "no baseline" in out, err
    assert not b.exists()


# -- 3. baseline update is written as a set ------------------------------------------------------------


def ci_run_of(scale: float, names=("sslr", "hzct", "ssct")) -> gate.CIRun:
    rng = np.random.default_rng(7)
    methods = {
        n: gate.MethodResult(
            n,
            {},
            {},
            None,
            (rng.random((6, 8, 3)) * scale).astype(np.float32),
            rng.random((6, 8)).astype(np.float32),
            {},
        )
        for n in names
    }
    case = gate.CICaseResult("cylinder", (8, 6), 0.1, "digest", {}, {"spp": 4}, methods)
    return gate.CIRun([case], 0.0, {})


@pytest.fixture
def baselines(tmp_path) -> Path:
    """A baselines folder holding the old set (scale 1) and a file that is not part of it."""
    d = tmp_path / "baselines"
    gate.update_baselines(ci_run_of(1.0), d)
    (d / "window_sslr.npz").write_bytes((d / "cylinder_sslr.npz").read_bytes())
    return d


def _which(d: Path) -> set:
    """'old' or 'new' for every baseline of the set: the radiance of the new run is doubled."""
    old = ci_run_of(1.0).cases[0].methods
    out = set()
    for name, r in old.items():
        rad, _, _ = gate.load_baseline(d / f"cylinder_{name}.npz")
        out.add("old" if np.array_equal(rad, r.radiance) else "new" if np.array_equal(rad, r.radiance * 2) else "?")
    return out


def _hidden(d: Path) -> list:
    return sorted(p.name for p in d.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("errno_", [errno.EIO, errno.ENOSPC])
@pytest.mark.parametrize("step", ["write-1", "write-3", "swap"])
def test_a_failing_disk_during_baseline_update_keeps_the_old_set(errno_, step, baselines, monkeypatch, snapshot):
    before = snapshot(baselines)
    calls = {"n": 0}
    real = atomic.write_file

    def write_file(path, data):
        calls["n"] += 1
        if step == f"write-{calls['n']}":
            raise atomic.with_path(OSError(errno_, os.strerror(errno_)), path)
        real(path, data)

    def swap(a, b):
        raise OSError(errno_, os.strerror(errno_), str(b))

    monkeypatch.setattr(atomic, "write_file", write_file)
    if step == "swap":
        monkeypatch.setattr(atomic, "exchange", swap)
    with pytest.raises(OSError) as e:
        gate.update_baselines(ci_run_of(2.0), baselines)
    assert e.value.errno == errno_
    assert snapshot(baselines) == before and _which(baselines) == {"old"}
    assert _hidden(baselines) == [] and sorted(p.name for p in baselines.parent.iterdir()) == ["baselines"]


@pytest.mark.parametrize("hard", [False, True], ids=["interrupt", "sigkill"])
def test_a_kill_at_any_step_of_baseline_update_leaves_one_whole_set(hard, baselines, monkeypatch, snapshot):
    for step in [("write", 0), ("write", 1), ("write", 2), ("carry", 0), ("swap", 0)]:
        before = snapshot(baselines)
        with monkeypatch.context() as m:
            kill_set_write_at(m, *step, hard)
            with pytest.raises(Killed):
                gate.update_baselines(ci_run_of(2.0), baselines)
        assert snapshot(baselines) == before and _which(baselines) == {"old"}, step
        assert _hidden(baselines) == [], step
        left = [p for p in baselines.parent.iterdir() if p.name != "baselines"]
        assert len(left) == (1 if hard else 0) and all(p.name.startswith(".baselines.set-") for p in left), left
        for p in left:
            shutil.rmtree(p)
    gate.update_baselines(ci_run_of(2.0), baselines)
    assert _which(baselines) == {"new"} and (baselines / "window_sslr.npz").is_file() and _hidden(baselines) == []


KILLER = """
import os, signal, sys
import numpy as np
sys.path[:0] = [{tests!r}]
from harness.io import atomic
from harness.suites import gate
from test_faults_control import ci_run_of

step, calls = {step!r}, {{"n": 0}}
real_write, real_exchange, real_rename = atomic.write_file, atomic.exchange, os.rename

def write_file(path, data):
    calls["n"] += 1
    if step == "write-%d" % calls["n"]:
        os.kill(os.getpid(), signal.SIGKILL)
    real_write(path, data)

def exchange(a, b):
    if step == "swap":
        os.kill(os.getpid(), signal.SIGKILL)
    real_exchange(a, b)
    if step == "after-swap":
        os.kill(os.getpid(), signal.SIGKILL)

atomic.write_file, atomic.exchange = write_file, exchange
gate.update_baselines(ci_run_of(2.0), {folder!r})
"""


@pytest.mark.parametrize("step", ["write-1", "write-3", "swap", "after-swap"])
def test_a_sigkilled_baseline_update_leaves_old_or_new_never_mixed(step, baselines, tmp_path):
    code = KILLER.format(tests=str(ROOT / "tests"), step=step, folder=str(baselines))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == -signal.SIGKILL, p.stderr
    assert _which(baselines) == ({"new"} if step == "after-swap" else {"old"})
    assert (baselines / "window_sslr.npz").is_file() and _hidden(baselines) == []
    # only a hidden sibling may be left; the next update ignores it and writes the new set whole
    assert all(p.name.startswith(".baselines.set-") for p in baselines.parent.iterdir() if p.name != "baselines")
    gate.update_baselines(ci_run_of(2.0), baselines)
    assert _which(baselines) == {"new"}


@pytest.mark.slow
def test_baseline_update_on_a_full_disk_exits_2_and_keeps_every_baseline(tmp_path, loose, cache, monkeypatch, cli):
    b = tmp_path / "baselines"
    assert cli(["baseline", "update", "--thresholds", loose, "--cache-dir", cache, "--baselines", b]).rc == 0
    old = (b / "cylinder_sslr.npz").read_bytes()
    (b / "cylinder_sslr.npz").write_bytes(old[:-1] + bytes([old[-1] ^ 1]))  # "stale": must be rewritten
    stale = (b / "cylinder_sslr.npz").read_bytes()
    real = atomic.write_file

    def write_file(path, data):
        raise atomic.with_path(OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)), path)

    monkeypatch.setattr(atomic, "write_file", write_file)
    rc, _, err = cli(["baseline", "update", "--thresholds", loose, "--cache-dir", cache, "--baselines", b])
    line = one_line_error(err, "baseline")
    assert rc == 2 and "cylinder_sslr.npz" in line and "(ENOSPC)" in line, err
    assert (b / "cylinder_sslr.npz").read_bytes() == stale and _hidden(b) == []
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    monkeypatch.setattr(atomic, "write_file", real)


# -- 5. Ctrl-C at any moment ---------------------------------------------------------------------------

#: The harness as `python -m harness` runs it, after Python's own start-up (which no harness code can
#: guard): "go" on stdout says the interpreter is up and `harness` is about to be imported.
GO = (
    "import runpy, sys; print('go', flush=True); sys.argv[0] = 'ssct-harness'; "
    "runpy.run_module('harness', run_name='__main__', alter_sys=True)"
)


def _interrupt_at(argv, delay: float, *, timeout: float = 120, after: str = "") -> tuple[int, list, str]:
    """SIGINT to the process group of ``ssct-harness argv``, ``delay`` s after its start (after the
    stderr line holding ``after``, when given)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(
        [sys.executable, "-c", GO, *map(str, argv)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )
    assert p.stdout.readline() == "go\n"
    head = []
    while after and not (head and after in head[-1]) and p.poll() is None:
        head.append(p.stderr.readline())  # e.g. the cluster is up: a Ctrl-C during its start is not seen
    time.sleep(delay)
    try:
        os.killpg(p.pid, signal.SIGINT)
    except ProcessLookupError:
        pass
    _, rest = p.communicate(timeout=timeout)
    err = "".join(head) + rest
    lines = [l for l in err.splitlines() if l.strip() and not l.startswith(("INFO ", "DEBUG "))]
    return p.returncode, lines, err


@pytest.mark.parametrize("delay", [0.01, 0.02, 0.05, 0.2, 0.5, 1.0])
def test_ctrl_c_at_any_moment_is_exit_130_and_one_line(delay, cache, tmp_path):
    """Imports, variant selection, the reference load and the kernels' Dr.Jit loops: check of four
    methods on the cached cylinder (about 1.4 s uninterrupted here with warm kernels, so every
    delay lands inside the run)."""
    th = tmp_path / "th.toml"
    th.write_text(thresholds_text(methods='["sslr", "hzct", "ssct", "sssr"]'))
    argv = ["check", "--thresholds", th, "--no-baselines", "--cache-dir", cache, "--json", tmp_path / "v.json"]
    rc, lines, err = _interrupt_at(argv, delay)
    assert rc == 130, err
    assert len(lines) == 1 and "interrupted" in lines[0] and lines[0].startswith("ssct-harness"), err
    assert "Traceback" not in err


def test_a_ctrl_c_python_cannot_raise_is_dropped_silently(monkeypatch):
    """A KeyboardInterrupt raised in a finalizer is "unraisable": Python prints "Exception ignored
    in ..." and goes on. The CLI's hook drops it without a line once the SIGINT is recorded (the
    run then ends in 130); any other unraisable error goes to the previous hook as before."""
    import types

    from harness.cli import main as cli_main

    passed_on = []
    monkeypatch.setattr(cli_main._unraisable, "previous", passed_on.append)
    clear_interrupt()
    note_interrupt()
    try:
        cli_main._unraisable(types.SimpleNamespace(exc_value=KeyboardInterrupt()))
        assert passed_on == []
    finally:
        clear_interrupt()
    cli_main._unraisable(types.SimpleNamespace(exc_value=KeyboardInterrupt()))  # no Ctrl-C recorded: kept
    cli_main._unraisable(types.SimpleNamespace(exc_value=ValueError("kept")))
    assert len(passed_on) == 2


def test_whatever_a_run_raises_after_a_ctrl_c_is_exit_130(monkeypatch, tmp_path, cli):
    """What an interrupted Dr.Jit loop or import raises instead of KeyboardInterrupt."""
    from harness.cli.commands import stability

    for e in (
        RuntimeError("dr.while_loop(): encountered an exception (see above)"),
        NameError("name '_drjit_ext' is not defined"),
        SystemError("<built-in function __import__> returned a result with an exception set"),
        HarnessError("cannot select the Mitsuba variant llvm_ad_rgb"),
    ):

        def interrupted(args, e=e):
            note_interrupt()
            raise e

        monkeypatch.setattr(stability, "run", interrupted)
        rc, _, err = cli(["stability", "--out", tmp_path / "o"])
        assert rc == 130 and "interrupted" in one_line_error(err, "stability") and "error" not in err, err

        def swallowed(args):
            note_interrupt()  # a Ctrl-C that something caught: still 130, never 0
            return 0

        monkeypatch.setattr(stability, "run", swallowed)
        rc, _, err = cli(["stability", "--out", tmp_path / "o"])
        assert rc == 130, err


@pytest.mark.slow
def test_ctrl_c_with_dask_workers_prints_no_worker_traceback(tmp_path):
    argv = ["references", "--scenes", "cylinder", "--resolution", "160x90", "--spp", "128", "--workers", "2"]
    argv += ["--no-progress", "--cache-dir", tmp_path / "cache"]
    rc, lines, err = _interrupt_at(argv, 1.0, after="LocalCluster of 2 workers is up")
    assert rc == 130, err
    assert len(lines) == 1 and "interrupted" in lines[0] and "Traceback" not in err, err
    assert [p for p in (tmp_path / "cache").iterdir() if not p.name.startswith(".")] == []


# -- 6. any --out -----------------------------------------------------------------------------------------

STAB = ["stability", "--cases", "res_3x5", "--methods", "sslr"]


@pytest.mark.parametrize("dot", [".", ".."])
def test_out_dot_and_dotdot_write_the_set_beside_the_real_folder(dot, tmp_path, monkeypatch, cli):
    target = tmp_path / "reports"
    (target / "inner").mkdir(parents=True)
    (target / "SENTINEL").write_text("keep\n")
    cwd = target if dot == "." else target / "inner"
    monkeypatch.chdir(cwd)
    t0 = time.perf_counter()
    rc, _, err = cli([*STAB, "--out", dot])
    assert rc == 0, err
    assert time.perf_counter() - t0 < 60
    assert (target / "stability.json").is_file() and (target / "SENTINEL").read_text() == "keep\n"
    assert (target / "inner").is_dir() and not (target / "stability.json").is_symlink()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reports"]  # no temporary folder left beside it
    assert not any(p.name.startswith(".") for p in target.iterdir())  # none inside it either
    assert Path.cwd() == cwd and os.path.samefile(os.getcwd(), cwd)  # the process's folder is the new one
    rc, _, err = cli([*STAB, "--out", dot])  # and again, over the first set
    assert rc == 0 and (target / "SENTINEL").read_text() == "keep\n", err


def test_write_set_into_the_current_folder(tmp_path, monkeypatch):
    d = tmp_path / "d"
    d.mkdir()
    (d / "old.txt").write_text("old\n")
    monkeypatch.chdir(d)
    atomic.write_set(".", {"a.json": "new\n", "sub/b.html": "b\n"})
    assert Path("a.json").read_text() == "new\n" and Path("sub/b.html").read_text() == "b\n"
    assert Path("old.txt").read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["d"]


@pytest.mark.parametrize(
    "argv,flag",
    [
        (STAB, "--out"),
        (["compare", "--scenes", "cylinder", "--methods", "sslr"], "--out"),
        (["check", "--no-baselines"], "--json"),
        (["check"], "--baselines"),
        (["baseline", "update"], "--baselines"),
        (["check"], "--thresholds"),
        (["references", "--scenes", "cylinder"], "--cache-dir"),
    ],
)
def test_an_empty_path_is_refused(argv, flag, tmp_path, monkeypatch, cli, snapshot):
    monkeypatch.chdir(tmp_path)
    _no_render(monkeypatch)
    before = snapshot(tmp_path)
    rc, out, err = cli([*argv, flag, ""])
    line = one_line_error(err, argv[0])
    assert rc == 2 and line.endswith(f"error: {flag} is empty: name a path ({flag} . for the current folder)"), err
    assert snapshot(tmp_path) == before


# -- 11. stability: defects only ---------------------------------------------------------------------------


def test_the_published_sslr_continuity_jump_is_a_documented_limitation(tmp_path, cli):
    out = tmp_path / "stab"
    cases = "mirror_facing_camera,mirror_facing_camera_r1e-6,res_3x5"
    rc, stdout, err = cli(["stability", "--cases", cases, "--methods", "sslr,sslr@paper", "--out", out])
    assert rc == 0, err
    doc = json.loads((out / "stability.json").read_text())
    (r,) = [c for c in doc["cases"] if c["name"] == "mirror_facing_camera_r1e-6" and c["method"] == "sslr@paper"]
    assert r["passed"] and r["status"] == "limitation" and "lerp(0.001, 0.1, alpha)" in r["note"]
    if not r["checks"]["continuity"]["passed"]:  # where the jump shows (the vector width decides)
        assert "continuity: 1 bad pixels, as documented" in r["note"] or "bad pixels, as documented" in r["note"]
    page = (out / "stability.html").read_text()
    assert "lerp(0.001, 0.1, alpha)" in page
    # the terminal's labels are the page's: PASS, LIMITATION, FAIL (never WARNING)
    labels = {line.split()[0] for line in stdout.splitlines() if " / " in line}
    assert labels <= {"PASS", "LIMITATION", "FAIL"} and "WARNING" not in stdout, stdout
    passes = sum(c["status"] == "pass" and bool(c["note"]) for c in doc["cases"])
    assert sum(line.startswith("PASS ") for line in stdout.splitlines()) == passes > 0


def test_an_excused_check_is_only_continuity():
    from harness.suites.stability_cases import EXCUSABLE, cases

    assert EXCUSABLE == ("continuity",)
    for c in cases(big=True):
        for method, checks in c.excused.items():
            assert set(checks) <= set(EXCUSABLE) and method in c.limitations, (c.name, method)


def test_help_documents_the_plugin_timeout(capsys):
    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    assert "--plugin-timeout SECONDS" in capsys.readouterr().out
