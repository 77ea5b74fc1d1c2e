"""Thruster faults applied to MuJoCo's actuators on their physics steps.

A loss scales an actuator's gain; a stuck thruster stops following its commands and is driven
to the thrust it holds instead. Each fault acts from the physics step nearest to its start to the
one nearest to its end (:meth:`ThrusterFault.steps`); the actuators' state is rebuilt from every
active fault at each step where one starts or ends.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import numpy as np

from medusa_sim.errors import ConfigError
from medusa_sim.vehicle.thrusters import ThrusterFault


class FaultApplier:
    """The faults of one plant and what they do to its actuators.

    Attributes:
        faults: the faults, by start time.
    """

    def __init__(self, faults: Sequence[ThrusterFault], names: Sequence[str], dt_s: float,
                 gain: np.ndarray, act: np.ndarray) -> None:
        """Args:
            faults: the faults (each naming a vehicle of ``names``).
            names: the vehicles, in row order.
            dt_s: the physics step [s].
            gain: (N, 2) view of the actuators' gains (written here).
            act: (N, 2) view of the thrusters' lag states [N] (a stuck fault reads the thrust
                it holds from it as it starts).

        Raises:
            ConfigError: a fault on a vehicle not in ``names``.
        """
        faults = list(faults)
        for f in faults:
            if f.vehicle not in names:
                raise ConfigError(f"fault.vehicle = {f.vehicle!r} is not in the scene {list(names)}")
        self.faults = sorted(faults, key=lambda f: f.t_start_s)
        self._rows = [list(names).index(f.vehicle) for f in self.faults]
        self._steps = [f.steps(dt_s) for f in self.faults]
        self._events = sorted({k for window in self._steps for k in window if k < sys.maxsize})
        self._dt_s = dt_s
        self._gain, self._act = gain, act
        self._stuck = np.zeros(gain.shape, dtype=bool)
        self.reset()

    def __bool__(self) -> bool:
        return bool(self.faults)

    def reset(self) -> None:
        """No fault active yet: full gains, no thruster stuck."""
        self._gain[:] = 1.0
        self._stuck[:] = False
        self._any_stuck = False
        self._stuck_value = np.zeros(self._gain.shape)
        self._next_event = 0
        self._held_n: dict[int, float] = {}  # a stuck fault's thrust, fixed when it starts

    def event_times(self, t0_s: float, t1_s: float) -> list[float]:
        """Times in (t0, t1) [s] where a fault starts or ends (on its step)."""
        return [k * self._dt_s for k in self._events if t0_s < k * self._dt_s < t1_s]

    def sync(self, k: int) -> None:
        """Apply the faults' starts and ends up to physics step k."""
        if not self._events:
            return
        passed = self._next_event
        while self._next_event < len(self._events) and self._events[self._next_event] <= k:
            self._next_event += 1
        if self._next_event > passed:
            self._apply(k)

    def hold_stuck(self, ctrl: np.ndarray) -> None:
        """(N, 2) ctrl: the stuck thrusters' commands replaced by the thrust they hold [N]."""
        if self._any_stuck:
            ctrl[self._stuck] = self._stuck_value[self._stuck]

    def _apply(self, k: int) -> None:
        """The gains and stuck values from the faults active on physics step k: a gain is the
        product of the remaining fractions of its active losses; the latest active stuck fault
        holds its thruster (at the thrust delivered when it started, unless it names one)."""
        self._gain[:] = 1.0
        self._stuck[:] = False
        for i, (fault, row, (k0, k1)) in enumerate(zip(self.faults, self._rows, self._steps, strict=True)):
            if not k0 <= k < k1:
                continue
            for j in fault.thruster_indices:
                if fault.kind == "loss":
                    self._gain[row, j] *= 1.0 - fault.fraction
                    continue
                key = 2 * i + j
                if key not in self._held_n:
                    self._held_n[key] = (float(self._act[row, j]) if fault.stuck_thrust_n is None
                                         else fault.stuck_thrust_n)
                self._stuck[row, j] = True
                self._stuck_value[row, j] = self._held_n[key]
        self._any_stuck = bool(self._stuck.any())
