"""The one writer of every report's results.json: strict JSON (RFC 8259), whatever the tables hold.

``json.dumps`` writes a float NaN or infinity as the bare words ``NaN`` / ``Infinity``, which no strict
parser (a browser's ``JSON.parse``) accepts, and calls its ``default`` only for values it cannot write
at all, so a ``default`` alone never catches them. :func:`jsonable` walks the value first: a missing
value (None, NaN, an infinity, pandas' NA / NaT) becomes ``null``, numpy scalars and arrays become
Python numbers and lists, a complex number ``[real, imag]``, a mapping's keys text, and anything else
its text (an enum its value). :func:`write_results` then writes with ``allow_nan=False``, so a value
this misses raises rather than writing a file a reader refuses.
"""

from __future__ import annotations

import json
import math
from enum import Enum
from pathlib import Path

import numpy as np
import pandas as pd


def _number(x: float) -> float | None:
    return x if math.isfinite(x) else None


def jsonable(value):
    """``value`` as plain JSON types (dict, list, str, int, float, bool, None), non-finite numbers as None."""
    if isinstance(value, dict):
        return {str(k.value if isinstance(k, Enum) else k): jsonable(v) for k, v in value.items()}
    if isinstance(value, pd.DataFrame):
        return [jsonable(r) for r in value.to_dict("records")]
    if isinstance(value, (list, tuple, set, frozenset, np.ndarray, pd.Series)):
        return [jsonable(v) for v in (value.tolist() if isinstance(value, (np.ndarray, pd.Series)) else value)]
    if isinstance(value, Enum):
        return jsonable(value.value)
    if value is None or isinstance(value, (str, bool)):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return _number(float(value))
    if isinstance(value, (complex, np.complexfloating)):
        return [_number(float(value.real)), _number(float(value.imag))]
    if value is pd.NA or value is pd.NaT:
        return None
    if isinstance(value, Path):
        return str(value)
    return str(value)


def dumps(payload) -> str:
    """Strict JSON text of a report's payload (indent 1, as every results.json)."""
    return json.dumps(jsonable(payload), indent=1, allow_nan=False)


def write_results(path: Path, payload) -> Path:
    """Write ``payload`` to ``path`` (a report's results.json) as strict JSON; returns the path."""
    path = Path(path)
    path.write_text(dumps(payload))
    return path
