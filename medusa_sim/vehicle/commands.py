"""The thruster commands on their way to MuJoCo: limits and dead zone, then the delay.

:class:`ThrusterLimits` turns a command (percent, newtons, or common and differential modes)
into the thrust each thruster is asked for; :class:`CommandSchedule` holds what was asked when
and gives what the thrusters receive at any later time, after their transport delay.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from medusa_sim.rows import row_index
from medusa_sim.vehicle.params import ThrusterParams
from medusa_sim.vehicle.thrusters import DelayLine, percent_to_thrust, thrusts_from_modes


class ThrusterLimits:
    """Every vehicle's thruster limits: saturation and dead zone (per vehicle, both thrusters
    alike), and the lever arm of the differential mode."""

    def __init__(self, thrusters: Sequence[ThrusterParams], arm_m: np.ndarray) -> None:
        """Args:
            thrusters: each vehicle's thruster parameters, in row order.
            arm_m: (N,) each vehicle's thruster arm [m] (half the distance between them).
        """
        self._thrusters = list(thrusters)
        self._arm_m = arm_m
        self._max_n = np.array([[tp.max_thrust_n] for tp in self._thrusters])
        self._min_n = -self._max_n
        self._dead_n = np.array([[float(percent_to_thrust(np.array(tp.dead_zone_pct), tp))]
                                 for tp in self._thrusters])

    def from_percent(self, pct: np.ndarray) -> np.ndarray:
        """(N, 2) the thrust [N] of (N, 2) commands in percent (its curve, dead zone, limits)."""
        cmd = np.empty((len(self._thrusters), 2))
        for k, tp in enumerate(self._thrusters):
            cmd[k] = percent_to_thrust(pct[k], tp)
        return cmd

    def limited(self, thrust_n: np.ndarray) -> np.ndarray:
        """(N, 2) thrust commands [N] clipped to the limits, zero inside the dead zone."""
        clipped = np.minimum(np.maximum(thrust_n, self._min_n), self._max_n)
        return np.where(np.abs(clipped) < self._dead_n, 0.0, clipped)

    def from_modes(self, tau_u_n: np.ndarray, tau_r_nm: np.ndarray) -> np.ndarray:
        """(N, 2) port and starboard thrust [N] of the common mode tau_u [N] and the
        differential mode tau_r [N m] (inverse of Eq. 2.18), before the limits."""
        fp, fs = thrusts_from_modes(tau_u_n, tau_r_nm, self._arm_m)
        return np.stack([fp, fs], axis=1)


class CommandSchedule:
    """The thrust commands over time and what the thrusters receive after their delay.

    Vehicles whose thrusters share a delay share one :class:`DelayLine` (one push, one lookup
    for all of them).

    Attributes:
        min_delay_s: the shortest delay [s]: a command acts no earlier than this after it is
            given.
    """

    def __init__(self, delays_s: Sequence[float]) -> None:
        """Args:
            delays_s: each vehicle's thruster delay [s], in row order.
        """
        groups: dict[float, list[int]] = {}
        for k, delay in enumerate(delays_s):
            groups.setdefault(delay, []).append(k)
        self._lines = [(DelayLine(d, 2 * len(rows)), row_index(rows)) for d, rows in groups.items()]
        self.min_delay_s = min(groups)

    def reset(self, thrust_n: np.ndarray | None = None) -> None:
        """Forget every command: the thrusters have received ``thrust_n`` ((N, 2) [N]; default
        zero) for all past time."""
        for line, rows in self._lines:
            line.reset(None if thrust_n is None else thrust_n[rows].ravel())

    def push(self, t_s: float, thrust_n: np.ndarray) -> None:
        """Command (N, 2) thrusts [N] from t [s] on (t must not go back in time)."""
        for line, rows in self._lines:
            line.push(t_s, thrust_n[rows].ravel())

    def received(self, t_s: float, out: np.ndarray) -> None:
        """(N, 2) out: what the thrusters receive at t [s] (the commands delayed) [N]."""
        for line, rows in self._lines:
            out[rows] = line.output(t_s).reshape(-1, 2)

    def forget(self, t_s: float) -> None:
        """Drop the commands no time from t [s] on receives."""
        for line, _ in self._lines:
            line.forget(t_s)

    def switch_times(self, t0_s: float, t1_s: float) -> list[float]:
        """Times in (t0, t1) [s] at which what the thrusters receive changes."""
        return [t for line, _ in self._lines for t in line.switch_times(t0_s, t1_s)]

    @property
    def single_line(self) -> DelayLine | None:
        """The one line when every vehicle's thrusters share a delay (its rows are then every
        vehicle's, in order: (2 N,) values), else None."""
        return self._lines[0][0] if len(self._lines) == 1 else None
