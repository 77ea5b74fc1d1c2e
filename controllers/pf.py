"""Path-following laws of Chapter 3, each a small object with explicit state.

Every law takes the vehicle's pose (x, y [m], theta [rad], NED plane) and speed and returns
what the thesis's law returns: a turn-rate command (Lapierre, Micaelli-Samson) or a desired
heading / course (the LOS family), which :class:`HeadingP` turns into a turn rate on the
kinematic plant (the inner-loops package does it on the dynamic vehicle). All scalar ``math``:
these run once per vehicle per control step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import NamedTuple, Protocol, runtime_checkable

from controllers.angles import wrap
from controllers.errors import ConfigError
from controllers.fields import param
from controllers.paths import Path


def sin_diff_ratio(a: float, b: float) -> float:
    """(sin a - sin b) / (a - b), continuous at a = b (where it is cos a)."""
    h = 0.5 * (a - b)
    return math.cos(0.5 * (a + b)) * (math.sin(h) / h if abs(h) > 1e-9 else 1.0 - h * h / 6.0)


def _check_gains(owner: str, **gains: float) -> None:
    for name, value in gains.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value)) or value < 0:
            raise ConfigError(f"{owner}.{name} = {value!r} must be a finite number >= 0")


def _pose_error(owner: str, x: float, y: float, theta: float, v: float) -> ConfigError:
    return ConfigError(f"{owner}: pose or speed is not finite: x={x}, y={y}, theta={theta}, v={v}")


def _check_pose(owner: str, x: float, y: float, theta: float, v: float) -> None:
    # one isfinite on the sum: NaN or inf in any term makes it non-finite (runs every step)
    if not math.isfinite(x + y + theta + v):
        raise _pose_error(owner, x, y, theta, v)


class PFOutput(NamedTuple):
    """What a path-following law computed at one control step (an immutable record; a named
    tuple because one is made per vehicle per control step).

    Attributes:
        omega: turn-rate command [rad/s] (for heading laws: from the heading loop, if any).
        s: arc length of the reference point (virtual target or projection) [m].
        s_dot: its rate [m/s].
        s1: along-track error in the path frame [m].
        y1: cross-track error in the path frame [m].
        heading_ref: desired heading / course [rad] (heading laws; NaN for turn-rate laws).
        lyapunov: the law's Lyapunov function value (NaN where none is defined).
        channels: the step's values of the law's declared telemetry channels (its ``channels``
            attribute: ``(name, unit)`` pairs), name -> float; None for a law without any.
    """

    omega: float
    s: float
    s_dot: float
    s1: float
    y1: float
    heading_ref: float = math.nan
    lyapunov: float = math.nan
    channels: Mapping[str, float] | None = None

    @property
    def distance(self) -> float:
        """Distance from the vehicle to the reference point [m]."""
        return math.hypot(self.s1, self.y1)


class Reference(NamedTuple):
    """Where a vehicle at (x, y) stands relative to its law's reference point (the virtual target,
    or its projection on the path), in the path's Serret-Frenet frame there. A law computes it
    once per step: the layers above read its distance (SCPF's e_f) and hand it back to ``step``.

    Attributes:
        s: arc length of the reference point [m].
        s1: along-track error [m].
        y1: cross-track error [m].
        theta_c: tangent angle there [rad].
        curvature: curvature there [1/m].
        x: North of the reference point [m].
        y: East of the reference point [m].
    """

    s: float
    s1: float
    y1: float
    theta_c: float
    curvature: float
    x: float
    y: float

    @property
    def distance(self) -> float:
        """Distance from the vehicle to the reference point [m]."""
        return math.hypot(self.s1, self.y1)

    def distance_from(self, x: float, y: float) -> float:
        """Distance from another point (x, y) to the same reference point [m]."""
        return math.hypot(x - self.x, y - self.y)


def approach_angle(y1: float, v: float, theta_a: float, k_delta: float,
                   form: str = "text") -> tuple[float, float, float]:
    """The approach angle delta(y1, v) and its partial derivatives.

    "text": delta = -sign(v) theta_a tanh(k_delta y1) (Eqs. 3.50-3.51); "code": delta =
    -theta_a tanh(k_delta y1 v), the thesis code's form (docs/thesis.md).

    Returns:
        (delta [rad], d delta / d y1 [rad/m], d delta / d v [rad s/m]).
    """
    if form == "text":
        sg = (v > 0) - (v < 0)
        th = math.tanh(k_delta * y1)
        return -sg * theta_a * th, -sg * theta_a * k_delta * (1 - th * th), 0.0
    th = math.tanh(k_delta * y1 * v)
    sech2 = 1 - th * th
    return -theta_a * th, -theta_a * k_delta * v * sech2, -theta_a * k_delta * y1 * sech2


def frenet_errors(path: Path, s: float, x: float, y: float) -> tuple[float, float, float, float]:
    """Position of (x, y) in the Serret-Frenet frame at s.

    Returns:
        (s1, y1, theta_c, curvature): along- and cross-track [m], tangent angle, curvature.
    """
    return frenet_at(path.frame(s), x, y)


def frenet_at(frame: tuple[float, float, float, float, float, float], x: float,
              y: float) -> tuple[float, float, float, float]:
    """:func:`frenet_errors` in a frame already evaluated, ``path.frame(s)``."""
    px, py, th, kappa, c, sn = frame
    dx, dy = x - px, y - py
    return c * dx + sn * dy, -sn * dx + c * dy, th, kappa


@dataclass(frozen=True)
class LapierreParams:
    """Gains of the nonsingular law (Table 3.1).

    Attributes:
        gamma: Lyapunov weight gamma of Eq. 3.66.
        k1: virtual-target gain of Eq. 3.68 [1/s].
        k2: heading-error gain of Eq. 3.68 [1/s].
        k_delta: approach-angle gain [1/m] ("text") or [s/m^2] ("code").
        theta_a: maximum approach angle [rad], in [0, pi).
        delta_form: "text": delta = -sign(v) theta_a tanh(k_delta y1) (Eqs. 3.50-3.51);
            "code": delta = -theta_a tanh(k_delta y1 v), the thesis code's form (docs/thesis.md).
        turn_rate_inputs: what :meth:`LapierrePF.step`'s turn rate is evaluated on: "current",
            this step's position, heading, speed and speed rate; or "previous", the previous
            step's (zeros before the first) with this step's virtual target, as the thesis
            code's ``Lapierre.pf_output``, which reads the inputs its ``pf_update`` stored a step
            before (the virtual target's rate takes this step's in both).
    """

    gamma: float = param(1.0, doc="Lyapunov weight gamma of Eq. 3.66", gt=0.0)
    k1: float = param(1.0, doc="virtual-target gain of Eq. 3.68", unit="1/s", ge=0.0)
    k2: float = param(0.3, doc="heading-error gain of Eq. 3.68", unit="1/s", ge=0.0)
    k_delta: float = param(0.5, doc="approach-angle gain ([1/m] text form, [s/m^2] code form)", ge=0.0)
    theta_a: float = param(0.8, doc="maximum approach angle", unit="rad", ge=0.0, lt=math.pi)
    delta_form: str = param("code", doc='"code": delta = -theta_a tanh(k_delta y1 v), the thesis code\'s form; '
                            '"text": -sign(v) theta_a tanh(k_delta y1), Eqs. 3.50-3.51')
    turn_rate_inputs: str = param("current", doc='the turn rate on this step\'s pose and speed, "current", or on '
                                  'the previous step\'s, "previous" (the thesis code\'s path follower)')

    def __post_init__(self) -> None:
        _check_gains("lapierre", gamma=self.gamma, k1=self.k1, k2=self.k2, k_delta=self.k_delta,
                     theta_a=self.theta_a)
        if self.gamma == 0 or self.theta_a >= math.pi:
            raise ConfigError("lapierre: need gamma > 0 and 0 <= theta_a < pi")
        if self.delta_form not in ("text", "code"):
            raise ConfigError(f"lapierre.delta_form = {self.delta_form!r}: 'text' or 'code'")
        if self.turn_rate_inputs not in ("current", "previous"):
            raise ConfigError(f"lapierre.turn_rate_inputs = {self.turn_rate_inputs!r}: 'current' or 'previous'")


@dataclass
class LapierrePF:
    """Lapierre's nonsingular path following with a virtual target (Eqs. 3.56-3.70).

    Virtual target at arc length s; errors (s1, y1) of the vehicle in its Serret-Frenet frame;
    theta = theta_m - theta_c; approach angle delta(y1, v). Laws (3.68, 3.70)::

        s_dot     = v cos(theta) + k1 s1
        theta_dot = delta_dot - gamma y1 v (sin theta - sin delta) / (theta - delta)
                    - k2 (theta - delta)
        omega     = theta_dot + c_c(s) s_dot

    so that V1 = (s1^2 + y1^2) / 2 + (theta - delta)^2 / (2 gamma) (3.66) has
    V1_dot = -k1 s1^2 + y1 v sin(delta) - k2 (theta - delta)^2 / gamma <= 0 (3.69).

    Attributes:
        path: the path.
        params: gains.
        s: virtual-target arc length [m] (the law's state; unwrapped on closed paths).
    """

    path: Path
    params: LapierreParams = field(default_factory=LapierreParams)
    s: float = 0.0
    #: the last step's (x, y, theta_m, v, v_dot), for ``turn_rate_inputs = "previous"``
    _previous_inputs: tuple[float, float, float, float, float] = field(
        default=(0.0, 0.0, 0.0, 0.0, 0.0), init=False, repr=False, compare=False)

    def target(self) -> tuple[float, float, float, float, float, float]:
        """The virtual target's Serret-Frenet frame now, ``path.frame(s)``: (x, y, theta_c,
        curvature, cos theta_c, sin theta_c)."""
        return self.path.frame(self.s)

    def locate(self, x: float, y: float) -> None:
        """The virtual target starts where the scenario puts it (s0), wherever the vehicle is."""

    def reference(self, x: float, y: float) -> Reference:
        """(x, y) relative to the virtual target now (does not change the state)."""
        frame = self.target()
        s1, y1, theta_c, kappa = frenet_at(frame, x, y)
        return Reference(self.s, s1, y1, theta_c, kappa, frame[0], frame[1])

    def command(self, x: float, y: float, theta_m: float, v: float, v_dot: float = 0.0,
                geometry: tuple[float, float, float, float] | None = None) -> PFOutput:
        """Evaluate the law at the current virtual target (does not advance it).

        Args:
            x: North [m].
            y: East [m].
            theta_m: heading [rad].
            v: speed [m/s].
            v_dot: its rate [m/s^2].
            geometry: ``frenet_at(self.target(), x, y)``, if the caller already has it.

        Returns:
            The command and the errors.
        """
        if not math.isfinite(x + y + theta_m + v):  # _check_pose, inline: this runs per vehicle per step
            raise _pose_error("lapierre", x, y, theta_m, v)
        p = self.params
        s1, y1, theta_c, kappa = geometry if geometry is not None else frenet_errors(self.path, self.s, x, y)
        theta = wrap(theta_m - theta_c)
        s_dot = v * math.cos(theta) + p.k1 * s1
        y1_dot = -kappa * s_dot * s1 + v * math.sin(theta)
        delta, d_dy, d_dv = approach_angle(y1, v, p.theta_a, p.k_delta, p.delta_form)
        delta_dot = d_dy * y1_dot + d_dv * v_dot
        err = theta - delta
        theta_dot = delta_dot - p.gamma * y1 * v * sin_diff_ratio(theta, delta) - p.k2 * err
        v1 = 0.5 * (s1 * s1 + y1 * y1) + 0.5 * err * err / p.gamma
        return PFOutput(theta_dot + kappa * s_dot, self.s, s_dot, s1, y1, math.nan, v1)

    def advance(self, s_dot: float, dt: float) -> None:
        """Integrate the virtual target over one control step (explicit Euler, as the thesis)."""
        self.s += s_dot * dt

    def step(self, x: float, y: float, theta_m: float, v: float, dt: float,
             v_dot: float = 0.0, reference: Reference | None = None) -> PFOutput:
        """Command for this step, then advance the virtual target by dt (``reference``: this
        step's :meth:`reference` at (x, y), if the caller has it)."""
        geometry = None if reference is None else reference[1:5]
        out = self.command(x, y, theta_m, v, v_dot, geometry=geometry)
        if self.params.turn_rate_inputs == "previous":
            previous, self._previous_inputs = self._previous_inputs, (x, y, theta_m, v, v_dot)
            out = out._replace(omega=self.command(*previous).omega)
        self.advance(out.s_dot, dt)
        return out


@dataclass
class HeadingP:
    """Kinematic heading loop with reference-rate feedforward:
    omega = (psi_d,k - psi_d,k-1) / dt + k wrap(psi_d - psi) (Eq. 3.21 with K_i = K_d = 0, plus
    the rate of the reference, so that a turning LOS reference is tracked without lag).

    Attributes:
        k: proportional gain [1/s].
        previous_ref: last reference [rad] (state; None before the first step).
    """

    k: float = 1.0
    previous_ref: float | None = None

    def __post_init__(self) -> None:
        _check_gains("heading_p", k=self.k)

    def omega(self, heading_ref: float, theta: float, dt: float) -> float:
        """Turn-rate command towards the desired heading, the shortest way round."""
        ff = 0.0 if self.previous_ref is None else wrap(heading_ref - self.previous_ref) / dt
        self.previous_ref = heading_ref
        return ff + self.k * wrap(heading_ref - theta)


@dataclass
class _ProjectionLaw:
    """Shared state of the laws that follow the vehicle's projection on the path.

    Attributes:
        path: the path.
        heading_loop: turns the law's desired heading into a turn rate.
        s: arc length of the last projection [m] (None before the first step). Unwrapped on
            closed paths (each new projection is taken within half a length of the last), so the
            coordination state s / L of CPF does not jump from 1 to 0.
    """

    path: Path
    heading_loop: HeadingP = field(default_factory=HeadingP)
    s: float | None = None

    def _closest(self, x: float, y: float) -> float:
        s = self.path.closest(x, y, self.s)
        if self.path.closed:  # the representative nearest the last one (or nearest s = 0)
            ref = 0.0 if self.s is None else self.s
            s = ref + math.remainder(s - ref, self.path.length)
        return s

    def _project(self, x: float, y: float, reference: Reference | None) -> tuple[float, float, float, float]:
        """Move to the projection of (x, y) (``reference``, if the caller computed it this step)."""
        ref = self.reference(x, y) if reference is None else reference
        self.s = ref.s
        return ref.s1, ref.y1, ref.theta_c, ref.curvature

    def locate(self, x: float, y: float) -> None:
        """Start from the projection of (x, y), unless a start was given."""
        if self.s is None:
            self.s = self._closest(x, y)

    def reference(self, x: float, y: float) -> Reference:
        """(x, y) relative to its projection on the path (does not change the state)."""
        s = self._closest(x, y)
        frame = self.path.frame(s)
        s1, y1, theta_c, kappa = frenet_at(frame, x, y)
        return Reference(s, s1, y1, theta_c, kappa, frame[0], frame[1])

    def _out(self, heading: float, theta_m: float, y1: float, v: float, dt: float) -> PFOutput:
        return PFOutput(self.heading_loop.omega(heading, theta_m, dt), float(self.s), v, 0.0, y1,
                        heading_ref=heading)


@dataclass
class EnclosureLOS(_ProjectionLaw):
    """Enclosure-based LOS (Eqs. 3.1-3.7): aim at the intersection ahead of a circle of radius R
    about the vehicle with the path's tangent line at the closest point (3.5); if the circle does
    not reach the path, aim at the closest point.

    Attributes:
        radius: enclosure radius R [m].
    """

    radius: float = 5.0

    def step(self, x: float, y: float, theta_m: float, v: float, dt: float,
             reference: Reference | None = None) -> PFOutput:
        """Desired course chi_d = atan2(y_los - y, x_los - x) (3.2) and its turn rate."""
        _check_pose("enclosure_los", x, y, theta_m, v)
        _, y1, _, _ = self._project(x, y, reference)
        px, py, _, _, c, sn = self.path.frame(self.s)  # the closest point and its tangent
        lam = math.sqrt(max(self.radius**2 - y1 * y1, 0.0))
        chi = math.atan2(py + lam * sn - y, px + lam * c - x)
        return self._out(chi, theta_m, y1, v, dt)


@dataclass
class LookaheadLOS(_ProjectionLaw):
    """Lookahead-based LOS (Eqs. 3.8-3.12): chi_d = alpha_c + atan(-K_p e - K_i int e), with
    K_p = 1 / Delta and e the cross-track error at the closest point (3.11).

    Attributes:
        lookahead_m: Delta [m].
        k_i: integral gain K_i of Eq. 3.10 [1/(m s)] (0: plain lookahead LOS).
        integral: int e dt [m s] (state).
    """

    lookahead_m: float = 5.0
    k_i: float = 0.0
    integral: float = 0.0

    def __post_init__(self) -> None:
        _check_gains("lookahead_los", lookahead_m=self.lookahead_m, k_i=self.k_i)
        if self.lookahead_m == 0:
            raise ConfigError("lookahead_los.lookahead_m must be > 0")

    def step(self, x: float, y: float, theta_m: float, v: float, dt: float,
             reference: Reference | None = None) -> PFOutput:
        """Desired course and its turn rate; integrates e."""
        _check_pose("lookahead_los", x, y, theta_m, v)
        _, e, alpha, _ = self._project(x, y, reference)
        chi = alpha + math.atan(-e / self.lookahead_m - self.k_i * self.integral)
        self.integral += e * dt
        return self._out(chi, theta_m, e, v, dt)


@dataclass
class CircularLOS(_ProjectionLaw):
    """LOS for circular paths (Eqs. 3.13-3.19): p_c on the circle along the ray from the centre
    through the vehicle (3.14), p_los a lookahead d along the tangent there (3.13), and
    chi_d = atan2 of the LOS vector p_los - p (3.15-3.19, with atan2 for all quadrants).

    On a circle the point on the ray is the vehicle's projection on the path, so the law is
    written with the projection: on any other path (a line, a lawn-mower) p_c is the projection
    too, which is where the thesis's construction generalises to (on a line it is lookahead LOS).

    Attributes:
        lookahead_m: d [m].
    """

    lookahead_m: float = 5.0

    def __post_init__(self) -> None:
        _check_gains("los_circular", lookahead_m=self.lookahead_m)
        if self.lookahead_m == 0:
            raise ConfigError("los_circular.lookahead_m must be > 0")

    def step(self, x: float, y: float, theta_m: float, v: float, dt: float,
             reference: Reference | None = None) -> PFOutput:
        """Desired course and its turn rate."""
        _check_pose("los_circular", x, y, theta_m, v)
        _, y1, _, _ = self._project(x, y, reference)
        px, py, _, _, c, sn = self.path.frame(self.s)  # p_c and the tangent there
        chi = math.atan2(py + self.lookahead_m * sn - y, px + self.lookahead_m * c - x)
        return self._out(chi, theta_m, y1, v, dt)


@dataclass
class MauryaILOS(_ProjectionLaw):
    """Maurya's simplified integral LOS with anti-windup (Eqs. 3.24-3.34).

    u = -(K1 e + K2 varsigma) / U, psi_d = alpha_c + asin(sat(u)) with sat to +-l_s (3.31-3.33),
    varsigma_dot = e while |u| < l_s and 0 otherwise (3.34). The integral state lets the vehicle
    crab into a cross current without estimating it.

    Attributes:
        k1: K1 [1/s].
        k2: K2 [1/s^2].
        speed_mps: U, speed through the water [m/s] (> 0).
        l_s: saturation level of sin(psi_d - alpha_c), in (0, 1].
        varsigma: int e dt under anti-windup [m s] (state).
    """

    k1: float = 0.2
    k2: float = 0.01
    speed_mps: float = 0.8
    l_s: float = 0.9
    varsigma: float = 0.0

    def __post_init__(self) -> None:
        _check_gains("maurya_ilos", k1=self.k1, k2=self.k2, speed_mps=self.speed_mps, l_s=self.l_s)
        if self.speed_mps == 0 or not 0 < self.l_s <= 1:
            raise ConfigError("maurya_ilos: need speed_mps > 0 and 0 < l_s <= 1")

    def step(self, x: float, y: float, theta_m: float, v: float, dt: float,
             reference: Reference | None = None) -> PFOutput:
        """Desired heading, its turn rate, and the anti-windup integration of e."""
        _check_pose("maurya_ilos", x, y, theta_m, v)
        _, e, alpha, _ = self._project(x, y, reference)
        u = -(self.k1 * e + self.k2 * self.varsigma) / self.speed_mps
        psi_d = alpha + math.asin(max(-self.l_s, min(self.l_s, u)))
        if abs(u) < self.l_s:
            self.varsigma += e * dt
        return self._out(psi_d, theta_m, e, v, dt)


@dataclass(frozen=True)
class MicaelliParams:
    """Gains of the Micaelli-Samson law (Eqs. 3.47-3.53).

    Attributes:
        k1: scale of f (3.52) [m].
        k2: softening of f (3.52) [m].
        k: heading gain k of 3.47 [1/m].
        lambda_theta: lambda_theta of 3.43-3.47.
        k_delta: approach gain of 3.51 [1/m].
        theta_a: maximum approach angle of 3.51 [rad].
    """

    k1: float = 1.0
    k2: float = 5.0
    k: float = 1.0
    lambda_theta: float = 1.0
    k_delta: float = 0.5
    theta_a: float = 0.8

    def __post_init__(self) -> None:
        _check_gains("micaelli", k1=self.k1, k2=self.k2, k=self.k, lambda_theta=self.lambda_theta,
                     k_delta=self.k_delta, theta_a=self.theta_a)
        if min(self.k1, self.k2, self.lambda_theta) == 0:
            raise ConfigError("micaelli: k1, k2 and lambda_theta must be > 0")


@dataclass
class MicaelliSamson(_ProjectionLaw):
    """Micaelli-Samson path following on the vehicle's projection (Eqs. 3.35-3.55).

    omega = c v cos(theta) / (1 - c y) + delta'_y v sin(theta) + delta'_v v_dot
            - lambda f f'_y v (sin theta - sin delta) / (theta - delta) - k lambda |v| (theta - delta)

    with delta = -sign(v) theta_a tanh(k_delta y) (3.50-3.51) and f of 3.52 (through g_y of 3.53
    when the path is curved), so V = (f^2 + (theta - delta)^2 / lambda) / 2 decreases (3.49). The
    projection is singular at |y| = 1 / c_max: a start outside that tube is refused.

    Attributes:
        c_max: the path's maximum |curvature| [1/m] (0 for a straight path; None: the path's own
            ``max_curvature``).
        params: gains.
    """

    c_max: float | None = None
    params: MicaelliParams = field(default_factory=MicaelliParams)

    def __post_init__(self) -> None:
        if self.c_max is None:
            self.c_max = self.path.max_curvature

    def _f(self, y: float) -> tuple[float, float]:
        p = self.params
        if self.c_max > 0:
            r = 1.0 / self.c_max
            g = 0.5 * r * math.log((r + y) / (r - y))
            dg = r * r / (r * r - y * y)
        else:
            g, dg = y, 1.0
        q = (g / p.k2) ** 2
        f = (g / p.k1) / (1 + q) ** (1 / 3)
        df_dg = (1 + q - 2 * q / 3) / (p.k1 * (1 + q) ** (4 / 3))
        return f, df_dg * dg

    def step(self, x: float, y: float, theta_m: float, v: float, dt: float,
             v_dot: float = 0.0, reference: Reference | None = None) -> PFOutput:
        """Turn-rate command of 3.47 at the vehicle's projection.

        Raises:
            ConfigError: the vehicle is outside the tube |y| < 1 / c_max.
        """
        _check_pose("micaelli_samson", x, y, theta_m, v)
        _, yc, th_c, kappa = self._project(x, y, reference)
        if self.c_max > 0 and abs(yc) >= 1.0 / self.c_max:
            raise ConfigError(f"micaelli_samson: cross-track error {yc:.3f} m is outside the tube "
                              f"|y| < 1/c_max = {1.0 / self.c_max:.3f} m where the projection is defined")
        p = self.params
        theta = wrap(theta_m - th_c)
        delta, d_dy, _ = approach_angle(yc, v, p.theta_a, p.k_delta)
        f, df = self._f(yc)
        err = theta - delta
        omega = (kappa * v * math.cos(theta) / (1 - kappa * yc) + d_dy * v * math.sin(theta)
                 - p.lambda_theta * f * df * v * sin_diff_ratio(theta, delta)
                 - p.k * p.lambda_theta * abs(v) * err)
        lyap = 0.5 * (f * f + err * err / p.lambda_theta)
        s_dot = v * math.cos(theta) / (1 - kappa * yc)
        return PFOutput(omega, float(self.s), s_dot, 0.0, yc, lyapunov=lyap)


@runtime_checkable
class PathFollowingLaw(Protocol):
    """What every law of Section 3.1 offers the layers above it (CPF, ETC, CMFC, the simulator).

    A law may also declare telemetry channels, a ``channels`` attribute of ``(name, unit)``
    pairs, and return their values with each step (:attr:`PFOutput.channels`); the simulator
    records them for its AUV (:mod:`controllers.interface`).

    Attributes:
        path: the path it follows.
        s: arc length of its reference point [m]: the virtual target (Lapierre) or the vehicle's
            projection (the LOS family, ILOS, Micaelli-Samson); unwrapped on closed paths. CPF
            coordinates the vehicles on gamma = s / L, so every law can be coordinated.
    """

    path: Path
    s: float | None

    def locate(self, x: float, y: float) -> None:
        """Place the reference point for a vehicle at (x, y) before the first step."""

    def reference(self, x: float, y: float) -> Reference:
        """(x, y) relative to the reference point now (does not change the state)."""

    def step(self, x: float, y: float, theta_m: float, v: float, dt: float, *,
             reference: Reference | None = None) -> PFOutput:
        """The turn-rate command for this control step; advances the law's state by dt.
        ``reference``: this step's :meth:`reference` at (x, y), so it is not computed twice."""


class LawName(StrEnum):
    """The path-following laws a vehicle can use, by the names of scenarios and the CLI."""

    LAPIERRE = "lapierre"
    LOS_ENCLOSURE = "los_enclosure"
    LOS_LOOKAHEAD = "los_lookahead"
    LOS_CIRCULAR = "los_circular"
    ILOS = "ilos"
    MICAELLI_SAMSON = "micaelli_samson"

    @classmethod
    def parse(cls, name: str, where: str) -> LawName:
        """The law called ``name``.

        Raises:
            ConfigError: an unknown name, naming ``where`` and the known ones.
        """
        try:
            return cls(name)
        except ValueError:
            raise ConfigError(f"{where} = {name!r}: unknown law; known: {[m.value for m in cls]}") from None


#: Each law's gains, by name, with unit (the defaults are the dataclasses' own).
LAW_GAINS: dict[LawName, tuple[str, ...]] = {
    LawName.LAPIERRE: ("gamma", "k1", "k2", "k_delta", "theta_a", "delta_form"),
    LawName.LOS_ENCLOSURE: ("radius", "heading_gain"),
    LawName.LOS_LOOKAHEAD: ("lookahead_m", "k_i", "heading_gain"),
    LawName.LOS_CIRCULAR: ("lookahead_m", "heading_gain"),
    LawName.ILOS: ("k1", "k2", "l_s", "heading_gain"),
    LawName.MICAELLI_SAMSON: ("k1", "k2", "k", "lambda_theta", "k_delta", "theta_a"),
}


@dataclass(frozen=True)
class LawSpec:
    """A law and its gains, as a scenario states them.

    Attributes:
        name: the law.
        gains: gain name -> value (names of :data:`LAW_GAINS`; the rest keep their defaults).
            ``heading_gain`` is the proportional gain of :class:`HeadingP` [1/s].
    """

    name: LawName = LawName.LAPIERRE
    gains: tuple[tuple[str, float | str], ...] = ()

    def __post_init__(self) -> None:
        allowed = LAW_GAINS[self.name]
        bad = sorted(k for k, _ in self.gains if k not in allowed)
        if bad:
            raise ConfigError(f"{self.name.value}: unknown gain(s) {bad}; allowed: {list(allowed)}")

    @classmethod
    def of(cls, name: str | LawName, where: str = "law", **gains: float | str) -> LawSpec:
        """A spec from a name and keyword gains."""
        law = name if isinstance(name, LawName) else LawName.parse(name, where)
        return cls(law, tuple(sorted(gains.items())))

    def build(self, path: Path, speed_mps: float, s0: float = 0.0,
              lapierre: LapierreParams | None = None) -> PathFollowingLaw:
        """The law object on ``path``.

        Args:
            path: the path to follow.
            speed_mps: the vehicle's nominal speed (ILOS's U) [m/s].
            s0: the reference point's initial arc length (Lapierre's virtual target; a hint for
                the projection laws on closed paths) [m].
            lapierre: Lapierre's gains before this spec's own (default: Table 3.1, delta in the
                thesis code's form).

        Returns:
            A fresh law with its own state.
        """
        g = dict(self.gains)
        heading = HeadingP(float(g.pop("heading_gain", 1.0)))
        if self.name is LawName.LAPIERRE:
            base = lapierre if lapierre is not None else LapierreParams(delta_form="code")
            return LapierrePF(path, replace(base, **g), float(s0))
        hint = float(s0) if path.closed else None
        if self.name is LawName.LOS_ENCLOSURE:
            return EnclosureLOS(path, heading, hint, **g)
        if self.name is LawName.LOS_LOOKAHEAD:
            return LookaheadLOS(path, heading, hint, **g)
        if self.name is LawName.LOS_CIRCULAR:
            return CircularLOS(path, heading, hint, **g)
        if self.name is LawName.ILOS:
            return MauryaILOS(path, heading, hint, speed_mps=speed_mps, **g)
        return MicaelliSamson(path, heading, hint, params=MicaelliParams(**g))
