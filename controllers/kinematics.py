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

from controllers._lists import as_floats
from controllers.errors import ConfigError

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
        """Saturate an array of turn-rate commands [rad/s]."""
        return np.array([self.apply_scalar(w) for w in as_floats(omega)])

    def apply_scalar(self, omega: float) -> float:
        """Saturate one turn-rate command [rad/s]."""
        if self.kind == "clip":
            return min(max(omega, -self.limit_radps), self.limit_radps)
        if self.kind == "tanh":
            return self.limit_radps * math.tanh(omega)
        return omega


class KinematicPlant:
    """N unicycles (Eq. 2.24).

    Attributes:
        pose: (N, 3) x, y [m], theta [rad] (unwrapped); one array for the plant's life, updated
            in place (views of it stay current).
        limits: one TurnRateLimit per vehicle.
        current_ned: (2,) uniform current [m/s].
        method: "exact" (closed-form arc under held commands, no integration error) or "euler"
            (the thesis code's explicit Euler step).
        water_velocity_ned: (N, 2) velocity through the water v (cos theta, sin theta) over the
            last step (its start), what a DVL measures [m/s]; one array, updated in place.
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
        self.current_ned = np.array(current_ned, dtype=float)
        if method not in ("exact", "euler"):
            raise ConfigError(f"kinematic plant: method = {method!r}: expected 'exact' or 'euler'")
        self.method = method
        self.water_velocity_ned = np.zeros((n, 2))
        self._saturators = [lim.apply_scalar for lim in self.limits]

    def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
        """Advance all vehicles by dt with held speed and turn-rate commands.

        Scalar ``math`` per vehicle (a few vehicles, every control step: cheaper than numpy on
        length-N arrays). Also sets :attr:`water_velocity_ned`, the velocity through the water
        v (cos theta, sin theta) at the start of the step, what a DVL measures.

        Args:
            v: (N,) surge speeds through the water [m/s].
            omega: (N,) turn-rate commands [rad/s] (saturated here).
            dt: step [s].

        Returns:
            The N turn rates applied after saturation, a list [rad/s].
        """
        v_l, w_cmd = as_floats(v), as_floats(omega)
        if len(v_l) != len(self.limits) or len(w_cmd) != len(self.limits) \
                or not math.isfinite(sum(v_l) + sum(w_cmd)):
            raise ConfigError("kinematic plant: speed or turn-rate command is not finite (or has the "
                              "wrong length)")
        cx, cy = self.current_ned.tolist()
        euler = self.method == "euler"
        flat = self.pose.ravel().tolist()  # x0, y0, th0, x1, ...
        new, water, w_l = [], [], []
        for x, y, th, vi, wc, sat in zip(flat[0::3], flat[1::3], flat[2::3], v_l, w_cmd, self._saturators):
            wi = sat(wc)
            w_l.append(wi)
            c, sn = math.cos(th), math.sin(th)
            water += (vi * c, vi * sn)
            if euler:
                x, y = x + (vi * c + cx) * dt, y + (vi * sn + cy) * dt
            else:
                # displacement along an arc: a chord of v dt sin(h) / h, exact for held v and omega
                half = 0.5 * wi * dt
                chord = vi * dt * (math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0)
                mid = th + half
                x, y = x + chord * math.cos(mid) + cx * dt, y + chord * math.sin(mid) + cy * dt
            new += (x, y, th + wi * dt)
        self.pose.flat = new  # row-major, whatever the array's layout
        self.water_velocity_ned.flat = water
        return w_l
