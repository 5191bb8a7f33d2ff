"""The per-pixel baselines: each method's ``radiance`` and ``coverage`` on the CI cases, stored as
compressed ``.npz`` (``references/baselines/<scene>_<method>.npz``), compared with
``|new - old| <= atol + rtol * |old|`` and rewritten on purpose (``ssct-harness baseline update``).

Beside them, each case's input frame (``<scene>_frame.npz``, :mod:`harness.io.framefile`): the check
runs the methods on it, so that a machine which renders the scene to other bits still judges the
same input. Baselines are made, and checked, with the CPU kernels compiled for
:data:`BASELINE_LLVM_TARGET`; each records that target and its case's content key, and a baseline
made for another target or another case is a mismatch, never a silent pass."""

from __future__ import annotations

import dataclasses
import datetime
import io
import json
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from harness.errors import HarnessError
from harness.io.atomic import check_dir_path, write_atomically, write_set
from harness.io.bounded import load_json, read_npz
from harness.io.framefile import frame_bytes, load_frame
from harness.io.jsonable import jsonable
from harness.suites.gate.thresholds import ROOT

DEFAULT_BASELINES = ROOT / "references" / "baselines"
#: The LLVM target (:data:`harness.frames.backend.LLVM_TARGETS`) the gate compiles the CPU kernels
#: for: the AVX2 level, which every x86-64 CI machine runs, so the baselines' bits hold on all.
BASELINE_LLVM_TARGET = "x86-64-v3"
#: Per-pixel baseline tolerance: ``|new - old| <= atol + rtol * |old|``.
BASELINE_RTOL = 1e-5
BASELINE_ATOL = 1e-6

BASELINE_FORMAT = "ssct-harness-baseline-1"


def baseline_path(directory, scene: str, method: str) -> Path:
    return Path(directory) / f"{scene}_{method}.npz"


def frame_path(directory, scene: str) -> Path:
    """The stored input frame of a CI scene's baselines."""
    return Path(directory) / f"{scene}_frame.npz"


def load_stored_frame(directory, scene: str):
    """The Frame stored beside ``scene``'s baselines, or None where there is none (HarnessError
    naming the file when it is unreadable or breaks the Frame contract)."""
    path = frame_path(directory, scene)
    if not os.path.lexists(path):
        return None
    return load_frame(path)


def baseline_bytes(radiance, coverage, meta: Mapping) -> bytes:
    """One baseline file's bytes: compressed npz of radiance float32 (H, W, 3), coverage float32
    (H, W) and meta as JSON."""
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        radiance=np.asarray(radiance, np.float32),
        coverage=np.asarray(coverage, np.float32),
        meta=np.array(json.dumps(jsonable(dict(meta, format=BASELINE_FORMAT)), sort_keys=True)),
    )
    return buf.getvalue()


def save_baseline(path, radiance, coverage, meta: Mapping) -> None:
    """Write one baseline (:func:`baseline_bytes`) through a temporary file and a rename."""
    write_atomically(Path(path), baseline_bytes(radiance, coverage, meta))


def load_baseline(path) -> tuple[np.ndarray, np.ndarray, dict]:
    """(radiance, coverage, meta) of a baseline file; HarnessError naming it when it is not a
    regular file of at most 1 GiB (members unpacked too), not an npz, or holds arrays that are not
    real floats (complex, string, integer) or metadata that is not a bounded JSON object."""
    label = f"baseline {str(path)!r}"
    z = read_npz(path, ("radiance", "coverage", "meta"), label)
    radiance, coverage, meta = z["radiance"], z["coverage"], z["meta"]
    for name, a in (("radiance", radiance), ("coverage", coverage)):
        if a.dtype.kind != "f":
            raise HarnessError(f"{label} is unreadable: {name} has dtype {a.dtype}, not a real float")
    if meta.dtype.kind != "U" or meta.ndim != 0:
        raise HarnessError(f"{label} is unreadable: meta is not one JSON string (dtype {meta.dtype})")
    doc = load_json(str(meta), f"{label} meta")
    if not isinstance(doc, dict):
        raise HarnessError(f"{label} is unreadable: meta is not a JSON object")
    return radiance, coverage, doc


