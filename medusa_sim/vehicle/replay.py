"""Open-loop replay: thruster commands over time in, one vehicle's trajectory out.

This is how a user checks the model against a logged field trial: feed the trial's thruster
commands, compare the trajectory.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from medusa_sim.errors import ConfigError
from medusa_sim.vehicle.currents import Current
from medusa_sim.vehicle.plant import MujocoPlant
from medusa_sim.vehicle.scene import VehicleSpec, build_scene

COMMAND_COLUMNS = {
    "n": ("t_s", "thrust_port_n", "thrust_stbd_n"),
    "pct": ("t_s", "port_pct", "stbd_pct"),
}
TRAJECTORY_COLUMNS = ("t_s", "x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_radps",
                      "thrust_port_n", "thrust_stbd_n")


@dataclass(frozen=True)
class CommandTable:
    """Thruster commands, each held until the next row.

    Attributes:
        t_s: (K,) strictly increasing times, the first >= 0 [s].
        values: (K, 2) port and starboard commands, in ``unit``.
        unit: "n" (newtons) or "pct" (percent).
    """

    t_s: np.ndarray
    values: np.ndarray
    unit: str


@dataclass(frozen=True)
class Trajectory:
    """One row per physics step, the columns of :data:`TRAJECTORY_COLUMNS`.

    Attributes:
        table: (K, 9) float array.
    """

    table: np.ndarray

    def column(self, name: str) -> np.ndarray:
        """One column by name."""
        return self.table[:, TRAJECTORY_COLUMNS.index(name)]


def read_commands(path: str | os.PathLike) -> CommandTable:
    """Read and validate a command CSV.

    Args:
        path: CSV with a header of either ``t_s, thrust_port_n, thrust_stbd_n`` or
            ``t_s, port_pct, stbd_pct`` (extra columns are ignored).

    Returns:
        The validated table.

    Raises:
        ConfigError: missing file or columns, a non-numeric or non-finite value, or times that
            are negative or not strictly increasing; the message names the row and column.
    """
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read commands ({exc.strerror})") from exc
    if not rows:
        raise ConfigError(f"{path}: empty file, expected a header row")
    header = [h.strip() for h in rows[0]]
    unit = next((u for u, cols in COMMAND_COLUMNS.items() if set(cols[1:]) <= set(header)), None)
    if unit is None or "t_s" not in header:
        raise ConfigError(
            f"{path}: missing columns; header is {header}, expected "
            f"{list(COMMAND_COLUMNS['n'])} or {list(COMMAND_COLUMNS['pct'])}")
    idx = [header.index(c) for c in COMMAND_COLUMNS[unit]]
    body = [r for r in rows[1:] if any(cell.strip() for cell in r)]
    if not body:
        raise ConfigError(f"{path}: no command rows after the header")
    data = np.empty((len(body), 3))
    for i, row in enumerate(body):
        for j, col in enumerate(idx):
            name = COMMAND_COLUMNS[unit][j]
            try:
                value = float(row[col])
            except (IndexError, ValueError):
                raise ConfigError(f"{path}: row {i + 2}, column {name}: not a number") from None
            if not math.isfinite(value):
                raise ConfigError(f"{path}: row {i + 2}, column {name} = {value}: not finite")
            data[i, j] = value
    t = data[:, 0]
    if t[0] < 0.0:
        raise ConfigError(f"{path}: row 2, column t_s = {t[0]}: times must be >= 0")
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        r = int(bad[0]) + 3
        raise ConfigError(f"{path}: row {r}, column t_s = {t[bad[0] + 1]}: time is not increasing")
    return CommandTable(t.copy(), data[:, 1:].copy(), unit)


def replay(
    commands: CommandTable,
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    initial_nu: tuple[float, float, float] = (0.0, 0.0, 0.0),
    current: Current | None = None,
    spec: VehicleSpec | None = None,
    timestep_s: float | None = None,
) -> Trajectory:
    """Simulate one vehicle from t = 0 to the last command time.

    Args:
        commands: the thruster commands (zero before the first row).
        initial_pose: NED x, y [m], psi [rad].
        initial_nu: body u, v [m/s], r [rad/s].
        current: current field; None for still water.
        spec: the vehicle (its start pose and velocity are replaced by the initial state);
            None for a default MEDUSA ASV.
        timestep_s: physics step [s]; None keeps the scene's.

    Returns:
        The trajectory, one row per physics step including t = 0.
    """
    base = spec if spec is not None else VehicleSpec("medusa")
    spec = replace(base, start_pose=tuple(initial_pose), start_velocity=tuple(initial_nu))
    plant = MujocoPlant(build_scene([spec], timestep_s=timestep_s), current=current)
    dt = plant.dt
    n_steps = int(math.ceil(commands.t_s[-1] / dt - 1e-9))
    out = np.empty((n_steps + 1, len(TRAJECTORY_COLUMNS)))
    send = plant.command_thrust if commands.unit == "n" else plant.command_percent
    j, n_cmd = 0, len(commands.t_s)
    _record(plant, out[0])
    for k in range(n_steps):
        t_next = (k + 1) * dt
        while j < n_cmd and commands.t_s[j] < t_next - 1e-12:
            send(commands.values[j][None, :], at_s=max(float(commands.t_s[j]), plant.t_s))
            j += 1
        plant.step()
        _record(plant, out[k + 1])
    return Trajectory(out)


def _record(plant: MujocoPlant, row: np.ndarray) -> None:
    row[0] = plant.t_s
    row[1:4] = plant.pose_ned[0]
    row[4:7] = plant.nu_body[0]
    row[7:9] = plant.thrust_n[0]


def write_trajectory(path: str | os.PathLike, traj: Trajectory) -> Path:
    """Write a trajectory CSV, all or nothing (:func:`medusa_sim.output.outputs.write_atomically`).

    Args:
        path: output file; its directory is created if needed.
        traj: the trajectory.

    Returns:
        The path written.

    Raises:
        ConfigError: the directory cannot be created or written.
    """
    from medusa_sim.output.outputs import write_atomically

    path = Path(path)

    def write(p: Path) -> None:
        with p.open("w", newline="") as fh:
            fh.write(",".join(TRAJECTORY_COLUMNS) + "\n")
            np.savetxt(fh, traj.table, delimiter=",", fmt="%.12g")

    write_atomically(path.parent, {path.name: write})
    return path
