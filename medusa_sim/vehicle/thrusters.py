"""The DSOR thruster model, the common/differential mode mapping (Eq. 2.18) and faults.

Chain, per thruster (DSOR's MEDUSA configurations): command [%] -> saturation at +-max_pct -> dead zone ->
RPM = 45 pct -> force = K RPM |RPM| [N] -> transport delay -> first-order lag on the force.
The static part and the delay are here (vectorised over all thrusters); the lag is MuJoCo's own
actuator dynamics (``dyntype="filter"``), so the RK4 integrator integrates it with the hull.
"""

from __future__ import annotations

import bisect
import math
import sys
from dataclasses import dataclass

import numpy as np

from controllers.fields import param
from medusa_sim.errors import ConfigError
from medusa_sim.vehicle.params import ThrusterParams

THRUSTERS = ("port", "stbd")


def percent_to_thrust(pct: np.ndarray, params: ThrusterParams) -> np.ndarray:
    """Static thruster map: saturation, dead zone and the RPM-squared force law.

    Args:
        pct: commands [%], any shape.
        params: thruster model.

    Returns:
        Commanded forces [N], same shape (the delay and lag come after).
    """
    p = np.clip(np.asarray(pct, dtype=float), -params.max_pct, params.max_pct)
    p = np.where(np.abs(p) < params.dead_zone_pct, 0.0, p)
    rpm = params.rpm_per_pct * p
    return params.thrust_coeff_n_per_rpm2 * rpm * np.abs(rpm)


def command_to_thrust(values: np.ndarray, unit: str, params: ThrusterParams) -> np.ndarray:
    """A command as the plant takes it, in newtons before the delay and the lag.

    Args:
        values: commands, any shape: percent (``unit`` "pct") or newtons ("n").
        unit: "pct" (the static map) or "n" (the limits and the dead zone's force applied).
        params: thruster model.

    Returns:
        Commanded forces [N], same shape.
    """
    if unit == "pct":
        return percent_to_thrust(values, params)
    f = np.clip(np.asarray(values, dtype=float), -params.max_thrust_n, params.max_thrust_n)
    dead = float(percent_to_thrust(np.array(params.dead_zone_pct), params))
    return np.where(np.abs(f) < dead, 0.0, f)


def thrust_to_percent(thrust_n: np.ndarray, params: ThrusterParams) -> np.ndarray:
    """Inverse of the force law (no saturation or dead zone applied): the command for a force.

    Args:
        thrust_n: desired forces [N], any shape.
        params: thruster model.

    Returns:
        Commands [%] whose RPM-squared force is the given one.
    """
    f = np.asarray(thrust_n, dtype=float)
    rpm = np.sign(f) * np.sqrt(np.abs(f) / params.thrust_coeff_n_per_rpm2)
    return rpm / params.rpm_per_pct


