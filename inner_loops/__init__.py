"""Low-level surge, yaw-rate and heading loops and thrust allocation.

Never imports mujoco or rerun: parameters come in as data.
"""
