"""Surge, yaw-rate and heading loops and the thrust allocation, vectorised over N vehicles.

Each loop is a small object whose memory (integrators, rate-limiter outputs) is explicit state.
Measurements are velocities through the water (u_r, v_r) and the yaw rate r, as a DVL in water
track and a gyro give them: the loops regulate speed through the water, like the kinematic
design's v. Parameters come in as data (:class:`inner_loops.model.LoopModel`,
:class:`inner_loops.design.LoopGains`); nothing here imports MuJoCo.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from controllers.angles import wrap
from controllers.errors import ConfigError
from inner_loops.design import LoopGains
from inner_loops.model import LoopModel


def clip(x: np.ndarray, lo, hi) -> np.ndarray:
    """np.clip without its dispatch overhead (two ufuncs; this runs every control step)."""
    return np.minimum(np.maximum(x, lo), hi)


def check_finite(name: str, value: np.ndarray, t_s: float | None = None, n: int | None = None) -> np.ndarray:
    """Refuse NaN or infinite commands and measurements, naming them (and broadcast a scalar to n)."""
    arr = np.asarray(value, dtype=float)
    if n is not None and arr.shape != (n,):
        arr = np.full(n, float(arr)) if arr.ndim == 0 else arr.reshape(n)
    if not np.isfinite(arr).all():
        when = "" if t_s is None else f" at t = {t_s:.3f} s"
        raise ConfigError(f"inner loops: {name} is not finite{when}: {arr}")
    return arr


class RateLimiter:
    """Limits how fast a reference may change: |dy/dt| <= max_rate (None: no limit).

    Attributes:
        max_rate: the limit (per second), or None.
        value: (N,) current output (state; None until the first call).
    """

    def __init__(self, max_rate: float | None) -> None:
        if max_rate is not None and not (math.isfinite(max_rate) and max_rate > 0):
            raise ConfigError(f"rate limit = {max_rate} must be a finite number > 0 (or None)")
        self.max_rate = max_rate
        self.value: np.ndarray | None = None

    def step(self, target: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Move towards the target by at most max_rate dt.

        Returns:
            (output, its rate over this step).
        """
        target = np.asarray(target, dtype=float)
        if self.value is None or self.max_rate is None:
            prev = target if self.value is None else self.value
            self.value = target.copy()
            return self.value.copy(), (target - prev) / dt if self.max_rate else np.zeros_like(target)
        change = clip(target - self.value, -self.max_rate * dt, self.max_rate * dt)
        self.value = self.value + change
        return self.value.copy(), change / dt


@dataclass
class PIState:
    """Integrator of a PI loop with conditional-integration (clamping) anti-windup.

    Attributes:
        integral: (N,) integral term [force or moment units] (state).
    """

    integral: np.ndarray

    def integrate(self, ki: float, error: np.ndarray, commanded: np.ndarray, achieved: np.ndarray,
                  dt: float) -> None:
        """dI = K_i e dt, except where the actuation is saturated and the error pushes further
        into the saturation (then I holds). Back-calculation would instead drive I to cancel the
        part of the feedforward beyond the limit, leaving a large opposite bias when the command
        comes back into range."""
        shortfall = commanded - achieved
        frozen = (np.abs(shortfall) > 1e-9) & (error * shortfall > 0)
        self.integral = self.integral + np.where(frozen, 0.0, ki * error * dt)


class _PILoop:
    """Shared part of the surge and yaw-rate loops: gains, integrator, its update."""

    def __init__(self, model: LoopModel, kp: float, ki: float, n: int) -> None:
        self.model, self.kp, self.ki = model, kp, ki
        self.state = PIState(np.zeros(n))

    def update(self, error: np.ndarray, commanded: np.ndarray, achieved: np.ndarray, dt: float) -> None:
        """Advance the integrator over one control period."""
        self.state.integrate(self.ki, error, commanded, achieved, dt)


