"""The per-step hydrodynamic force compiled with numba: the hot path of every dynamic run.

Same equations as :func:`medusa_sim.vehicle.hydro.applied_force_ned` (the readable numpy form, which
the tests hold this against to 1e-12), for the case the plant uses, where MuJoCo's mass matrix is
exact on surge and yaw (``HydroCoefficients.thrust_exact``). One loop over the vehicles in
machine code instead of ~40 numpy calls on five-element arrays: about 1 us per step instead of
~20 us, which is most of the plant's cost beyond ``mj_step`` itself.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, fastmath=False)
def applied_force_ned_kernel(pose, vel, vcx, vcy, added, lin, quad, scale, out):  # pragma: no cover
    """Write the generalised hydrodynamic force of every vehicle into out (N, 3).

    Args:
        pose: (N, 3) x, y, psi. vel: (N, 3) x_dot, y_dot, r. vcx, vcy: uniform current [m/s].
        added, lin, quad, scale: (N, 3) HydroCoefficients arrays. out: (N, 3) output.
    """
    for k in range(pose.shape[0]):
        c = math.cos(pose[k, 2])
        s = math.sin(pose[k, 2])
        dx = vel[k, 0] - vcx
        dy = vel[k, 1] - vcy
        ur = c * dx + s * dy
        vr = c * dy - s * dx
        r = vel[k, 2]
        dm = added[k, 1] - added[k, 0]
        f_u = scale[k, 0] * (dm * r * vr - (lin[k, 0] + quad[k, 0] * abs(ur)) * ur)
        f_v = scale[k, 1] * (dm * r * ur - (lin[k, 1] + quad[k, 1] * abs(vr)) * vr)
        f_r = scale[k, 2] * (-dm * ur * vr - (lin[k, 2] + quad[k, 2] * abs(r)) * r)
        out[k, 0] = c * f_u - s * f_v
        out[k, 1] = s * f_u + c * f_v
        out[k, 2] = f_r

