"""What the plant answers about its state now, and what has been evaluated at it.

MuJoCo's derived quantities (``sensordata``) are those of the last evaluation, which ``mj_step``
leaves at the start of its last step. The readout knows what has been evaluated at the state as
it is: nothing, ``mj_forward``, or ``mj_forward`` and the compiled advance's end-state sample
(:func:`medusa_sim.vehicle.native_step._sample`: the same operations as the Python answers here,
done in the kernel); it answers from the sample where there is one, and evaluates only when it
must.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from typing import NamedTuple

import mujoco
import numpy as np

from medusa_sim.vehicle import frames
from medusa_sim.vehicle.frames import ned_to_body_velocity
from medusa_sim.vehicle.hydro import relative_body_velocity
from medusa_sim.vehicle.native_step import DVL, GPS, GYRO, NU_BODY, NU_R_BODY, THRUST
from medusa_sim.vehicle.passive import installed


class Evaluated(enum.Enum):
    """What has been evaluated at the state as it is now: nothing (STALE), ``mj_forward``
    (FORWARD: sensordata current), or mj_forward and the compiled advance's end-state sample
    (SAMPLE)."""

    STALE = 0
    FORWARD = 1
    SAMPLE = 2


class SensorData(NamedTuple):
    """What the MJCF sensors read, in NED (see :meth:`StateReadout.sensors`)."""

    gps_position: np.ndarray
    dvl_velocity: np.ndarray
    gyro: np.ndarray


class StateReadout:
    """The body velocities, the delivered thrust and the sensors of a plant's state.

    Attributes:
        evaluated: what has been evaluated at the state as it is now.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, sensor_rows: tuple[np.ndarray, ...],
                 sample: np.ndarray, n_vehicles: int) -> None:
        """Args:
            model, data: the plant's.
            sensor_rows: (N, 3) sensordata indices of the GPS, the DVL and the gyro.
            sample: (N, SAMPLE_COLUMNS) the compiled advance's end state (written there).
            n_vehicles: N.
        """
        self._model, self._data = model, data
        self._pose = data.qpos.reshape(n_vehicles, 3)
        self._vel = data.qvel.reshape(n_vehicles, 3)
        self._act = data.act.reshape(n_vehicles, 2)
        self._gain = model.actuator_gainprm[:, 0].reshape(n_vehicles, 2)
        self._gps_rows, self._dvl_rows, self._gyro_rows = sensor_rows
        self._sample = sample
        self.evaluated = Evaluated.STALE

    def forward(self) -> None:
        """mj_forward with the hydrodynamic force (so qacc and qfrc_passive are the model's)."""
        with installed():
            mujoco.mj_forward(self._model, self._data)
        self.evaluated = Evaluated.FORWARD

    def nu_body(self) -> np.ndarray:
        """(N, 3) body velocity over ground u, v [m/s], r [rad/s]."""
        if self.evaluated is Evaluated.SAMPLE:
            return self._sample[:, NU_BODY].copy()
        return ned_to_body_velocity(self._pose[:, 2], self._vel)

    def nu_r_body(self, current_ned: Callable[[], np.ndarray]) -> np.ndarray:
        """(N, 3) body velocity relative to the water u_r, v_r [m/s], r [rad/s]; ``current_ned``
        gives the water's velocity now [m/s] (asked only without a sample: it holds its own)."""
        if self.evaluated is Evaluated.SAMPLE:
            return self._sample[:, NU_R_BODY].copy()
        return relative_body_velocity(self._pose, self._vel, current_ned())

    def thrust_n(self) -> np.ndarray:
        """(N, 2) thrust delivered now by the port and starboard thrusters [N]."""
        if self.evaluated is Evaluated.SAMPLE:
            return self._sample[:, THRUST].copy()
        return self._gain * self._act

    def sensors(self) -> SensorData:
        """The MJCF sensors of every vehicle, in NED (evaluated first if nothing is)."""
        if self.evaluated is Evaluated.SAMPLE:  # a compiled advance evaluated them at its end, in the same operations
            sample = self._sample
            return SensorData(sample[:, GPS].copy(), sample[:, DVL].copy(), sample[:, GYRO].copy())
        # mj_step leaves sensordata at the start of the last step: evaluate it at the state now
        # (a pure function of the state; the next step recomputes everything it uses), unless an
        # advance just did
        if self.evaluated is Evaluated.STALE:
            self.forward()
        data = self._data.sensordata
        return SensorData(frames.world_to_ned(data[self._gps_rows]), frames.flu_to_frd(data[self._dvl_rows]),
                          frames.flu_to_frd(data[self._gyro_rows]))