def preflight_baselines(directory, pairs) -> None:
    """What a check compares against, before it renders anything: ``directory`` is a folder or can
    be one, and every baseline of ``pairs`` ((scene, method)) that exists is a regular, readable
    ``.npz`` of float radiance (H, W, 3) and coverage (H, W) with a JSON object as meta. Anything
    else raises HarnessError naming the file and the field (exit 2, never a regression); a missing
    baseline is left for the verdict (MISSING)."""
    folder = Path(directory)
    check_dir_path(folder, "--baselines")
    if not folder.is_dir():
        return
    for scene in dict.fromkeys(scene for scene, _ in pairs):
        load_stored_frame(folder, scene)
    for scene, method in pairs:
        path = baseline_path(folder, scene, method)
        if not os.path.lexists(path):
            continue
        if not path.is_file():
            kind = "a folder" if path.is_dir() else "not a regular file (a dangling link?)"
            raise HarnessError(f"baseline {str(path)!r} is {kind}")
        radiance, coverage, meta = load_baseline(path)
        for field, a, ndim in (("radiance", radiance, 3), ("coverage", coverage, 2)):
            if a.dtype.kind != "f":
                raise HarnessError(f"baseline {str(path)!r}: {field} has dtype {a.dtype}, expected float32")
            if a.ndim != ndim or (field == "radiance" and a.shape[-1] != 3):
                want = "(H, W, 3)" if ndim == 3 else "(H, W)"
                raise HarnessError(f"baseline {str(path)!r}: {field} has shape {a.shape}, expected {want}")
        if not isinstance(meta, dict):
            raise HarnessError(f"baseline {str(path)!r}: meta is a {type(meta).__name__}, expected a JSON object")
        check_consistent(path, radiance, coverage, meta)


def check_consistent(path, radiance, coverage, meta) -> None:
    """HarnessError naming the file unless a baseline agrees with itself: every value finite (a
    method's output never holds NaN or Inf: the run fails before a baseline is written),
    coverage (H, W) under radiance (H, W, 3), and both the size its meta records."""
    label = f"baseline {str(path)!r}"
    for field, a in (("radiance", radiance), ("coverage", coverage)):
        bad = int(np.count_nonzero(~np.isfinite(a)))
        if bad:
            raise HarnessError(f"{label}: {field} holds {bad} NaN or Inf value(s); a baseline is always finite")
    if coverage.shape != radiance.shape[:2]:
        raise HarnessError(f"{label}: coverage is {coverage.shape}, radiance {radiance.shape}: not one image")
    res = meta.get("resolution")
    if isinstance(res, list) and len(res) == 2 and tuple(radiance.shape[:2]) != (res[1], res[0]):
        raise HarnessError(
            f"{label}: its images are {radiance.shape[1]}x{radiance.shape[0]}, its meta says "
            f"{res[0]}x{res[1]}: the file is broken (run `ssct-harness baseline update`)"
        )


def compare_arrays(new, old, *, rtol: float = BASELINE_RTOL, atol: float = BASELINE_ATOL) -> dict:
    """Per-pixel comparison ``|new - old| <= atol + rtol * |old|``.

    Returns ``{"equal_shape", "max_abs", "max_rel", "bad", "size", "worst"}``: the largest
    absolute and relative (``|new - old| / |old|``, over pixels where old != 0) differences, the
    number of elements outside the tolerance, and the index of the worst one (largest excess
    over the tolerance), or None. Non-finite values count as outside unless equal on both sides.
    """
    new = np.asarray(new, dtype=np.float64)
    old = np.asarray(old, dtype=np.float64)
    if new.shape != old.shape:
        return {
            "equal_shape": False,
            "shape_new": list(new.shape),
            "shape_old": list(old.shape),
            "max_abs": None,
            "max_rel": None,
            "bad": int(max(new.size, old.size)),
            "size": int(new.size),
            "worst": None,
        }
    with np.errstate(invalid="ignore", over="ignore"):
        diff = np.abs(new - old)
        same_nonfinite = ~np.isfinite(new) & (new == old)
        diff = np.where(same_nonfinite, 0.0, np.where(np.isnan(diff), np.inf, diff))
        excess = diff - (atol + rtol * np.abs(np.where(np.isfinite(old), old, 0.0)))
        nz = old != 0
        rel = np.where(nz, diff / np.where(nz, np.abs(old), 1.0), np.where(diff > 0, np.inf, 0.0))
    bad = excess > 0
    worst = None
    if bad.any():
        worst = [int(i) for i in np.unravel_index(int(np.argmax(np.where(bad, excess, -np.inf))), new.shape)]
    return {
        "equal_shape": True,
        "max_abs": float(diff.max()) if diff.size else 0.0,
        "max_rel": float(rel.max()) if rel.size else 0.0,
        "bad": int(np.count_nonzero(bad)),
        "size": int(new.size),
        "worst": worst,
    }


