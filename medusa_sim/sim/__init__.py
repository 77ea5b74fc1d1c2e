"""The simulation: the one loop that owns time, its plants (kinematic and MuJoCo), sensors, and the
scenarios (registry and TOML).
"""
