"""The MuJoCo plant behind the simulation loop: MEDUSA hulls driven through their inner loops.

Every vehicle is a MEDUSA in one MuJoCo scene (AUVs submerged, ASVs at the surface). Each
control period the commands go through the inner loops (surge and yaw rate, or surge and heading,
per the vehicle's :class:`controllers.interface.Steering`), the resulting thrusts are held over
the physics steps, and the vehicles' sensors are read from MuJoCo's ``sensordata``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from controllers.angles import wrap
from controllers.errors import ConfigError
from controllers.interface import Commands, Measurements, Role, Steering, VehicleInfo
from controllers.kinematics import TurnRateLimit
from inner_loops.design import LoopGains, design
from inner_loops.loops import LoopSettings
from inner_loops.model import LoopModel
from inner_loops.predictor import PosePredictor
from medusa_sim.sim.loop import PlantStep
from medusa_sim.sim.sensors import SensorSuite, SensorTruth
from medusa_sim.vehicle.currents import Current
from medusa_sim.vehicle.frames import body_to_ned_velocity
from medusa_sim.vehicle.plant import MujocoPlant, row_index
from medusa_sim.vehicle.scene import VehicleSpec, build_scene
from medusa_sim.vehicle.thrusters import ThrusterFault, common_differential
from medusa_sim.vehicle.tracking import control_substeps, default_loops, loop_model
from medusa_sim.vehicle.vehicle_file import VehicleFile

#: Control period of the dynamic mode: the real vehicles' 10 Hz (SPEC 3) [s].
DYNAMIC_CONTROL_PERIOD_S = 0.1
#: Depth of the AUVs in the dynamic scene [m] (the planar model does not depend on it).
AUV_DEPTH_M = 4.0
#: Below this speed through the water the sideslip is undefined and the course is the heading [m/s].
COURSE_MIN_SPEED_MPS = 0.05


class PFFeedback(StrEnum):
    """The angle the controllers are fed as the vehicle's theta in dynamic runs.

    ``heading``: the hull's yaw psi (what the real MEDUSA stack feeds; the default).
    ``course-water``: psi + atan2(v_r, u_r), the direction of motion through the water (the
    kinematic model's theta, Eq. 2.24): the hull skids outward when the yaw rate steps, and the
    course lags the heading by (0.2 s + 1) / (0.94 s + 1), which costs the cross-track loop some
    28 degrees of phase at its crossover (SPEC section 8).
    ``course-ground``: atan2 of the velocity over the ground (the current included).
    """

    HEADING = "heading"
    COURSE_WATER = "course-water"
    COURSE_GROUND = "course-ground"

    @classmethod
    def parse(cls, value: str, where: str = "dynamics.pf_feedback") -> PFFeedback:
        """The feedback named ``value``.

        Raises:
            ConfigError: an unknown name, naming ``where``.
        """
        try:
            return cls(value)
        except ValueError:
            raise ConfigError(f"{where} = {value!r}: expected one of {[m.value for m in cls]}") from None


@dataclass(frozen=True)
class DynamicSetup:
    """What a dynamic run feeds its controllers (kinematic runs ignore it).

    Attributes:
        pf_feedback: the angle fed as theta (:class:`PFFeedback`).
        latency_compensation: feed the pose predicted at the time a command takes effect (one
            thruster delay plus lag ahead; :class:`inner_loops.predictor.PosePredictor`).
        assumed_delay_s: the thruster delay the predictor assumes [s] (None: the vehicle's, from
            the MJCF); set it off the truth to test the predictor's robustness.
        inner_gains: the inner loops' PI gains (K_p,u [N s/m], K_i,u [N/m], K_p,r [N m s],
            K_i,r [N m]) instead of :func:`inner_loops.design.design`'s (None).
        r_max_radps, min_turn_radius_m, surge_ref_max_mps, yaw_error_clamp_radps,
            yaw_moment_limit_nm: the inner loops' limits (:class:`inner_loops.loops.LoopSettings`).
    """

    pf_feedback: str = "heading"
    latency_compensation: bool = False
    assumed_delay_s: float | None = None
    inner_gains: tuple[float, float, float, float] | None = None
    r_max_radps: float = 0.4
    min_turn_radius_m: float | None = None
    surge_ref_max_mps: float | None = None
    yaw_error_clamp_radps: float | None = None
    yaw_moment_limit_nm: float | None = None

    def loop_settings(self, period_s: float) -> LoopSettings:
        """The inner loops' settings at a control period."""
        return LoopSettings(period_s=period_s, r_max=self.r_max_radps, min_turn_radius_m=self.min_turn_radius_m,
                            surge_ref_max_mps=self.surge_ref_max_mps, yaw_error_clamp_radps=self.yaw_error_clamp_radps,
                            yaw_moment_limit_nm=self.yaw_moment_limit_nm)

    def gains(self, model: LoopModel, period_s: float) -> LoopGains:
        """The inner loops' gains: the design's, with ``inner_gains`` in place of its PIs."""
        designed = design(model, period_s=period_s)
        if self.inner_gains is None:
            return designed
        kp_u, ki_u, kp_r, ki_r = self.inner_gains
        return replace(designed, kp_u=kp_u, ki_u=ki_u, kp_r=kp_r, ki_r=ki_r)

    def __post_init__(self) -> None:
        object.__setattr__(self, "pf_feedback", PFFeedback.parse(self.pf_feedback))  # parsed once, here
        if not isinstance(self.latency_compensation, bool):
            raise ConfigError(f"dynamics.latency_compensation = {self.latency_compensation!r} must be true or false")
        if self.inner_gains is not None and (len(self.inner_gains) != 4 or not all(
                math.isfinite(g) and g >= 0 for g in self.inner_gains)):
            raise ConfigError(f"dynamics.inner_gains = {self.inner_gains!r}: four finite gains >= 0")
        for name in ("r_max_radps", "min_turn_radius_m", "surge_ref_max_mps", "yaw_error_clamp_radps",
                     "yaw_moment_limit_nm"):
            v = getattr(self, name)
            optional = name != "r_max_radps"
            if (v is None and optional) or (not isinstance(v, bool) and isinstance(v, (int, float))
                                            and math.isfinite(v) and v > 0):
                continue
            raise ConfigError(f"dynamics.{name} = {v!r} must be a finite number > 0{' (or unset)' if optional else ''}")
        d = self.assumed_delay_s
        if d is not None and (isinstance(d, bool) or not (isinstance(d, (int, float)) and math.isfinite(d) and d >= 0)):
            raise ConfigError(f"dynamics.assumed_delay_s = {d!r} must be a finite number >= 0 (or unset)")


