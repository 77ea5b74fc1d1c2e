"""medusa-sim: MEDUSA-class vehicles in MuJoCo with the thesis's 3-DOF hydrodynamics."""

import os as _os

# Offscreen rendering must pick its GL backend before mujoco is first imported: EGL works
# headless on the CPU (Mesa) and on GPUs. A user's own MUJOCO_GL wins.
_os.environ.setdefault("MUJOCO_GL", "egl")

#: The public API by the module that defines it, imported on first use (PEP 562), so that a light
#: module of the package (the command line's entry point, the errors) imports no simulator.
_LAZY = {"Mode": "medusa_sim.sim.loop", "RunResult": "medusa_sim.sim.loop", "Scenario": "medusa_sim.sim.scenario",
         "simulate": "medusa_sim.sim.scenario", "scenarios": "medusa_sim.sim.scenarios",
         "write_run": "medusa_sim.output.outputs", "load_run": "medusa_sim.output.outputs",
         "validate": "medusa_sim.api", "sweep": "medusa_sim.api", "campaign": "medusa_sim.api"}

__all__ = ["Mode", "RunResult", "Scenario", "campaign", "load_run", "scenarios", "simulate", "sweep", "validate",
           "write_run"]


def __getattr__(name: str):
    """The public API's names, imported on first use, and ``__version__``, the installed
    distribution's (from its metadata)."""
    import importlib

    if name == "__version__":
        return importlib.import_module("medusa_sim.listing").version()
    if name not in _LAZY:
        raise AttributeError(f"module 'medusa_sim' has no attribute {name!r}")
    module = importlib.import_module(_LAZY[name])
    value = module if _LAZY[name].endswith(f".{name}") else getattr(module, name)
    globals()[name] = value
    return value
