"""One runner for both plants: the same controller objects on the kinematic or the MuJoCo plant.

Kinematic mode is :func:`controllers.formation.run` itself. Dynamic mode passes it a
:class:`DynamicBackend`: every vehicle is a MEDUSA in one MuJoCo scene (AUVs submerged, ASVs at
the surface), the controllers' speed and turn-rate (AUVs) or speed and heading (ASVs) commands go
through the inner loops at the control rate, held over the 100 Hz physics steps, and the
plant's state comes back as the controllers' measurements. Sensors (ranges, DVL) and the acoustic
channel are sampled by the controllers on their own periods, all seeded.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, replace

import numpy as np

from controllers.formation import FormationRun, FormationSetup, KinematicBackend, StepCommands
from controllers.formation import run as run_formation
from inner_loops.loops import LoopSettings
from medusa_sim.errors import ConfigError
from medusa_sim.vehicle.currents import ConstantCurrent, Current
from medusa_sim.vehicle.plant import MujocoPlant
from medusa_sim.vehicle.scene import VehicleSpec, build_scene
from medusa_sim.vehicle.thrusters import ThrusterFault, common_differential
from medusa_sim.vehicle.tracking import control_substeps, default_loops

MODES = ("kinematic", "dynamic")
#: Control period of the dynamic mode: the real vehicles' 10 Hz (SPEC 3) [s].
DYNAMIC_CONTROL_PERIOD_S = 0.1
#: Depth of the AUVs in the dynamic scene [m] (the planar model does not depend on it).
AUV_DEPTH_M = 4.0


class Progress:
    """A one-line progress bar on stderr for long runs (only when stderr is a terminal)."""

    def __init__(self, total_s: float, enabled: bool) -> None:
        self.total, self.enabled, self.last = total_s, enabled and sys.stderr.isatty(), -1

    def update(self, t_s: float) -> None:
        """Show the simulated time reached."""
        if not self.enabled:
            return
        pct = int(100 * t_s / self.total)
        if pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\r[{bar:<25}] {pct:3d}% {t_s:7.1f}/{self.total:.0f} s")
            sys.stderr.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            sys.stderr.write("\n")


class DynamicBackend:
    """All vehicles in one MuJoCo scene, driven through the inner loops.

    Attributes:
        plant: the MuJoCo plant (AUVs first, then ASVs).
        auv_loops, asv_loops: the inner loops of each group.
        thrust: (K, N, 2) delivered thrust per control step [N].
        nu_r: (K, N, 3) velocity through the water per control step.
        nu: (K, N, 3) body velocity over ground per control step.
        saturated: (K, N) a thruster at its limit.
        power_w: (K, N) propulsive power |tau_u u_r| + |tau_r r| [W].
    """

    def __init__(self, setup: FormationSetup, current: Current | None = None,
                 faults: tuple[ThrusterFault, ...] = (), progress: Progress | None = None) -> None:
        auv_names, asv_names = setup.vehicle_names()
        self.na, self.ns = len(auv_names), len(asv_names)
        specs = [VehicleSpec(n, "auv", AUV_DEPTH_M, tuple(p)) for n, p in zip(auv_names, setup.auv_starts, strict=True)]
        specs += [VehicleSpec(n, "asv", 0.0, tuple(p)) for n, p in zip(asv_names, setup.asv_starts, strict=True)]
        self.plant = MujocoPlant(build_scene(specs), current=current, faults=faults)
        dt, n_t = setup.grid()
        self.sub = control_substeps(dt, self.plant.dt)
        settings = LoopSettings(period_s=dt)
        self.auv_loops = default_loops(self.plant, settings, n=self.na)
        model, gains = self.auv_loops.model, self.auv_loops.gains
        self.asv_loops = default_loops(self.plant, settings, gains, n=self.ns) if self.ns else None
        self.setup, self.progress = setup, progress
        n = self.na + self.ns
        self.thrust = np.full((n_t, n, 2), np.nan)
        self.nu_r = np.full((n_t, n, 3), np.nan)
        self.nu = np.full((n_t, n, 3), np.nan)
        self.saturated = np.zeros((n_t, n), dtype=bool)
        self.power_w = np.full((n_t, n), np.nan)
        self.r_ref = np.full((n_t, n), np.nan)
        self.k = 0
        self._f_max = model.max_thrust_n
        self._arm = model.arm_m
        self._sample()

    def _sample(self) -> None:
        """Read the plant's pose and velocity through the water once per control instant (every
        reader until the next control step uses these)."""
        self._pose, self._nu_r = self.plant.pose_ned, self.plant.nu_r_body
        self._pose.flags.writeable = False

    @property
    def pose(self) -> np.ndarray:
        """(Na + Ns, 3) every vehicle's NED pose, AUVs first (this control instant's sample, read-only)."""
        return self._pose

    @property
    def auv_pose(self) -> np.ndarray:
        """(Na, 3) AUV NED poses (read-only view of this control instant's sample)."""
        return self._pose[: self.na]

    @property
    def asv_pose(self) -> np.ndarray:
        """(Ns, 3) ASV NED poses (the same)."""
        return self._pose[self.na:]

    def measured(self) -> tuple[np.ndarray, np.ndarray]:
        """What the controllers see: (x, y, course through the water) for every vehicle.

        The kinematic model's theta is the direction the vehicle moves through the water (Eq.
        2.24, no sideslip); a MEDUSA turning at 0.4 rad/s slips some 15 degrees, so its heading
        is not that direction. The controllers get psi + atan2(v_r, u_r) instead (the heading
        itself below 0.05 m/s, where the slip angle is undefined).
        """
        nu_r = self._nu_r
        slip = np.where(np.hypot(nu_r[:, 0], nu_r[:, 1]) > 0.05, np.arctan2(nu_r[:, 1], nu_r[:, 0]), 0.0)
        pose = self._pose.copy()
        pose[:, 2] += slip
        return pose[: self.na], pose[self.na:]

    def advance(self, t: float, cmd: StepCommands, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Inner loops once, then the physics steps of one control period."""
        p, s = self.plant, self.setup
        nu_r, pose = self._nu_r, self._pose
        w_auv = s.auv_limit.apply(cmd.auv_omega)
        thrust = np.empty((self.na + self.ns, 2))
        thrust[: self.na] = self.auv_loops.surge_yaw_rate(cmd.auv_speed, w_auv, nu_r[: self.na], t)
        if self.asv_loops is not None:
            thrust[self.na:] = self.asv_loops.surge_heading(cmd.asv_speed, cmd.asv_heading,
                                                            pose[self.na:, 2], nu_r[self.na:], t)
        k = self.k
        f = p.thrust_n
        self.nu_r[k], self.thrust[k], self.nu[k] = nu_r, f, p.nu_body
        self.saturated[k] = np.any(np.abs(thrust) >= self._f_max - 1e-9, axis=1)
        tau_u, tau_r = common_differential(f[:, 0], f[:, 1], self._arm)
        self.power_w[k] = np.abs(tau_u * nu_r[:, 0]) + np.abs(tau_r * nu_r[:, 2])
        self.r_ref[k, : self.na] = self.auv_loops.last_refs[1]
        if self.asv_loops is not None:
            self.r_ref[k, self.na:] = self.asv_loops.last_refs[1]
        p.command_thrust(thrust)
        for _ in range(self.sub):
            p.step()
        self.k += 1
        if self.progress is not None:
            self.progress.update(p.t_s)
        self._sample()
        ground = p.vel_ned[: self.na, :2]
        return ground - p.current.sample(p.t_s)[0], ground


@dataclass(frozen=True)
class RunResult:
    """A run of a scenario in one mode.

    Attributes:
        run: the controllers' time series (one row per control step).
        mode: "kinematic" or "dynamic".
        wall_s: wall-clock time of the simulation [s].
        dynamic: the dynamic backend's records (None in kinematic mode).
        current: the current the run used.
    """

    run: FormationRun
    mode: str
    wall_s: float
    dynamic: DynamicBackend | None
    current: Current

    @property
    def names(self) -> list[str]:
        """All vehicle names, AUVs first."""
        a, s = self.run.setup.vehicle_names()
        return a + s


def run_scenario(setup: FormationSetup, mode: str, current: Current | None = None,
                 faults: tuple[ThrusterFault, ...] = (), progress: bool = False) -> RunResult:
    """Run a scenario kinematic or dynamic.

    Args:
        setup: the scenario (dynamic mode runs its controllers at 10 Hz).
        mode: "kinematic" or "dynamic".
        current: a current (constant or Gauss-Markov); None for the setup's constant current.
        faults: thruster faults (dynamic mode only).
        progress: show a progress bar on a terminal.

    Returns:
        The result.

    Raises:
        ConfigError: an unknown mode, or faults in kinematic mode.
    """
    if mode not in MODES:
        raise ConfigError(f"mode = {mode!r}: expected one of {MODES}")
    if current is None:
        vc = setup.current_ned
        current = ConstantCurrent(math.hypot(*vc), math.atan2(vc[1], vc[0]))
    bar = Progress(setup.duration_s, progress)
    t0 = time.perf_counter()
    if mode == "kinematic":
        if faults:
            raise ConfigError("thruster faults apply to dynamic runs only")
        result = run_formation(setup, KinematicBackend(setup, current))
        dyn = None
    else:
        setup = replace(setup, dt=DYNAMIC_CONTROL_PERIOD_S)
        dyn = DynamicBackend(setup, current, faults, bar)
        result = run_formation(setup, dyn)
    bar.close()
    return RunResult(result, mode, time.perf_counter() - t0, dyn, current)
