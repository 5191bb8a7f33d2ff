"""Hi-Z pyramid and pre-integrated visibility.

Depth representation
--------------------
The kernels trace in inverse depth ``q = 1/z`` (view z). Along a straight 3D
line q is affine in screen space (like the post-projective depth d, which is
an affine function of q), sky is simply ``q = 0`` instead of infinity, and
float32 keeps its relative precision for near = 1e-4 / far = 1e6, where d
saturates towards 1.

Levels
------
Level 0 is the frame itself; level l+1 has size ``(max(w//2, 1), max(h//2, 1))``
and each texel reduces its 2x2 children, plus the 3rd column (row) when it is
the last column (row) of an odd-sized level, so no texel is dropped and a
coarse cell bounds every fine texel under it. Consequently the cell of level-0
pixel x at level l is ``min(x >> l, w_l - 1)``, and cell c covers pixels
``[c << l, (c + 1) << l)``, the last cell reaching to W.

Pyramids (flat buffers, all levels concatenated, an (offset, w, h) table):

* ``q_near``: max of q = the nearest surface of the cell (the book's min-Z);
* ``q_far``: min of q over geometry only (sky texels ignored; +inf if the cell
  is all sky) = the farthest surface of the cell (the book's max-Z);
* ``visibility``: pre-integrated visibility in [0, 1], see :func:`build_visibility`.
"""

from __future__ import annotations

import dataclasses
import math

import drjit as dr

from . import backend

#: Planar visibility: intervals this close (relative, in q) count as touching (float rounding).
PLANAR_REL_TOL = 1e-4


@dataclasses.dataclass
class Pyramid:
    """A mip pyramid stored as one flat buffer per quantity, or with quantities interleaved
    in packets of 2 or 4 floats per texel (``packs``: one packet gather reads them all)."""

    width: int
    height: int
    levels: list  # [(offset, w, h)] per level, level 0 first (kernels compute these: level_offset, level_extent)
    data: dict  # name -> flat Float buffer (a packed buffer: its names joined by PACK_SEP, interleaved)
    row_stride: int | None = None  # None: level rows are contiguous (stride w); else every level's row stride
    packs: dict = dataclasses.field(default_factory=dict)  # channel -> (packed buffer's key, component, packet width)

    @property
    def n_levels(self) -> int:
        return len(self.levels)


#: Separator of the channel names in a packed buffer's key ("r+g+b+m").
PACK_SEP = "+"


def packet_type(n: int):
    """The Dr.Jit array type of a packet of `n` interleaved floats (2 or 4: packet gathers and
    scatters need a power of two); ValueError otherwise."""
    T = backend.types()
    if n not in (2, 4):
        raise ValueError(f"a packet holds 2 or 4 floats, got {n}")
    return T.Array2f if n == 2 else T.Array4f


