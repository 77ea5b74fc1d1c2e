"""Where a path-following law settles in a current, and what a run's offset is made of.

A law's steady state, from the law itself (its ``step``, so a plug-in law's too): on a path of
curvature kappa, in a current with components c_t along the path and c_n across it (towards
+y1, the path's starboard side, NED), a vehicle at speed v through the water holds a constant
cross-track error y1 when its ground velocity has no normal component and its heading turns with
the path's tangent::

    v sin(theta + beta) + c_n = 0                          (theta = theta_m - theta_c)
    omega(y1, theta) = kappa (v cos(theta + beta) + c_t) / (1 - kappa y1)

beta being the sideslip between the angle the law is fed (the heading) and the course through
the water (0 kinematic, or fed the course). The first fixes theta = -asin(c_n / v) - beta;
the second, with the law's own turn-rate command at that pose (one step of a fresh law, its
reference point at the pose's projection), is solved for y1 (Brent's method). For Lapierre on a
straight path it is gamma y1 v (sin theta - sin delta) / (theta - delta) + k2 (theta - delta) = 0
(Eq. 3.68 with theta_dot = 0), about y1 = -(k_theta / k_y) asin(c_n / v) for small errors,
with omega = -(k_theta theta + k_y y1) the law's linearisation.

A law whose state integrates the error (ILOS, lookahead LOS with k_i) settles on the path
whatever the one-step command says: :func:`has_integral_action` runs the law's closed loop on a
unicycle in a probe current and sees whether the one-step offset survives.

:func:`offset_parts` reads a run: along the judging window (the last quarter) the steady
distance where the vehicle was (its reference point's arc length, the current it met), with and
without the hull's sideslip, and the navigation error. They are what the verdict compares the
run against (:mod:`medusa_sim.output.verdict`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.optimize import brentq

from controllers.interface import Role
from controllers.paths import Line, Path
from controllers.pf import PathFollowingLaw
from medusa_sim.output.verdict import STEADY_SEARCH_M, OffsetParts
from medusa_sim.sim.loop import Mode, RunResult

#: Points along the window where the steady distance is solved (interpolated between).
WINDOW_POINTS = 24
#: Points along the path where the largest steady distance is sought.
PATH_POINTS = 24
#: The probe current of the integral-action test, as a fraction of the speed across the path.
PROBE_RATIO = 0.2
#: The integral-action test's closed loop: its length [s] and step [s].
PROBE_S, PROBE_DT_S = 150.0, 0.25
#: A law has integral action when its closed loop ends within this fraction of the one-step offset.
INTEGRAL_RATIO = 0.1

MakeLaw = Callable[[Path, float], PathFollowingLaw]


def law_omega(make_law: MakeLaw, path: Path, s_m: float, y1_m: float, theta_rad: float, speed_mps: float) -> float:
    """The turn-rate command of a fresh law for a vehicle y1 off the path at s, its fed heading
    theta from the tangent.

    Args:
        make_law: a fresh law on ``path`` with its reference point at the given arc length.
        path: the path.
        s_m: arc length of the pose's projection [m].
        y1_m: cross-track error (+ to starboard of the tangent) [m].
        theta_rad: fed heading less the tangent angle [rad].
        speed_mps: speed through the water [m/s].

    Returns:
        omega [rad/s].
    """
    px, py, th_c, _, c, sn = path.frame(s_m)
    x, y = px - sn * y1_m, py + c * y1_m
    law = make_law(path, s_m)
    _hint(law, s_m)
    law.locate(x, y)
    return float(law.step(x, y, th_c + theta_rad, speed_mps, 1e-9)[0])


def _hint(law: PathFollowingLaw, s_m: float) -> None:
    """A projection law on an open path starts without a reference point (``s`` None) and
    searches the whole path for it; the pose's own arc length spares the search."""
    try:
        if law.s is None:
            law.s = s_m
    except AttributeError:  # a plug-in law without a settable s searches itself
        pass


