"""JSON-safe copies of results, tables and records (for ``results.json`` and the fleet store).

One rule for every writer: NaN and inf become ``null`` (JSON has no such numbers), numpy
scalars become Python ones, arrays become lists (large numeric ones a short summary),
NoiseParams, NamedTuples, dataclasses, mappings and DataFrames become objects keyed by their
field names, and anything else its ``repr``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from noisefit.params import NoiseParams

__all__ = ["jsonable"]

#: numeric arrays with more elements than this are summarised (shape and mean), not listed
MAX_ARRAY = 5000
_MAX_DEPTH = 8


def jsonable(obj: Any, depth: int = 0):
    """A JSON-safe copy of `obj` (NaN/inf -> None, arrays -> lists, big arrays summarised).

    `depth` counts the levels of nesting already entered; below 8 levels the object is written
    as its ``repr``.
    """
    if depth > _MAX_DEPTH:
        return repr(obj)
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, NoiseParams):
        return {k: jsonable(v, depth + 1) for k, v in obj.as_dict().items()}
    if isinstance(obj, tuple) and hasattr(obj, "_asdict"):  # a NamedTuple: keep its names
        return {k: jsonable(v, depth + 1) for k, v in obj._asdict().items()}
    if hasattr(obj, "to_dict") and hasattr(obj, "columns"):  # DataFrame
        return jsonable(obj.reset_index().to_dict(orient="records"), depth + 1)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name), depth + 1) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v, depth + 1) for k, v in obj.items()}
    if hasattr(obj, "__array__") or isinstance(obj, (list, tuple)):
        arr = np.asarray(obj) if not isinstance(obj, (list, tuple)) else None
        if arr is not None and arr.dtype.kind in "biuf":
            if arr.size > MAX_ARRAY:
                return {"shape": list(arr.shape), "mean": jsonable(float(np.mean(arr))),
                        "note": "array too large for results.json"}
            return jsonable(arr.tolist(), depth + 1)
        return [jsonable(v, depth + 1) for v in (obj if arr is None else arr.tolist())]
    return repr(obj)