def vehicle_specs(vehicles: tuple[VehicleInfo, ...], start_poses: np.ndarray | None = None,
                  hull: VehicleFile | None = None) -> list[VehicleSpec]:
    """The MJCF specs of a scenario's vehicles: AUVs at AUV_DEPTH_M, ASVs at the surface.

    Args:
        vehicles: the vehicles, in row order.
        start_poses: (N, 3) NED start poses (default: the origin, heading North).
        hull: the vehicle file every vehicle's parameters come from (None: MEDUSA's).
    """
    poses = np.zeros((len(vehicles), 3)) if start_poses is None else np.asarray(start_poses, dtype=float)
    specs = [VehicleSpec(v.name, v.role.value, AUV_DEPTH_M if v.role is Role.AUV else 0.0, tuple(p))
             for v, p in zip(vehicles, poses.tolist(), strict=True)]
    return specs if hull is None else [hull.apply(s) for s in specs]


class MujocoAdapter:
    """All vehicles in one MuJoCo scene, driven through the inner loops.

    What the controllers see: x, y and the angle :class:`DynamicSetup` names (the heading by
    default; the course through the water psi + atan2(v_r, u_r) is the kinematic model's theta,
    Eq. 2.24, and a MEDUSA turning at 0.4 rad/s slips some 15 degrees). The sensors read the
    MJCF's.

    Attributes:
        vehicles: the vehicles, in row order.
        dt_s: control period [s].
        plant: the MuJoCo plant.
    """

    def __init__(self, vehicles: tuple[VehicleInfo, ...], start_poses: np.ndarray,
                 limits: list[TurnRateLimit], dt_s: float, current: Current, sensors: SensorSuite,
                 faults: tuple[ThrusterFault, ...] = (), setup: DynamicSetup | None = None,
                 hull: VehicleFile | None = None) -> None:
        self.vehicles, self.dt_s, self.sensors = vehicles, dt_s, sensors
        self.setup = setup if setup is not None else DynamicSetup()
        self.feedback = self.setup.pf_feedback
        self.plant = MujocoPlant(build_scene(vehicle_specs(vehicles, start_poses, hull)), current=current,
                                 faults=faults)
        self.sub = control_substeps(dt_s, self.plant.dt)
        settings = self.setup.loop_settings(dt_s)
        gains = self.setup.gains(loop_model(self.plant.scene.params[0]), dt_s)
        self._rate_rows = [j for j, v in enumerate(vehicles) if v.steering is Steering.YAW_RATE]
        self._heading_rows = [j for j, v in enumerate(vehicles) if v.steering is Steering.HEADING]
        first = default_loops(self.plant, settings, gains, n=max(len(self._rate_rows), 1))
        self._rate_loops = first if self._rate_rows else None
        self._heading_loops = (default_loops(self.plant, settings, first.gains, n=len(self._heading_rows))
                               if self._heading_rows else None)
        self._rate_limits = [limits[j] for j in self._rate_rows]
        self._rate_index, self._heading_index = row_index(self._rate_rows), row_index(self._heading_rows)
        self.predictor = (PosePredictor(first.model, dt_s, self.setup.assumed_delay_s)
                          if self.setup.latency_compensation else None)
        self._f_max = first.model.max_thrust_n
        self._arm = first.model.arm_m
        self._velocity = self.plant.vel_ned[:, :2]  # the ground velocity at the last sample
        self._sample()

    def _sample(self) -> None:
        """The plant's pose and velocity through the water at this control instant."""
        self._pose, self._nu_r = self.plant.pose_ned, self.plant.nu_r_body

    def measure(self, k: int) -> Measurements:
        """Navigation (x, y, the fed angle), the last period's ground velocity, and the MJCF
        sensors: GPS antenna position, DVL velocimeter (water track: the current the hull sits in
        removed, rotated to NED with the heading), gyro."""
        if self.predictor is None:
            nav = self._pose.copy()
            nav[:, 2] = self._fed_angle(self._pose[:, 2], self._nu_r, self._velocity)
        else:  # what the hull will be when this command acts
            nav, nu_p = self.predictor.predict(self._pose, self._nu_r)
            drift = self._velocity - body_to_ned_velocity(self._pose[:, 2], self._nu_r)[:, :2]
            ground_p = body_to_ned_velocity(nav[:, 2], nu_p)[:, :2] + drift
            nav[:, 2] = self._fed_angle(nav[:, 2], nu_p, ground_p)
        data = self.plant.read_sensors()
        ground_ned = body_to_ned_velocity(self._pose[:, 2], data.dvl_velocity)[:, :2]
        water_ned = ground_ned - self.plant.current.sample(self.plant.t_s)[0][:2]
        truth = SensorTruth(data.gps_position[:, :2], water_ned, data.gyro[:, 2], self._pose[:, 2])
        readings = self.sensors.read(k, truth)
        return Measurements(nav, self._velocity, readings.yaw_rate_radps, readings.dvl_water_ned,
                            readings.ranges)

    def _fed_angle(self, psi: np.ndarray, nu_r: np.ndarray, vel_ned: np.ndarray) -> np.ndarray:
        """(N,) the angle fed as theta: heading, course through the water or over the ground
        (the heading below COURSE_MIN_SPEED_MPS, where a course is undefined)."""
        if self.feedback is PFFeedback.HEADING:
            return psi
        if self.feedback is PFFeedback.COURSE_WATER:
            moving = np.hypot(nu_r[:, 0], nu_r[:, 1]) > COURSE_MIN_SPEED_MPS
            return psi + np.where(moving, np.arctan2(nu_r[:, 1], nu_r[:, 0]), 0.0)
        moving = np.hypot(vel_ned[:, 0], vel_ned[:, 1]) > COURSE_MIN_SPEED_MPS
        course = psi + wrap(np.arctan2(vel_ned[:, 1], vel_ned[:, 0]) - psi)  # unwrapped like psi
        return np.where(moving, course, psi)

    def advance(self, commands: Commands) -> PlantStep:
        """Inner loops once, then the physics steps of one control period."""
        p = self.plant
        nu_r, pose, t = self._nu_r, self._pose, p.t_s
        n = len(self.vehicles)
        thrust = np.empty((n, 2))
        r_ref, u_ref = np.empty(n), np.empty(n)
        if self._rate_rows:
            rows = self._rate_index
            requested = commands.yaw_rate_radps[rows].tolist()
            w = np.array([lim.apply_scalar(w) for lim, w in zip(self._rate_limits, requested, strict=True)])
            thrust[rows] = self._rate_loops.surge_yaw_rate(commands.surge_mps[rows], w, nu_r[rows], t)
            u_ref[rows], r_ref[rows] = self._rate_loops.last_refs
        if self._heading_rows:
            rows = self._heading_index
            thrust[rows] = self._heading_loops.surge_heading(commands.surge_mps[rows], commands.heading_rad[rows],
                                                             pose[rows, 2], nu_r[rows], t)
            u_ref[rows], r_ref[rows] = self._heading_loops.last_refs
        if self.predictor is not None:
            self.predictor.record(u_ref, r_ref)
        f = p.thrust_n
        saturated = np.any(np.abs(thrust) >= self._f_max - 1e-9, axis=1)
        tau_u, tau_r = common_differential(f[:, 0], f[:, 1], self._arm)
        power = np.abs(tau_u * nu_r[:, 0]) + np.abs(tau_r * nu_r[:, 2])
        current = p.current.sample(t)[0][:2]
        record = PlantStep(pose, r_ref, current, nu_r, p.nu_body, f, saturated, power)
        p.command_thrust(thrust)
        p.advance(self.sub)
        self._sample()
        self._velocity = p.vel_ned[:, :2]
        return record

    def finish(self, series: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The hulls report everything per step."""
        return series
