"""Turn-rate saturation of the thesis code, shared by the laws (the trackers' relative clip) and
by both plants (the kinematic unicycle in ``medusa_sim.sim.kinematic``, the inner loops' input on
the MuJoCo hulls)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers._lists import as_floats
from controllers.errors import ConfigError
from controllers.fields import param

SATURATIONS = ("none", "clip", "tanh")


@dataclass(frozen=True)
class TurnRateLimit:
    """Turn-rate saturation (the thesis code's two options).

    Attributes:
        kind: "none"; "clip" (omega clipped to +-limit, the thesis's ASVs); "tanh"
            (limit tanh(omega), the thesis's AUVs with limit pi/4).
        limit_radps: the limit [rad/s] (> 0 unless kind is "none").
    """

    kind: str = param("none", doc='"none", "clip" (to +-limit) or "tanh" (limit tanh(omega))')
    limit_radps: float = param(math.inf, doc="the limit", unit="rad/s", gt=0.0, allow_inf=True)

    def __post_init__(self) -> None:
        if self.kind not in SATURATIONS:
            raise ConfigError(f"turn_rate_limit.kind = {self.kind!r}: expected one of {SATURATIONS}")
        if self.kind != "none" and not (self.limit_radps > 0 and math.isfinite(self.limit_radps)):
            raise ConfigError(f"turn_rate_limit.limit_radps = {self.limit_radps} must be finite, > 0")

    def apply(self, omega: np.ndarray) -> np.ndarray:
        """Saturate an array of turn-rate commands [rad/s]."""
        return np.array([self.apply_scalar(w) for w in as_floats(omega)])

    def apply_scalar(self, omega: float) -> float:
        """Saturate one turn-rate command [rad/s]."""
        if self.kind == "clip":
            return min(max(omega, -self.limit_radps), self.limit_radps)
        if self.kind == "tanh":
            return self.limit_radps * math.tanh(omega)
        return omega