def steady_offset(make_law: MakeLaw, path: Path, s_m: float, speed_mps: float, current_t_mps: float,
                  current_n_mps: float, beta_rad: float = 0.0) -> float | None:
    """The law's steady cross-track error at s (module docstring), from its one-step command.

    Args:
        make_law: a fresh law on ``path`` with its reference point at the given arc length.
        path: the path.
        s_m: arc length [m] (its curvature is the path's there).
        speed_mps: speed through the water v [m/s] (> 0).
        current_t_mps: the current along the tangent [m/s].
        current_n_mps: the current across it, + to starboard [m/s].
        beta_rad: sideslip between the fed angle and the course through the water [rad].

    Returns:
        y1 [m], or None where no steady state exists (a current across the path as fast as the
        vehicle, or none within ``STEADY_SEARCH_M``).
    """
    if speed_mps <= 0 or abs(current_n_mps) >= speed_mps:
        return None
    course = -math.asin(current_n_mps / speed_mps)
    kappa = path.curvature(s_m)
    tube = path.max_curvature  # Micaelli-Samson's projection, and 1 - kappa y1, need |y1| < 1 / it
    reach = STEADY_SEARCH_M if tube == 0 else min(STEADY_SEARCH_M, 0.9 / tube)

    def residual(y1: float) -> float:
        need = kappa * (speed_mps * math.cos(course) + current_t_mps) / (1.0 - kappa * y1)
        return law_omega(make_law, path, s_m, y1, course - beta_rad, speed_mps) - need

    lo, hi = -reach, reach
    f_lo, f_hi = residual(lo), residual(hi)
    if not (math.isfinite(f_lo) and math.isfinite(f_hi)) or f_lo * f_hi > 0:
        return None
    return float(brentq(residual, lo, hi, xtol=1e-6))


def has_integral_action(make_law: MakeLaw, speed_mps: float) -> bool:
    """Whether a law settles on the path in a steady current across it.

    The law's closed loop on a unicycle (x_dot = v cos theta_m + c_x, ..., theta_m_dot = omega)
    along a straight line, in a probe current of ``PROBE_RATIO`` v across it, from the one-step
    steady state, for ``PROBE_S``: a law without integral action stays there; one with it ends
    within ``INTEGRAL_RATIO`` of the path.

    Args:
        make_law: a fresh law on a given path with its reference point at a given arc length.
        speed_mps: speed through the water [m/s].

    Returns:
        True for integral action.
    """
    line = Line((0.0, 0.0), 0.0, 10.0 * PROBE_S * speed_mps + 1000.0)
    c_n = PROBE_RATIO * speed_mps
    y_star = steady_offset(make_law, line, 500.0, speed_mps, 0.0, c_n)
    if y_star is None or abs(y_star) < 1e-4:
        return False  # no offset to remove (a law that holds the path by its geometry alone)
    law = make_law(line, 500.0)
    x, y, theta = 500.0, y_star, -math.asin(c_n / speed_mps)
    _hint(law, x)
    law.locate(x, y)
    for _ in range(int(round(PROBE_S / PROBE_DT_S))):
        omega = float(law.step(x, y, theta, speed_mps, PROBE_DT_S)[0])
        x += speed_mps * math.cos(theta) * PROBE_DT_S
        y += (speed_mps * math.sin(theta) + c_n) * PROBE_DT_S
        theta += omega * PROBE_DT_S
        if not math.isfinite(x + y + theta):
            return False
    return abs(y) < INTEGRAL_RATIO * abs(y_star)


def _law_maker(res: RunResult, j: int, speed_mps: float) -> MakeLaw | None:
    """A fresh copy of AUV j's law on a given path (None: another controller drove)."""
    if res.controller != "formation":
        return None
    setup = res.scenario.formation
    auv = setup.auv[j]
    if auv.builtin_law:
        spec = auv.law_spec()
        return lambda path, s0: spec.build(path, speed_mps, s0, setup.pf)
    from medusa_sim.sim import plugins

    def make(path: Path, s0: float) -> PathFollowingLaw:
        return plugins.build(auv.law, "law", path, speed_mps=speed_mps, s0_m=s0, **auv.law_args)[0]

    return make


def _components(path: Path, s_m: float, current_ned: np.ndarray) -> tuple[float, float]:
    """(c_t, c_n) of a current in the path's frame at s [m/s]."""
    _, _, _, _, c, sn = path.frame(s_m)
    return c * current_ned[0] + sn * current_ned[1], -sn * current_ned[0] + c * current_ned[1]


