"""Scenarios as data: a TOML file describes everything a registry scenario does, and the command
line's overrides apply on top of either.

A file either starts from a registry scenario (``base = "cmfc"``) and changes what it names, or
defines the whole scenario (no ``base``; then ``[[auv]]`` is required). Every key is checked; an
unknown one is an error naming it. Units are in the names; angles are in degrees. Schema::

    base = "cmfc"                  # optional: a registry scenario to start from
    vehicle = "my_hull.toml"       # optional: every vehicle's parameters, a vehicle file
                                   # (medusa_sim.vehicle.vehicle_file; relative to this file)
    profile = "thesis-code"        # filter profile applied before [filters] / [sensors]:
                                   # "default" or "thesis-code" (medusa_sim.sim.profiles)
    name = "my_survey"
    duration_s = 600.0
    seed = 3
    dt_s = 0.05                    # kinematic control step (default: the thesis code's grid)
    method = "euler"               # or "exact": the kinematic plant's integration
    law = "ilos"                   # every AUV's law (unless its [[auv]] names one) ...
    law_gains = {k1 = 0.2}         # ... and its gains
    [pf]                           # Lapierre's gains (Table 3.1 names), AUVs and trackers
    gamma = 0.3
    [[auv]]                        # one table per AUV, in order (replaces the base's AUVs)
    start = [0.0, -5.0, 30.0]      # x_m, y_m, psi_deg
    speed_mps = 0.5
    k_xi = 0.2                     # CPF gain [m/s]
    s0_m = 0.0                     # initial virtual-target arc length
    law = "lapierre"
    gains = {gamma = 0.3}
    path = {type = "lawn_mower", start = [0, 0], leg_length_m = 120, spacing_m = 20, n_legs = 4,
            heading_deg = 0}
        # or {type = "line", start = [x, y], heading_deg, length_m}
        #    {type = "circle", centre = [x, y], radius_m, start_angle_deg = -90, clockwise = true}
        #    {type = "arc", centre = [x, y], radius_m, start_angle_deg, sweep_deg}
        #    {type = "lemniscate", centre = [x, y], a_m}
        #    {type = "composite", sections = [{...}, {...}], closed = false}
    [[asv]]                        # one table per tracker
    start = [-15.0, 60.0, 0.0]
    speed_mps = 0.9
    k_xi = 0.5
    start_angle_deg = -90.0        # polar angle of s = 0 on its circle about the moving frame
    [trackers]
    radius_m = 15.0
    frame = "auv_virtual_target"   # auv_position | auv_virtual_target | ekf | virtual_circle
    frame_auv = 1
    rotating = false
    [turn_limits]
    auv = {kind = "clip", limit_radps = 0.785}     # kind: none | clip | tanh
    asv = {kind = "clip", limit_radps = 0.785}
    [auv_network]
    comm = "etc"                   # etc | continuous | none
    adjacency = [[0, 1, 1], [1, 0, 1], [1, 1, 0]]
    trigger = {kind = "time", c0 = 0.01, c1 = 0.5, c2 = 1.0}   # or {kind = "state", l, k, ...}
    error_units = "metres"         # or "normalised" (Eq. 4.12 as printed)
    initial_estimates = "true_states"   # or "zero": every network's estimates start at 0
                                   # (the thesis code; controllers.formation.InitialEstimates)
    [asv_network]
    adjacency = [[0, 1], [1, 0]]
    [cmfc]                         # Chapter 7 (needs trackers)
    path = {type = "circle", centre = [0, 0], radius_m = 50}
    gamma0 = 0.125
    speed_mps = 0.2
    k_xi_circle = 0.1
    k_xi_target = 0.1
    k_f = 1.0
    k_g = 1.0
    k_s = 0.01
    clip_tracker_factor = true     # cap Eq. 7.10's first factor at 1 (false: the thesis code)
    [filters]                      # what the filters assume (FilterSetup); absent: no filters
    ckf = true
    navigate_on_ckf = true
    range_variance_m2 = 0.01       # R; default: sensors.range_std_m squared
    ekf_q = [[...4 rows of 4...]]  # EKF Q per control step [m^2, m^2/s^2]; default: white
    ekf_acceleration_psd_m2ps3 = 3e-4   # acceleration of this PSD at the run's step
    ekf_p0 = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0.04, 0], [0, 0, 0, 0.04]]
    ekf_initial_offset = [0.0, 0.0]      # EKF start minus the truth [m]
    ekf_guard = {gate = true, gate_probability = 0.9999, max_rejections = 3,
                 reset_position_variance_m2 = 100.0, reset_velocity_variance_m2ps2 = 0.25,
                 settle_updates = 3, trusted_position_std_m = 1.0,
                 mirror_decision_nis = 18.42}   # EKFGuard; false gate: fuse all
    ckf_w = [[...]]                # CKF W [m^2, m^2/s^2]; default 1e-6 diag(10, 10, 1, 1)
    ckf_p0 = [[...]]               # default diag(1, 1, 0.04, 0.04); false: W_nu (thesis-code)
    dvl_variance_m2ps2 = 0.01      # N per axis; default: sensors.dvl_std_mps squared
    dvl_noise = "input"            # how W_nu carries N: input | printed | code
    fix_period_s = 5.0
    fix_on_range_steps = true      # false: at any step (the thesis code)
    fix_needs_trusted_ekf = true
    ckf_fix_gate_probability = 0.9999   # a CKF's gate on fixes against its prediction (false: none)
    ckf_max_gated = 3              # gated fixes in a row before a CKF re-acquires
    fixes_only_within_th = false
    t_h = 0.05
    [sensors]                      # what the sensors draw (SensorSetup)
    ranges = true
    range_period_s = 2.0
    range_std_m = 0.1
    dvl = true
    dvl_std_mps = 0.05
    dvl_noise_axes = "ned"         # or "surge": drawn on the speed along the heading
    gps_std_m = 0.0
    gyro_std_radps = 0.0
    [current]
    model = "constant"             # or "gauss_markov"
    speed_mps = 0.1
    direction_deg = 90.0           # where it flows to, from North
    [comms]
    loss = 0.3                     # acoustic message loss (AUV network and CMFC link)
    delay_s = 2.0
    [dynamics]                     # what dynamic runs feed the controllers (DynamicSetup)
    pf_feedback = "heading"        # or "course-water" | "course-ground"
    latency_compensation = false   # feed the pose predicted one thruster delay + lag ahead
    assumed_delay_s = 0.345        # the predictor's thruster delay (default: the MJCF's)
    inner_gains = [6.03, 0.997, 9.17, 2.55]   # the inner PIs K_p,u [N s/m], K_i,u [N/m], K_p,r
                                   # [N m s], K_i,r [N m] (default, or false: the pole-placement design)
    r_max_radps = 0.4              # yaw-rate reference limit
    min_turn_radius_m = 5.0        # yaw-rate reference limited to u / R (false: none)
    surge_ref_max_mps = 0.7        # surge reference cap (false: none)
    yaw_error_clamp_radps = 0.052  # the yaw-rate PI's error clamp (false: none)
    yaw_moment_limit_nm = 14.0     # the yaw-rate PI's moment limit (false: none)
    [[faults]]
    vehicle = "auv1"
    thruster = "port"              # or "stbd" | "both"
    t_start_s = 100.0
    t_end_s = 300.0                # optional: the thruster heals then (default: never)
    kind = "loss"                  # or "stuck" (stuck_thrust_n = N, default: what it gives then)
    fraction = 0.5                 # kinematic runs take only motors off: both, loss, 1.0
"""

