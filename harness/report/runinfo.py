"""What the compare pages say beside the scores, read from the results.json document: the machine
the times come from (backend, CPU model, threads, load average, and that CPU times are not GPU
times) and, per result, its work per reflective pixel.

Everything here reads the document as :mod:`harness.scoring.compare` writes it
(``config.backend``, ``config.machine``: ``cpus``, ``load_before``/``load_after`` and, where the
run recorded them, ``cpu``, ``threads`` and ``note``; ``results[]``: ``work``), and falls back to
what an older document has."""

from __future__ import annotations

import math


def _load_text(load) -> str | None:
    if not load:
        return None
    return " ".join(f"{v:.2f}" for v in load[:3])


def clock(cfg: dict) -> dict:
    """What the run's times are, for every ms column: ``{"name": "CPU" or "GPU", "engine": the
    Dr.Jit backend in words, "other": the kind of time they are not}``, from ``config.backend``."""
    gpu = str(cfg.get("backend") or "cpu").startswith("cuda")
    return {
        "name": "GPU" if gpu else "CPU",
        "engine": "Dr.Jit on CUDA" if gpu else "Dr.Jit on LLVM",
        "other": "CPU" if gpu else "GPU",
    }


def machine_context(cfg: dict) -> dict:
    """The page's statement of where the times come from: ``{backend, device, cpu, threads,
    load_before, load_after, note, gpu}``; ``gpu`` when the backend is CUDA."""
    machine = cfg.get("machine") or {}
    backend = str(cfg.get("backend") or "cpu")
    gpu = backend.startswith("cuda")
    threads = machine.get("threads") or machine.get("cpus")
    if gpu:
        device = "GPU (Dr.Jit on CUDA): kernel times on the GPU"
        note = machine.get("note") or "GPU times: they do not carry over to a CPU, nor to another GPU."
    else:
        device = "CPU (Dr.Jit on LLVM): kernel times on the CPU"
        note = machine.get("note") or (
            "These are CPU times, not GPU times: on the CPU a 16-wide gather costs tens of cycles even from "
            "L1, a cost a GPU does not pay in that form, so the ratios between methods need not carry over "
            "to a GPU. The work counts (fetches per pixel) do."
        )
    return {
        "backend": backend,
        "device": device,
        "cpu": machine.get("cpu"),
        "threads": threads,
        "threads_known": bool(machine.get("threads")),
        "load_before": _load_text(machine.get("load_before")),
        "load_after": _load_text(machine.get("load_after")),
        "note": note,
        "gpu": gpu,
    }


def result_index(doc: dict) -> dict:
    """``results[]`` by (scene, roughness, (W, H), method)."""
    out = {}
    for r in doc.get("results") or []:
        out[(r.get("scene"), r.get("roughness"), tuple(r.get("resolution") or ()), r.get("method"))] = r
    return out


def fetches_per_pixel(entry: dict | None, run, reflective: int) -> float | None:
    """``work.fetches`` divided by the case's reflective pixel count: from the results.json entry,
    else from the run's ``Reflection.diagnostics["work"]``; None when the method counts no work (a
    plugin, an external result) or the case has no reflective pixel."""
    work = (entry or {}).get("work")
    if work is None and run is not None:
        work = (getattr(run.reflection, "diagnostics", None) or {}).get("work")
    if not isinstance(work, dict) or work.get("fetches") is None or reflective <= 0:
        return None
    v = float(work["fetches"]) / reflective
    return v if math.isfinite(v) else None


def fmt_per_px(v: float | None) -> str:
    """Fetches per reflective pixel for a table: 3 significant digits, a dash for none."""
    if v is None:
        return "–"
    return f"{v:.3g}" if v < 1000 else f"{v:.0f}"