def level_sizes(width: int, height: int) -> list[tuple[int, int]]:
    sizes = [(width, height)]
    while sizes[-1] != (1, 1):
        w, h = sizes[-1]
        sizes.append((max(w // 2, 1), max(h // 2, 1)))
    return sizes


def _children(src, w: int, h: int, nw: int, nh: int):
    """Yield (value gather, valid mask) for every child slot of each parent texel.

    Slots per axis: 2p, 2p+1 (when the child level is wider than 1) and 2p+2
    (for the last parent of an odd-sized child level)."""
    T = backend.types()
    i = dr.arange(T.UInt32, nw * nh)
    px, py = i % nw, i // nw
    true = dr.full(T.Bool, True, nw * nh)

    def axis_slots(p, n, nn):
        slots = [(2 * p, true)]
        if n > 1:
            slots.append((2 * p + 1, true))
            if n % 2 == 1:
                slots.append((2 * p + 2, p == nn - 1))
        return slots

    for cy, vy in axis_slots(py, h, nh):
        for cx, vx in axis_slots(px, w, nw):
            valid = vx & vy
            idx = dr.minimum(cy, h - 1) * w + dr.minimum(cx, w - 1)
            yield dr.gather(T.Float, src, idx, valid), valid


def hiz_fetches(width: int, height: int, n_planes: int) -> int:
    """Fetches (``ssct.work``) of :func:`build_hiz` with `n_planes` pyramids: each level
    above 0 reads every texel of the level below once per plane (:func:`_children`'s
    slots cover each child texel exactly once, the odd fold included)."""
    return n_planes * sum(w * h for w, h in level_sizes(width, height)[:-1])


def visibility_fetches(width: int, height: int, model: str) -> dict[str, int]:
    """Fetches of :func:`build_visibility` per buffer kind (``fetches_depth``,
    ``fetches_visibility``): per level above 0 with children (w, h) and cells (nw, nh),
    'planar' reads the children's surface extents (lo, hi), geometry and visibility
    (3 w h depth, w h visibility); 'hermanns' the children's q_near twice (gathered, then
    its depth read per slot) and visibility; 'book' those and its own cell's q_near and q_far."""
    sizes = level_sizes(width, height)
    depth = vis = 0
    for (w, h), (nw, nh) in zip(sizes, sizes[1:]):
        depth += (3 if model == "planar" else 2) * w * h + (2 * nw * nh if model == "book" else 0)
        vis += w * h
    return {"fetches_depth": depth, "fetches_visibility": vis}


def traversal_quad_fetches(width: int, height: int) -> int:
    """Fetches of building the quad (:func:`traversal_quad`) with the pyramid
    (``build_hiz(..., quad_of=gb)``): one more plane, the pixels' nearest plane points, and per
    level-0 texel dq/dx and dq/dy; the other two floats of each texel are the level's own."""
    return hiz_fetches(width, height, 1) + 2 * width * height


def atlas_row(height: int, level):
    """First row of `level` in the Hi-Z atlas (int, or UInt32 array of levels).

    The Hi-Z buffers are an atlas ``width`` texels wide: level l occupies rows
    ``[R_l, R_l + h_l)`` (its first ``w_l`` columns) with ``R_l = 2 (H - (H >> l)) + l``.
    Consecutive levels never overlap: ``R_{l+1} - R_l = 2 ceil((H >> l) / 2) + 1 > h_l``
    (``= h_l = 1`` once ``H >> l`` is 0). The traversal computes a level's offset
    ``R_l * W`` with a handful of integer operations instead of looking it up."""
    return 2 * (height - (height >> level)) + level


def _table(width: int, height: int):
    """Level sizes and (offset, w, h) of each level in the Hi-Z atlas (row stride `width`)."""
    sizes = level_sizes(width, height)
    levels = [(atlas_row(height, l) * width, w, h) for l, (w, h) in enumerate(sizes)]
    for (o0, _, h0), (o1, _, _) in zip(levels, levels[1:]):
        assert o0 + h0 * width <= o1, "Hi-Z atlas levels overlap"
    return sizes, levels


def _atlas_total(levels, width: int) -> int:
    off, w, h = levels[-1]
    return off + (h - 1) * width + w


def _atlas_index(off: int, w: int, h: int, stride: int):
    """Atlas index of every texel of a level, in row-major texel order."""
    T = backend.types()
    i = dr.arange(T.UInt32, w * h)
    if w == stride:
        return i + off if off else i
    return (i // w) * stride + i % w + off


def _flat_buffers(names, levels, width: int):
    """Uninitialised atlas buffers for all levels (each level kernel writes its own part)."""
    T = backend.types()
    return {k: dr.empty(T.Float, _atlas_total(levels, width)) for k in names}


#: The traversal's interleaved buffer: per atlas texel (q_near, q_back), or (q_near, q_far)
#: without q_back; two floats per texel, read with one packet gather.
TRAVERSAL_PAIR = "q_trav"


#: The closest-depth traversal's interleaved buffer (``ssct.trace_closest``): per atlas texel
#: (q_near of the pixels' tangent planes, q_back or q_far, dq/dx, dq/dy): the largest q any
#: pixel's tangent plane reaches over its own square, the deepest surface, and the pixel's
#: tangent-plane gradient at level 0 (0 above it); four floats per texel, one packet gather.
TRAVERSAL_QUAD = "q_quad"


def traversal_quad(pyr: Pyramid):
    """The buffer ``TRAVERSAL_QUAD`` of `pyr`; ValueError when the pyramid was built without
    it (``build_hiz(..., quad_of=gb)``)."""
    if TRAVERSAL_QUAD not in pyr.data:
        raise ValueError("the closest-depth traversal needs the Hi-Z pyramid built with quad_of=gb (build_hiz)")
    return pyr.data[TRAVERSAL_QUAD]


def _edge_q(gb):
    """Per pixel the nearest point of its tangent plane over the pixel square:
    ``q + (|dq/dx| + |dq/dy|) / 2`` (0 on sky). Its max over a cell is the quad's q_near:
    the centres' q_near would let a ray in front of all the centres skip a plane it crosses
    near an edge."""
    half = 0.5 * (dr.abs(gb.dqdx) + dr.abs(gb.dqdy))
    return dr.select(gb.inv_depth > 0, gb.inv_depth + half, 0.0)


def _write_level(flat: dict, values: dict, levels, lvl: int, width: int, packs: dict | None = None) -> None:
    """Scatter a level into its place in the atlas buffers: the level's own kernel does it,
    next to the store of the level (which the next level reads), so nothing is copied later.
    `packs`: interleaved buffers, name -> the plane names (or Float values) of its 2 or 4
    floats per texel, each written by one packet scatter."""
    idx = _atlas_index(*levels[lvl], width)
    for k, v in values.items():
        dr.scatter(flat[k], v, idx)
    for k, parts in (packs or {}).items():
        vals = [values[p] if isinstance(p, str) else p for p in parts]
        dr.scatter(flat[k], packet_type(len(vals))(*vals), idx)


def _level_packs(back: str, quad_of, lvl: int, n: int) -> dict:
    """The interleaved buffers of level `lvl` (`n` texels), for :func:`_write_level`: the
    traversal pair (q_near, `back`), and with `quad_of` (a GBuffer) the quad, whose gradients are
    the G-buffer's at level 0 and 0 above (``trace_closest`` reads them at level 0 only). The
    traversals read a texel's floats together: one packet gather is much cheaper on the CPU
    than one gather per float."""
    packs = {TRAVERSAL_PAIR: ("q_near", back)}
    if quad_of is not None:
        if lvl == 0:
            grads = (quad_of.dqdx, quad_of.dqdy)
        else:
            zero = dr.zeros(backend.types().Float, n)
            grads = (zero, zero)
        packs[TRAVERSAL_QUAD] = ("q_edge", back, *grads)
    return packs


def _reduce_level(cur: dict, planes: dict, w: int, h: int, nw: int, nh: int) -> dict:
    """The (nw, nh) level of every plane from its (w, h) children in `cur` (name -> Float),
    each with its reduction and empty value from `planes` (name -> (_, op, empty)). (A helper,
    so that no gather of `cur` outlives it: one would keep the atlas referenced.)"""
    T = backend.types()
    nxt = {}
    for k, (_, op, empty) in planes.items():
        acc = dr.full(T.Float, empty, nw * nh)
        for a, ok in _children(cur[k], w, h, nw, nh):
            acc = dr.select(ok, op(acc, a), acc)
        nxt[k] = acc
    return nxt


@backend.frozen
def build_hiz(depth, width: int, height: int, q_lo=None, quad_of=None) -> Pyramid:
    """Hi-Z pyramids ``q_near`` (max of 1/z: the nearest surface of each cell)
    and ``q_far`` (min of 1/z over geometry: its farthest surface; +inf when
    the cell is all sky), and with ``q_lo`` also ``q_back``: the min over the
    far ends of the pixels' surface extents (``ssct.buffers.surface_extent``),
    the deepest any surface of the cell reaches. One kernel per level; each
    writes its level into the flat buffers as well (level 1 in a second kernel:
    it reads level 0 from those buffers, see below).

    Parameters
    ----------
    depth : Float
        Flat linear view depth (row-major, H*W), +inf on sky.
    q_lo : Float or None
        The far ends of the pixels' surface extents (+inf on sky).
    quad_of : GBuffer or None
        Also build ``TRAVERSAL_QUAD``, the closest-depth traversal's buffer
        (``ssct.trace_closest``), from this G-buffer's tangent planes: one more max plane
        (``q_edge``, the pixels' nearest plane points) in the same level kernels.
    """
    T = backend.types()
    sizes, levels = _table(width, height)
    geo = dr.isfinite(depth)
    q0 = dr.select(geo, dr.rcp(depth), 0.0)
    # name -> (level-0 values, reduction, value of an empty cell)
    planes = {"q_near": (q0, dr.maximum, 0.0), "q_far": (dr.select(geo, q0, dr.inf), dr.minimum, dr.inf)}
    if q_lo is not None:
        planes["q_back"] = (q_lo, dr.minimum, dr.inf)
    if quad_of is not None:
        planes["q_edge"] = (_edge_q(quad_of), dr.maximum, 0.0)
    data = _flat_buffers(tuple(planes), levels, width)
    back = "q_back" if q_lo is not None else "q_far"
    data[TRAVERSAL_PAIR] = dr.empty(T.Float, 2 * _atlas_total(levels, width))
    if quad_of is not None:
        data[TRAVERSAL_QUAD] = dr.empty(T.Float, 4 * _atlas_total(levels, width))
    level0 = {k: v for k, (v, _, _) in planes.items()}
    _write_level(data, level0, levels, 0, width, _level_packs(back, quad_of, 0, width * height))
    # Level 0 fills the atlas's first W*H texels in row-major order (offset 0, row stride W):
    # the flat buffers hold the level itself, and level 1 reads its children from them (a
    # separate store of level 0 made the level-0 kernel 2.5x as long at 1080p)
    dr.eval(*data.values())
    cur = {k: data[k] for k in planes}
    for lvl in range(1, len(sizes)):
        (w, h), (nw, nh) = sizes[lvl - 1], sizes[lvl]
        nxt = _reduce_level(cur, planes, w, h, nw, nh)
        if lvl == 1:
            # level 1 reads the atlas: scattered into it in the same kernel, Dr.Jit would first
            # copy the whole buffer (copy on write), so its write follows in a kernel of its own
            dr.eval(*nxt.values())
        _write_level(data, nxt, levels, lvl, width, _level_packs(back, quad_of, lvl, nw * nh))
        dr.eval(*nxt.values(), *data.values())
        cur = nxt
    return Pyramid(width, height, levels, data, row_stride=width)


def _level_planar(children, n_slots):
    """One level of the planar model from the children's (lo, hi_back, V, geometry, slot valid).

    The *back surface* of a cell is the surface of its farthest child, grown by every
    child whose interval touches it (``lo_i <= R``, R the nearest q reached so far),
    repeated until nothing is added. A child in front of it by a gap is an occluder.
    ``V = sum(V_i over back-connected children) / (geometry children)``; ``hi_back`` is
    R, the front extent of the back surface only, so a mixed child (occluder over
    background) joins its parent's back surface without carrying its occluder along."""
    T = backend.types()
    lo_back = T.Float(dr.inf)
    for lo, _, _, g, ok in children:
        lo_back = dr.select(ok & g, dr.minimum(lo_back, lo), lo_back)
    reach = T.Float(lo_back)
    conn = [None] * len(children)
    for _ in range(n_slots):
        for k, (lo, hi_b, _, g, ok) in enumerate(children):
            conn[k] = ok & g & (lo <= reach * (1.0 + PLANAR_REL_TOL))
            reach = dr.select(conn[k], dr.maximum(reach, hi_b), reach)
    acc, n_geo = T.Float(0.0), T.Float(0.0)
    for k, (_, _, v, g, ok) in enumerate(children):
        acc += dr.select(conn[k], v, 0.0)
        n_geo += dr.select(ok & g, 1.0, 0.0)
    any_geo = n_geo > 0
    vis = dr.select(any_geo, acc / dr.maximum(n_geo, 1.0), 1.0)
    return lo_back, reach, vis, any_geo


def build_visibility(pyr: Pyramid, model: str = "planar", gb=None, far: float | None = None) -> None:
    """Pre-integration: adds ``visibility`` (in [0, 1]) to a Hi-Z pyramid.

    Level 0 is fully visible. Models (the ``visibility_model`` setting):

    * ``'planar'`` (default): the fraction of the cell's geometry on its back surface,
      i.e. not hidden behind an occluder: 1 on any unoccluded plane at every level,
      ``1 - f`` where an occluder in front covers a fraction f of the cell (see
      ``ssct.buffers.surface_extent``, :func:`_level_planar`); needs ``gb``.
    * ``'hermanns'`` (ForkENGINE ``SSCTVisibilityMapPixelShader.glsl``):
      ``V = mean_i(z_i / max_j z_j * V_i)`` over the 2x2 children's front depths.
    * ``'book'`` (GPU Pro 5, Listing 4.4, as printed and stored in UNORM):
      ``V = saturate(mean_i(z_i / (z_max - z_min) * V_i))`` with the cell's own depth
      range (1 where the range is 0).

    The Hermanns and book models read sky as the far plane (``far``; their depth buffers
    hold it there). One kernel per level, each writing its level into the flat buffer.
    """
    T = backend.types()
    if model not in ("planar", "hermanns", "book"):
        raise ValueError(f"unknown visibility model {model!r}")
    vis = [dr.full(T.Float, 1.0, pyr.width * pyr.height)]
    if pyr.n_levels == 1:
        pyr.data["visibility"] = vis[0]
        dr.eval(pyr.data["visibility"])
        return
    stride = pyr.row_stride or pyr.width
    far_z = float(far) if far is not None and math.isfinite(far) else 1e30
    if model == "planar":
        lo, hi = gb.q_lo, gb.q_hi
        geo = T.Float(dr.isfinite(lo))
        dr.eval(lo, hi, geo)
    # level 0 (and the atlas' unused texels) is a fill with 1 (a memset), the coarser
    # levels are written by their kernels
    flat = {"visibility": dr.full(T.Float, 1.0, _atlas_total(pyr.levels, stride))}
    for lvl in range(1, pyr.n_levels):
        (_, w, h), (off, nw, nh) = pyr.levels[lvl - 1], pyr.levels[lvl]
        if model == "planar":
            slots = list(
                zip(
                    _children(lo, w, h, nw, nh),
                    _children(hi, w, h, nw, nh),
                    _children(vis[-1], w, h, nw, nh),
                    _children(geo, w, h, nw, nh),
                )
            )
            children = [(a, b, v, g > 0.5, ok) for (a, ok), (b, _), (v, _), (g, _) in slots]
            lo, hi, v, any_geo = _level_planar(children, len(children))
            geo = T.Float(any_geo)
            dr.eval(lo, hi, geo)
        else:
            child_q = dr.gather(T.Float, pyr.data["q_near"], _atlas_index(*pyr.levels[lvl - 1], stride))
            z_child = dr.select(child_q > 0, dr.rcp(child_q), far_z)
            kids = [
                (zc, vc, ok)
                for (zc, ok), (vc, _) in zip(_children(z_child, w, h, nw, nh), _children(vis[-1], w, h, nw, nh))
            ]
            cnt = sum(dr.select(ok, 1.0, 0.0) for _, _, ok in kids)
            if model == "hermanns":
                z_max = T.Float(0.0)
                for zc, _, ok in kids:
                    z_max = dr.select(ok, dr.maximum(z_max, zc), z_max)
                inv = dr.select(z_max > 0, dr.rcp(z_max), 0.0)
                v = sum(dr.select(ok, zc * inv * vc, 0.0) for zc, vc, ok in kids) / cnt
            else:
                own = _atlas_index(off, nw, nh, stride)
                qn = dr.gather(T.Float, pyr.data["q_near"], own)
                qf = dr.gather(T.Float, pyr.data["q_far"], own)
                z_min = dr.select(qn > 0, dr.rcp(qn), far_z)
                z_max = dr.select(dr.isfinite(qf) & (qf > 0), dr.rcp(qf), far_z)
                rng = z_max - z_min
                inv = dr.select(rng > 0, dr.rcp(rng), 0.0)
                v = sum(dr.select(ok, zc * inv * vc, 0.0) for zc, vc, ok in kids) / cnt
                v = dr.select(rng > 0, dr.clip(v, 0.0, 1.0), 1.0)
        _write_level(flat, {"visibility": v}, pyr.levels, lvl, stride)
        dr.eval(v)
        vis.append(v)
    dr.eval(flat["visibility"])
    pyr.data["visibility"] = flat["visibility"]


@backend.frozen
def visibility(pyr: Pyramid, model: str, gb, far: float | None):
    """The ``visibility`` buffer :func:`build_visibility` makes for `pyr` (left as it is), frozen
    (``ssct.backend.frozen``): ``pyr.data["visibility"] = visibility(pyr, ...)``."""
    own = dataclasses.replace(pyr, data=dict(pyr.data))
    build_visibility(own, model, gb, far)
    return own.data["visibility"]


def level_extent(n: int, level):
    """Cells along an axis of n level-0 pixels at `level` (UInt32): ``max(n >> level, 1)``.

    Equal to the level table (``level_sizes``: ``max(w // 2, 1)`` per level, and
    ``(n >> l) >> 1 == n >> (l + 1)``), computed instead of gathered."""
    T = backend.types()
    return dr.maximum(T.UInt32(n) >> level, 1)


def level_offset(pyr: Pyramid, level):
    """Flat offset of `level` (UInt32) in the pyramid's buffers, computed instead of
    gathered from the offset table: ``R_l * W`` in the Hi-Z atlas (:func:`atlas_row`),
    else a chain of selects over the (few) levels."""
    T = backend.types()
    if pyr.row_stride:
        return atlas_row(T.UInt32(pyr.height), level) * pyr.row_stride
    off = T.UInt32(0)
    for l, (o, _, _) in enumerate(pyr.levels[1:], start=1):
        off = dr.select(level >= l, T.UInt32(o), off)
    return off


def cell_of(pyr: Pyramid, ix, iy, level):
    """Flat index and cell coordinates at `level` of level-0 pixels (ix, iy).

    ix, iy: Int32 pixel coordinates (clamped into the image); level: Int32 or int."""
    T = backend.types()
    lvl = T.UInt32(level)
    w = level_extent(pyr.width, lvl)
    h = level_extent(pyr.height, lvl)
    off = level_offset(pyr, lvl)
    ux = T.UInt32(dr.clip(ix, 0, pyr.width - 1))
    uy = T.UInt32(dr.clip(iy, 0, pyr.height - 1))
    cx = dr.minimum(ux >> lvl, w - 1)
    cy = dr.minimum(uy >> lvl, h - 1)
    return off + cy * (pyr.row_stride or w) + cx, cx, cy, w, h