@dataclasses.dataclass
class BaselineCheck:
    scene: str
    method: str
    path: str
    status: str  #: "match" | "differs" | "missing" | "mismatch" (case or shape) | "unreadable"
    passed: bool
    radiance: dict | None = None
    coverage: dict | None = None
    note: str = ""

    def to_json(self) -> dict:
        return jsonable(dataclasses.asdict(self))

    def summary(self) -> str:
        if self.status in ("match", "differs"):
            r, c = self.radiance, self.coverage
            s = (
                f"radiance max |d| {_g(r['max_abs'])} (rel {_g(r['max_rel'])}), {r['bad']} of {r['size']} "
                f"values outside; coverage max |d| {_g(c['max_abs'])}, {c['bad']} outside"
            )
            if r.get("worst") is not None:
                s += f"; worst radiance at (row, col, ch) = {tuple(r['worst'])}"
            return s + (f"; {self.note}" if self.note else "")
        return self.note


def _g(v) -> str:
    return "-" if v is None else f"{v:.3g}"


def check_baseline(
    path,
    radiance,
    coverage,
    *,
    scene: str = "",
    method: str = "",
    expect: Mapping | None = None,
    rtol: float = BASELINE_RTOL,
    atol: float = BASELINE_ATOL,
) -> BaselineCheck:
    """Compare a method's output with its stored baseline.

    ``expect`` holds the case keys the baseline must have been made for (resolution, roughness,
    the case's content ``key``, the ``llvm_target`` of the kernels); a different case is a
    ``mismatch``. When the output differs and the baseline recorded the input frame's digest
    (``expect["frame"]``), the note says whether the input changed too.
    """
    path = Path(path)
    if not path.is_file():
        return BaselineCheck(
            scene,
            method,
            str(path),
            "missing",
            False,
            note="no baseline; create it with `ssct-harness baseline update`",
        )
    try:
        old_r, old_c, meta = load_baseline(path)
    except HarnessError as e:
        return BaselineCheck(scene, method, str(path), "unreadable", False, note=str(e))
    expect = dict(expect or {})
    what = {"key": "the case key", "llvm_target": "the LLVM target"}
    for key in ("resolution", "roughness", "key", "llvm_target"):
        if key in expect and key in meta and jsonable(expect[key]) != meta[key]:
            return BaselineCheck(
                scene,
                method,
                str(path),
                "mismatch",
                False,
                note=f"baseline was made for {what.get(key, key)} {meta[key]}, this run uses "
                f"{jsonable(expect[key])}; run `ssct-harness baseline update`",
            )
    r = compare_arrays(radiance, old_r, rtol=rtol, atol=atol)
    c = compare_arrays(coverage, old_c, rtol=rtol, atol=atol)
    if not (r["equal_shape"] and c["equal_shape"]):
        return BaselineCheck(
            scene,
            method,
            str(path),
            "mismatch",
            False,
            r,
            c,
            note=f"shape differs: radiance {r.get('shape_new')} vs baseline {r.get('shape_old')}",
        )
    ok = r["bad"] == 0 and c["bad"] == 0
    note = ""
    if not ok:
        notes = []
        if "frame" in expect and meta.get("frame") and expect["frame"] != meta["frame"]:
            notes.append(
                f"the input frame differs from the baseline's (digest {expect['frame']} vs {meta['frame']}): "
                "the references were rendered differently (scene change, Mitsuba/LLVM version, or a "
                "non-reproducible render)"
            )
        elif "frame" in expect and meta.get("frame"):
            notes.append("same input frame as the baseline: the method's output changed")
        if (
            "settings" in expect
            and meta.get("settings") is not None
            and jsonable(expect["settings"]) != meta["settings"]
        ):
            notes.append("settings differ from the baseline's")
        note = "; ".join(notes)
    return BaselineCheck(scene, method, str(path), "match" if ok else "differs", ok, r, c, note)


