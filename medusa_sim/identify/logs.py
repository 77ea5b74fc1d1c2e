"""Vehicle logs for identification: reading, checking, resampling and cutting into segments.

A log has the columns of ``replay``'s output (:data:`medusa_sim.vehicle.replay.TRAJECTORY_COLUMNS`):
time, NED pose, body velocity over the ground and the delivered thrusts (:data:`LOG_COLUMNS`, all
required), and optionally the commands, ``cmd_port_n, cmd_stbd_n`` (after the static thruster
map; ``replay`` writes them) or ``port_pct, stbd_pct``; with commands the thruster's lag and
delay are identified too. Extra columns are ignored.

What a log may and may not hold:

- an empty ``x_m`` / ``y_m`` cell is a GPS dropout: that sample's position is left out of the fit;
- a gap in time (a step over :data:`GAP_FACTOR` times the median step) cuts the log there;
- any other empty, non-numeric or non-finite cell, and a time that repeats or goes back, is an
  error naming the file, the row and the column.
"""

from __future__ import annotations

import itertools
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from medusa_sim.errors import ConfigError
from medusa_sim.files import number_cell, read_csv
from medusa_sim.vehicle.replay import TRAJECTORY_COLUMNS

#: The required columns: time, pose, velocity, delivered thrust.
LOG_COLUMNS = TRAJECTORY_COLUMNS[:9]

#: The measured channels, in the fit's state order.
STATE_COLUMNS = ("x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_radps")
#: Optional command columns: newtons after the static map, or percent.
COMMAND_COLUMNS = {"n": ("cmd_port_n", "cmd_stbd_n"), "pct": ("port_pct", "stbd_pct")}
#: Cells that may be empty: the GPS position (a dropout).
DROPOUT_COLUMNS = ("x_m", "y_m")
#: A time step longer than this many median steps cuts the log (a logging gap).
GAP_FACTOR = 2.5


@dataclass(frozen=True)
class VehicleLog:
    """One log, checked.

    Attributes:
        name: the file's name (for messages and reports).
        t_s: (K,) strictly increasing times [s].
        states: (K, 6) x, y [m], psi [rad] (unwrapped), u, v [m/s], r [rad/s]; NaN where a
            GPS dropout left the position out.
        thrust_n: (K, 2) delivered port and starboard thrust [N].
        commands: (K, 2) the commands, or None.
        command_unit: "n" or "pct" (None without commands).
        impulse_n_s: (K, 2) the thrust's time integral from the first row [N s], from the
            identified thruster model (:func:`medusa_sim.identify.thruster.with_model_impulse`);
            None: the trapezoid of the logged rows.
    """

    name: str
    t_s: np.ndarray
    states: np.ndarray
    thrust_n: np.ndarray
    commands: np.ndarray | None = None
    command_unit: str | None = None
    impulse_n_s: np.ndarray | None = None

    @property
    def dropouts(self) -> int:
        """Samples without a position."""
        return int(np.isnan(self.states[:, 0]).sum())

    def window(self, t0_s: float, t1_s: float) -> VehicleLog:
        """The rows with t0 <= t < t1."""
        return self._rows((self.t_s >= t0_s) & (self.t_s < t1_s))

    def _rows(self, rows) -> VehicleLog:
        cmd = None if self.commands is None else self.commands[rows]
        impulse = None if self.impulse_n_s is None else self.impulse_n_s[rows]
        return VehicleLog(self.name, self.t_s[rows], self.states[rows], self.thrust_n[rows], cmd, self.command_unit,
                          impulse)


def read_log(path: str | os.PathLike) -> VehicleLog:
    """Read and check a log (see the module docstring).

    Raises:
        ConfigError: unreadable file, missing column, bad cell or bad time, naming the row
            (as a spreadsheet counts them: the header is row 1) and the column.
    """
    path = Path(path)
    header, body = read_csv(path, "the log")
    missing = [c for c in LOG_COLUMNS if c not in header]
    if missing:
        raise ConfigError(f"{path}: missing column(s) {missing}; a log has {list(LOG_COLUMNS)}")
    unit = next((u for u, cols in COMMAND_COLUMNS.items() if set(cols) <= set(header)), None)
    wanted = list(LOG_COLUMNS) + (list(COMMAND_COLUMNS[unit]) if unit else [])
    if len(body) < 2:
        raise ConfigError(f"{path}: fewer than two rows of data after the header")
    data = np.empty((len(body), len(wanted)))
    for k, (row_no, row) in enumerate(body):
        for j, name in enumerate(wanted):
            data[k, j] = _cell(path, row_no, name, row, header.index(name))
    t = data[:, 0]
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        row_no = body[int(bad[0]) + 1][0]
        raise ConfigError(f"{path}: row {row_no}, column t_s = {t[bad[0] + 1]:g}: time is not increasing "
                          f"(row {body[int(bad[0])][0]} has {t[bad[0]]:g}); repeated time stamps are not allowed")
    states = data[:, 1:7].copy()
    states[:, 2] = np.unwrap(states[:, 2])
    commands = data[:, 9:11].copy() if unit else None
    return VehicleLog(path.name, t.copy(), states, data[:, 7:9].copy(), commands, unit)