def common_differential(
    thrust_port_n: np.ndarray, thrust_stbd_n: np.ndarray, arm_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 2.18: tau_u = F_p + F_s, tau_r = l (F_p - F_s) (NED: port thrust turns to starboard).

    Args:
        thrust_port_n: port thrust [N].
        thrust_stbd_n: starboard thrust [N].
        arm_m: l, lateral arm of each thruster [m].

    Returns:
        (tau_u [N], tau_r [N m]).
    """
    return thrust_port_n + thrust_stbd_n, arm_m * (thrust_port_n - thrust_stbd_n)


def thrusts_from_modes(
    tau_u_n: np.ndarray, tau_r_nm: np.ndarray, arm_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of Eq. 2.18: the port and starboard thrusts for a common and differential mode.

    Args:
        tau_u_n: common mode, surge force [N].
        tau_r_nm: differential mode, yaw moment [N m].
        arm_m: l [m].

    Returns:
        (F_p [N], F_s [N]), unsaturated.
    """
    half_diff = 0.5 * np.asarray(tau_r_nm, dtype=float) / arm_m
    half_sum = 0.5 * np.asarray(tau_u_n, dtype=float)
    return half_sum + half_diff, half_sum - half_diff


@dataclass(frozen=True)
class ThrusterFault:
    """A thruster fault over a time window [t_start_s, t_end_s).

    While several faults of one thruster are active, its gain is the product of their
    remaining fractions and the latest stuck fault holds it; when the last one ends the
    thruster is healthy again (it follows its commands through its delay and lag).

    Attributes:
        vehicle: vehicle name.
        thruster: "port", "stbd" or "both".
        t_start_s: time the fault appears [s].
        t_end_s: time it ends [s] (inf: never).
        kind: "loss" (the thruster gives only 1 - fraction of its thrust) or "stuck" (it stops
            following commands and holds the thrust it delivered at t_start_s, or
            ``stuck_thrust_n`` if given, which it approaches through its lag).
        fraction: lost fraction of thrust for "loss", in [0, 1].
        stuck_thrust_n: thrust a stuck thruster settles to [N]; None holds the current one.
    """

    vehicle: str = param(doc="the vehicle's name (auv0, asv1, ...)")
    thruster: str = param(doc='"port", "stbd" or "both"')
    t_start_s: float = param(doc="time the fault appears", unit="s", ge=0.0)
    kind: str = param("loss", doc='"loss" (a fraction of the thrust lost) or "stuck" (the thrust held)')
    fraction: float = param(1.0, doc="lost fraction of thrust (kind = loss)", unit="1", ge=0.0, le=1.0)
    stuck_thrust_n: float | None = param(None, doc="thrust a stuck thruster settles to (false: the one it gives "
                                         "then)", unit="N", ge=-1000.0, le=1000.0)
    t_end_s: float = param(math.inf, doc="time it ends (the thruster heals; inf: never)", unit="s", gt=0.0,
                           allow_inf=True)

    def __post_init__(self) -> None:
        if self.thruster not in (*THRUSTERS, "both"):
            raise ConfigError(f"fault.thruster = {self.thruster!r}: expected 'port', 'stbd' or 'both'")
        if self.kind not in ("loss", "stuck"):
            raise ConfigError(f"fault.kind = {self.kind!r}: expected 'loss' or 'stuck'")
        if not math.isfinite(self.t_start_s) or self.t_start_s < 0.0:
            raise ConfigError(f"fault.t_start_s = {self.t_start_s} must be finite and >= 0")
        if math.isnan(self.t_end_s) or self.t_end_s <= self.t_start_s:
            raise ConfigError(f"fault.t_end_s = {self.t_end_s} must be after t_start_s = {self.t_start_s}")
        if not 0.0 <= self.fraction <= 1.0:
            raise ConfigError(f"fault.fraction = {self.fraction} must be in [0, 1]")
        if self.stuck_thrust_n is not None and not math.isfinite(self.stuck_thrust_n):
            raise ConfigError("fault.stuck_thrust_n must be finite")

    @property
    def thruster_indices(self) -> tuple[int, ...]:
        """Indices into :data:`THRUSTERS` of the thrusters it affects."""
        return (0, 1) if self.thruster == "both" else (THRUSTERS.index(self.thruster),)

    @property
    def motors_off(self) -> bool:
        """Both thrusters give nothing: the one fault a unicycle can also have (it stops)."""
        return self.thruster == "both" and self.kind == "loss" and self.fraction == 1.0

    def steps(self, dt_s: float) -> tuple[int, int]:
        """The steps [k0, k1) of a grid of step dt_s it is on: it starts and ends on the steps
        nearest to its times (k1 = sys.maxsize for a fault that never ends). Both plants use
        it, the MuJoCo one on its physics steps, the kinematic one on its control steps."""
        k1 = sys.maxsize if math.isinf(self.t_end_s) else math.floor(self.t_end_s / dt_s + 0.5)
        return math.floor(self.t_start_s / dt_s + 0.5), k1


class DelayLine:
    """Transport delay of a zero-order-held vector signal.

    The signal u(t) is piecewise constant, changing at the times it is pushed; the line's output
    is u(t - delay). The plant reads the output's switch times within each control period and
    steps MuJoCo exactly to them, so a delay that is not a multiple of the physics step costs
    nothing in accuracy.

    Attributes:
        delay_s: the transport delay [s].
        kept: how many inputs the line keeps (the one held now and those still to come out).
    """

    def __init__(self, delay_s: float, size: int) -> None:
        """Create an idle line.

        Args:
            delay_s: transport delay [s] (>= 0).
            size: length of the signal vector.
        """
        self.delay_s = float(delay_s)
        self.size = int(size)
        self.reset()

    def reset(self, value: np.ndarray | None = None) -> None:
        """Forget every command: the input is ``value`` (default zero) for all past time."""
        # the inputs kept, in time order, as arrays (so that compiled code can read them): the
        # first `kept` rows of each; the first time is -inf (the input for all past time)
        self._times = np.full(4, -math.inf)
        self._values = np.zeros((4, self.size))
        if value is not None:
            self._values[0] = np.asarray(value, dtype=float)
        self.kept = 1

    def push(self, t_s: float, value: np.ndarray) -> None:
        """Set the input from time t on (t must not go back in time).

        Args:
            t_s: time of the change [s].
            value: the new input.
        """
        last = self.kept - 1
        if t_s < self._times[last]:
            raise ConfigError(f"delay line: command time {t_s} s goes back in time")
        value = np.asarray(value, dtype=float)
        if value.tolist() == self._values[last].tolist():  # unchanged (np.array_equal, at a third of its cost)
            return
        if t_s == self._times[last]:
            self._values[last] = value
            return
        if self.kept == len(self._times):  # full: twice the room
            self._times = np.concatenate([self._times, np.full(len(self._times), math.inf)])
            self._values = np.concatenate([self._values, np.zeros_like(self._values)])
        self._times[self.kept] = t_s
        self._values[self.kept] = value
        self.kept += 1

    def output(self, t_s: float) -> np.ndarray:
        """The delayed input u(t - delay), at any t not before the last :meth:`forget`.

        Args:
            t_s: time [s].

        Returns:
            The output vector (a view of the line's storage, valid until the next push or
            forget: do not modify it).
        """
        k = bisect.bisect_right(self._times, t_s - self.delay_s, 0, self.kept) - 1
        if k < 0:
            raise ValueError(f"delay line: output at t = {t_s} s, before the inputs forgotten")
        return self._values[k]

    def forget(self, t_s: float) -> None:
        """Drop the inputs that no output at t or later gives (those replaced by t - delay).

        Args:
            t_s: the earliest time [s] an output will be asked for from now on.
        """
        a = t_s - self.delay_s
        drop = 0
        while self.kept - drop > 1 and self._times[drop + 1] <= a:
            drop += 1
        if drop:
            keep = self.kept - drop
            self._times[:keep] = self._times[drop:self.kept]
            self._values[:keep] = self._values[drop:self.kept]
            self.kept = keep

    def switch_times(self, t0_s: float, t1_s: float) -> list[float]:
        """Times in (t0, t1) at which the output changes (the pushes, delayed).

        Args:
            t0_s: start [s].
            t1_s: end [s].

        Returns:
            Sorted times [s].
        """
        return [t + self.delay_s for t in self._times[1:self.kept].tolist() if t0_s < t + self.delay_s < t1_s]

    def held(self) -> tuple[np.ndarray, np.ndarray, int]:
        """The inputs kept, for compiled readers: (times [s], (rows, size) values, how many of
        the rows are kept); rows past those are free room. Valid until the next push or forget."""
        return self._times, self._values, self.kept
