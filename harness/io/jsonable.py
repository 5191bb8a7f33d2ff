"""The one JSON convention of every file the harness writes (``results.json``, ``bench.json``,
``stability.json``, ``temporal.json``, ``check.json``, the baselines' metadata): strict JSON, so
``json.dumps(jsonable(x), allow_nan=False)`` never fails on a number.

* a non-finite float (NaN, +inf, -inf) becomes ``null``: a reader tells "no finite value" from
  ``null`` and finds the detail (which of them) in the field's documentation or its neighbours
  (e.g. a check's ``error`` text), never in a string standing for a number;
* numpy scalars become Python numbers (``np.bool_`` a bool), numpy arrays and tuples lists;
* a dataclass instance becomes the dict of its fields; dict keys become strings;
* None and strings stay; anything else becomes its ``str()``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["jsonable"]


def jsonable(obj):
    """`obj` as strict JSON values, by the convention in the module docstring (non-finite -> None)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return jsonable(dataclasses.asdict(obj))
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)
