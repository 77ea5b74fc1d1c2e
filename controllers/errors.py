"""Errors that medusa-sim raises on bad input or a failed run.

Defined in the bottom layer (the control laws) so that every layer above raises the same types;
``medusa_sim.errors`` re-exports them.
"""

from __future__ import annotations

import math


class MedusaSimError(Exception):
    """Base class of every error medusa-sim raises on purpose."""


class ConfigError(MedusaSimError, ValueError):
    """A parameter, scenario field, command or file is malformed; the message names it."""


class DivergenceError(MedusaSimError, RuntimeError):
    """A run's state became non-finite; the message names the vehicle and the time.

    Attributes:
        vehicle: name of the first vehicle whose state is not finite.
        t_s: simulation time at which it was detected [s].
    """

    def __init__(self, vehicle: str, t_s: float, detail: str = "") -> None:
        self.vehicle = vehicle
        self.t_s = t_s
        msg = f"vehicle {vehicle!r}: state became non-finite at t = {t_s:.3f} s"
        super().__init__(f"{msg} ({detail})" if detail else msg)


def require_finite(name: str, value: object) -> None:
    """Refuse anything but a finite real number, naming the field.

    Raises:
        ConfigError: ``name = value must be a finite number``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name} = {value!r} must be a finite number")
