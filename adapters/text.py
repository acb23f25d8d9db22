"""Text helpers every adapter shares: numbers written into decks, CSV outputs read back exactly.

A leaf of the adapters package: it imports nothing of it but :class:`~.base.ReadError`, so every
engine's writer and reader (and the shared LAMMPS-family, layer and staged modules) can use it
without an import cycle.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from .base import ReadError

#: pandas options that read a 17-digit float back to the same double (pandas 3 does by default)
CSV_EXACT = {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 else {}


def num(x: float) -> str:
    """A float for a deck or data file: the shortest string that round-trips (``repr``)."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"refusing to write the non-finite number {x!r} into a deck")
    return repr(x)


def read_csv(path: Path, columns: list[str], *, engine: str, finite: bool = False) -> pd.DataFrame:
    """A runner's CSV output, exactly: :class:`ReadError` if it is missing, garbled, has other
    columns than ``columns`` or (``finite``) a non-finite number (the run blew up)."""
    try:
        df = pd.read_csv(path, **CSV_EXACT)
    except FileNotFoundError:
        raise ReadError(f"{engine} wrote no {path.name} in {path.parent} (see stderr.log)") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ReadError(f"{path} is not a readable CSV ({exc})") from None
    if list(df.columns) != columns:
        raise ReadError(f"{path}: columns {list(df.columns)}, expected {columns}")
    if finite and not np.isfinite(df.drop(columns=[c for c in ("wall", "stage") if c in df]).to_numpy(float)).all():
        raise ReadError(f"{path}: non-finite values (did the run blow up?)")
    return df
