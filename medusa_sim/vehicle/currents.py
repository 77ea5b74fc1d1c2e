"""Ocean currents: uniform and irrotational, constant or slowly varying in time.

A current is described by the direction it flows *to*, in degrees from North at the edge (CLI,
config) and radians inside, and its speed. It enters the dynamics through the relative velocity
nu_r = nu - R(psi)^T V_c and, when it varies, through M_A nu_c_dot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from medusa_sim.errors import ConfigError, require_finite


class Current:
    """Interface: a uniform current field V_c(t) in NED."""

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Current velocity and its time derivative at time t.

        Args:
            t_s: simulation time [s].

        Returns:
            (V_c, V_c_dot): NED velocity [m/s] and acceleration [m/s^2], each of shape (2,).
        """
        raise NotImplementedError

    @property
    def is_constant(self) -> bool:
        """True when V_c_dot is zero at all times (lets the plant skip that term)."""
        return False

    def breakpoints(self, t0_s: float, t1_s: float) -> np.ndarray:
        """Times in (t0, t1) where V_c_dot jumps. The MuJoCo plant cuts its steps there and takes
        V_c as linear in between (exact for both currents here; a subclass whose current curves
        between breakpoints is linearised over each control period); the reference integrator
        integrates piece by piece.

        Args:
            t0_s: start of the interval [s].
            t1_s: end of the interval [s].

        Returns:
            Sorted times [s]; empty for a constant current.
        """
        return np.empty(0)


@dataclass(frozen=True)
class ConstantCurrent(Current):
    """Constant current.

    Attributes:
        speed_mps: current speed [m/s] (>= 0).
        direction_rad: direction it flows to, from North, clockwise [rad].
    """

    speed_mps: float = 0.0
    direction_rad: float = 0.0

    def __post_init__(self) -> None:
        require_finite("current.speed_mps", self.speed_mps)
        require_finite("current.direction_rad", self.direction_rad)
        if self.speed_mps < 0.0:
            raise ConfigError(f"current.speed_mps = {self.speed_mps} must be >= 0")
        vel = np.array([self.speed_mps * math.cos(self.direction_rad),
                        self.speed_mps * math.sin(self.direction_rad)])
        vel.flags.writeable = False
        object.__setattr__(self, "_vel", vel)
        object.__setattr__(self, "_zero", np.zeros(2))
        self._zero.flags.writeable = False

    @classmethod
    def from_degrees(cls, speed_mps: float, direction_deg: float) -> ConstantCurrent:
        """Build from a speed and a direction in degrees from North (where it flows to)."""
        require_finite("current.direction_deg", direction_deg)
        return cls(float(speed_mps), math.radians(direction_deg))

    @property
    def velocity_ned(self) -> np.ndarray:
        """V_c in NED [m/s], shape (2,), read-only."""
        return self._vel

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        return self._vel, self._zero

    @property
    def is_constant(self) -> bool:
        """True: V_c_dot is zero at all times."""
        return True


@dataclass(frozen=True)
class GaussMarkov:
    """A bounded first-order Gauss-Markov (Ornstein-Uhlenbeck) process.

    x_dot = -(x - mean) / tau + w, discretised exactly on the sample period, then clipped
    to [lower, upper].

    Attributes:
        mean: long-run mean.
        std: stationary standard deviation (>= 0).
        tau_s: correlation time [s] (> 0).
        lower: lower bound.
        upper: upper bound.
    """

    mean: float
    std: float
    tau_s: float
    lower: float
    upper: float

    def __post_init__(self) -> None:
        for name in ("mean", "std", "tau_s", "lower", "upper"):
            require_finite(f"gauss_markov.{name}", getattr(self, name))
        if self.std < 0.0 or self.tau_s <= 0.0:
            raise ConfigError("gauss_markov.std must be >= 0 and gauss_markov.tau_s > 0")
        if not self.lower <= self.mean <= self.upper:
            raise ConfigError("gauss_markov: need lower <= mean <= upper")


