"""Work counters: deterministic integer counts of what a method did, per pass.

Each method fills a :class:`Work` while it runs and puts its totals in
``Reflection.diagnostics["work"]`` (a flat dict of ints) and the per-pass counts in
``diagnostics["work_passes"]`` (``{pass: {counter: int}}``, the pass names of
``Reflection.timings_ms``).

A **fetch** is one texel read by one ``dr.gather`` on one active lane, as the kernel's
source writes it: a packet gather of a texel's 2 or 4 interleaved floats (the Hi-Z pair,
the traversal quad, the packed tangent plane, the G-buffer's normal-depth or colour texel, a packet
of the pre-convolution chain's channels) is one fetch; a bilinear tap of one buffer is 4
fetches (its 4 texels), so a tap of the packed r, g, b, m is 4; the 3 normal components
gathered apart are 3 fetches. A masked-off lane reads nothing and counts nothing. (Dr.Jit may merge two
identical gathers in one kernel; they count twice here, as written.) Writes (scatters)
and the compaction of ray lanes (``raysetup.take``) are not fetches.

Fetches are counted per buffer:

* ``fetches_depth``: depth, 1/z, the tangent-plane gradients and the packed planes, the
  Hi-Z pyramids (``q_near``, ``q_far``, ``q_back``, their pair and quad) and the surface
  extents;
* ``fetches_color``: the colour buffer and its pre-convolved mips (SSLR: the trace
  buffer and its mips);
* ``fetches_visibility``: the pre-integrated visibility;
* ``fetches_normal``: the normals (and the normal-depth texel, ``ssct.buffers.surface_fetch``);
* ``fetches_other``: everything else (SSSR's per-ray buffers and per-pixel ray tables in
  the resolve, the rescale's roughness, albedo and mask planes and its upsampled output).

``fetches`` is their sum. The other counters: ``rays`` (rays traced), ``hiz_iterations``
(Hi-Z traversal iterations), ``closest_iterations`` (closest-depth traversal iterations,
``ssct.trace_closest``), ``march_steps`` (linear-march samples), ``refine_steps``
(binary-search halvings), ``unfinished`` (traversed rays whose iteration budget ran out
before they hit or ended, as ``diagnostics['unfinished']``; a linear march has none), ``cone_taps``
(colour lookups of the cone tracer, one per circle and anisotropic tap), ``circles``
(cone circles read), ``resolve_reuse`` (SSSR: neighbour rays reused by the resolve).

Per-lane counts are computed in the kernels that do the work (evaluated with their
outputs, so nothing is traced twice) and summed after the timed pass in 64 bits;
pyramid and pre-convolution passes count their fetches from the level sizes. Only the timed
passes count: SSSR's untimed mirror rays for ``diagnostics['hit_px']`` do not.
"""

from __future__ import annotations

import drjit as dr

from . import backend

#: The fetch counters, one per buffer kind (their sum is ``fetches``).
FETCH_KEYS = ("fetches_depth", "fetches_color", "fetches_visibility", "fetches_normal", "fetches_other")


def lane_count(mask, n: int = 1):
    """Per lane: `n` where `mask` holds, else 0 (UInt32)."""
    T = backend.types()
    return dr.select(mask, T.UInt32(n), T.UInt32(0))


def add_counts(counts: dict | None, key: str, value) -> None:
    """Append `value` (a per-lane UInt32 array, or an int) to ``counts[key]``, a list of
    parts (arrays of different widths and ints are summed apart); no-op for counts None."""
    if counts is not None:
        counts.setdefault(key, []).append(value)


def lane_arrays(counts: dict | None) -> list:
    """The Dr.Jit arrays among `counts`' parts: evaluate them with the pass's outputs, in its
    own kernels, so that counting re-runs nothing."""
    return [v for parts in (counts or {}).values() for v in parts if not isinstance(v, int)]


class Work:
    """Counters of one method run: per pass, counter -> list of ints and per-lane arrays."""

    def __init__(self):
        self._parts: dict[str, dict[str, list]] = {}

    def add(self, pass_name: str, counter: str, value) -> None:
        """Add an int or a per-lane UInt32 array (evaluated, or evaluated with the pass)."""
        self._parts.setdefault(pass_name, {}).setdefault(counter, []).append(value)

    def add_all(self, pass_name: str, counts: dict) -> None:
        """Add every part of `counts` ({counter: [parts]}, see :func:`add_counts`)."""
        for k, parts in counts.items():
            for v in parts:
                self.add(pass_name, k, v)

    def passes(self) -> dict[str, dict[str, int]]:
        """{pass: {counter: int}}, with each pass's ``fetches`` (the sum of its FETCH_KEYS).
        Arrays of one width are added in 64 bits and reduced once per counter, all the
        reductions evaluated together."""
        T = backend.types()
        fixed, sums = {}, []  # (pass, counter) -> the int parts; [((pass, counter), sum)]
        for name, counters in self._parts.items():
            for key, parts in counters.items():
                total, by_width = 0, {}
                for v in parts:
                    if isinstance(v, int):
                        total += v
                    elif dr.width(v):
                        n = dr.width(v)
                        by_width[n] = T.UInt64(v) if n not in by_width else by_width[n] + T.UInt64(v)
                fixed[(name, key)] = total
                sums += [((name, key), dr.sum(v, mode="symbolic")) for v in by_width.values()]
        dr.eval(*(v for _, v in sums))  # every reduction in one launch
        for k, v in sums:
            fixed[k] += int(v[0])
        out = {}
        for (name, key), total in fixed.items():
            out.setdefault(name, {})[key] = total
        for row in out.values():
            row["fetches"] = sum(row.get(k, 0) for k in FETCH_KEYS)
        return out

    def diagnostics(self) -> dict:
        """``{"work": totals, "work_passes": per pass}`` for a Reflection's diagnostics."""
        passes = self.passes()
        return {"work": totals(passes), "work_passes": passes}


def totals(passes: dict[str, dict[str, int]]) -> dict[str, int]:
    """The flat totals over the passes (every FETCH_KEYS, ``fetches`` and ``rays`` present)."""
    out = {k: 0 for k in ("rays", "fetches", *FETCH_KEYS)}
    for row in passes.values():
        for k, v in row.items():
            out[k] = out.get(k, 0) + int(v)
    return out


def merge(*pass_dicts: dict) -> dict[str, dict[str, int]]:
    """Per-pass counts of several runs added pass by pass (the rescale: its own passes and the
    reduced frame's)."""
    out: dict[str, dict[str, int]] = {}
    for passes in pass_dicts:
        for name, row in passes.items():
            dst = out.setdefault(name, {})
            for k, v in row.items():
                dst[k] = dst.get(k, 0) + int(v)
    return out
