"""The kinematic unicycle plant of Eq. 2.24 for N vehicles, with turn-rate saturation and current.

    x_dot = v cos(theta) + V_c,x,   y_dot = v sin(theta) + V_c,y,   theta_dot = sat(omega)

(x North, y East, theta = psi). v is the surge speed through the water, so a current makes the
vehicle drift exactly as the dynamic model's kinematics eta_dot = R(psi) nu_r + V_c do with no
sideslip. Commands are held over each step (zero-order hold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from medusa_sim.errors import ConfigError

SATURATIONS = ("none", "clip", "tanh")


@dataclass(frozen=True)
class TurnRateLimit:
    """Turn-rate saturation (SPEC 5: the thesis code's two options).

    Attributes:
        kind: "none"; "clip" (omega clipped to +-limit, the thesis's ASVs); "tanh"
            (limit tanh(omega), the thesis's AUVs with limit pi/4).
        limit_radps: the limit [rad/s] (> 0 unless kind is "none").
    """

    kind: str = "none"
    limit_radps: float = math.inf

    def __post_init__(self) -> None:
        if self.kind not in SATURATIONS:
            raise ConfigError(f"turn_rate_limit.kind = {self.kind!r}: expected one of {SATURATIONS}")
        if self.kind != "none" and not (self.limit_radps > 0 and math.isfinite(self.limit_radps)):
            raise ConfigError(f"turn_rate_limit.limit_radps = {self.limit_radps} must be finite, > 0")

    def apply(self, omega: np.ndarray) -> np.ndarray:
        """Saturate turn-rate commands [rad/s]."""
        if self.kind == "clip":
            return np.clip(omega, -self.limit_radps, self.limit_radps)
        if self.kind == "tanh":
            return self.limit_radps * np.tanh(omega)
        return omega


class KinematicPlant:
    """N unicycles (Eq. 2.24).

    Attributes:
        pose: (N, 3) x, y [m], theta [rad] (unwrapped).
        limits: one TurnRateLimit per vehicle.
        current_ned: (2,) uniform current [m/s].
        method: "exact" (closed-form arc under held commands, no integration error) or "euler"
            (the thesis code's explicit Euler step).
    """

    def __init__(self, pose: np.ndarray, limits: TurnRateLimit | list[TurnRateLimit] | None = None,
                 current_ned: tuple[float, float] = (0.0, 0.0), method: str = "exact") -> None:
        """Create the plant.

        Args:
            pose: (N, 3) initial poses.
            limits: one limit for all or one per vehicle; None for no limit.
            current_ned: uniform current (V_c,x, V_c,y) [m/s].
            method: "exact" or "euler".
        """
        self.pose = np.array(pose, dtype=float).reshape(-1, 3)
        n = len(self.pose)
        if not np.isfinite(self.pose).all():
            raise ConfigError("kinematic plant: initial pose is not finite")
        if limits is None:
            limits = TurnRateLimit()
        self.limits = [limits] * n if isinstance(limits, TurnRateLimit) else list(limits)
        if len(self.limits) != n:
            raise ConfigError(f"kinematic plant: {len(self.limits)} turn-rate limits for {n} vehicles")
        self._uniform = all(lim == self.limits[0] for lim in self.limits)
        self._clip = np.array([lim.kind == "clip" for lim in self.limits], dtype=bool)
        self._tanh = np.array([lim.kind == "tanh" for lim in self.limits], dtype=bool)
        self._lim = np.array([lim.limit_radps for lim in self.limits], dtype=float)
        self.current_ned = np.array(current_ned, dtype=float)
        if method not in ("exact", "euler"):
            raise ConfigError(f"kinematic plant: method = {method!r}: expected 'exact' or 'euler'")
        self.method = method

    def saturate(self, omega: np.ndarray) -> np.ndarray:
        """The turn rates the vehicles actually achieve for the commands [rad/s]."""
        if self._uniform:
            return self.limits[0].apply(omega)
        w = np.array(omega, dtype=float)
        w[self._clip] = np.minimum(np.maximum(w[self._clip], -self._lim[self._clip]), self._lim[self._clip])
        w[self._tanh] = self._lim[self._tanh] * np.tanh(w[self._tanh])
        return w

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
        """Advance all vehicles by dt with held speed and turn-rate commands.

        Args:
            v: (N,) surge speeds through the water [m/s].
            omega: (N,) turn-rate commands [rad/s] (saturated here).
            dt: step [s].

        Returns:
            (N,) the turn rates applied after saturation [rad/s].
        """
        v = np.asarray(v, dtype=float)
        w = self.saturate(np.asarray(omega, dtype=float))
        if not (np.isfinite(v).all() and np.isfinite(w).all()):
            raise ConfigError("kinematic plant: speed or turn-rate command is not finite")
        th = self.pose[:, 2]
        if self.method == "euler":
            self.pose[:, 0] += (v * np.cos(th) + self.current_ned[0]) * dt
            self.pose[:, 1] += (v * np.sin(th) + self.current_ned[1]) * dt
        else:
            dth = w * dt
            # displacement along an arc: v dt (sinc-like factors), exact for held v and omega
            half = 0.5 * dth
            chord = v * dt * np.sinc(half / math.pi)
            mid = th + half
            self.pose[:, 0] += chord * np.cos(mid) + self.current_ned[0] * dt
            self.pose[:, 1] += chord * np.sin(mid) + self.current_ned[1] * dt
        self.pose[:, 2] = th + w * dt
        return w