from __future__ import annotations

import math
from dataclasses import MISSING, Field, fields, is_dataclass, replace
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from controllers.errors import ConfigError, require_finite
from controllers.etc import StateTrigger, TimeTrigger
from controllers.formation import CMFCSetup, FilterSetup, FormationSetup, InitialEstimates
from controllers.kinematics import TurnRateLimit
from controllers.paths import Arc, CompositePath, Lemniscate, Line, Path, circle, lawn_mower
from controllers.pf import LapierreParams, LawSpec
from medusa_sim.files import read_toml
from medusa_sim.sim.dynamic_setup import DynamicSetup
from medusa_sim.sim.profiles import FilterProfile, cmfc_values, filters_for, formation_values, sensors_for
from medusa_sim.sim.scenario import Scenario
from medusa_sim.sim.scenarios import get
from medusa_sim.sim.sensors import SensorSetup
from medusa_sim.vehicle.currents import ConstantCurrent, Current, GaussMarkov, GaussMarkovCurrent
from medusa_sim.vehicle.thrusters import ThrusterFault
from medusa_sim.vehicle.vehicle_file import read_vehicle

TOP_KEYS = {"base", "profile", "name", "duration_s", "seed", "dt_s", "method", "law", "law_gains", "pf", "auv", "asv",
            "trackers", "turn_limits", "auv_network", "asv_network", "cmfc", "filters", "sensors", "current",
            "comms", "faults", "dynamics", "vehicle"}


