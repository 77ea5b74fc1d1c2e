"""Open-loop replay: thruster commands over time in, one vehicle's trajectory out.

This is how a user checks the model against a logged field trial: feed the trial's thruster
commands, compare the trajectory.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from medusa_sim.errors import ConfigError
from medusa_sim.files import number_cell, read_csv
from medusa_sim.vehicle.currents import Current
from medusa_sim.vehicle.plant import MujocoPlant
from medusa_sim.vehicle.scene import VehicleSpec, build_scene
from medusa_sim.vehicle.thrusters import command_to_thrust

COMMAND_COLUMNS = {
    "n": ("t_s", "thrust_port_n", "thrust_stbd_n"),
    "pct": ("t_s", "port_pct", "stbd_pct"),
}
TRAJECTORY_COLUMNS = ("t_s", "x_m", "y_m", "psi_rad", "u_mps", "v_mps", "r_radps",
                      "thrust_port_n", "thrust_stbd_n", "cmd_port_n", "cmd_stbd_n")
#: Largest physics step a replay takes [s]. Measured on examples/turn_in_current.csv (100 s,
#: 0.2 m/s current towards 60 deg) against a 1 ms replay: 2e-8 m / 3e-9 rad at 0.01 s, 6e-8 m at
#: 0.02 s, 2.3e-6 m / 5e-7 rad at 0.05 s (RK4 integrates the whole model, fourth order). The bound
#: is the thruster lag's (tau 0.14 s, integrated by RK4), which diverges beyond 2.78 tau = 0.39 s
#: and overshoots the thrust limit well before; below the bound the lag's RK4 step is a convex
#: blend of the old thrust and the command, so delivered thrust never exceeds the limit.
MAX_TIMESTEP_S = 0.05
#: Smallest physics step [s] (below it the step count, not accuracy, is what grows).
MIN_TIMESTEP_S = 1e-4
#: Most physics steps one replay records (the trajectory is held in memory: 11 floats a step).
MAX_REPLAY_STEPS = 2_500_000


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
    """One row per physics step, the columns of :data:`TRAJECTORY_COLUMNS`: time, NED pose,
    body velocity over the ground, the delivered thrusts, and the commanded ones (the last
    command issued, after the static map, before the delay and the lag).

    Attributes:
        table: (K, 11) float array.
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
    header, body = read_csv(path, "commands")
    unit = next((u for u, cols in COMMAND_COLUMNS.items() if set(cols[1:]) <= set(header)), None)
    if unit is None or "t_s" not in header:
        raise ConfigError(
            f"{path}: missing columns; header is {header}, expected "
            f"{list(COMMAND_COLUMNS['n'])} or {list(COMMAND_COLUMNS['pct'])}")
    idx = [header.index(c) for c in COMMAND_COLUMNS[unit]]
    if not body:
        raise ConfigError(f"{path}: no command rows after the header")
    data = np.empty((len(body), 3))
    for i, (row_no, row) in enumerate(body):
        for j, (name, col) in enumerate(zip(COMMAND_COLUMNS[unit], idx, strict=True)):
            data[i, j] = number_cell(path, row_no, name, row[col].strip() if col < len(row) else "")
    t = data[:, 0]
    if t[0] < 0.0:
        raise ConfigError(f"{path}: row {body[0][0]}, column t_s = {t[0]}: times must be >= 0")
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        r = body[int(bad[0]) + 1][0]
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

    Raises:
        ConfigError: a timestep outside [MIN_TIMESTEP_S, MAX_TIMESTEP_S], or more than
            MAX_REPLAY_STEPS steps.
    """
    if timestep_s is not None and not MIN_TIMESTEP_S <= timestep_s <= MAX_TIMESTEP_S:
        raise ConfigError(f"--timestep = {timestep_s} s: expected {MIN_TIMESTEP_S} to {MAX_TIMESTEP_S} s (above it "
                          "the replay loses accuracy and the thruster lag's integration diverges)")
    base = spec if spec is not None else VehicleSpec("medusa")
    spec = replace(base, start_pose=tuple(initial_pose), start_velocity=tuple(initial_nu))
    plant = MujocoPlant(build_scene([spec], timestep_s=timestep_s), current=current)
    dt = plant.dt
    steps = commands.t_s[-1] / dt  # a float: a last time of 1e308 s has no integer step count
    if steps > MAX_REPLAY_STEPS:
        raise ConfigError(f"replay: the commands last {commands.t_s[-1]:g} s, more than {MAX_REPLAY_STEPS} physics "
                          f"steps of {dt:g} s; at most {MAX_REPLAY_STEPS * dt:g} s fit in memory")
    n_steps = math.ceil(steps - 1e-9)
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
    in_force = np.searchsorted(commands.t_s, out[:, 0] + 1e-9, side="right") - 1  # the last issued by then
    held = np.where(in_force[:, None] >= 0, commands.values[np.maximum(in_force, 0)], 0.0)
    out[:, 9:11] = command_to_thrust(held, commands.unit, spec.thruster)
    return Trajectory(out)


def _record(plant: MujocoPlant, row: np.ndarray) -> None:
    row[0] = plant.t_s
    row[1:4] = plant.pose_ned[0]
    row[4:7] = plant.nu_body[0]
    row[7:9] = plant.thrust_n[0]


def check_output_file(path: str | os.PathLike) -> Path:
    """The trajectory CSV's path, checked before a replay runs.

    Raises:
        ConfigError: an empty name, an existing folder, or a folder that cannot be written.
    """
    from medusa_sim.output.outputs import check_writable

    if not str(path).strip():
        raise ConfigError("--out '': give the trajectory CSV's file name")
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"--out {path}: is a folder; give the trajectory CSV's file name")
    check_writable(path.parent)
    return path


def write_trajectory(path: str | os.PathLike, traj: Trajectory) -> Path:
    """Write a trajectory CSV, all or nothing (:func:`medusa_sim.output.outputs.staged_folder`).

    Args:
        path: output file; its directory is created if needed.
        traj: the trajectory.

    Returns:
        The path written.

    Raises:
        ConfigError: the directory cannot be created or written.
    """
    from medusa_sim.output.outputs import staged_folder

    path = check_output_file(path)
    with staged_folder(path.parent, replace_all=False) as stage, (stage / path.name).open("w", newline="") as fh:
        fh.write(",".join(TRAJECTORY_COLUMNS) + "\n")
        np.savetxt(fh, traj.table, delimiter=",", fmt="%.12g")
    return path