def offset_parts(res: RunResult, k0: int) -> list[tuple[OffsetParts, np.ndarray] | None]:
    """Each AUV's offset parts over the window from step k0, and its law's steady distance along
    the window (what :func:`medusa_sim.output.verdict.classify` takes as ``expected_m``).

    Args:
        res: the run (the formation's: its laws, gammas and, navigating on CKFs, their estimates).
        k0: the window's first step.

    Returns:
        Per vehicle: (parts, (K - k0,) |steady distance| [m]); None for a vehicle without a law
        of the formation (a tracker, or another controller's vehicle) or a gamma series.
    """
    gamma = res.control.gamma
    out: list[tuple[OffsetParts, np.ndarray] | None] = [None] * len(res.vehicles)
    if gamma is None or res.controller != "formation" or len(res.t_s) - k0 < 2:
        return out
    auv = [j for j, v in enumerate(res.vehicles) if v.role is Role.AUV]
    fed_heading = res.mode is Mode.DYNAMIC and res.scenario.dynamics.pf_feedback == "heading"
    nav = _navigation_error(res, k0)
    current = res.current_ned[k0:, :2]
    for i, j in enumerate(auv):
        path = res.paths[j]
        speed = float(np.mean(res.surge_cmd_mps[k0:, j]))
        make = _law_maker(res, i, speed) if path is not None and speed > 0 else None
        if make is None:
            continue
        try:
            out[j] = _vehicle_parts(res, j, k0, path, speed, make, fed_heading, current, nav[i])
        except Exception:  # a law that cannot be evaluated off its run: that vehicle is judged on d alone
            out[j] = None
    return out


def _vehicle_parts(res: RunResult, j: int, k0: int, path: Path, speed: float, make: MakeLaw, fed_heading: bool,
                   current: np.ndarray, navigation_m: float) -> tuple[OffsetParts, np.ndarray]:
    """One AUV's :func:`offset_parts`."""
    gamma = res.control.gamma
    beta = 0.0
    if fed_heading:
        nu = res.nu_r_body[k0:, j]
        moving = nu[:, 0] > 0.1
        beta = float(np.mean(np.arctan2(nu[moving, 1], nu[moving, 0]))) if moving.any() else 0.0
    integral = has_integral_action(make, speed)
    s_all = gamma[k0:, j] * path.length
    picks = np.unique(np.linspace(0, len(s_all) - 1, WINDOW_POINTS).round().astype(int))
    with_slip, no_slip = [], []
    for k in picks:
        c_t, c_n = _components(path, float(s_all[k]), current[k])
        with_slip.append(steady_offset(make, path, float(s_all[k]), speed, c_t, c_n, beta))
        no_slip.append(steady_offset(make, path, float(s_all[k]), speed, c_t, c_n) if beta else with_slip[-1])
    a, b = _abs_series(with_slip), _abs_series(no_slip)
    mean_current = current.mean(axis=0)
    peak = [steady_offset(make, path, float(s), speed, *_components(path, float(s), mean_current), beta)
            for s in np.linspace(0.0, path.length, PATH_POINTS, endpoint=not path.closed)]
    # no steady state somewhere: no figure (NaN, null in metrics.json), and never converged
    steady_peak = math.nan if any(p is None for p in peak) else max(abs(p) for p in peak)
    held = all(v is not None for v in with_slip + no_slip)  # a steady state all along the window
    current_m = float(np.mean(b)) if held else math.nan
    sideslip_m = float(np.mean(a) - np.mean(b)) if held else math.nan
    if integral:
        a, b, steady_peak, current_m, sideslip_m = np.zeros_like(a), np.zeros_like(b), 0.0, 0.0, 0.0
    expected = np.interp(np.arange(len(s_all)), picks, a)
    parts = OffsetParts(current_m=current_m, current_mps=float(np.mean(np.hypot(*current.T))),
                        integral_action=integral, steady_peak_m=float(steady_peak),
                        sideslip_m=sideslip_m, navigation_m=navigation_m)
    return parts, expected


def _abs_series(values: list[float | None]) -> np.ndarray:
    """|values|, a point without a steady state as the largest search distance."""
    return np.array([STEADY_SEARCH_M if v is None else abs(v) for v in values])


def _navigation_error(res: RunResult, k0: int) -> list[float]:
    """Per AUV, the mean distance from the estimate it navigates on to the truth from step k0 [m]
    (0 navigating on the truth)."""
    from medusa_sim.output.metrics import filter_errors

    n_auv = sum(v.role is Role.AUV for v in res.vehicles)
    filters = res.scenario.formation.filters
    e = filter_errors(res, "ckf") if filters is not None and filters.navigate_on_ckf else None
    if e is None:
        return [0.0] * n_auv
    return [float(np.mean(e[k0:, i])) for i in range(n_auv)]