# ---------------------------------------------------------------------------------------------
# small checked readers
def _no_unknown(where: str, table: Any, allowed: set[str]) -> dict:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table")
    bad = sorted(set(table) - allowed)
    if bad:
        raise ConfigError(f"{where}: unknown field(s) {bad}; allowed: {sorted(allowed)}")
    return table


def _number(where: str, value: Any, positive: bool = False) -> float:
    require_finite(where, value)
    if positive and value <= 0:
        raise ConfigError(f"{where} = {value!r} must be > 0")
    return float(value)


def _integer(where: str, value: Any, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{where} = {value!r} must be an integer")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{where} = {value!r} must be >= {minimum}")
    return value


def _vector(where: str, value: Any, n: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise ConfigError(f"{where} must be a list of {n} numbers")
    return tuple(_number(f"{where}[{i}]", v) for i, v in enumerate(value))


def _dataclass(cls, where: str, table: Any, base=None, renames: dict[str, str] | None = None):
    """An instance of a frozen dataclass from a table of its fields (numbers, booleans, strings,
    lists, nested tables; ``false`` for a field that may be None sets it to None)."""
    known = {f.name: f for f in fields(cls)}
    _no_unknown(where, table, set(known))
    values = {}
    for key, value in table.items():
        default = getattr(base, key) if base is not None else _field_default(known[key])
        if is_dataclass(default) or isinstance(value, dict):  # a nested table: the field's own dataclass
            if not (is_dataclass(default) and isinstance(value, dict)):
                raise ConfigError(f"{where}.{key} must be {'a table' if is_dataclass(default) else 'a value'}")
            values[key] = _dataclass(type(default), f"{where}.{key}", value, default)
        elif value is False and not isinstance(default, bool) and "None" in str(known[key].type):
            values[key] = None  # false unsets an optional field (no gate, no limit, the default model)
        elif isinstance(default, bool) or isinstance(value, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{where}.{key} = {value!r} must be true or false")
            values[key] = value
        elif isinstance(default, str) or isinstance(value, str):
            if not isinstance(value, str):
                raise ConfigError(f"{where}.{key} = {value!r} must be a string")
            values[key] = value
        elif isinstance(default, tuple) or isinstance(value, list):
            if not isinstance(value, list):
                raise ConfigError(f"{where}.{key} must be a list")
            values[key] = _nested_tuple(f"{where}.{key}", value)
        else:
            values[key] = _number(f"{where}.{key}", value)
    try:
        return replace(base, **values) if base is not None else cls(**values)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _field_default(f: Field) -> Any:
    """A dataclass field's default (made by its factory where it has one)."""
    return f.default_factory() if f.default_factory is not MISSING else f.default


def _nested_tuple(where: str, value: list):
    out = []
    for i, v in enumerate(value):
        out.append(_nested_tuple(f"{where}[{i}]", v) if isinstance(v, list) else
                   (int(v) if isinstance(v, int) and not isinstance(v, bool) else _number(f"{where}[{i}]", v)))
    return tuple(out)


# ---------------------------------------------------------------------------------------------
# paths, laws, vehicles
PATH_KEYS = {
    "line": {"start", "heading_deg", "length_m"},
    "circle": {"centre", "radius_m", "start_angle_deg", "clockwise"},
    "arc": {"centre", "radius_m", "start_angle_deg", "sweep_deg"},
    "lawn_mower": {"start", "leg_length_m", "spacing_m", "n_legs", "heading_deg"},
    "lemniscate": {"centre", "a_m"},
    "composite": {"sections", "closed"},
}


def make_path(where: str, spec: Any) -> Path:
    """A path from its table (see the module docstring for the types and their keys).

    Raises:
        ConfigError: an unknown type or key, a missing or bad value, naming it.
    """
    if not isinstance(spec, dict) or "type" not in spec:
        raise ConfigError(f"{where} must be a table with a 'type' (one of {sorted(PATH_KEYS)})")
    kind = spec["type"]
    if kind not in PATH_KEYS:
        raise ConfigError(f"{where}.type = {kind!r}: expected one of {sorted(PATH_KEYS)}")
    _no_unknown(where, spec, PATH_KEYS[kind] | {"type"})

    def need(key: str) -> Any:
        if key not in spec:
            raise ConfigError(f"{where}: missing field {key!r} for a {kind}")
        return spec[key]

    deg = math.radians
    try:
        if kind == "line":
            return Line(_vector(f"{where}.start", need("start"), 2), deg(_number(f"{where}.heading_deg",
                        spec.get("heading_deg", 0.0))), _number(f"{where}.length_m", need("length_m"), True))
        if kind == "circle":
            cw = spec.get("clockwise", True)
            if not isinstance(cw, bool):
                raise ConfigError(f"{where}.clockwise must be true or false")
            return circle(_vector(f"{where}.centre", need("centre"), 2),
                          _number(f"{where}.radius_m", need("radius_m"), True),
                          deg(_number(f"{where}.start_angle_deg", spec.get("start_angle_deg", -90.0))), cw)
        if kind == "arc":
            return Arc(_vector(f"{where}.centre", need("centre"), 2),
                       _number(f"{where}.radius_m", need("radius_m"), True),
                       deg(_number(f"{where}.start_angle_deg", need("start_angle_deg"))),
                       deg(_number(f"{where}.sweep_deg", need("sweep_deg"))))
        if kind == "lawn_mower":
            return lawn_mower(_vector(f"{where}.start", need("start"), 2),
                              _number(f"{where}.leg_length_m", need("leg_length_m"), True),
                              _number(f"{where}.spacing_m", need("spacing_m"), True),
                              _integer(f"{where}.n_legs", need("n_legs"), 1),
                              deg(_number(f"{where}.heading_deg", spec.get("heading_deg", 0.0))))
        if kind == "lemniscate":
            return Lemniscate(_vector(f"{where}.centre", need("centre"), 2), _number(f"{where}.a_m", need("a_m"), True))
        sections = need("sections")
        if not isinstance(sections, list) or not sections:
            raise ConfigError(f"{where}.sections must be a non-empty list of path tables")
        closed = spec.get("closed", False)
        if not isinstance(closed, bool):
            raise ConfigError(f"{where}.closed must be true or false")
        return CompositePath([make_path(f"{where}.sections[{i}]", s) for i, s in enumerate(sections)], closed)
    except ConfigError as exc:
        if str(exc).startswith(where):
            raise
        raise ConfigError(f"{where}: {exc}") from None


def make_law(where: str, name: Any, gains: Any) -> LawSpec:
    """A law and its gains from a name and a table."""
    if not isinstance(name, str):
        raise ConfigError(f"{where}.law must be a string")
    table = gains if gains is not None else {}
    if not isinstance(table, dict):
        raise ConfigError(f"{where}.gains must be a table")
    values = {k: v if isinstance(v, str) else _number(f"{where}.gains.{k}", v) for k, v in table.items()}
    try:  # LawSpec names the law and its allowed gains when one is unknown
        return LawSpec.of(name, where=f"{where}.law", **values)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


AUV_KEYS = {"start", "speed_mps", "k_xi", "s0_m", "law", "gains", "path"}
ASV_KEYS = {"start", "speed_mps", "k_xi", "start_angle_deg"}


def _pose(where: str, value: Any) -> tuple[float, float, float]:
    x, y, psi_deg = _vector(where, value, 3)
    return x, y, math.radians(psi_deg)


def _auvs(where: str, tables: Any, default_law: LawSpec | None) -> dict:
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"{where}.auv must be a non-empty array of tables ([[auv]])")
    paths, starts, speeds, gains, s0, laws = [], [], [], [], [], []
    for i, t in enumerate(tables):
        w = f"{where}.auv[{i}]"
        _no_unknown(w, t, AUV_KEYS)
        for key in ("start", "speed_mps", "path"):
            if key not in t:
                raise ConfigError(f"{w}: missing field {key!r}")
        paths.append(make_path(f"{w}.path", t["path"]))
        starts.append(_pose(f"{w}.start", t["start"]))
        speeds.append(_number(f"{w}.speed_mps", t["speed_mps"], True))
        gains.append(_number(f"{w}.k_xi", t.get("k_xi", 0.0)))
        s0.append(_number(f"{w}.s0_m", t.get("s0_m", 0.0)))
        law = make_law(w, t["law"], t.get("gains")) if "law" in t else default_law
        laws.append(law if law is not None else LawSpec())
    return {"auv_paths": tuple(paths), "auv_starts": tuple(starts), "auv_speeds": tuple(speeds),
            "auv_gains": tuple(gains), "auv_s0": tuple(s0), "auv_laws": tuple(laws)}


def _asvs(where: str, tables: Any) -> dict:
    if not isinstance(tables, list):
        raise ConfigError(f"{where}.asv must be an array of tables ([[asv]])")
    starts, speeds, gains, angles = [], [], [], []
    for i, t in enumerate(tables):
        w = f"{where}.asv[{i}]"
        _no_unknown(w, t, ASV_KEYS)
        for key in ("start", "speed_mps"):
            if key not in t:
                raise ConfigError(f"{w}: missing field {key!r}")
        starts.append(_pose(f"{w}.start", t["start"]))
        speeds.append(_number(f"{w}.speed_mps", t["speed_mps"], True))
        gains.append(_number(f"{w}.k_xi", t.get("k_xi", 0.0)))
        angles.append(math.radians(_number(f"{w}.start_angle_deg", t.get("start_angle_deg", -90.0))))
    return {"asv_starts": tuple(starts), "asv_speeds": tuple(speeds), "asv_gains": tuple(gains),
            "asv_start_angles": tuple(angles)}


def _trigger(where: str, spec: Any) -> TimeTrigger | StateTrigger:
    if not isinstance(spec, dict):
        raise ConfigError(f"{where} must be a table")
    kind = spec.get("kind", "time")
    rest = {k: v for k, v in spec.items() if k != "kind"}
    if kind == "time":
        return _dataclass(TimeTrigger, where, rest)
    if kind == "state":
        return _dataclass(StateTrigger, where, rest)
    raise ConfigError(f"{where}.kind = {kind!r}: expected 'time' or 'state'")


def _adjacency(where: str, value: Any, n: int) -> np.ndarray:
    if not isinstance(value, list) or len(value) != n:
        raise ConfigError(f"{where} must be a {n} x {n} list of lists")
    return np.array([_vector(f"{where}[{i}]", row, n) for i, row in enumerate(value)])


# ---------------------------------------------------------------------------------------------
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


def _fault(where: str, i: int, spec: Any) -> ThrusterFault:
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}.faults[{i}] must be a table")
    w = f"{where}.faults[{i}]"
    _no_unknown(w, spec, {"vehicle", "thruster", "t_start_s", "t_end_s", "kind", "fraction", "stuck_thrust_n"})
    try:
        for key in ("vehicle", "thruster", "kind"):
            if key in spec and not isinstance(spec[key], str):
                raise ConfigError(f"{w}.{key} = {spec[key]!r} must be a string")
        stuck = spec.get("stuck_thrust_n")
        end = spec.get("t_end_s")
        return ThrusterFault(spec["vehicle"], spec["thruster"], _number(f"{w}.t_start_s", spec["t_start_s"]),
                             spec.get("kind", "loss"), _number(f"{w}.fraction", spec.get("fraction", 1.0)),
                             None if stuck is None else _number(f"{w}.stuck_thrust_n", stuck),
                             math.inf if end is None else _number(f"{w}.t_end_s", end))
    except KeyError as exc:
        raise ConfigError(f"{where}.faults[{i}]: missing field {exc.args[0]!r}") from None
    except ConfigError as exc:
        if str(exc).startswith(where):
            raise
        raise ConfigError(f"{where}.faults[{i}]: {exc}") from None


