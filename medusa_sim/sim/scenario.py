"""Scenarios and :func:`simulate`, the public entry point of the simulator.

A :class:`Scenario` is plain data: the vehicles, their paths, laws and gains, the networks and
filters (all in the formation controller's :class:`controllers.formation.FormationSetup`), the
sensors and the noise they draw, the current and the thruster faults. Registry scenarios are
factories registered by name (:mod:`medusa_sim.sim.scenarios`); a TOML file describes the same
thing (:mod:`medusa_sim.sim.config`).

    from medusa_sim import simulate, scenarios
    result = simulate(scenarios.get("pf"), mode="dynamic")
    result = simulate(scenarios.get("pf_line"), mode="kinematic", controller=MyController())
"""

from __future__ import annotations

import math
import unicodedata
from dataclasses import dataclass, field, fields, replace

import numpy as np

from controllers.errors import ConfigError
from controllers.formation import FormationController, FormationSetup
from controllers.interface import Controller, Role
from controllers.kinematics import TurnRateLimit
from medusa_sim.sim.dynamic_setup import DYNAMIC_CONTROL_PERIOD_S, DynamicSetup
from medusa_sim.sim.kinematic import KinematicAdapter
from medusa_sim.sim.loop import Mode, RunResult, run_loop
from medusa_sim.sim.profiles import FilterProfile, formation_for, profile_of, sensors_for
from medusa_sim.sim.sensors import SensorSetup, SensorSuite
from medusa_sim.vehicle.currents import ConstantCurrent, Current
from medusa_sim.vehicle.thrusters import ThrusterFault
from medusa_sim.vehicle.vehicle_file import VehicleFile


def _check_label(what: str, text: str) -> None:
    """A name is a label printed on terminals, in files and figures: a control character in it
    (ESC, a newline, a tab) would act there (colour or clear a terminal, break a line of a table)
    rather than show.

    Raises:
        ConfigError: naming the character and where it is.
    """
    bad = next(((i, c) for i, c in enumerate(text) if unicodedata.category(c) == "Cc"), None)
    if bad is not None:
        raise ConfigError(f"{what} {text!r}: control character {bad[1]!r} at {bad[0]}; a name is printed, "
                          "so it may hold no control characters (ESC, newline, tab)")


@dataclass(frozen=True)
class Scenario:
    """Everything a run needs but the plant (see the module docstring).

    Attributes:
        formation: vehicles, paths, laws, networks and filters.
        sensors: the sensors fitted and the noise they draw.
        current: the current (None: the constant ``formation.current_ned``).
        faults: thruster faults (dynamic mode; a kinematic run takes motors-off faults only).
        dynamics: what a dynamic run feeds the controllers (the angle, latency compensation).
        vehicle: the hull every vehicle of a dynamic run has (a vehicle file,
            :mod:`medusa_sim.vehicle.vehicle_file`); None for MEDUSA's.
    """

    formation: FormationSetup
    sensors: SensorSetup = field(default_factory=SensorSetup)
    current: Current | None = None
    faults: tuple[ThrusterFault, ...] = ()
    dynamics: DynamicSetup = field(default_factory=DynamicSetup)
    vehicle: VehicleFile | None = None

    def __post_init__(self) -> None:
        _check_label("scenario name", self.name)
        f, s = self.formation.filters, self.sensors
        if f is not None and not s.ranges:
            raise ConfigError(f"{self.name}: the EKFs need range sensors (sensors.ranges = true)")
        if f is not None and f.ckf and not s.dvl:
            raise ConfigError(f"{self.name}: the CKFs need a DVL on every AUV (sensors.dvl = true)")
        names = [v.name for v in self.formation.vehicles()]
        for fault in self.faults:
            if fault.vehicle not in names:
                raise ConfigError(f"{self.name}: fault on vehicle {fault.vehicle!r}, which is not in the "
                                  f"scenario {names}")

    def check_mode(self, mode: Mode) -> None:
        """Refuse what the plant of ``mode`` cannot run, before anything runs.

        Raises:
            ConfigError: a kinematic run with a fault other than motors off (a unicycle has no
                thrusters: only both of them lost entirely stops it).
        """
        if mode is Mode.KINEMATIC:
            for f in self.faults:
                if not f.motors_off:
                    raise ConfigError(f"{self.name}: fault on {f.vehicle} ({f.thruster}, {f.kind}): a kinematic run "
                                      "has no thrusters; only motors off (thruster = both, kind = loss, fraction = 1) "
                                      "stops a unicycle, other faults need --mode dynamic")

    def with_profile(self, profile: FilterProfile | str, where: str = "profile") -> Scenario:
        """A copy with a filter profile's fields set on its filters, sensors and networks
        (:mod:`medusa_sim.sim.profiles`).

        Raises:
            ConfigError: an unknown profile, naming ``where``.
        """
        profile = FilterProfile.parse(profile, where)
        return replace(self, formation=formation_for(self.formation, profile),
                       sensors=sensors_for(self.sensors, profile))

    @property
    def profile(self) -> str:
        """The filter profile its filters, sensors and networks are in (:func:`profiles.profile_of`)."""
        return profile_of(self.formation, self.sensors)

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self.formation.name

    def current_field(self) -> Current:
        """The current the run uses."""
        if self.current is not None:
            return self.current
        vc = self.formation.current_ned
        return ConstantCurrent(math.hypot(*vc), math.atan2(vc[1], vc[0]))

    def with_overrides(self, **changes) -> Scenario:
        """A copy with fields of the formation (``duration_s``, ``seed``, ``auv_laws``, ...) or of
        the scenario itself (``sensors``, ``current``, ``faults``) replaced.

        Raises:
            ConfigError: an unknown field, naming it.
        """
        own = {f.name for f in fields(Scenario)} - {"formation"}
        known = {f.name for f in fields(FormationSetup)}
        bad = sorted(set(changes) - own - known)
        if bad:
            raise ConfigError(f"scenario {self.name!r}: unknown field(s) {bad}")
        mine = {k: v for k, v in changes.items() if k in own}
        formation = replace(self.formation, **{k: v for k, v in changes.items() if k not in own})
        return replace(self, formation=formation, **mine)

    def default_controller(self) -> FormationController:
        """The thesis's layered controller with this scenario's parameters; each filter's assumed
        noise left unset equals the noise its sensor draws."""
        f, s = self.formation.filters, self.sensors
        setup = self.formation
        if f is not None:
            f = replace(f, range_variance_m2=s.range_std_m**2 if f.range_variance_m2 is None else f.range_variance_m2,
                        dvl_variance_m2ps2=(s.dvl_std_mps**2 if f.dvl_variance_m2ps2 is None
                                            else f.dvl_variance_m2ps2))
            setup = replace(setup, filters=f)
        return FormationController(setup)