class SurgeLoop(_PILoop):
    """Surge speed PI with model feedforward (Eq. 2.19):

    tau_u = m_u u_dot_ref - m_v v r + d_u(u_ref) u_ref + K_p (u_ref - u) + I,   dI/dt = K_i (u_ref - u),

    with the integrator held while the allocation cannot deliver tau_u in the error's direction
    (:meth:`PIState.integrate`).
    """

    def __init__(self, model: LoopModel, gains: LoopGains, n: int) -> None:
        super().__init__(model, gains.kp_u, gains.ki_u, n)

    def command(self, u_ref: np.ndarray, u_ref_dot: np.ndarray, u_expected: np.ndarray,
                u: np.ndarray, v: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Unsaturated surge force [N]; the feedback acts on u_expected - u (see InnerLoops)."""
        m = self.model
        ff = m.m_u * u_ref_dot - m.m_v * v * r + m.surge_damping_force(u_ref)
        return ff + self.kp * (u_expected - u) + self.state.integral


class YawRateLoop(_PILoop):
    """Yaw-rate PI with model feedforward, countering the Munk moment (Eq. 2.19):

    tau_r = m_r r_dot_ref - m_uv u v + d_r(r_ref) r_ref + K_p (r_ref - r) + I,   dI/dt = K_i (r_ref - r),

    with the same anti-windup as the surge loop.
    """

    def __init__(self, model: LoopModel, gains: LoopGains, n: int) -> None:
        super().__init__(model, gains.kp_r, gains.ki_r, n)

    @staticmethod
    def error(r_expected: np.ndarray, r: np.ndarray, error_clamp: float | None = None) -> np.ndarray:
        """The feedback error r_expected - r, clamped to +-error_clamp (None: not clamped)."""
        return r_expected - r if error_clamp is None else clip(r_expected - r, -error_clamp, error_clamp)

    def command(self, r_ref: np.ndarray, r_ref_dot: np.ndarray, error: np.ndarray,
                u: np.ndarray, v: np.ndarray, moment_limit: float | None = None) -> np.ndarray:
        """Yaw moment [N m]; the feedback acts on ``error`` (:meth:`error`), the moment limited to
        +-moment_limit (None: not limited)."""
        m = self.model
        ff = m.m_r * r_ref_dot - m.m_uv * u * v + m.yaw_damping_moment(r_ref)
        tau = ff + self.kp * error + self.state.integral
        return tau if moment_limit is None else clip(tau, -moment_limit, moment_limit)


class HeadingLoop:
    """Heading to yaw-rate reference: r_ref = K_psi wrap(psi_ref - psi) + psi_dot_ref, saturated
    to |r_ref| <= r_max and, with a minimum turning radius, |r_ref| <= |u| / R_min.

    It regulates the heading (where the hull points), not the course over ground: in a cross
    current the vehicle holds its heading and crabs, its course differing by the drift angle
    atan2(v_ground, u_ground). Compensating drift is the guidance law's job (an integral LOS such
    as Maurya's, Eqs. 3.24-3.34, or a course reference).

    Attributes:
        k_psi: gain [1/s].
        r_max: yaw-rate reference limit [rad/s].
        min_turn_radius_m: R_min [m] or None.
        previous_ref: (N,) last heading reference (state, for psi_dot_ref).
    """

    def __init__(self, gains: LoopGains, r_max: float, min_turn_radius_m: float | None = None) -> None:
        if not (math.isfinite(r_max) and r_max > 0):
            raise ConfigError(f"heading loop: r_max = {r_max} must be a finite number > 0")
        if min_turn_radius_m is not None and not (math.isfinite(min_turn_radius_m) and min_turn_radius_m > 0):
            raise ConfigError(f"heading loop: min_turn_radius_m = {min_turn_radius_m} must be > 0")
        self.k_psi, self.r_max, self.min_turn_radius_m = gains.k_psi, r_max, min_turn_radius_m
        self.previous_ref: np.ndarray | None = None

    def yaw_rate_ref(self, psi_ref: np.ndarray, psi: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Yaw-rate reference [rad/s] for the heading reference."""
        ff = np.zeros_like(psi) if self.previous_ref is None else wrap(psi_ref - self.previous_ref) / dt
        self.previous_ref = np.array(psi_ref, dtype=float)
        return self.limit(self.k_psi * wrap(psi_ref - psi) + ff, u)

    def limit(self, r_ref: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Apply r_max and the minimum turning radius to a yaw-rate reference."""
        lim = np.full_like(r_ref, self.r_max)
        if self.min_turn_radius_m is not None:
            lim = np.minimum(lim, np.abs(u) / self.min_turn_radius_m)
        return clip(r_ref, -lim, lim)


class Allocator:
    """(tau_u, tau_r) -> (F_p, F_s) by the inverse of Eq. 2.18, with yaw priority.

    Policy: the differential mode (steering) is met first, up to what the thrusters can give;
    the common mode (surge) gets what is left, F_c in [-F_max + |F_d|, F_max - |F_d|]. A vehicle
    that cannot steer cannot follow a path, while a speed shortfall is absorbed by coordination.
    Thrusts below the dead zone are delivered as zero by the thruster; the achieved modes
    returned here account for that, so the loops' anti-windup sees what the vehicle gets.
    """

    def __init__(self, model: LoopModel) -> None:
        self.model = model

    def allocate(self, tau_u: np.ndarray, tau_r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Allocate.

        Returns:
            (thrust (N, 2) [N], achieved tau_u [N], achieved tau_r [N m]).
        """
        m = self.model
        f_max = m.max_thrust_n
        f_d = clip(0.5 * tau_r / m.arm_m, -f_max, f_max)
        room = f_max - np.abs(f_d)
        f_c = clip(0.5 * tau_u, -room, room)
        thrust = np.stack([f_c + f_d, f_c - f_d], axis=1)
        thrust = np.where(np.abs(thrust) < m.dead_zone_n, 0.0, thrust)
        return thrust, thrust[:, 0] + thrust[:, 1], m.arm_m * (thrust[:, 0] - thrust[:, 1])


@dataclass(frozen=True)
class LoopSettings:
    """Options of the inner loops.

    Attributes:
        period_s: control period [s] (10 Hz on the real vehicles).
        surge_accel_limit: max |du_ref/dt| [m/s^2] (None: no limit).
        yaw_accel_limit: max |dr_ref/dt| [rad/s^2] (None: no limit).
        r_max: yaw-rate reference limit [rad/s], applied to every yaw-rate reference (from the
            heading loop or commanded directly): 0.4 rad/s needs about 9 N of differential
            thrust per thruster at 0.8 m/s, leaving three quarters of the thrust for surge.
        min_turn_radius_m: minimum turning radius [m] or None.
        surge_ref_max_mps: cap on the surge reference [m/s] or None (DSOR's farol: 0.7 m/s).
        yaw_error_clamp_radps: clamp on the yaw-rate PI's error [rad/s] or None (farol: 3 deg/s).
        yaw_moment_limit_nm: limit on the yaw loop's moment [N m] or None (farol: 14 N m).
    """

    period_s: float = 0.1
    surge_accel_limit: float | None = 0.25
    yaw_accel_limit: float | None = 0.5
    r_max: float = 0.4
    min_turn_radius_m: float | None = None
    surge_ref_max_mps: float | None = None
    yaw_error_clamp_radps: float | None = None
    yaw_moment_limit_nm: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ConfigError(f"inner loops: period_s = {self.period_s} must be a finite number > 0")
        for name in ("surge_ref_max_mps", "yaw_error_clamp_radps", "yaw_moment_limit_nm"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ConfigError(f"inner loops: {name} = {v} must be a finite number > 0 (or unset)")


def reference_lag_steps(model: LoopModel, period_s: float) -> int:
    """Control periods by which the PI feedback's reference is delayed: the thrusters' delay
    plus lag, rounded (see :class:`InnerLoops`)."""
    return int(round((model.delay_s + model.lag_s) / period_s))


class InnerLoops:
    """The three loops and the allocation for N vehicles: commands in, thrusts out.

    Call :meth:`surge_yaw_rate` (PF/CPF/CMFC commands), :meth:`surge_heading` (LOS, MPF) or, for
    a mixed fleet in one batch, :meth:`surge_steered` once per control period; the result is held
    by the caller until the next period.

    Two degrees of freedom: the feedforward acts on the (rate-limited) reference at once, and the
    PI feedback compares the measurement with the reference as it was one thruster delay plus
    lag ago (rounded to control periods), which is when the feedforward's effect arrives. The
    integrators therefore do not wind up on the thrusters' known latency, which would otherwise
    overshoot every step by some 15 % (surge) to 70 % (yaw rate).

    Attributes:
        reference_lag_steps: control periods by which the feedback's reference is delayed.
    """

    def __init__(self, model: LoopModel, gains: LoopGains, n: int,
                 settings: LoopSettings | None = None) -> None:
        self.model, self.gains, self.n = model, gains, n
        self.settings = settings if settings is not None else LoopSettings()
        s = self.settings
        self.surge = SurgeLoop(model, gains, n)
        self.yaw = YawRateLoop(model, gains, n)
        self.heading = HeadingLoop(gains, s.r_max, s.min_turn_radius_m)
        self.allocator = Allocator(model)
        self.u_limiter = RateLimiter(s.surge_accel_limit)
        self.r_limiter = RateLimiter(s.yaw_accel_limit)
        self.last_refs = (np.zeros(n), np.zeros(n))
        self.reference_lag_steps = reference_lag_steps(model, s.period_s)
        # the (rate-limited) references of the last reference_lag_steps + 1 periods
        self._history: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.reference_lag_steps + 1)

    def surge_yaw_rate(self, u_ref: np.ndarray, r_ref: np.ndarray, nu_r: np.ndarray,
                       t_s: float | None = None) -> np.ndarray:
        """Thrusts for surge-speed and yaw-rate references.

        Args:
            u_ref: (N,) surge speed through the water [m/s].
            r_ref: (N,) yaw rate [rad/s].
            nu_r: (N, 3) measured u_r, v_r [m/s], r [rad/s].
            t_s: time, for error messages.

        Returns:
            (N, 2) port and starboard thrust commands [N].
        """
        u_ref = check_finite("surge command", u_ref, t_s, self.n)
        r_ref = check_finite("yaw-rate command", r_ref, t_s, self.n)
        nu_r = check_finite("velocity measurement", nu_r, t_s).reshape(self.n, 3)
        return self._run(u_ref, r_ref, nu_r)

    def surge_heading(self, u_ref: np.ndarray, psi_ref: np.ndarray, psi: np.ndarray,
                      nu_r: np.ndarray, t_s: float | None = None) -> np.ndarray:
        """Thrusts for surge-speed and heading references (heading -> yaw rate -> thrust)."""
        u_ref = check_finite("surge command", u_ref, t_s, self.n)
        psi_ref = check_finite("heading command", psi_ref, t_s, self.n)
        psi = check_finite("heading measurement", psi, t_s, self.n)
        nu_r = check_finite("velocity measurement", nu_r, t_s).reshape(self.n, 3)
        r_ref = self.heading.yaw_rate_ref(psi_ref, psi, nu_r[:, 0], self.settings.period_s)
        return self._run(u_ref, r_ref, nu_r)

    def surge_steered(self, u_ref: np.ndarray, r_ref: np.ndarray, psi_ref: np.ndarray, psi: np.ndarray,
                      nu_r: np.ndarray, by_heading: np.ndarray, t_s: float | None = None) -> np.ndarray:
        """Thrusts for vehicles steered either way, in one batch: where ``by_heading`` the heading
        reference goes through the heading loop (:meth:`surge_heading`), elsewhere the yaw-rate
        reference is tracked (:meth:`surge_yaw_rate`). Row by row the same equations as those two.

        Args:
            u_ref: (N,) surge speed through the water [m/s].
            r_ref: (N,) yaw rate [rad/s] (used where not ``by_heading``).
            psi_ref: (N,) heading [rad] (used where ``by_heading``; NaN elsewhere is fine).
            psi: (N,) measured heading [rad].
            nu_r: (N, 3) measured u_r, v_r [m/s], r [rad/s].
            by_heading: (N,) bool, the heading-steered rows.
            t_s: time, for error messages.

        Returns:
            (N, 2) port and starboard thrust commands [N].
        """
        u_ref = check_finite("surge command", u_ref, t_s, self.n)
        psi = check_finite("heading measurement", psi, t_s, self.n)
        r_ref = check_finite("yaw-rate command", np.where(by_heading, 0.0, r_ref), t_s, self.n)
        psi_ref = check_finite("heading command", np.where(by_heading, psi_ref, psi), t_s, self.n)
        nu_r = check_finite("velocity measurement", nu_r, t_s).reshape(self.n, 3)
        r_from_heading = self.heading.yaw_rate_ref(psi_ref, psi, nu_r[:, 0], self.settings.period_s)
        return self._run(u_ref, np.where(by_heading, r_from_heading, r_ref), nu_r)

    def _run(self, u_ref: np.ndarray, r_ref: np.ndarray, nu_r: np.ndarray) -> np.ndarray:
        dt, s = self.settings.period_s, self.settings
        r_ref = self.heading.limit(r_ref, nu_r[:, 0])
        if s.surge_ref_max_mps is not None:
            u_ref = np.minimum(u_ref, s.surge_ref_max_mps)
        if self.u_limiter.value is None:  # start the references from where the vehicle is
            self.u_limiter.value = nu_r[:, 0].copy() if self.u_limiter.max_rate else None
            self.r_limiter.value = nu_r[:, 2].copy() if self.r_limiter.max_rate else None
        u_c, u_c_dot = self.u_limiter.step(u_ref, dt)
        r_c, r_c_dot = self.r_limiter.step(r_ref, dt)
        self._history.append((u_c, r_c))
        u_exp, r_exp = self._history[0]
        u, v, r = nu_r[:, 0], nu_r[:, 1], nu_r[:, 2]
        tau_u = self.surge.command(u_c, u_c_dot, u_exp, u, v, r)
        r_err = self.yaw.error(r_exp, r, s.yaw_error_clamp_radps)  # the same error drives the moment and the integral
        tau_r = self.yaw.command(r_c, r_c_dot, r_err, u, v, s.yaw_moment_limit_nm)
        thrust, ach_u, ach_r = self.allocator.allocate(tau_u, tau_r)
        self.surge.update(u_exp - u, tau_u, ach_u, dt)
        self.yaw.update(r_err, tau_r, ach_r, dt)
        self.last_refs = (u_c, r_c)
        return thrust
