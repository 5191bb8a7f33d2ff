"""A Reflection's diagnostics: a dict whose per-pixel maps are made when first read.

A method knows, per lane, what its diagnostic maps hold (the path each ray took, its
iterations, its hit pixel), but turning them into full-frame numpy images costs a device
scatter and a host copy per map, more than some of its passes at 1080p, and most calls (the
timed rounds of a comparison, a benchmark's repeats) never read them. So a map is *deferred*:
the dict holds the key, and the first read of it (``d[key]``, ``d.get``, ``d.items()``,
``dict(d)``, pickling) runs the function that makes it, once, and keeps the image.

Everything else behaves as a plain dict; the scalars (rays, hits, work counters, pass lists)
are stored as they are.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["Diagnostics"]


class _Pending:
    __slots__ = ()

    def __repr__(self) -> str:
        return "<deferred>"


_PENDING = _Pending()


class Diagnostics(dict):
    """A dict of diagnostics whose deferred values (:meth:`defer`) are computed on first read."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._make: dict[str, Callable[[], object]] = {}

    def defer(self, key: str, make: Callable[[], object]) -> None:
        """Store `key`, computed by ``make()`` when it is first read."""
        dict.__setitem__(self, key, _PENDING)
        self._make[key] = make

    def pending(self) -> list[str]:
        """The deferred keys not read yet."""
        return list(self._make)

    def __getitem__(self, key):
        value = dict.__getitem__(self, key)
        if value is _PENDING:
            value = self._make.pop(key)()
            dict.__setitem__(self, key, value)
        return value

    def __setitem__(self, key, value) -> None:
        self._make.pop(key, None)
        dict.__setitem__(self, key, value)

    def __delitem__(self, key) -> None:
        self._make.pop(key, None)
        dict.__delitem__(self, key)

    def update(self, *args, **kwargs) -> None:
        for k, v in dict(*args, **kwargs).items():
            self[k] = v

    def get(self, key, default=None):
        return self[key] if key in self else default

    def __iter__(self):  # not dict's own: dict(d) and {**d} then read every value through __getitem__
        return iter(list(dict.keys(self)))

    def items(self):
        return [(k, self[k]) for k in dict.keys(self)]

    def values(self):
        return [self[k] for k in dict.keys(self)]

    def pop(self, key, *default):
        if key in self:
            value = self[key]
            del self[key]
            return value
        return dict.pop(self, key, *default)

    def setdefault(self, key, default=None):
        if key not in self:
            self[key] = default
        return self[key]

    def copy(self) -> dict:
        return dict(self.items())

    def __eq__(self, other) -> bool:
        return dict(self.items()) == (dict(other.items()) if isinstance(other, dict) else other)

    __hash__ = None

    def __repr__(self) -> str:
        return f"Diagnostics({dict.__repr__(self)})"

    def __reduce__(self):  # pickled (a plugin's child process) and copied with every value made
        return (Diagnostics, (dict(self.items()),))
