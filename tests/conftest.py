"""Shared fixtures and helpers for the physics regressions."""

from __future__ import annotations

import numpy as np
import pytest

from medusa_sim.vehicle.plant import MujocoPlant
from medusa_sim.vehicle.scene import VehicleSpec, build_scene


def run_schedule(plant: MujocoPlant, times_s: np.ndarray, thrust_n: np.ndarray,
                 t_end_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Drive vehicle 0 with held thrust commands issued at the given times.

    Returns:
        (t, pose) sampled at every physics step including t = 0: shapes (K,), (K, 3).
    """
    dt = plant.dt
    n = int(round(t_end_s / dt))
    pose = np.empty((n + 1, 3))
    pose[0] = plant.pose_ned[0]
    j = 0
    for k in range(n):
        while j < len(times_s) and times_s[j] < (k + 1) * dt - 1e-12:
            plant.command_thrust(thrust_n[j][None, :], at_s=max(float(times_s[j]), plant.t_s))
            j += 1
        plant.step()
        pose[k + 1] = plant.pose_ned[0]
    return np.arange(n + 1) * dt, pose


@pytest.fixture
def one_vehicle():
    """Factory of a one-vehicle plant: one_vehicle(**spec_kwargs, current=..., timestep_s=...)."""

    def make(current=None, timestep_s=None, faults=(), **spec):
        scene = build_scene([VehicleSpec("medusa", **spec)], timestep_s=timestep_s)
        return MujocoPlant(scene, current=current, faults=faults)

    return make
