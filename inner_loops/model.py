"""What the low-level loops know of the vehicle: Eq. 2.19-2.22 coefficients, as data.

The simulator builds it from its vehicle parameters (``medusa_sim.vehicle.params``:
``loop_model(params)``), so the loops use the same Table 2.2 numbers as the plant, from the one
place they live; this package knows nothing of the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class LoopModel:
    """Surge and yaw model of one MEDUSA (Eq. 2.19/2.20) and its actuation limits.

    Attributes:
        m_u: m - X_udot [kg].
        m_v: m - Y_vdot [kg].
        m_r: I_z - N_rdot [kg m^2].
        d_u_lin: -X_u [kg/s].
        d_u_quad: -X_|u|u [kg/m].
        d_r_lin: -N_r [kg m^2/s].
        d_r_quad: -N_|r|r [kg m^2].
        d_v_lin: -Y_v [kg/s].
        arm_m: thruster arm l [m].
        max_thrust_n: per-thruster limit [N].
        dead_zone_n: smallest thrust a thruster delivers [N].
        lag_s: thruster lag time constant [s].
        delay_s: thruster transport delay [s].
    """

    m_u: float
    m_v: float
    m_r: float
    d_u_lin: float
    d_u_quad: float
    d_r_lin: float
    d_r_quad: float
    d_v_lin: float
    arm_m: float
    max_thrust_n: float
    dead_zone_n: float
    lag_s: float
    delay_s: float

    @property
    def m_uv(self) -> float:
        """m_u - m_v [kg] (the Munk-moment coefficient of Eq. 2.19)."""
        return self.m_u - self.m_v

    def surge_damping_force(self, u):
        """d_u(u) u = (-X_u - X_|u|u |u|) u [N], the thrust that holds speed u through the water."""
        return (self.d_u_lin + self.d_u_quad * abs(u)) * u

    def yaw_damping_moment(self, r):
        """d_r(r) r [N m], the moment that holds yaw rate r."""
        return (self.d_r_lin + self.d_r_quad * abs(r)) * r

    @property
    def max_surge_force_n(self) -> float:
        """Both thrusters at full forward thrust [N]."""
        return 2.0 * self.max_thrust_n

    @property
    def max_speed_mps(self) -> float:
        """Steady speed at full common-mode thrust [m/s]."""
        a, b, c = self.d_u_quad, self.d_u_lin, -self.max_surge_force_n
        return (-b + (b * b - 4 * a * c) ** 0.5) / (2 * a)