def from_table(data: dict, where: str, folder: FilePath | None = None) -> Scenario:
    """A scenario from a parsed TOML document (see the module docstring).

    Args:
        data: the parsed document.
        where: its name in messages (the file's name).
        folder: what a relative ``vehicle`` path is relative to (default: the working folder).

    Raises:
        ConfigError: any malformed, unknown or missing field, naming it.
    """
    _no_unknown(where, data, TOP_KEYS)
    if "base" in data:
        if not isinstance(data["base"], str):
            raise ConfigError(f"{where}.base must be a registry scenario's name")
        sc = get(data["base"])
    elif "auv" not in data:
        raise ConfigError(f"{where}: give 'base' (a registry scenario) or define the vehicles with [[auv]]")
    else:
        sc = None
    profile = None
    if "profile" in data:
        if not isinstance(data["profile"], str):
            raise ConfigError(f"{where}.profile must be a string")
        profile = FilterProfile.parse(data["profile"], f"{where}.profile")
        if sc is not None:
            sc = sc.with_profile(profile)
    setup = sc.formation if sc is not None else None
    ch: dict[str, Any] = {}
    default_law = make_law(where, data["law"], data.get("law_gains")) if "law" in data else None
    if "law_gains" in data and "law" not in data:
        raise ConfigError(f"{where}.law_gains needs a 'law'")
    if "auv" in data:
        ch.update(_auvs(where, data["auv"], default_law))
    elif default_law is not None:
        ch["auv_laws"] = (default_law,) * len(setup.auv_paths)
    if "asv" in data:
        ch.update(_asvs(where, data["asv"]))
    for key, field_name, check in (("duration_s", "duration_s", lambda w, v: _number(w, v, True)),
                                   ("seed", "seed", lambda w, v: _integer(w, v, 0)),
                                   ("dt_s", "dt", lambda w, v: _number(w, v, True))):
        if key in data:
            ch[field_name] = check(f"{where}.{key}", data[key])
    if "method" in data:
        if data["method"] not in ("euler", "exact"):
            raise ConfigError(f"{where}.method = {data['method']!r}: expected 'euler' or 'exact'")
        ch["method"] = data["method"]
    if "pf" in data:
        ch["pf"] = _dataclass(LapierreParams, f"{where}.pf", data["pf"],
                              setup.pf if setup is not None else LapierreParams(delta_form="code"))
    if "trackers" in data:
        t = _no_unknown(f"{where}.trackers", data["trackers"], {"radius_m", "frame", "frame_auv", "rotating"})
        if "radius_m" in t:
            ch["asv_radius"] = _number(f"{where}.trackers.radius_m", t["radius_m"], True)
        if "frame" in t:
            ch["frame"] = t["frame"]
        if "frame_auv" in t:
            ch["frame_auv"] = _integer(f"{where}.trackers.frame_auv", t["frame_auv"], 0)
        if "rotating" in t:
            if not isinstance(t["rotating"], bool):
                raise ConfigError(f"{where}.trackers.rotating must be true or false")
            ch["rotating"] = t["rotating"]
    if "turn_limits" in data:
        lim = _no_unknown(f"{where}.turn_limits", data["turn_limits"], {"auv", "asv"})
        for role, spec in lim.items():
            ch[f"{role}_limit"] = _dataclass(TurnRateLimit, f"{where}.turn_limits.{role}", spec)
    n_auv = len(ch.get("auv_paths", setup.auv_paths if setup is not None else ()))
    n_asv = len(ch.get("asv_starts", setup.asv_starts if setup is not None else ()))
    if "auv_network" in data:
        net = _no_unknown(f"{where}.auv_network", data["auv_network"],
                          {"comm", "adjacency", "trigger", "error_units", "delay_s", "loss",
                           "initial_estimates"})
        if "comm" in net:
            ch["auv_comm"] = net["comm"]
        if "adjacency" in net:
            ch["auv_adjacency"] = _adjacency(f"{where}.auv_network.adjacency", net["adjacency"], n_auv)
        if "trigger" in net:
            ch["trigger"] = _trigger(f"{where}.auv_network.trigger", net["trigger"])
        if "error_units" in net:
            ch["error_units"] = net["error_units"]
        if "initial_estimates" in net:
            value = net["initial_estimates"]
            if value not in [m.value for m in InitialEstimates]:
                raise ConfigError(f"{where}.auv_network.initial_estimates = {value!r}: expected one of "
                                  f"{[m.value for m in InitialEstimates]}")
            ch["initial_estimates"] = InitialEstimates(value)
        if "delay_s" in net:
            ch["auv_delay_s"] = _number(f"{where}.auv_network.delay_s", net["delay_s"])
        if "loss" in net:
            ch["auv_loss"] = _number(f"{where}.auv_network.loss", net["loss"])
    if "asv_network" in data:
        net = _no_unknown(f"{where}.asv_network", data["asv_network"], {"adjacency"})
        if "adjacency" in net:
            ch["asv_adjacency"] = _adjacency(f"{where}.asv_network.adjacency", net["adjacency"], n_asv)
    if "cmfc" in data:
        c = dict(_no_unknown(f"{where}.cmfc", data["cmfc"], {"path", "gamma0", "speed_mps", "k_xi_circle",
                                                             "k_xi_target", "k_f", "k_g", "k_s", "trigger",
                                                             "clip_tracker_factor"}))
        base_c = setup.cmfc if setup is not None else None
        if "path" not in c and base_c is None:
            raise ConfigError(f"{where}.cmfc: missing field 'path'")
        if "trigger" in c:
            ch["cmfc_trigger"] = _trigger(f"{where}.cmfc.trigger", c.pop("trigger"))
        values: dict[str, Any] = {}  # CMFCSetup's fields, the base's kept where the table is silent
        if "path" in c:
            values["path"] = make_path(f"{where}.cmfc.path", c.pop("path"))
        if "clip_tracker_factor" in c:
            values["clip_tracker_factor"] = c.pop("clip_tracker_factor")
            if not isinstance(values["clip_tracker_factor"], bool):
                raise ConfigError(f"{where}.cmfc.clip_tracker_factor must be true or false")
        if "speed_mps" in c:
            values["speed_profile"] = _number(f"{where}.cmfc.speed_mps", c.pop("speed_mps"))
        values |= {k: _number(f"{where}.cmfc.{k}", v) for k, v in c.items()}
        if base_c is not None:
            ch["cmfc"] = replace(base_c, **values)
        else:
            ch["cmfc"] = CMFCSetup(**{"gamma0": 0.0, "speed_profile": 0.2,
                                      **(cmfc_values(profile) if profile is not None else {}), **values})
    if "filters" in data:
        base_f = setup.filters if setup is not None and setup.filters is not None else FilterSetup()
        if profile is not None:
            base_f = filters_for(base_f, profile)
        ch["filters"] = _dataclass(FilterSetup, f"{where}.filters", data["filters"], base_f)
    comms = _no_unknown(f"{where}.comms", data.get("comms", {}), {"loss", "delay_s"})
    if "loss" in comms:
        ch["auv_loss"] = _number(f"{where}.comms.loss", comms["loss"])
    if "delay_s" in comms:
        ch["auv_delay_s"] = _number(f"{where}.comms.delay_s", comms["delay_s"])
    if "name" in data:
        if not isinstance(data["name"], str) or not data["name"]:
            raise ConfigError(f"{where}.name must be a non-empty string")
        ch["name"] = data["name"]
    try:
        if setup is None:
            for key in ("asv_starts", "asv_speeds", "asv_gains", "asv_start_angles"):
                ch.setdefault(key, ())
            if profile is not None:  # the profile's network fields, under the file's
                ch = {**formation_values(profile), **ch}
            ch.setdefault("asv_radius", 1.0)
            ch.setdefault("name", FilePath(where).stem)
            formation = FormationSetup(**ch)
        else:
            formation = replace(setup, **ch)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    sensors = sc.sensors if sc is not None else SensorSetup()
    if profile is not None:
        sensors = sensors_for(sensors, profile)
    if "sensors" in data:
        sensors = _dataclass(SensorSetup, f"{where}.sensors", data["sensors"], sensors)
    current = sc.current if sc is not None else None
    if "current" in data:
        current = make_current(where, data["current"], formation.seed)
    faults = tuple(_fault(where, i, f) for i, f in enumerate(_list(where, data.get("faults", []))))
    dynamics = sc.dynamics if sc is not None else DynamicSetup()
    if "dynamics" in data:
        dynamics = _dataclass(DynamicSetup, f"{where}.dynamics", data["dynamics"], dynamics)
    hull = sc.vehicle if sc is not None else None
    if "vehicle" in data:
        if not isinstance(data["vehicle"], str) or not data["vehicle"]:
            raise ConfigError(f"{where}.vehicle must be a vehicle file's path")
        hull = read_vehicle((folder or FilePath()) / data["vehicle"])
    return Scenario(formation, sensors, current, faults if "faults" in data else (sc.faults if sc else ()), dynamics,
                    hull)


