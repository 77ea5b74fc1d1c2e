"""Kinematic scenarios of Chapters 3-4 (SPEC section 6) in a registry, and their runner.

``run(get("cpf_etc"))`` gives a :class:`KinematicRun` of typed arrays allocated up front. Every
scenario factory takes keyword overrides (duration, step, integration method, delta form, error
units, channel, ...). Defaults are the thesis code's setups: its step dt = T / (20 T - 1) and
20 T updates (numpy linspace), explicit Euler, its delta function and metre-scaled CPF error.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from controllers.cpf import ContinuousCPF, CPFParams, Graph
from controllers.etc import Channel, EventTriggeredCPF, StateTrigger, TimeTrigger
from controllers.kinematics import KinematicPlant, TurnRateLimit
from controllers.paths import Path, circle
from controllers.pf import LapierreParams, LapierrePF
from medusa_sim.errors import ConfigError

COMMS = ("none", "continuous", "etc")


def thesis_step(duration_s: float) -> tuple[float, int]:
    """The thesis code's time grid: numpy.linspace(0, T, 20 T) gives dt = T / (20 T - 1).

    Returns:
        (dt [s], number of updates).
    """
    n = int(round(20 * duration_s))
    return duration_s / (n - 1), n


@dataclass(frozen=True)
class CooperativeSetup:
    """Everything a kinematic PF / CPF run needs.

    Attributes:
        name: scenario name.
        paths: one path per vehicle.
        starts: (x, y, theta) per vehicle.
        speed_profiles: v_p per vehicle [m/s].
        gains: k_xi per vehicle [m/s].
        adjacency: the communication graph.
        comm: "none", "continuous" or "etc".
        trigger: the ETC trigger.
        delay_s: channel delay (scalar or per link) [s].
        loss: channel loss probability (scalar or per link).
        seed: channel seed.
        duration_s: simulated time T [s].
        dt: step [s]; None: the thesis grid of :func:`thesis_step`.
        method: plant integration, "euler" (thesis code) or "exact".
        pf: the Lapierre gains.
        limits: turn-rate limit (one for all).
        current_ned: uniform current [m/s].
        error_units: CPF error units, "metres" or "normalised".
        s0: initial virtual-target arc lengths [m] (default 0).
    """

    name: str
    paths: tuple[Path, ...]
    starts: tuple[tuple[float, float, float], ...]
    speed_profiles: tuple[float, ...]
    gains: tuple[float, ...] = ()
    adjacency: np.ndarray | None = None
    comm: str = "none"
    trigger: TimeTrigger | StateTrigger = field(default_factory=TimeTrigger)
    delay_s: float | np.ndarray = 0.0
    loss: float | np.ndarray = 0.0
    seed: int = 0
    duration_s: float = 100.0
    dt: float | None = None
    method: str = "euler"
    pf: LapierreParams = field(default_factory=lambda: LapierreParams(delta_form="code"))
    limits: TurnRateLimit = field(default_factory=TurnRateLimit)
    current_ned: tuple[float, float] = (0.0, 0.0)
    error_units: str = "metres"
    s0: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.paths)
        if n == 0 or len(self.starts) != n or len(self.speed_profiles) != n:
            raise ConfigError(f"scenario {self.name!r}: paths, starts and speed_profiles must "
                              "have one entry per vehicle")
        if self.comm not in COMMS:
            raise ConfigError(f"scenario {self.name!r}: comm = {self.comm!r}, expected one of {COMMS}")
        if self.comm != "none" and len(self.gains) != n:
            raise ConfigError(f"scenario {self.name!r}: gains needs one k_xi per vehicle")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError(f"scenario {self.name!r}: duration_s = {self.duration_s} must be > 0")
        if self.dt is not None and not (math.isfinite(self.dt) and self.dt > 0):
            raise ConfigError(f"scenario {self.name!r}: dt = {self.dt} must be > 0")

    def grid(self) -> tuple[float, int]:
        """(dt, number of updates)."""
        if self.dt is None:
            return thesis_step(self.duration_s)
        return self.dt, int(round(self.duration_s / self.dt)) + 1


@dataclass(frozen=True)
class KinematicRun:
    """Typed time series of a kinematic run; K updates, N vehicles.

    Attributes:
        setup: what was run.
        t: (K,) times [s].
        pose: (K, N, 3) x, y [m], theta [rad] (unwrapped).
        v_cmd: (K, N) speed commands [m/s].
        omega_cmd: (K, N) turn-rate commands before saturation [rad/s].
        gamma: (K, N) unwrapped coordination states s / L.
        pf_error: (K, N) distance to the virtual target [m].
        lyapunov: (K, N) V1 of Eq. 3.66.
        coord_error: (K, N) true coordination error L_D gamma, in gamma units.
        broadcasts: (K, N) True where a vehicle broadcast.
        deliveries: (M, 5) t_sent, t_delivered (NaN if lost), sender, receiver, delivered.
    """

    setup: CooperativeSetup
    t: np.ndarray
    pose: np.ndarray
    v_cmd: np.ndarray
    omega_cmd: np.ndarray
    gamma: np.ndarray
    pf_error: np.ndarray
    lyapunov: np.ndarray
    coord_error: np.ndarray
    broadcasts: np.ndarray
    deliveries: np.ndarray

    @property
    def broadcast_counts(self) -> np.ndarray:
        """(N,) broadcasts per vehicle."""
        return self.broadcasts.sum(axis=0)

    def settle_time(self, series: np.ndarray, threshold: float) -> float:
        """First time after which |series| stays below threshold for every vehicle (inf if never).

        Args:
            series: (K, N) or (K,).
            threshold: bound.
        """
        bad = np.abs(series).reshape(len(self.t), -1).max(axis=1) >= threshold
        if not bad.any():
            return float(self.t[0])
        last = int(np.flatnonzero(bad)[-1])
        return math.inf if last == len(self.t) - 1 else float(self.t[last + 1])


def run(setup: CooperativeSetup) -> KinematicRun:
    """Run a PF / CPF / ETC scenario on the kinematic plant.

    Per update k at t = k dt: (1) communication (ETC deliveries and triggers), (2) the CPF speed
    law, (3) the PF law at that speed, (4) record, (5) plant, virtual targets and estimators step.

    Returns:
        The time series.
    """
    n = len(setup.paths)
    dt, n_t = setup.grid()
    lengths = np.array([p.length for p in setup.paths])
    s0 = np.array(setup.s0 if setup.s0 else [0.0] * n, dtype=float)
    laws = [LapierrePF(p, setup.pf, float(s)) for p, s in zip(setup.paths, s0, strict=True)]
    plant = KinematicPlant(np.array(setup.starts, dtype=float), setup.limits, setup.current_ned,
                           setup.method)
    graph = Graph(setup.adjacency if setup.adjacency is not None else np.zeros((n, n)))
    vp = np.array(setup.speed_profiles, dtype=float)
    net_cont = net_etc = None
    if setup.comm != "none":
        params = CPFParams(tuple(vp), tuple(setup.gains), tuple(lengths), setup.error_units)
        if setup.comm == "continuous":
            net_cont = ContinuousCPF(graph, params)
        else:
            chan = Channel(n, setup.delay_s, setup.loss, setup.seed)
            net_etc = EventTriggeredCPF(graph, params, setup.trigger, chan, s0 / lengths)
    out = {k: np.empty((n_t, n)) for k in ("v", "w", "g", "e", "V", "c")}
    pose = np.empty((n_t, n, 3))
    fired = np.zeros((n_t, n), dtype=bool)
    t = np.arange(n_t) * dt
    for k in range(n_t):
        gamma = np.array([law.s for law in laws]) / lengths
        if net_etc is not None:
            fired[k] = net_etc.communicate(t[k], gamma)
            v, _ = net_etc.command(gamma)
        elif net_cont is not None:
            v, _ = net_cont.command(gamma)
        else:
            v = vp.copy()
        pose[k] = plant.pose
        omega = np.empty(n)
        for i, law in enumerate(laws):
            res = law.command(*plant.pose[i], float(v[i]))
            omega[i] = res.omega
            out["e"][k, i], out["V"][k, i] = res.distance, res.lyapunov
            law.advance(res.s_dot, dt)
        out["v"][k], out["w"][k], out["g"][k] = v, omega, gamma
        out["c"][k] = graph.normalised_laplacian @ gamma
        plant.step(v, omega, dt)
        if net_etc is not None:
            net_etc.propagate(dt)
    deliveries = np.array(net_etc.channel.deliveries, dtype=float).reshape(-1, 5) if net_etc \
        else np.empty((0, 5))
    return KinematicRun(setup, t, pose, out["v"], out["w"], out["g"], out["e"], out["V"],
                        out["c"], fired, deliveries)


# ---------------------------------------------------------------------------------------------
# registry

def pf(**overrides) -> CooperativeSetup:
    """Section 3.2.3: one vehicle, circle R 25 about (10, 5), start (5, 0), 0.8 m/s, turn rate
    clipped to 1.5 rad/s, 200 s, Table 3.1 gains."""
    base = CooperativeSetup(
        name="pf", paths=(circle((10.0, 5.0), 25.0),), starts=((5.0, 0.0, 0.0),),
        speed_profiles=(0.8,), duration_s=200.0, limits=TurnRateLimit("clip", 1.5))
    return replace(base, **overrides)


def cpf(**overrides) -> CooperativeSetup:
    """Section 4.1.3: two vehicles on circles R 25 and R 20 about the origin, continuous
    communication, 0.5 and 0.4 m/s (equal rates 0.5 / L), k_xi 0.1, from (-10, -14) and
    (-10, -9), 200 s."""
    p0, p1 = circle((0.0, 0.0), 25.0), circle((0.0, 0.0), 20.0)
    base = CooperativeSetup(
        name="cpf", paths=(p0, p1), starts=((-10.0, -14.0, 0.0), (-10.0, -9.0, 0.0)),
        speed_profiles=(0.5, 0.5 * p1.length / p0.length), gains=(0.1, 0.1),
        adjacency=np.array([[0.0, 1.0], [1.0, 0.0]]), comm="continuous", duration_s=200.0)
    return replace(base, **overrides)


def cpf_etc(**overrides) -> CooperativeSetup:
    """Section 4.2.2: circles R 25 and R 20, 0.5 and 0.4 m/s, k_xi 0.4 and 0.32, both from
    (0, 0), time trigger c0 0.01, c1 0.5, c2 1 (Table 4.1), no turn limit, 300 s."""
    p0, p1 = circle((0.0, 0.0), 25.0), circle((0.0, 0.0), 20.0)
    ratio = p1.length / p0.length
    base = CooperativeSetup(
        name="cpf_etc", paths=(p0, p1), starts=((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        speed_profiles=(0.5, 0.5 * ratio), gains=(0.4, 0.4 * ratio),
        adjacency=np.array([[0.0, 1.0], [1.0, 0.0]]), comm="etc",
        trigger=TimeTrigger(0.01, 0.5, 1.0), duration_s=300.0)
    return replace(base, **overrides)


SCENARIOS: dict[str, Callable[..., CooperativeSetup]] = {"pf": pf, "cpf": cpf, "cpf_etc": cpf_etc}


def get(name: str, **overrides) -> CooperativeSetup:
    """A scenario by name, with overrides.

    Raises:
        ConfigError: unknown name or override.
    """
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; known: {sorted(SCENARIOS)}")
    fields_ = set(CooperativeSetup.__dataclass_fields__)
    bad = sorted(set(overrides) - fields_)
    if bad:
        raise ConfigError(f"scenario {name!r}: unknown override(s) {bad}")
    return SCENARIOS[name](**overrides)
