"""Angle arithmetic shared by the laws, the inner loops and the simulator."""

from __future__ import annotations

import math


def wrap(angle):
    """Angle(s) wrapped to [-pi, pi), the shortest way round (floats or numpy arrays).

    Args:
        angle: angle(s) [rad].

    Returns:
        The same angle(s) in [-pi, pi) [rad].
    """
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