def _list(where: str, value: Any) -> list:
    if not isinstance(value, list):
        raise ConfigError(f"{where}.faults must be an array of tables ([[faults]])")
    return value


def load_file(path: str | FilePath) -> Scenario:
    """A scenario from a TOML file (see the module docstring).

    Raises:
        ConfigError: unreadable or malformed file, unknown key or value, naming it.
    """
    return from_table(read_table(path), FilePath(path).name, FilePath(path).parent)


def read_table(path: str | FilePath) -> dict:
    """A scenario file's parsed table (not yet checked).

    Raises:
        ConfigError: unreadable file or not TOML.
    """
    return read_toml(path, "the scenario file")


def apply_overrides(sc: Scenario, *, where: str = "--", duration_s: float | None = None, seed: int | None = None,
                    current: dict[str, Any] | None = None, loss: float | None = None, delay_s: float | None = None,
                    range_std_m: float | None = None, dvl_std_mps: float | None = None,
                    gps_std_m: float | None = None, faults: list[dict[str, Any]] | None = None,
                    pf_law: str | None = None, profile: str | None = None, pf_feedback: str | None = None,
                    latency_compensation: bool | None = None, vehicle: str | None = None) -> Scenario:
    """Command-line overrides on top of a scenario (registry or file). A filter profile applies
    first (it sets the noise that ``range_std_m`` and ``dvl_std_mps`` then override).

    Raises:
        ConfigError: a bad value, or noise for sensors the scenario does not fit, naming it.
    """
    if profile is not None:
        sc = sc.with_profile(profile, f"{where}profile")
    ch: dict[str, Any] = {}
    f = sc.formation
    if duration_s is not None:
        ch["duration_s"] = _number(f"{where}duration", duration_s, positive=True)
    if seed is not None:
        ch["seed"] = _integer(f"{where}seed", seed, 0)
    if loss is not None:
        ch["auv_loss"] = _number(f"{where}loss", loss)
    if delay_s is not None:
        ch["auv_delay_s"] = _number(f"{where}delay", delay_s)
    if pf_law is not None:
        from medusa_sim.sim.scenarios import pf_law as bench_gains

        ch["auv_laws"] = (bench_gains(pf_law),) * len(f.auv_paths)
    if range_std_m is not None or dvl_std_mps is not None or gps_std_m is not None:
        s = sc.sensors
        if not (s.ranges or s.dvl):
            raise ConfigError(f"{where}range-std/--dvl-std/--gps-std: scenario {sc.name!r} has no sensors to add "
                              "noise to")
        ch["sensors"] = replace(s, **{k: _number(f"{where}{k}", v) for k, v in
                                      (("range_std_m", range_std_m), ("dvl_std_mps", dvl_std_mps),
                                       ("gps_std_m", gps_std_m)) if v is not None})
    out = sc.with_overrides(**ch) if ch else sc
    if current:
        out = replace(out, current=make_current(where, current, out.formation.seed))
    elif seed is not None and isinstance(out.current, GaussMarkovCurrent):  # a new seed redraws the current too
        out = replace(out, current=replace(out.current, seed=out.formation.seed))
    if faults:
        out = replace(out, faults=tuple(_fault(where, i, spec) for i, spec in enumerate(faults)))
    if vehicle is not None:
        out = replace(out, vehicle=read_vehicle(vehicle))
    if pf_feedback is not None or latency_compensation is not None:
        dyn = {"pf_feedback": pf_feedback, "latency_compensation": latency_compensation}
        out = replace(out, dynamics=replace(out.dynamics, **{k: v for k, v in dyn.items() if v is not None}))
    return out
