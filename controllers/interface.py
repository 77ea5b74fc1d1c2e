"""The contract between a controller and the simulator that runs it.

The simulator owns time. Once per control period it hands the controller what the vehicles'
sensors and navigation report (:class:`Measurements`) and applies what the controller returns
(:class:`Commands`) to whichever plant runs: the kinematic unicycle or the MuJoCo hulls through
their inner loops. A controller is any object with::

    reset(vehicles, dt_s, first)        # before the first step
    step(t_s, measurements) -> Commands  # once per control period

and optionally a ``telemetry`` attribute (a NamedTuple of floats or arrays, refreshed by each
step) that the simulator records every step into ``RunResult.control`` (the Rerun log and the
metrics read the formation controller's fields from there; another controller's fields are in the
result, not in the log). Nothing here imports the simulator, MuJoCo or Rerun: the same objects
drive both plants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from controllers._lists import all_finite
from controllers.errors import ConfigError


class Role(StrEnum):
    """What a vehicle is: an AUV (submerged, acoustic links) or an ASV (surface, GPS, WiFi)."""

    AUV = "auv"
    ASV = "asv"


class Steering(StrEnum):
    """Which of a vehicle's commands its inner loops track (dynamic mode): the yaw rate (the
    AUVs of the thesis) or the heading (the ASVs). The kinematic plant always takes the yaw rate."""

    YAW_RATE = "yaw_rate"
    HEADING = "heading"


@dataclass(frozen=True)
class VehicleInfo:
    """What a controller may know of a vehicle before the run.

    Attributes:
        name: unique name (``auv0``, ``asv1``, ...).
        role: AUV or ASV.
        steering: what its inner loops track in dynamic mode.
    """

    name: str
    role: Role
    steering: Steering


class RangeFix(NamedTuple):
    """Acoustic ranges taken at one instant.

    Attributes:
        ranges_m: (Na, M) horizontal range from each AUV to each measuring ASV [m].
        trackers_ned: (M, 2) the measuring ASVs' GPS positions at that instant [m].
    """

    ranges_m: np.ndarray
    trackers_ned: np.ndarray


class Measurements(NamedTuple):
    """What the controllers see at one control instant (N vehicles in the scenario's order).

    Attributes:
        pose_ned: (N, 3) navigation pose (x North, y East [m], the direction the law is fed [rad]:
            the heading on the unicycle, the course through the water on the dynamic hulls).
        velocity_ned: (N, 2) velocity over ground over the last control period [m/s] (zero before
            the first step).
        yaw_rate_radps: (N,) gyro yaw rate [rad/s].
        dvl_water_ned: (N, 2) DVL water-track velocity rotated to NED [m/s], or None on instants
            without a DVL sample (the first one, or a scenario without DVLs).
        ranges: the acoustic ranges of this instant, or None when none were taken.
    """

    pose_ned: np.ndarray
    velocity_ned: np.ndarray
    yaw_rate_radps: np.ndarray
    dvl_water_ned: np.ndarray | None
    ranges: RangeFix | None


class Commands(NamedTuple):
    """One control period's commands, one entry per vehicle.

    Attributes:
        surge_mps: (N,) surge speed through the water [m/s].
        yaw_rate_radps: (N,) yaw-rate command [rad/s] (what the kinematic plant integrates, and
            what yaw-rate-steered vehicles track in dynamic mode).
        heading_rad: (N,) heading reference [rad] for heading-steered vehicles (NaN where unused).
    """

    surge_mps: np.ndarray
    yaw_rate_radps: np.ndarray
    heading_rad: np.ndarray

    @classmethod
    def of(cls, surge_mps, yaw_rate_radps, heading_rad=None) -> Commands:
        """Commands from sequences of floats (heading NaN when not given)."""
        u = np.asarray(surge_mps, dtype=float)
        r = np.asarray(yaw_rate_radps, dtype=float)
        psi = np.full(u.shape, math.nan) if heading_rad is None else np.asarray(heading_rad, dtype=float)
        return cls(u, r, psi)

    def check(self, vehicles: tuple[VehicleInfo, ...], t_s: float, heading_rows: list[int]) -> None:
        """Refuse commands of the wrong shape or a non-finite command a plant would use.

        Args:
            vehicles: the vehicles, in row order.
            t_s: time, for the message [s].
            heading_rows: rows of the heading-steered vehicles (whose heading is used).

        Raises:
            ConfigError: naming the vehicle, the command and the time.
        """
        n = len(vehicles)
        if self.surge_mps.shape == self.yaw_rate_radps.shape == self.heading_rad.shape == (n,):
            psi = self.heading_rad.tolist()
            if all_finite(self.surge_mps.tolist() + self.yaw_rate_radps.tolist() + [psi[j] for j in heading_rows]):
                return  # every used command finite
        for name in ("surge_mps", "yaw_rate_radps", "heading_rad"):
            if getattr(self, name).shape != (n,):
                raise ConfigError(f"controller at t = {t_s:.3f} s: {name} has shape "
                                  f"{getattr(self, name).shape}, expected ({n},)")
        for j, v in enumerate(vehicles):
            used = [("surge_mps", self.surge_mps[j]), ("yaw_rate_radps", self.yaw_rate_radps[j])]
            if j in heading_rows:
                used.append(("heading_rad", self.heading_rad[j]))
            for name, value in used:
                if not math.isfinite(value):
                    raise ConfigError(f"controller at t = {t_s:.3f} s: {name} of vehicle {v.name!r} "
                                      f"is {value}")


def heading_rows(vehicles: tuple[VehicleInfo, ...]) -> list[int]:
    """Rows of the heading-steered vehicles (whose heading command is used)."""
    return [j for j, v in enumerate(vehicles) if v.steering is Steering.HEADING]


@runtime_checkable
class Controller(Protocol):
    """Any controller the simulator can run (see the module docstring)."""

    def reset(self, vehicles: tuple[VehicleInfo, ...], dt_s: float, first: Measurements) -> None:
        """Start from the first measurements (the vehicles' start poses)."""

    def step(self, t_s: float, measurements: Measurements) -> Commands:
        """Commands for the control period starting at t_s."""
