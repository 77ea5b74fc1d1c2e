"""The one simulation loop: any controller on any plant, the simulator owning time.

Per control step k (t = k dt)::

    m   = plant.measure(k)            # sensors and navigation at t
    cmd = controller.step(t, m)       # the controller's commands for [t, t + dt)
    s   = plant.advance(cmd)          # inner loops and physics over one control period

and the step's record (the :class:`PlantStep`, the commands, the controller's telemetry and its
declared channels) is written into arrays allocated at the first step. The result,
:class:`RunResult`, is plain data: metrics, the Rerun log, the video and validate all read it,
whichever plant and controller made it.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from controllers.errors import ConfigError
from controllers.interface import (
    ChannelSpec,
    Commands,
    Controller,
    Measurements,
    VehicleInfo,
    check_channels,
    declared_channels,
    heading_rows,
)
from controllers.paths import Path
from medusa_sim.sim.control_record import ControlRecord

if TYPE_CHECKING:  # the scenario module builds on this one
    from medusa_sim.sim.scenario import Scenario


class Mode(StrEnum):
    """Which plant runs: the kinematic unicycle (Eq. 2.24) or the MuJoCo hulls."""

    KINEMATIC = "kinematic"
    DYNAMIC = "dynamic"

    @classmethod
    def parse(cls, mode: str | Mode) -> Mode:
        """The mode called ``mode``.

        Raises:
            ConfigError: naming the known modes.
        """
        try:
            return cls(mode)
        except ValueError:
            raise ConfigError(f"mode = {mode!r}: expected one of {[m.value for m in cls]}") from None


class PlantStep(NamedTuple):
    """What a plant reports of one control period (N vehicles). A plant reports None for what it
    does not have per step and fills it in :meth:`Plant.finish` from the records (the unicycle
    has no thrusters, and its body velocity follows from its commands and the current).

    Attributes:
        pose_ned: (N, 3) true pose at the period's start [m, m, rad].
        yaw_rate_ref_radps: (N,) the yaw rate the vehicle is asked for after saturation and, for
            heading-steered vehicles, the heading loop [rad/s] (kinematic: the applied turn rate).
        current_ned: (2,) the current at the period's start [m/s].
        nu_r_body: (N, 3) body velocity through the water u_r, v_r [m/s], r [rad/s] at the start
            (kinematic: the commanded speed, no sway, the applied turn rate).
        nu_body: (N, 3) body velocity over ground at the start.
        thrust_n: (N, 2) thrust delivered at the start, port and starboard [N] (NaN kinematic).
        saturated: (N,) a thruster commanded at its limit (False kinematic).
        power_w: (N,) propulsive power |tau_u u_r| + |tau_r r| [W] (NaN kinematic).
    """

    pose_ned: np.ndarray
    yaw_rate_ref_radps: np.ndarray
    current_ned: np.ndarray
    nu_r_body: np.ndarray | None = None
    nu_body: np.ndarray | None = None
    thrust_n: np.ndarray | None = None
    saturated: np.ndarray | None = None
    power_w: np.ndarray | None = None


class Plant(Protocol):
    """A plant the loop can drive (:class:`medusa_sim.sim.kinematic.KinematicAdapter`,
    :class:`medusa_sim.sim.dynamic.MujocoAdapter`).

    Attributes:
        vehicles: the vehicles, in row order.
        dt_s: the control period [s].
    """

    vehicles: tuple[VehicleInfo, ...]
    dt_s: float

    def measure(self, k: int) -> Measurements:
        """The measurements of control instant k (sensors sampled and their noise drawn here)."""

    def advance(self, commands: Commands) -> PlantStep:
        """Apply the commands over one control period; report the period's start and actuation."""

    def finish(self, series: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The run's (K, ...) series with every :class:`PlantStep` field the plant left None."""

    def close(self) -> None:
        """Release what stepping held (the MuJoCo plant's physics thread and a period left running
        on it when the run stopped early); the loop calls it when the run ends, however it ends."""


@dataclass(frozen=True)
class RunResult:
    """A finished run, as plain data (no live plant or controller inside).

    The plant's (K, ...) records ``pose_ned``, ``yaw_rate_ref_radps``, ``current_ned``,
    ``nu_r_body``, ``nu_body``, ``thrust_n``, ``saturated`` and ``power_w`` are those of
    :class:`PlantStep`, one row per control instant.

    Attributes:
        scenario: the scenario that was run (``medusa_sim.sim.scenario.Scenario``).
        mode: the plant.
        vehicles: the vehicles, in column order.
        paths: each vehicle's path (NED, fixed), or None (a tracker's circle moves: see
            ``control.frame_xy`` and ``scenario.formation.asv_paths()``).
        t_s: (K,) control instants [s].
        surge_cmd_mps, yaw_rate_cmd_radps, heading_cmd_rad: (K, N) the controller's commands.
        control: the controller's telemetry, one (K, ...) array per field of its ``telemetry``
            (:class:`~medusa_sim.sim.control_record.ControlRecord`; every field None for a
            controller without one).
        events: per-run tables the controller reports at the end (e.g. ``deliveries_auv``).
        channels: the telemetry channels the controller (or a plug-in law) declared, one (K, N)
            array each (NaN on the vehicles it has no value for), in declared order.
        channel_units: each channel's unit.
        wall_s: wall-clock time of the loop [s].
        controller: what drove the vehicles: "formation" (the thesis's layered controller), a
            plug-in's spec, or the class of a controller passed to ``simulate``.
    """

    scenario: Scenario
    mode: Mode
    vehicles: tuple[VehicleInfo, ...]
    paths: tuple[Path | None, ...]
    t_s: np.ndarray
    pose_ned: np.ndarray
    yaw_rate_ref_radps: np.ndarray
    current_ned: np.ndarray
    nu_r_body: np.ndarray
    nu_body: np.ndarray
    thrust_n: np.ndarray
    saturated: np.ndarray
    power_w: np.ndarray
    surge_cmd_mps: np.ndarray
    yaw_rate_cmd_radps: np.ndarray
    heading_cmd_rad: np.ndarray
    control: ControlRecord = field(default_factory=ControlRecord)
    events: dict[str, np.ndarray] = field(default_factory=dict)
    wall_s: float = math.nan
    controller: str = "formation"
    channels: dict[str, np.ndarray] = field(default_factory=dict)
    channel_units: dict[str, str] = field(default_factory=dict)

    def to_arrow(self):
        """The run as an Arrow table, trajectory.csv's columns and its channels'
        (:func:`medusa_sim.output.outputs.trajectory_arrow`)."""
        from medusa_sim.output.outputs import trajectory_arrow

        return trajectory_arrow(self)

    def to_pandas(self):
        """The run as a pandas DataFrame, trajectory.csv's columns (:meth:`to_arrow`'s table).

        Raises:
            ImportError: pandas is not installed (medusa-sim does not depend on it).
        """
        try:
            import pandas  # noqa: F401
        except ImportError:
            raise ImportError("RunResult.to_pandas() needs pandas, which medusa-sim does not install: "
                              "pip install pandas (or use to_arrow())") from None
        return self.to_arrow().to_pandas()

    @property
    def names(self) -> list[str]:
        """Vehicle names in column order."""
        return [v.name for v in self.vehicles]

    @property
    def dt_s(self) -> float:
        """Control period [s]."""
        return float(self.t_s[1] - self.t_s[0]) if len(self.t_s) > 1 else math.nan

    def settle_time(self, series: np.ndarray, threshold: float) -> float:
        """First time after which |series| stays below threshold everywhere (inf if never)."""
        bad = np.abs(series).reshape(len(self.t_s), -1).max(axis=1) >= threshold
        if not bad.any():
            return float(self.t_s[0])
        last = int(np.flatnonzero(bad)[-1])
        return math.inf if last == len(self.t_s) - 1 else float(self.t_s[last + 1])


#: Most memory a run's records may take [bytes]. Writing the outputs takes about as much again
#: on top of the ~0.45 GB the libraries take (measured: 10 000 s of dynamic cpf peaks at 0.50 GB,
#: 100 000 s of kinematic cpf, 0.67 GB of records, at 1.36 GB), so 4 GiB keeps a run within a
#: 16 GB machine.
MAX_RECORD_BYTES = 4 * 2**30


class _Budget:
    """The bytes the records of one run take, against MAX_RECORD_BYTES."""

    def __init__(self, n_steps: int, dt_s: float, limit: int = MAX_RECORD_BYTES) -> None:
        self.n_steps, self.dt_s, self.limit, self.per_step = n_steps, dt_s, limit, 0

    def take(self, per_step: int) -> None:
        """Add a recorder's bytes per step.

        Raises:
            ConfigError: the run's records would not fit, with the duration that would.
        """
        self.per_step += per_step
        need = self.per_step * self.n_steps
        if need > self.limit:
            fit = self.limit // self.per_step
            raise ConfigError(f"duration: {self.n_steps} control steps of {self.dt_s:g} s need {need / 1e9:.1f} GB "
                              f"of records ({self.per_step} bytes a step); at most {self.limit / 1e9:.1f} GB fit "
                              f"({fit} steps, {fit * self.dt_s:.0f} s)")


class _Recorder:
    """(K, ...) arrays, one per field of a NamedTuple record, allocated at the first write (a
    field None there is not recorded) once the budget has room for them, then written row by row."""

    def __init__(self, n_steps: int, budget: _Budget, names: tuple[str, ...] | None = None) -> None:
        self.n, self.budget, self.names = n_steps, budget, names
        self.series: dict[str, np.ndarray] = {}
        self._rows: list[tuple[int, np.ndarray]] | None = None

    def write(self, k: int, record: NamedTuple) -> None:
        if self._rows is None:
            values = [None if value is None else np.asarray(value) for value in record]
            self.budget.take(sum(v.nbytes for v in values if v is not None))
            allocated = [self._allocate(name, value) for name, value in
                         zip(self.names or record._fields, values, strict=True)]
            self._rows = [(i, rows) for i, rows in enumerate(allocated) if rows is not None]  # the recorded fields
        for i, rows in self._rows:
            rows[k] = record[i]

    def _allocate(self, name: str, value: np.ndarray | None) -> np.ndarray | None:
        if value is None:
            return None
        if value.dtype == np.bool_:
            fill = False
        elif np.issubdtype(value.dtype, np.integer):
            fill = 0  # counters (a row is always written before it is read)
        else:
            fill = math.nan
        rows = self.series[name] = np.full((self.n, *value.shape), fill, value.dtype)
        return rows


#: RunResult's names of the Commands fields.
COMMAND_SERIES = ("surge_cmd_mps", "yaw_rate_cmd_radps", "heading_cmd_rad")


class LoopRecords(NamedTuple):
    """What :func:`run_loop` recorded.

    Attributes:
        series: the plant's and the commands' (K, ...) series (RunResult's names).
        control: the controller's ``telemetry`` fields, (K, ...) each.
        channels: its declared channels, (K, N) each.
        channel_units: their units.
        wall_s: wall-clock time of the loop [s].
    """

    series: dict[str, np.ndarray]
    control: ControlRecord
    channels: dict[str, np.ndarray]
    channel_units: dict[str, str]
    wall_s: float


def controller_channels(controller: Controller, vehicles: tuple[VehicleInfo, ...],
                        owner: str = "controller") -> tuple[ChannelSpec, ...]:
    """The telemetry channels a (reset) controller declares (its ``channels``; none without one).

    Raises:
        ConfigError: a malformed declaration, or a name of trajectory.csv's own columns.
    """
    from medusa_sim.output.metrics import TRAJECTORY_COLUMNS  # the columns a channel may not replace

    return declared_channels(getattr(controller, "channels", ()), owner, [v.name for v in vehicles],
                             frozenset(TRAJECTORY_COLUMNS))


def run_loop(plant: Plant, controller: Controller, n_steps: int, progress=None,
             owner: str = "controller") -> LoopRecords:
    """Run the controller on the plant for n_steps control periods.

    Args:
        plant: the plant, at its start state.
        controller: the controller (reset here from the first measurements).
        n_steps: number of control steps.
        progress: an object with ``update(t_s)``, or None.
        owner: how messages about the controller's channels name it.

    Returns:
        The records.

    Raises:
        ConfigError: a command of the wrong shape or not finite, or a channel value undeclared,
            missing or not finite, naming the vehicle, the channel and the time; or records that
            would take more than MAX_RECORD_BYTES (at the first step).
    """
    dt = plant.dt_s
    vehicles = plant.vehicles
    steered_by_heading = heading_rows(vehicles)
    wall = time.perf_counter()
    budget = _Budget(n_steps, dt)
    plant_rec, ctl_rec = _Recorder(n_steps, budget), _Recorder(n_steps, budget)
    cmd_rec = _Recorder(n_steps, budget, COMMAND_SERIES)
    try:
        first = plant.measure(0)
        controller.reset(vehicles, dt, first)
        specs = controller_channels(controller, vehicles, owner)
        chan_rec = _Recorder(n_steps, budget, tuple(c.name for c in specs))
        m = first
        for k in range(n_steps):
            t = k * dt
            if k > 0:
                m = plant.measure(k)
            cmd = controller.step(t, m)
            cmd.check(vehicles, t, steered_by_heading)
            cmd_rec.write(k, cmd[:3])
            if specs or cmd.channels is not None:
                chan_rec.write(k, check_channels(cmd.channels, specs, vehicles, t, owner))
            telemetry = getattr(controller, "telemetry", None)
            if telemetry is not None:
                ctl_rec.write(k, telemetry)
            plant_rec.write(k, plant.advance(cmd))
            if progress is not None:
                progress.update(t + dt)
    except BaseException:
        with contextlib.suppress(Exception):  # the run's own error is the one to report
            plant.close()
        raise
    plant.close()
    wall = time.perf_counter() - wall
    return LoopRecords(plant.finish({**plant_rec.series, **cmd_rec.series}), ControlRecord.from_series(ctl_rec.series),
                       chan_rec.series, {c.name: c.unit for c in specs}, wall)