def control_grid(scenario: Scenario, mode: Mode) -> tuple[float, int]:
    """(control period [s], number of control steps) of a run: the scenario's grid kinematic
    (the thesis code's by default), the vehicles' 10 Hz dynamic."""
    if mode is Mode.DYNAMIC:
        return replace(scenario.formation, dt=DYNAMIC_CONTROL_PERIOD_S).grid()
    return scenario.formation.grid()


def simulate(scenario: Scenario, mode: Mode | str = Mode.KINEMATIC, controller: Controller | None = None,
             progress=None, control_period_s: float | None = None) -> RunResult:
    """Run a scenario on the kinematic or the MuJoCo plant.

    Args:
        scenario: what to run.
        mode: ``"kinematic"`` or ``"dynamic"``.
        controller: any :class:`controllers.interface.Controller` (default: the scenario's
            formation controller, the thesis's stack).
        progress: an object with ``update(t_s)`` (a progress bar), or None.
        control_period_s: the control period instead of the mode's default [s].

    Returns:
        The run, as plain data (:func:`with_fault_free_plan` adds the plan a faulty run's
        progress is measured against).

    Raises:
        ConfigError: an unknown mode, a fault the kinematic plant cannot have, a bad command.
        DivergenceError: the dynamic state became non-finite (naming the vehicle and time).
    """
    mode = Mode.parse(mode)
    scenario.check_mode(mode)
    if control_period_s is not None:
        scenario = scenario.with_overrides(dt=control_period_s)
        dt, n_steps = scenario.formation.grid()
    else:
        dt, n_steps = control_grid(scenario, mode)
    setup = scenario.formation
    vehicles = setup.vehicles()
    auv_rows = [j for j, v in enumerate(vehicles) if v.role is Role.AUV]
    asv_rows = [j for j, v in enumerate(vehicles) if v.role is Role.ASV]
    sensors = SensorSuite(scenario.sensors, auv_rows, asv_rows, dt, setup.seed)
    starts = np.array(list(setup.auv_starts) + list(setup.asv_starts), dtype=float)
    limits: list[TurnRateLimit] = [setup.auv_limit] * len(auv_rows) + [setup.asv_limit] * len(asv_rows)
    current = scenario.current_field()
    if mode is Mode.KINEMATIC:
        plant = KinematicAdapter(vehicles, starts, limits, dt, setup.method, current, sensors, scenario.faults)
    else:
        from medusa_sim.sim.dynamic import MujocoAdapter  # MuJoCo is imported when a dynamic run starts

        plant = MujocoAdapter(vehicles, starts, limits, dt, current, sensors, scenario.faults, scenario.dynamics,
                              scenario.vehicle)
    ctl = controller if controller is not None else scenario.default_controller()
    series, control, wall = run_loop(plant, ctl, n_steps, progress)
    events = {}
    if hasattr(ctl, "deliveries"):
        events["deliveries_auv"] = ctl.deliveries()
    paths = tuple(setup.auv_paths) + (None,) * len(asv_rows)
    return RunResult(scenario, mode, vehicles, paths, np.arange(n_steps) * dt, control=control,
                     events=events, wall_s=wall, **series)


def with_fault_free_plan(res: RunResult, progress=None) -> RunResult:
    """The run with its fault-free plan: the same scenario, mode, seed and control period run
    again without its faults by the scenario's own controller; the plan's gamma becomes
    ``events["fault_free_gamma"]``, which the metrics' ``progress`` and ``mission_time_lost_s``
    read. A run without faults or without a gamma series is returned as it is.

    Args:
        res: a finished run.
        progress: a progress bar for the plan's run, or None.
    """
    if not res.scenario.faults or "gamma" not in res.control:
        return res
    fault_free = replace(res.scenario, faults=())
    dt, n = control_grid(fault_free, res.mode)
    period = None if (dt, n) == (res.dt_s, len(res.t_s)) else res.dt_s  # the run's own grid either way
    plan = simulate(fault_free, res.mode, progress=progress, control_period_s=period)
    return replace(res, events={**res.events, "fault_free_gamma": plan.control["gamma"]})
