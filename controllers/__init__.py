"""Kinematic control laws of the thesis (PF, CPF, ETC, MPF, filters, CMFC).

Python, numpy and numba (the filter bank's prediction is a compiled kernel, tested against
filterpy's predict): never imports mujoco or rerun, so the same objects drive the
kinematic plant and the MuJoCo plant.
"""