def _cell(path: Path, row_no: int, name: str, row: list[str], col: int) -> float:
    text = row[col].strip() if col < len(row) else ""
    if not text:
        if name in DROPOUT_COLUMNS:
            return math.nan
        raise ConfigError(f"{path}: row {row_no}, column {name}: empty (only x_m and y_m may be, a GPS dropout)")
    return number_cell(path, row_no, name, text)


@dataclass(frozen=True)
class Node:
    """A stretch of log between two shooting nodes, sampled at the fit's period.

    Attributes:
        log: the log's name.
        t_s: (K + 1,) sample times [s]; the last is the next node's first.
        states: (K + 1, 6) measured states (NaN: not measured).
        thrust_n: (K, 3, 2) the thrust RK4 reads at the start, middle and end of each interval
            [N]: the logged ones at the ends, and in the middle the value whose Simpson weight
            (RK4's) gives the interval its impulse: the identified thruster model's when the
            log has commands (``VehicleLog.impulse_n_s``), else the trapezoid of the log's own
            rows. An interpolated middle missed the kink where a command step reaches the
            thruster inside an interval and biased the added masses by 0.3 % (2.5 standard
            errors) in the identification test; a 10 Hz log without commands has no rows
            inside an interval, and its straight line biases them by some 0.7 %.
        continues: whether the trajectory runs on from the previous node (same segment).
    """

    log: str
    t_s: np.ndarray
    states: np.ndarray
    thrust_n: np.ndarray
    continues: bool

    @property
    def n_intervals(self) -> int:
        """K, the number of sample intervals."""
        return len(self.t_s) - 1


def median_step(log: VehicleLog) -> float:
    """The log's median time step [s]."""
    return float(np.median(np.diff(log.t_s)))


def pieces(log: VehicleLog) -> list[VehicleLog]:
    """The log cut at its gaps (steps over GAP_FACTOR median steps)."""
    dt = np.diff(log.t_s)
    cuts = np.flatnonzero(dt > GAP_FACTOR * np.median(dt)) + 1
    bounds = [0, *cuts.tolist(), len(log.t_s)]
    return [log._rows(slice(a, b)) for a, b in itertools.pairwise(bounds)]


def fit_rows(log: VehicleLog, period_s: float) -> np.ndarray:
    """The rows a fit at ``period_s`` reads: every one, or every n-th when the log is faster."""
    return np.arange(0, len(log.t_s), max(1, round(period_s / median_step(log))))


def thrust_impulse(log: VehicleLog) -> np.ndarray:
    """(K, 2) the thrust's time integral from the first row [N s]: the thruster model's
    (``impulse_n_s``) when set, else the trapezoid of the logged rows."""
    if log.impulse_n_s is not None:
        return log.impulse_n_s
    return np.concatenate([np.zeros((1, 2)), np.cumsum(0.5 * (log.thrust_n[1:] + log.thrust_n[:-1])
                                                       * np.diff(log.t_s)[:, None], axis=0)])


def nodes(log: VehicleLog, period_s: float, intervals: int, per_segment: int) -> list[Node]:
    """Cut a gap-free log into shooting nodes of ``intervals`` sample intervals (the last one may
    be shorter), sampled every ``period_s`` (the log's own rows, every n-th when the log is
    faster), grouped into segments of ``per_segment`` nodes along which the trajectory is one.

    Args:
        log: a piece of log without gaps (:func:`pieces`).
        period_s: the fit's sample period [s] (at least the log's step).
        intervals: sample intervals per node.
        per_segment: nodes per segment.

    Returns:
        The nodes in time order.
    """
    rows = fit_rows(log, period_s)
    impulse = thrust_impulse(log)
    out = []
    for n, start in enumerate(range(0, len(rows) - 1, intervals)):
        idx = rows[start:start + intervals + 1]
        t = log.t_s[idx]
        f_a, f_b = log.thrust_n[idx[:-1]], log.thrust_n[idx[1:]]
        mean = (impulse[idx[1:]] - impulse[idx[:-1]]) / np.diff(t)[:, None]
        thrust = np.stack([f_a, (6.0 * mean - f_a - f_b) / 4.0, f_b], axis=1)
        out.append(Node(log.name, t, log.states[idx], thrust, n % per_segment != 0))
    return out
