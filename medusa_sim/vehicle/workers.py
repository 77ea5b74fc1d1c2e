"""What a worker process of a pool sets up before its runs (kept light: the parent that builds
the pool imports this module, not MuJoCo)."""

from __future__ import annotations


def one_core_per_run() -> None:
    """Make this process's plants step in the run's own thread: a pool runs one run per core, and
    the plant's physics thread would take a second core from the next worker
    (:attr:`medusa_sim.vehicle.plant.MujocoPlant.threaded`)."""
    from medusa_sim.vehicle.plant import MujocoPlant

    MujocoPlant.threaded = False
