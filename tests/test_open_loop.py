"""Open-loop facts of the 3-DOF MEDUSA model that a correct simulation reproduces (SPEC 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from medusa_sim.vehicle.currents import ConstantCurrent
from medusa_sim.vehicle.hydro import HydroCoefficients


def steady_surge(tau_n: float) -> float:
    """Positive root of 0.2 u + 25 u^2 = tau (Table 2.2 surge damping)."""
    return (-0.2 + math.sqrt(0.04 + 100.0 * tau_n)) / 50.0


@pytest.mark.parametrize(("tau_n", "expected_mps"), [(10.0, 0.6285), (36.0, 1.196)])
def test_steady_surge_speed_is_the_damping_root(one_vehicle, tau_n, expected_mps):
    """Constant common-mode thrust: u settles at the root of 0.2 u + 25 u^2 = tau (0.1 %).

    The surge time constant near the root is m_u / (0.2 + 50 u) < 1.2 s, so 40 s settles to
    far better than 0.1 %. SPEC's two figures are checked too (to their 4 digits).
    """
    assert steady_surge(tau_n) == pytest.approx(expected_mps, abs=6e-4)
    plant = one_vehicle()
    plant.set_thrust_state(np.array([[tau_n / 2, tau_n / 2]]))
    plant.command_thrust(np.array([[tau_n / 2, tau_n / 2]]))
    plant.run_until(40.0)
    u, v, r = plant.nu_body[0]
    assert u == pytest.approx(steady_surge(tau_n), rel=1e-3)
    assert abs(v) < 1e-9 and abs(r) < 1e-9


def test_first_surge_acceleration_uses_added_mass(one_vehicle):
    """From rest, the first acceleration under a surge thrust is tau / (m - X_udot) = tau / 37.

    Thrust builds through the lag; over one 1 ms step from rest the velocity gain is
    (mean thrust) * dt / 37 up to O(dt^2) terms (the mean of a lag over 1 ms, damping zero at
    rest), far below the 0.1 % asserted, while tau / 17 would be 118 % off.
    """
    plant = one_vehicle(timestep_s=1e-3)
    plant.set_thrust_state(np.array([[10.0, 10.0]]))
    f0 = plant.thrust_n.sum()
    plant.step()
    accel = plant.nu_body[0, 0] / plant.dt
    f_mean = 0.5 * (f0 + plant.thrust_n.sum())
    assert accel == pytest.approx(f_mean / 37.0, rel=1e-3)
    assert accel != pytest.approx(f_mean / 17.0, rel=0.5)


def test_zero_thrust_in_current_drifts_with_the_water(one_vehicle):
    """No thrust in a constant current: ground velocity -> V_c and relative velocity -> 0.

    Starting at rest, 45 degrees to a 0.3 m/s current: sway and yaw decay within seconds; surge
    relative speed obeys m_u du_r/dt <= -25 u_r^2, so |u_r(t)| <= 1 / (1/u0 + 25 t / 37); at
    600 s that bound is 2.4 mm/s. We assert both relative speed and ground-velocity error below
    it, and that the relative speed never grows (damping only dissipates in a constant current).
    """
    current = ConstantCurrent.from_degrees(0.3, 45.0)
    plant = one_vehicle(current=current)
    rel_speed = []
    for _ in range(60):
        plant.run_until(plant.t_s + 10.0)
        rel_speed.append(np.hypot(*plant.nu_r_body[0, :2]))
    bound = 1.0 / (1.0 / 0.3 + 25.0 * plant.t_s / 37.0)
    assert rel_speed[-1] < bound
    ground = plant.vel_ned[0, :2]
    assert np.hypot(*(ground - current.velocity_ned)) < bound
    assert np.all(np.diff(rel_speed) <= 1e-12)


def test_port_thrust_turns_to_starboard(one_vehicle):
    """Port-only thrust: positive yaw moment l F_p, so psi increases (clockwise seen from above)."""
    plant = one_vehicle()
    plant.command_thrust(np.array([[20.0, 0.0]]))
    plant.run_until(10.0)
    assert plant.nu_body[0, 2] > 0.05
    assert plant.pose_ned[0, 2] > 0.3
    assert plant.pose_ned[0, 1] > 0.0  # the track bends to the East (starboard of North)


def _sway_yaw_eigenvalue(u: float, coeffs: HydroCoefficients) -> float:
    """Largest real part of the sway-yaw linearisation of Eq. 2.19 about straight motion at u."""
    m, iz = coeffs.mass_kg[0], coeffs.iz_kgm2[0]
    ma, dl = coeffs.added_mass[0], coeffs.lin_damping[0]
    m_u, m_v, m_r = m + ma[0], m + ma[1], iz + ma[2]
    a = np.array([[-dl[1] / m_v, -m_u * u / m_v], [(m_u - m_v) * u / m_r, -dl[2] / m_r]])
    return float(np.linalg.eigvals(a).real.max())


@pytest.mark.parametrize("u0", [0.5, 1.0])
def test_straight_running_stability_changes_sign_near_075(one_vehicle, u0):
    """A small yaw disturbance decays at 0.5 m/s and grows at 1.0 m/s (Munk moment, SPEC 3).

    Steady thrust for u0, an initial 1e-4 rad/s yaw rate. The linearised sway-yaw eigenvalue
    predicts the rate: we fit log|r| over 5-15 s (the fast mode has died out, |r| < 3e-3 keeps
    the nonlinear terms below 1 %) and require it within 5 % of the eigenvalue, and
    growth/decay by a factor > 5 over 20 s.
    """
    tau = 0.2 * u0 + 25.0 * u0 * u0
    r0 = 1e-4
    plant = one_vehicle(start_velocity=(u0, 0.0, r0))
    plant.set_thrust_state(np.array([[tau / 2, tau / 2]]))
    plant.command_thrust(np.array([[tau / 2, tau / 2]]))
    r = []
    for _ in range(20):
        plant.run_until(plant.t_s + 1.0)
        r.append(abs(plant.nu_body[0, 2]))
    rate = np.polyfit(np.arange(5, 16), np.log(r[4:15]), 1)[0]
    lam = _sway_yaw_eigenvalue(u0, plant.scene.coeffs)
    assert rate == pytest.approx(lam, rel=0.05)
    if u0 < 0.75:
        assert lam < 0 and r[-1] < r0 / 5
    else:
        assert lam > 0 and r[-1] > r0 * 5
