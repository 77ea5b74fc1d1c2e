"""Per-vehicle values as plain Python lists, for the laws that run every control step on a handful
of vehicles (scalar ``math`` on lists beats numpy's per-call overhead there)."""

from __future__ import annotations

import math

import numpy as np

from controllers.errors import ConfigError


def all_finite(values) -> bool:
    """True when no value is NaN or infinite. For the handful of values checked every control step,
    3-4x cheaper than ``np.isfinite(a).all()`` or ``math.isfinite(a.sum())``: one Python sum, which
    NaN or inf anywhere (or +inf and -inf together) makes non-finite; only when it is, are the values
    tested one by one (finite values can overflow the sum).

    Args:
        values: an array (any shape) or a flat sequence of numbers.
    """
    if isinstance(values, np.ndarray):
        values = values.ravel().tolist()
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))


def as_floats(values, n: int | None = None, name: str = "values") -> list[float]:
    """A 1-D array as a list of floats; a list passes through unchanged.

    Args:
        values: the values.
        n: how many there must be (None: any number). The per-step laws check the length once
            here and then index their per-vehicle lists, instead of ``zip(..., strict=True)`` on
            every loop (whose keyword costs 0.2 us a call on CPython 3.11).
        name: what they are, for the message.

    Raises:
        ConfigError: not n values.
    """
    out = values if isinstance(values, list) else np.asarray(values, dtype=float).ravel().tolist()
    if n is not None and len(out) != n:
        raise ConfigError(f"{name}: {len(out)} values for {n} vehicles")
    return out
