"""medusa-sim: MEDUSA-class vehicles in MuJoCo with the thesis's 3-DOF hydrodynamics."""

import os as _os

# Offscreen rendering must pick its GL backend before mujoco is first imported: EGL works
# headless on the CPU (Mesa) and on GPUs. A user's own MUJOCO_GL wins.
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

from medusa_sim.sim import scenarios
from medusa_sim.sim.loop import Mode, RunResult
from medusa_sim.sim.scenario import Scenario, simulate

__all__ = ["Mode", "RunResult", "Scenario", "scenarios", "simulate"]