def update_baselines(run, directory=DEFAULT_BASELINES, *, llvm_target=None) -> list[tuple[str, str]]:
    """Rewrite the baselines of every (case, method) of a finished run (a
    :class:`harness.suites.gate.run.CIRun`).

    The files are written as one set (:func:`harness.io.atomic.write_set`: a temporary sibling
    folder swapped with ``directory`` in one rename), so a failure or a kill at any point leaves
    the old baselines whole or the new ones whole, never a mix; the other files of ``directory``
    are kept. Call this only after the whole run succeeded, with the kernels compiled for
    ``llvm_target`` (recorded in every baseline). Each case's input frame is stored beside its
    baselines (:func:`frame_path`). Returns ``[(path, change)]``, where change is "new",
    "unchanged" or the largest differences against the old file.
    """
    out, files = [], {}
    for case in run.cases:
        for name, r in case.methods.items():
            path = baseline_path(directory, case.scene, name)
            if not path.is_file():
                change = "new"
            else:
                try:
                    old_r, old_c, meta = load_baseline(path)
                    dr, dc = (
                        compare_arrays(r.radiance, old_r, rtol=0, atol=0),
                        compare_arrays(r.coverage, old_c, rtol=0, atol=0),
                    )
                    if not (dr["equal_shape"] and dc["equal_shape"]):
                        change = f"shape changed: {list(old_r.shape)} -> {list(r.radiance.shape)}"
                    elif dr["bad"] == 0 and dc["bad"] == 0:
                        change = "unchanged"
                    else:
                        change = (
                            f"radiance max |d| {_g(dr['max_abs'])} (max rel {_g(dr['max_rel'])}, "
                            f"{dr['bad']} of {dr['size']} values changed); coverage max |d| "
                            f"{_g(dc['max_abs'])} ({dc['bad']} changed)"
                        )
                        if meta.get("frame") and meta["frame"] != case.frame:
                            change += "; input frame changed"
                    old_f, new_f = (meta.get("work") or {}).get("fetches"), (r.work or {}).get("fetches")
                    if old_f != new_f:
                        change += f"; fetches {old_f if old_f is not None else 'not counted'} -> {new_f}"
                except HarnessError as e:
                    change = f"replaced an unreadable file ({e})"
            files[path.name] = baseline_bytes(r.radiance, r.coverage, baseline_meta(case, r, llvm_target))
            out.append((display_path(path), change))
        if case.input is not None:  # a run built without its frames (tests) stores none
            files[frame_path(directory, case.scene).name] = frame_bytes(case.input)
    write_set(directory, files)
    return out


def baseline_meta(case, r, llvm_target=None) -> dict:
    """The metadata stored with a baseline: the CI case (a :class:`harness.suites.gate.run.CICaseResult`) and
    the method's result (a :class:`~harness.suites.gate.run.MethodResult`) it was made from."""
    return {
        "key": case.key,
        "llvm_target": llvm_target,
        "scene": case.scene,
        "method": r.method,
        "resolution": list(case.resolution),
        "roughness": case.roughness,
        "settings": r.settings,
        "frame": case.frame,
        "reference_spp": case.reference_meta.get("spp"),
        "work": getattr(r, "work", None),  # the run's work counters (the work gate's baseline)
        "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


def display_path(path) -> str:
    """`path` relative to the working directory where it lies below it (as the verdict prints it)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)
