"""Kinematic control laws of the thesis (PF, CPF, ETC, MPF, filters, CMFC).

Pure Python and numpy: never imports mujoco or rerun, so the same objects drive the kinematic
plant and the MuJoCo plant.
"""
