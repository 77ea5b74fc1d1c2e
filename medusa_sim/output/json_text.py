"""JSON as strict parsers read it: a figure that is not finite (a steady state that does not
exist, a margin without a crossover) is written ``null``, never the ``NaN``/``Infinity`` tokens
that Python's json module writes by default and that JSON itself does not have."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def strict(value: Any) -> Any:
    """``value`` with every non-finite float (Python's or numpy's) replaced by None, numpy
    scalars and arrays made Python's, and tuples made lists.

    Args:
        value: a tree of dicts, lists, tuples, numbers, strings, None and numpy values.

    Returns:
        The same tree, JSON-safe.
    """
    if isinstance(value, dict):
        return {key: strict(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(item) for item in value]
    if isinstance(value, np.ndarray):
        return strict(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def dumps(value: Any, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`strict` ``(value)``, refusing anything else that is not JSON.

    Args:
        value: the tree to write.
        **kwargs: json.dumps's options (indent, sort_keys, ...).

    Returns:
        The JSON text.
    """
    return json.dumps(strict(value), allow_nan=False, **kwargs)
