"""A compare case page's viewer: the HDR layers and error maps it shows, its grid and readout,
and the per-pixel diagnostics panel (paths, iterations, hits) of each method
(:mod:`harness.report.compare` puts them on the page; ``assets/viewer.js`` draws them).

Images use the one display transform (:func:`harness.scoring.display.display`) and the error maps
the fixed scales of :data:`harness.report.layers.MAP_SCALES`.
"""

from __future__ import annotations

import base64
import io
import json

import numpy as np

from harness.report import layers as L
from harness.report.common import (
    METRIC_LABELS,
    fmt,
    label,
    slug,
)
from harness.scoring.compare import RANK_METRIC as PRIMARY
from harness.scoring.display import apply_colormap
from harness.scoring.verdict import lobe_share
from ssct.probe import probe_image

# -- images -------------------------------------------------------------------


def data_uri(rgb: np.ndarray, lossless: bool = False) -> str:
    from PIL import Image  # deferred: PIL loads only when an image is encoded

    buf = io.BytesIO()
    img = Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB")
    if lossless:
        img.save(buf, format="WEBP", lossless=True, method=4)
    else:
        img.save(buf, format="WEBP", quality=90, method=4)
    return "data:image/webp;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _hatch(shape) -> np.ndarray:
    """The 'not a reflective pixel' pattern: grey diagonal stripes, unlike any colour map."""
    i, j = np.indices(shape)
    stripe = ((i + j) // 3) % 2 == 0
    out = np.empty(shape + (3,), np.uint8)
    out[stripe], out[~stripe] = (92, 92, 92), (56, 56, 56)
    return out


def scalar_map_rgb(values: np.ndarray, mask: np.ndarray, vmin: float, vmax: float, cmap: str) -> np.ndarray:
    rgb = apply_colormap(values, vmin, vmax, cmap)
    rgb[~mask] = _hatch(mask.shape)[~mask]
    return rgb


# -- a case: the viewer -----------------------------------------------------------


def case_viewer(cid: str, case, methods: list) -> dict:
    """The viewer's layers (HDR images, the pixel classes and the error maps against the
    reference), its grid and readout rows. The maps are those the scores were computed from
    (``Score.maps``: HDR-FLIP as the mean over both reference seeds, relMSE as the cross term)."""
    mask = case.mask
    refs = case.references
    W, H = case.resolution
    ref = np.asarray(refs.reflection, np.float32)
    layers = []

    def add(lid, title, kind, data, **kw):
        layers.append(dict(id=f"{cid}-{lid}", title=title, kind=kind, data=data, **kw))
        return f"{cid}-{lid}"

    def add_map(lid, title, values, kind):
        """A map layer of the per-pixel `values` (NaN off the mask) on `kind`'s scale."""
        v = np.where(mask, values, np.nan)
        return add(lid, title, "map", L.map_layer(v, kind, mask), map=kind, fdata=L.float_layer(v, mask))

    def maps(name, score):
        return {
            f"{kind}-reference": add_map(
                f"{slug(name)}-{kind}", f"{name} · {METRIC_LABELS[kind]} vs the reference", score.maps[kind], kind
            )
            for kind in ("flip_hdr", "relmse")
        }

    rows = []
    rid = add("ref", "reference", "hdr", L.half_layer(ref))
    rows.append({"name": "reference", "note": "Mitsuba", "image": rid, "maps": {}})
    for m in methods:
        run = case.runs[m]
        on = run.on_screen()
        note = f"total {fmt(PRIMARY, run.metrics[PRIMARY])}" + (
            "" if on is None else f" · on screen {fmt(PRIMARY, on)}"
        )
        iid = add(slug(m), label(m), "hdr", L.half_layer(run.test))
        rows.append({"name": label(m), "note": note, "image": iid, "maps": maps(label(m), run.score)})
    for name, note in (
        ("oracle", "colour buffer over the on-screen hits, misses 0"),
        ("ratio oracle", "the same, renormalised"),
    ):
        score = (case.diagnostic_scores or {}).get(name)
        if score is None:
            continue
        image = refs.oracle if name == "oracle" else refs.ratio_oracle
        oid = add(slug(name), name, "hdr", L.half_layer(np.asarray(image, np.float32)))
        rows.append({"name": name, "note": note, "image": oid, "maps": maps(name, score)})
    cid_classes = None
    if case.truth is not None and case.truth.classes is not None:
        cid_classes = add_map("classes", "lobe on screen (classes)", case.truth.fraction, "lobe_on_screen")
    fallback_rows = _fallback_layers(case, add, add_map)
    fid = None
    if getattr(refs, "full", None) is not None:
        fid = add("full", "path-traced frame (−3 EV)", "hdr", L.half_layer(refs.full), ev_offset=-3.0)
    # the flip-book: reference, the methods, the oracles, then the maps, the classes and the frame last
    flip = [r["image"] for r in rows]
    for key in MAP_KEYS:
        flip += [r["maps"][key] for r in rows if key in r["maps"]]
    if cid_classes:
        flip.append(cid_classes)
        rows.append({"name": "lobe on screen", "note": CLASS_NOTE, "image": cid_classes, "maps": {}})
    for row in fallback_rows:
        flip.append(row["image"])
        rows.append(row)
    if fid:
        flip.append(fid)
        rows.append({"name": "path-traced frame", "note": "context, shown 3 EV darker", "image": fid, "maps": {}})
    return _viewer_payload(cid, (W, H), rid, rows, flip, layers)


def _fallback_layers(case, add, add_map) -> list:
    """Where the case has an environment: its layer as the fallback reads it (the specular albedo
    times the map along each pixel's mirror direction, filtered at its alpha) and the share of each
    lobe that leaves the scene (the reference's ``environment_weight``); their readout rows."""
    env = getattr(case.frame, "environment", None)
    refs, mask = case.references, case.mask
    rows = []
    if env is not None:
        p = np.asarray(case.frame.specular_albedo, np.float32) * probe_image(case.frame, env)
        pid = add("probe", f"fallback: the {env.source} along each mirror direction", "hdr", L.half_layer(p))
        rows.append({"name": "fallback (environment)", "note": FALLBACK_NOTE, "image": pid, "maps": {}})
    weight = getattr(refs, "environment_weight", None)
    if weight is not None:
        share = lobe_share(weight, refs.specular_albedo, mask)
        lid = add_map("leaves", "lobe that leaves the scene", share, "lobe_on_screen")
        rows.append({"name": "lobe leaves the scene", "note": LEAVES_NOTE, "image": lid, "maps": {}})
    return rows


FALLBACK_NOTE = "what each method adds where the screen gave less than the whole lobe, times 1 - coverage"
LEAVES_NOTE = "the share of the lobe whose ray leaves the scene (the reference's): what a sky fallback can give"

#: The viewer's map slots: every map is against the reference.
MAP_KEYS = ("flip_hdr-reference", "relmse-reference")
CLASS_NOTE = "the fraction of the lobe on screen: green >= 0.95 (on screen), red < 0.05 (off screen), between: partial"


def _viewer_payload(cid: str, size, rid: str, rows: list, flip: list, layers: list) -> dict:
    """The viewer's JSON (layers, flip-book order, scales, the A/B pair), its readout table and sizes."""
    W, H = size
    titles = {l["id"]: l["title"] for l in layers}
    data = {
        **L.viewer_json(W, H, ("flip_hdr", "relmse", "lobe_on_screen")),
        "a": rid,
        "b": rows[1]["image"] if len(rows) > 1 else rid,
        "flip": flip,
        "layers": layers,
    }
    readout = {
        "head": ["R G B (linear, as stored)", "HDR-FLIP", "relMSE"],
        "rows": [{"name": r["name"], "cells": [r["image"]] + [r["maps"].get(k) for k in MAP_KEYS]} for r in rows],
    }
    return {
        "id": f"{cid}-viewer",
        "json": json.dumps(data, separators=(",", ":")),
        "rows": rows,
        "readout": readout,
        "note": "Every map is against the Mitsuba reference: HDR-FLIP the mean over both reference seeds, relMSE "
        "the cross term of the two (a pixel can be below 0).",
        "flip": [{"id": f, "title": titles[f], "n": k + 1} for k, f in enumerate(flip)],
        "options": [{"id": l["id"], "title": l["title"]} for l in layers],
        "grid_w": round(W * L.grid_base(W)),
        "main_w": round(W * L.main_base(W)),
        "main_h": round(H * L.main_base(W)),
        "ev": data["ev"],
        "flip_exposures": data["flip_exposures"],
    }


#: Labels and colours of the ray path codes in ``diagnostics["path"]``, keyed by the
#: names of ssct.pipeline's PATH_* constants (the codes themselves come from there).
_PATH_STYLE = {
    "PATH_NONE": ("no ray / nothing found", (24, 24, 24)),
    "PATH_HIZ": ("Hi-Z traversal", (31, 119, 180)),
    "PATH_FALLBACK": ("fallback (camera-facing or retried: closest-depth traversal or linear march)", (44, 160, 44)),
    "PATH_LINEAR": ("linear march", (255, 127, 14)),
    "PATH_FACING_DROPPED": ("camera-facing, faded out", (214, 39, 40)),
    "PATH_DEGENERATE": ("degenerate ray", (148, 103, 189)),
}


def _path_styles() -> dict:
    """code -> (label, rgb), from ssct.pipeline's constants."""
    from ssct import pipeline  # deferred: ssct.pipeline loads the kernels (about 0.1 s)

    return {getattr(pipeline, name): style for name, style in _PATH_STYLE.items() if hasattr(pipeline, name)}


_UNKNOWN_PATH = (255, 255, 255)


def _is_map(v, shape) -> bool:
    return isinstance(v, np.ndarray) and v.shape == shape and v.dtype.kind in "biuf"


def case_diagnostics(case, methods, mask) -> dict:
    """What the methods' ``Reflection.diagnostics`` hold, laid out method by method:
    per-pixel maps on one scale per row, the ray paths (categorical), scalars, and
    the camera-facing-ray breakdown when the frame has such rays."""
    diags = {m: case.runs[m].reflection.diagnostics or {} for m in methods}
    rows = _map_rows(diags, methods, mask)
    paths, shares = _path_panel(case, diags, methods, mask)
    scalars = _scalar_rows(diags, methods)
    return {
        "methods": [label(m) for m in methods],
        "rows": rows,
        "paths": paths,
        "scalars": scalars,
        "fallback": _fallback_panel(diags, methods, shares),
        "empty": not (rows or paths or scalars),
    }


def _map_rows(diags, methods, mask) -> list[dict]:
    """One row per per-pixel diagnostic map (paths apart), every method on the row's shared scale."""
    shape = mask.shape
    keys = sorted({k for d in diags.values() for k, v in d.items() if _is_map(v, shape) and k != "path"})
    rows = []
    for k in keys:
        vals = [np.asarray(diags[m][k], np.float64) for m in methods if k in diags[m]]
        fin = np.concatenate([v[mask & np.isfinite(v)] for v in vals])
        lo, hi = (float(fin.min()), float(fin.max())) if fin.size else (0.0, 1.0)
        cells = []
        for m in methods:
            v = diags[m].get(k)
            if not _is_map(v, shape):
                cells.append(None)
                continue
            v = np.asarray(v, np.float64)
            cells.append(
                {
                    "uri": data_uri(scalar_map_rgb(v, mask, lo, hi, "viridis"), True),
                    "mean": f"{float(np.nanmean(v[mask])):.3g}",
                }
            )
        rows.append({"key": k, "range": f"{lo:.4g} (dark) … {hi:.4g} (bright), shared by the row", "cells": cells})

    return rows


def _path_panel(case, diags, methods, mask):
    """The ray paths as categorical maps with their legend, and each method's share of rays per path
    (with how many of them found something); (None, []) when no method reports paths."""
    shape = mask.shape
    n = max(1, int(np.count_nonzero(mask)))
    paths, shares = None, []
    if any(_is_map(d.get("path"), shape) for d in diags.values()):
        cells, used, styles = [], set(), _path_styles()
        for m in methods:
            p = diags[m].get("path")
            if not _is_map(p, shape):
                cells.append(None)
                continue
            p = np.asarray(p).astype(np.int64)
            rgb = np.empty(shape + (3,), np.uint8)
            rgb[:] = _UNKNOWN_PATH
            for code, (_, col) in styles.items():
                rgb[p == code] = col
            rgb[~mask] = _hatch(shape)[~mask]
            cov = np.asarray(case.runs[m].reflection.coverage)
            codes, counts = np.unique(p[mask], return_counts=True)
            used |= set(codes.tolist())
            shares.append(
                {
                    "method": label(m),
                    "paths": {
                        int(c): {
                            "share": float(k) / n,
                            "found": float(np.count_nonzero((p == c) & mask & (cov > 0))) / max(1, int(k)),
                        }
                        for c, k in zip(codes, counts)
                    },
                }
            )
            cells.append({"uri": data_uri(rgb, True)})
        paths = {
            "cells": cells,
            "legend": [
                {
                    "code": c,
                    "label": styles.get(c, (f"path {c}",))[0],
                    "rgb": "rgb({},{},{})".format(*styles.get(c, ("", _UNKNOWN_PATH))[1]),
                }
                for c in sorted(used)
            ],
        }
        for sh in shares:
            sh["cells"] = [sh["paths"].get(c["code"]) for c in paths["legend"]]

    return paths, shares


def _scalar_rows(diags, methods) -> list[dict]:
    """The scalar diagnostics (counts, flags), one row per key, a column per method."""
    skip = {"method", "compile_ms", "wall_ms", "kernels"}
    scalar_keys = sorted(
        {k for d in diags.values() for k, v in d.items() if k not in skip and not isinstance(v, (np.ndarray, dict))}
    )
    scalars = []
    for k in scalar_keys:
        vals = []
        for m in methods:
            v = diags[m].get(k, "")
            vals.append(
                ", ".join(map(str, v))
                if isinstance(v, (list, tuple))
                else (f"{v:.6g}" if isinstance(v, float) else str(v))
            )
        scalars.append({"key": k, "values": vals})

    return scalars


def _fallback_panel(diags, methods, shares) -> dict | None:
    """Camera-facing rays per method and how many took the fallback; None when the frame has none."""
    facing = {m: int(diags[m].get("camera_facing_rays", 0) or 0) for m in methods}
    rays = {m: int(diags[m].get("rays", 0) or 0) for m in methods}
    fallback = None
    if any(facing.values()):
        fallback = {
            "rows": [
                {
                    "method": label(m),
                    "rays": rays[m],
                    "facing": facing[m],
                    "share": facing[m] / rays[m] if rays[m] else 0.0,
                    "fallback": int(diags[m].get("fallback_rays", 0) or 0),
                }
                for m in methods
            ],
            "paths": shares,
        }
    return fallback
