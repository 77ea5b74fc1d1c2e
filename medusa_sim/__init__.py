"""medusa-sim: MEDUSA-class vehicles in MuJoCo with the thesis's 3-DOF hydrodynamics."""

__version__ = "0.1.0"
