"""Per-vehicle values as plain Python lists, for the laws that run every control step on a handful
of vehicles (scalar ``math`` on lists beats numpy's per-call overhead there)."""

from __future__ import annotations

import numpy as np


def as_floats(values) -> list[float]:
    """A 1-D array as a list of floats; a list passes through unchanged."""
    if isinstance(values, list):
        return values
    return np.asarray(values, dtype=float).ravel().tolist()
