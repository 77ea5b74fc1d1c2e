"""Indexing rows of per-vehicle arrays."""

from __future__ import annotations

import numpy as np


def row_index(rows: list[int]) -> slice | np.ndarray:
    """Rows of per-vehicle arrays: a slice when they are consecutive (the usual case: one delay
    for every vehicle, the AUVs first), so that reading them is a view and writing a plain copy."""
    if rows and rows == list(range(rows[0], rows[-1] + 1)):
        return slice(rows[0], rows[-1] + 1)
    return np.array(rows)