@dataclass
class GaussMarkovCurrent(Current):
    """Current whose speed and direction are bounded Gauss-Markov processes, seeded.

    Speed and direction are sampled every ``period_s`` and the NED velocity is interpolated
    linearly in between, so V_c is continuous and V_c_dot piecewise constant. Samples are drawn
    in time order from one seeded generator, so the same seed gives the same current however it
    is queried.

    Attributes:
        speed: process of the speed [m/s] (its bounds must be >= 0).
        direction: process of the direction it flows to [rad from North].
        period_s: sample period [s].
        seed: seed of the generator.
    """

    speed: GaussMarkov
    direction: GaussMarkov
    period_s: float = 1.0
    seed: int = 0
    _vel: np.ndarray = field(init=False, repr=False)
    _rng: np.random.Generator = field(init=False, repr=False)
    _state: np.ndarray = field(init=False, repr=False)
    _slope: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        require_finite("current.period_s", self.period_s)
        if self.period_s <= 0.0:
            raise ConfigError("current.period_s must be > 0")
        if self.speed.lower < 0.0:
            raise ConfigError("current.speed.lower must be >= 0")
        self._rng = np.random.default_rng(self.seed)
        self._state = np.array([self.speed.mean, self.direction.mean])
        self._vel = self._velocity(self._state)[None, :]
        self._slope = np.zeros((0, 2))

    @staticmethod
    def _velocity(state: np.ndarray) -> np.ndarray:
        return np.array([state[0] * math.cos(state[1]), state[0] * math.sin(state[1])])

    def _extend(self, n_samples: int) -> None:
        procs = (self.speed, self.direction)
        phi = np.array([math.exp(-self.period_s / p.tau_s) for p in procs])
        mean = np.array([p.mean for p in procs])
        gain = np.array([p.std for p in procs]) * np.sqrt(1.0 - phi * phi)
        lo = np.array([p.lower for p in procs])
        hi = np.array([p.upper for p in procs])
        new = np.empty((n_samples, 2))
        noise = self._rng.standard_normal((n_samples, 2))
        state = self._state
        for k in range(n_samples):
            state = np.clip(mean + phi * (state - mean) + gain * noise[k], lo, hi)
            new[k] = self._velocity(state)
        self._state = state
        self._vel = np.concatenate([self._vel, new])

    def _index(self, t_s: float) -> int:
        k = int(t_s // self.period_s)
        if k + 1 >= len(self._vel):
            self._extend(max(k + 2 - len(self._vel), len(self._vel)))
            self._slope = np.diff(self._vel, axis=0) / self.period_s
        return k

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        k = self._index(t_s)
        slope = self._slope[k]
        return self._vel[k] + slope * (t_s - k * self.period_s), slope

    def breakpoints(self, t0_s: float, t1_s: float) -> np.ndarray:
        k0 = math.floor(t0_s / self.period_s) + 1
        k1 = math.ceil(t1_s / self.period_s)
        times = np.arange(k0, k1) * self.period_s
        return times[(times > t0_s) & (times < t1_s)]



@dataclass(frozen=True)
class StepCurrent(Current):
    """A current that changes once: ``before`` until ``t_change_s``, then a linear ramp over
    ``ramp_s`` to ``after``, which it keeps. V_c is continuous and V_c_dot piecewise constant
    (its two breakpoints), so the plant integrates it exactly, as it does a Gauss-Markov current;
    a ramp rather than a jump keeps the added-mass term M_A nu_c_dot finite.

    Attributes:
        before: NED velocity before the change [m/s], shape (2,).
        after: NED velocity after the ramp [m/s], shape (2,).
        t_change_s: when the ramp starts [s].
        ramp_s: how long it takes [s] (> 0).
    """

    before: tuple[float, float]
    after: tuple[float, float]
    t_change_s: float
    ramp_s: float

    def __post_init__(self) -> None:
        for name in ("t_change_s", "ramp_s"):
            require_finite(f"current.{name}", getattr(self, name))
        for x in (*self.before, *self.after):
            require_finite("current velocity", x)
        if self.ramp_s <= 0.0:
            raise ConfigError(f"current.ramp_s = {self.ramp_s} must be > 0")
        v0, v1 = np.array(self.before, dtype=float), np.array(self.after, dtype=float)
        slope = (v1 - v0) / self.ramp_s
        zero = np.zeros(2)
        for a in (v0, v1, slope, zero):
            a.flags.writeable = False
        object.__setattr__(self, "_v0", v0)
        object.__setattr__(self, "_v1", v1)
        object.__setattr__(self, "_slope", slope)
        object.__setattr__(self, "_zero", zero)

    @classmethod
    def from_degrees(cls, speed_mps: float, direction_deg: float, speed_after_mps: float,
                     direction_after_deg: float, t_change_s: float, ramp_s: float) -> StepCurrent:
        """Build from speeds and directions in degrees from North (where it flows to)."""
        for name, value in (("speed_mps", speed_mps), ("speed_after_mps", speed_after_mps)):
            require_finite(f"current.{name}", value)
            if value < 0.0:
                raise ConfigError(f"current.{name} = {value} must be >= 0")
        v0 = ConstantCurrent.from_degrees(speed_mps, direction_deg).velocity_ned
        v1 = ConstantCurrent.from_degrees(speed_after_mps, direction_after_deg).velocity_ned
        return cls((float(v0[0]), float(v0[1])), (float(v1[0]), float(v1[1])), float(t_change_s), float(ramp_s))

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        if t_s < self.t_change_s:
            return self._v0, self._zero
        if t_s >= self.t_change_s + self.ramp_s:
            return self._v1, self._zero
        return self._v0 + self._slope * (t_s - self.t_change_s), self._slope

    def breakpoints(self, t0_s: float, t1_s: float) -> np.ndarray:
        times = np.array([self.t_change_s, self.t_change_s + self.ramp_s])
        return times[(times > t0_s) & (times < t1_s)]
