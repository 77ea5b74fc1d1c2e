"""MuJoCo against the independent CasADi/CVODES reference of the same equations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from medusa_sim.vehicle.currents import ConstantCurrent, GaussMarkov, GaussMarkovCurrent
from medusa_sim.vehicle.reference import simulate_reference, vehicle_ode

from .conftest import run_schedule

# A 120 s manoeuvre: thrust steps, differential turns both ways, a reversal through u = 0 and
# a differential turn at low speed. Commands in newtons (port, starboard).
MANOEUVRE = np.array([
    (0.0, 10.0, 10.0), (15.0, 20.0, 5.0), (30.0, 5.0, 20.0), (45.0, 15.0, 15.0),
    (60.0, -12.0, -12.0), (80.0, -8.0, 4.0), (90.0, 12.0, 0.0), (100.0, 2.0, 14.0),
    (110.0, 8.0, 8.0),
])
T_END = 120.0


def _errors(one_vehicle, current, dt):
    plant = one_vehicle(current=current, timestep_s=dt)
    t, pose = run_schedule(plant, MANOEUVRE[:, 0], MANOEUVRE[:, 1:], T_END)
    ref = simulate_reference(plant.scene.params[0], MANOEUVRE[:, 0], MANOEUVRE[:, 1:], t,
                             current=current)
    pos = np.hypot(*(pose[:, :2] - ref.pose_ned[:, :2]).T).max()
    psi = np.abs(pose[:, 2] - ref.pose_ned[:, 2]).max()
    return pos, psi, ref


CURRENTS = {
    "still": None,
    "constant": ConstantCurrent.from_degrees(0.2, 60.0),
    "gauss_markov": GaussMarkovCurrent(
        speed=GaussMarkov(mean=0.2, std=0.08, tau_s=20.0, lower=0.0, upper=0.4),
        direction=GaussMarkov(mean=math.radians(60), std=0.5, tau_s=30.0, lower=-1.0, upper=3.0),
        period_s=1.0, seed=7),
}


@pytest.mark.parametrize("name", list(CURRENTS))
def test_mujoco_matches_cvodes_and_converges(one_vehicle, name):
    """1 cm / 1e-3 rad over 120 s at the default step, and second-order convergence.

    The plant holds the hydrodynamic force over each step at its Adams-Bashforth midpoint value,
    so the global error is O(dt^2): halving the step must shrink it by about 4; we require at
    least 2.5 (the error also carries CVODES's 1e-11 tolerance and rounding, far below).
    """
    current = CURRENTS[name]
    pos_1, psi_1, ref = _errors(one_vehicle, current, None)
    assert np.abs(ref.nu_body[:, 0]).max() > 0.9, "manoeuvre must reach speeds > 0.75 m/s"
    assert ref.nu_body[:, 0].min() < -0.3, "manoeuvre must reverse through u = 0"
    assert pos_1 < 0.01, f"position error {pos_1:.3e} m"
    assert psi_1 < 1e-3, f"heading error {psi_1:.3e} rad"
    pos_2, psi_2, _ = _errors(one_vehicle, current, 0.005)
    assert pos_1 / pos_2 > 2.5 and psi_1 / psi_2 > 2.5, (pos_1, pos_2, psi_1, psi_2)


def test_instantaneous_acceleration_equals_reference_model(one_vehicle):
    """At arbitrary states, MuJoCo's acceleration equals the CasADi model's nu_dot.

    One very short step (1e-5 s) from a random state with thrust and a time-varying current:
    the finite difference of the body velocity must equal nu_dot of the reference to 1e-3
    relative (the step's own truncation is O(h) ~ 1e-5 relative).
    """
    rng = np.random.default_rng(3)
    h = 1e-5
    for _ in range(5):
        current = GaussMarkovCurrent(
            speed=GaussMarkov(0.3, 0.1, 5.0, 0.0, 0.6),
            direction=GaussMarkov(1.0, 0.5, 5.0, -2.0, 4.0), period_s=0.5, seed=int(rng.integers(99)))
        plant = one_vehicle(current=current, timestep_s=h)
        pose = np.array([rng.normal(0, 5), rng.normal(0, 5), rng.uniform(-3, 3)])
        nu = np.array([rng.uniform(-0.5, 1.2), rng.uniform(-0.3, 0.3), rng.uniform(-0.4, 0.4)])
        thrust = rng.uniform(-20, 30, size=2)
        plant.set_state(pose[None], nu[None])
        plant.set_thrust_state(thrust[None])
        vc, vc_dot = current.sample(0.0)
        ode = vehicle_ode(plant.scene.params[0])
        state = np.concatenate([pose, nu, thrust])
        expected = np.asarray(ode(state, np.concatenate([thrust, vc, vc_dot]))).ravel()[3:6]
        plant.step()
        got = (plant.nu_body[0] - nu) / h
        np.testing.assert_allclose(got, expected, rtol=1e-3, atol=1e-4)


def test_compiled_kernel_equals_the_numpy_force():
    """The numba kernel the plant steps with gives the numpy applied_force_ned to 1e-12
    (relative), at random states of 7 vehicles with different parameters, in a current."""
    from medusa_sim.vehicle.hydro import HydroCoefficients, applied_force_ned
    from medusa_sim.vehicle.hydro_kernel import applied_force_ned_kernel
    from medusa_sim.vehicle.params import HydroParams, RigidBody, VehicleParams

    rng = np.random.default_rng(11)
    params = [VehicleParams(RigidBody(17.0 + k, 1.5 + 0.1 * k, 0.15, -0.25),
                            HydroParams(y_vdot_kg=-30.0 - 2 * k, x_uu_kgpm=-25.0 + k)) for k in range(7)]
    coeffs = HydroCoefficients.from_params(params)
    pose = rng.normal(size=(7, 3)) * [10, 10, 3]
    vel = rng.normal(size=(7, 3)) * [0.8, 0.8, 0.3]
    vc = np.array([0.12, -0.07])
    want = applied_force_ned(pose, vel, None, vc, None, coeffs)
    got = np.empty((7, 3))
    applied_force_ned_kernel(pose, vel, vc[0], vc[1], coeffs.added_mass, coeffs.lin_damping,
                             coeffs.quad_damping, coeffs.axis_scale, got)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
