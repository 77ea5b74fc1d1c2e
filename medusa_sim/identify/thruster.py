"""The thruster's lag and transport delay, from logged commands and delivered thrusts.

Model (docs/thesis.md, "The vehicle"; :mod:`medusa_sim.vehicle.thrusters`): the command, held between log rows
and after the static map, reaches the propeller ``delay`` later and the delivered force follows
it through a first-order lag, F_dot = p (F_cmd(t - delay) - F). On a uniform log step h, with
delay = (j + phi) h, this is exactly the recursion

    F_{k+1} = e^{-p h} F_k + (e^{-p (1 - phi) h} - e^{-p h}) c_{k-j-1} + (1 - e^{-p (1 - phi) h}) c_{k-j},

a first-order filter (``scipy.signal.lfilter``) of the shifted commands. The delay is found on a
coarse grid and refined, the pole by a bounded scalar search for each delay; standard
errors come from the Gauss-Newton approximation with a central-difference Jacobian.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import optimize, signal

from medusa_sim.errors import ConfigError
from medusa_sim.identify.logs import VehicleLog, median_step
from medusa_sim.vehicle.params import ThrusterParams
from medusa_sim.vehicle.thrusters import percent_to_thrust

#: Delays searched [s].
MAX_DELAY_S = 1.5
#: The delay's coarse grid [s] (at least the log's step), refined around its best point.
DELAY_GRID_S = 0.02
#: Poles searched [rad/s].
POLE_RANGE_RADPS = (0.2, 200.0)
#: A log step may vary by this fraction and still count as uniform.
STEP_TOLERANCE = 1e-3


@dataclass(frozen=True)
class ThrusterFit:
    """The identified lag and delay.

    Attributes:
        lag_pole_radps: pole p of the lag [rad/s], and its standard error.
        delay_s: transport delay [s], and its standard error.
        rms_n: RMS of delivered thrust minus the model's [N].
    """

    lag_pole_radps: float
    lag_pole_stderr: float
    delay_s: float
    delay_stderr: float
    rms_n: float


def _commands_n(log: VehicleLog, thruster: ThrusterParams) -> np.ndarray:
    if log.command_unit == "pct":
        return percent_to_thrust(log.commands, thruster)
    return log.commands


def _response(cmd: np.ndarray, f0: np.ndarray, step_s: float, pole: float, delay_s: float) -> np.ndarray:
    """Delivered thrust at the log's rows for these commands (the recursion above)."""
    j = int(math.floor(delay_s / step_s + 1e-12))
    phi = delay_s / step_s - j
    pad = np.concatenate([np.repeat(cmd[:1], j + 1, axis=0), cmd])  # the first command held before
    n = len(cmd)
    earlier, later = pad[0:n - 1], pad[1:n]  # c_{k-j-1} and c_{k-j}, k = 0..n-2
    a = math.exp(-pole * step_s)
    rest = math.exp(-pole * (1.0 - phi) * step_s)
    drive = (rest - a) * earlier + (1.0 - rest) * later
    out = np.empty_like(cmd)
    out[0] = f0
    out[1:] = signal.lfilter([1.0], [1.0, -a], drive, axis=0, zi=(a * f0)[None, :])[0]
    return out


def with_model_impulse(log: VehicleLog, thruster: ThrusterParams, fit: ThrusterFit) -> VehicleLog:
    """The log with the thrust impulse between its rows from the identified lag and delay.

    Over each row interval the delayed command switches once, at phi h (see the module
    docstring); from the logged thrust at the interval's start the lag's response integrates in
    closed form. The fit then reads the thrust inside an interval from the model instead of a
    straight line between rows, which at 10 Hz biased the added masses by 0.7 % (6 standard errors).

    Args:
        log: a gap-free log with commands and a uniform step.
        thruster: the static map (for percent commands).
        fit: the identified lag and delay.

    Returns:
        The log with ``impulse_n_s`` set.
    """
    cmd, h = _commands_n(log, thruster), median_step(log)
    p, delay = fit.lag_pole_radps, fit.delay_s
    j = int(math.floor(delay / h + 1e-12))
    phi = delay / h - j
    pad = np.concatenate([np.repeat(cmd[:1], j + 1, axis=0), cmd])
    n = len(cmd)
    c1, c2, f_k = pad[0:n - 1], pad[1:n], log.thrust_n[:-1]
    first, second = phi * h, (1.0 - phi) * h
    f_switch = c1 + (f_k - c1) * math.exp(-p * first)
    area = (c1 * first + (f_k - c1) * (1.0 - math.exp(-p * first)) / p
            + c2 * second + (f_switch - c2) * (1.0 - math.exp(-p * second)) / p)
    return replace(log, impulse_n_s=np.concatenate([np.zeros((1, 2)), np.cumsum(area, axis=0)]))


def _residual(pieces: list[tuple[np.ndarray, np.ndarray, float]], pole: float, delay_s: float) -> np.ndarray:
    return np.concatenate([(_response(c, f[0], h, pole, delay_s) - f).ravel() for c, f, h in pieces])


def fit_thruster(logs: list[VehicleLog], thruster: ThrusterParams) -> ThrusterFit:
    """Identify the lag's pole and the delay from gap-free logs with commands.

    Args:
        logs: gap-free pieces with ``commands``.
        thruster: the static map (for percent commands).

    Returns:
        The estimates.

    Raises:
        ConfigError: a log without commands or with a non-uniform step.
    """
    pieces = []
    for log in logs:
        if log.commands is None:
            raise ConfigError(f"{log.name}: no command columns; the lag and delay need them in every log")
        h = median_step(log)
        if np.max(np.abs(np.diff(log.t_s) - h)) > STEP_TOLERANCE * h:
            raise ConfigError(f"{log.name}: the log's step varies (median {h:g} s); the lag and delay need a "
                              "uniform step")
        pieces.append((_commands_n(log, thruster), log.thrust_n, h))
    step = min(h for _, _, h in pieces)

    def best_pole(delay: float) -> tuple[float, float]:
        res = optimize.minimize_scalar(
            lambda lp: float(np.sum(_residual(pieces, math.exp(lp), delay) ** 2)),
            bounds=tuple(math.log(b) for b in POLE_RANGE_RADPS), method="bounded", options={"xatol": 1e-6})
        return math.exp(res.x), float(res.fun)

    grid = np.arange(0.0, MAX_DELAY_S + 1e-9, max(step, DELAY_GRID_S))
    costs = [best_pole(d)[1] for d in grid]
    k = int(np.argmin(costs))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    refined = optimize.minimize_scalar(lambda d: best_pole(d)[1], bounds=(lo, hi), method="bounded",
                                       options={"xatol": 1e-6})
    delay = float(refined.x)
    pole, sse = best_pole(delay)
    jac = np.column_stack([
        (_residual(pieces, pole * (1 + 1e-6), delay) - _residual(pieces, pole * (1 - 1e-6), delay)) / (2e-6 * pole),
        (_residual(pieces, pole, delay + 1e-6) - _residual(pieces, pole, max(delay - 1e-6, 0.0)))
        / (delay + 1e-6 - max(delay - 1e-6, 0.0)),
    ])
    n = jac.shape[0]
    s2 = sse / max(n - 2, 1)
    cov = np.linalg.pinv(jac.T @ jac) * s2
    return ThrusterFit(pole, math.sqrt(max(cov[0, 0], 0.0)), delay, math.sqrt(max(cov[1, 1], 0.0)),
                       math.sqrt(sse / n))
