"""The MuJoCo vehicle and its physics: parameters, MJCF assembly, the NED frames, hydrodynamics, the
MuJoCo plant, currents, thrusters, the CasADi reference, inner-loop tracking and open-loop replay.
"""
