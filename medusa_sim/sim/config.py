"""Scenario selection with overrides, from the command line or a TOML file, validated.

A scenario file is TOML::

    base = "cmfc"                 # a registry scenario (required)
    name = "cmfc_in_current"      # optional
    duration_s = 300.0
    seed = 3
    auv_speeds = [0.16, 0.2, 0.24]   # any numeric tuple field of the scenario, same length
    [pf]                          # Lapierre gains (Table 3.1 names)
    gamma = 0.3
    [current]
    model = "constant"            # or "gauss_markov"
    speed_mps = 0.2
    direction_deg = 90.0          # where it flows to, from North
    speed_std_mps = 0.05          # gauss_markov only
    direction_std_deg = 10.0      # gauss_markov only
    tau_s = 60.0                  # gauss_markov only
    [comms]
    loss = 0.3                    # acoustic message loss probability (AUV network, CMFC link)
    delay_s = 2.0                 # acoustic delay (AUV network, CMFC link)
    [sensors]
    range_std_m = 0.1
    dvl_std_mps = 0.1
    gps_std_m = 0.5
    [[faults]]
    vehicle = "auv1"
    thruster = "port"
    t_start_s = 100.0
    kind = "loss"                 # or "stuck"
    fraction = 0.5

Every unknown key is an error naming it.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from controllers import formation_scenarios as registry
from controllers.formation import FormationSetup
from controllers.pf import LapierreParams
from medusa_sim.errors import ConfigError, require_finite
from medusa_sim.vehicle.currents import ConstantCurrent, Current, GaussMarkov, GaussMarkovCurrent
from medusa_sim.vehicle.thrusters import ThrusterFault

TUPLE_FIELDS = {"auv_speeds", "auv_gains", "asv_speeds", "asv_gains"}
TOP_KEYS = {"base", "name", "duration_s", "seed", "pf", "current", "comms", "sensors", "faults"} | TUPLE_FIELDS


@dataclass(frozen=True)
class Selection:
    """A scenario ready to run.

    Attributes:
        setup: the controllers' scenario.
        current: the current (None: still water).
        faults: thruster faults.
    """

    setup: FormationSetup
    current: Current | None = None
    faults: tuple[ThrusterFault, ...] = ()


def make_current(where: str, spec: dict[str, Any], seed: int) -> Current:
    """A current from a ``[current]`` table (or the CLI's equivalent).

    Raises:
        ConfigError: unknown model or key, bad value.
    """
    allowed = {"model", "speed_mps", "direction_deg", "speed_std_mps", "direction_std_deg", "tau_s"}
    _no_unknown(f"{where}.current", spec, allowed)
    model = spec.get("model", "constant")
    speed = _number(f"{where}.current.speed_mps", spec.get("speed_mps", 0.0))
    direction = _number(f"{where}.current.direction_deg", spec.get("direction_deg", 0.0))
    if model == "constant":
        return ConstantCurrent.from_degrees(speed, direction)
    if model == "gauss_markov":
        s_std = _number(f"{where}.current.speed_std_mps", spec.get("speed_std_mps", 0.05))
        d_std = math.radians(_number(f"{where}.current.direction_std_deg", spec.get("direction_std_deg", 10.0)))
        tau = _number(f"{where}.current.tau_s", spec.get("tau_s", 60.0))
        d0 = math.radians(direction)
        return GaussMarkovCurrent(GaussMarkov(speed, s_std, tau, 0.0, speed + 3 * s_std),
                                  GaussMarkov(d0, d_std, tau, d0 - 3 * d_std, d0 + 3 * d_std), seed=seed)
    raise ConfigError(f"{where}.current.model = {model!r}: expected 'constant' or 'gauss_markov'")


def select(name: str, *, duration_s: float | None = None, seed: int | None = None,
           current: dict[str, Any] | None = None, loss: float | None = None,
           delay_s: float | None = None, range_std_m: float | None = None,
           dvl_std_mps: float | None = None, gps_std_m: float | None = None, faults: list[dict[str, Any]] | None = None,
           pf: dict[str, Any] | None = None, extra: dict[str, Any] | None = None,
           where: str = "scenario") -> Selection:
    """A registry scenario with overrides.

    Raises:
        ConfigError: an unknown scenario, override or value, naming it.
    """
    setup = registry.get(name)
    changes: dict[str, Any] = {}
    if duration_s is not None:
        changes["duration_s"] = _number(f"{where}.duration_s", duration_s, positive=True)
    if seed is not None:
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise ConfigError(f"{where}.seed = {seed!r} must be an integer")
        changes["seed"] = seed
    if loss is not None:
        changes["auv_loss"] = _number(f"{where}.comms.loss", loss)
    if delay_s is not None:
        changes["auv_delay_s"] = _number(f"{where}.comms.delay_s", delay_s)
    if pf:
        allowed = {f.name for f in fields(LapierreParams)}
        _no_unknown(f"{where}.pf", pf, allowed)
        changes["pf"] = replace(setup.pf, **pf)
    for key, value in (extra or {}).items():
        if key not in TUPLE_FIELDS:
            raise ConfigError(f"{where}: unknown field {key!r}")
        old = getattr(setup, key)
        if not isinstance(value, list) or len(value) != len(old):
            raise ConfigError(f"{where}.{key} must be a list of {len(old)} numbers")
        changes[key] = tuple(_number(f"{where}.{key}[{i}]", v) for i, v in enumerate(value))
    if range_std_m is not None or dvl_std_mps is not None or gps_std_m is not None:
        if setup.filters is None:
            raise ConfigError(f"{where}.sensors: scenario {name!r} has no filters to add noise to")
        f = setup.filters
        rng = f.range_std_m if range_std_m is None else _number(f"{where}.sensors.range_std_m", range_std_m)
        dvl = f.dvl_std_mps if dvl_std_mps is None else _number(f"{where}.sensors.dvl_std_mps", dvl_std_mps)
        gps = f.gps_std_m if gps_std_m is None else _number(f"{where}.sensors.gps_std_m", gps_std_m)
        changes["filters"] = replace(f, range_std_m=rng, dvl_std_mps=dvl, gps_std_m=gps)
    setup = replace(setup, **changes)
    cur = make_current(where, current, setup.seed) if current else None
    flt = tuple(_fault(where, i, spec) for i, spec in enumerate(faults or []))
    auv, asv = setup.vehicle_names()
    names = auv + asv
    for f in flt:
        if f.vehicle not in names:
            raise ConfigError(f"{where}.faults: vehicle {f.vehicle!r} is not in scenario {name!r} ({names})")
    return Selection(setup, cur, flt)


def load_file(path: str | Path) -> Selection:
    """A scenario from a TOML file (see the module docstring).

    Raises:
        ConfigError: unreadable or malformed file, unknown key or value, naming it.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the scenario file ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from exc
    where = path.name
    _no_unknown(where, data, TOP_KEYS)
    if "base" not in data:
        raise ConfigError(f"{where}: missing field 'base' (one of {sorted(registry.SCENARIOS)})")
    comms, sensors = data.get("comms", {}), data.get("sensors", {})
    _no_unknown(f"{where}.comms", comms, {"loss", "delay_s"})
    _no_unknown(f"{where}.sensors", sensors, {"range_std_m", "dvl_std_mps", "gps_std_m"})
    sel = select(data["base"], duration_s=data.get("duration_s"), seed=data.get("seed"),
                 current=data.get("current"), loss=comms.get("loss"), delay_s=comms.get("delay_s"),
                 range_std_m=sensors.get("range_std_m"), dvl_std_mps=sensors.get("dvl_std_mps"),
                 gps_std_m=sensors.get("gps_std_m"),
                 faults=data.get("faults"), pf=data.get("pf"),
                 extra={k: data[k] for k in TUPLE_FIELDS if k in data}, where=where)
    if "name" in data:
        if not isinstance(data["name"], str) or not data["name"]:
            raise ConfigError(f"{where}.name must be a non-empty string")
        sel = replace(sel, setup=replace(sel.setup, name=data["name"]))
    return sel


def _fault(where: str, i: int, spec: dict[str, Any]) -> ThrusterFault:
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}.faults[{i}] must be a table")
    _no_unknown(f"{where}.faults[{i}]", spec, {"vehicle", "thruster", "t_start_s", "kind", "fraction",
                                               "stuck_thrust_n"})
    try:
        return ThrusterFault(spec["vehicle"], spec["thruster"], float(spec["t_start_s"]),
                             spec.get("kind", "loss"), float(spec.get("fraction", 1.0)),
                             spec.get("stuck_thrust_n"))
    except KeyError as exc:
        raise ConfigError(f"{where}.faults[{i}]: missing field {exc.args[0]!r}") from None
    except ConfigError as exc:
        raise ConfigError(f"{where}.faults[{i}]: {exc}") from None


def _no_unknown(where: str, table: dict, allowed: set[str]) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table")
    bad = sorted(set(table) - allowed)
    if bad:
        raise ConfigError(f"{where}: unknown field(s) {bad}; allowed: {sorted(allowed)}")


def _number(where: str, value: Any, positive: bool = False) -> float:
    require_finite(where, value)
    if positive and value <= 0:
        raise ConfigError(f"{where} = {value!r} must be > 0")
    return float(value)
