"""The DSOR thruster model, Eq. 2.18 and fault injection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from medusa_sim.vehicle.params import ThrusterParams
from medusa_sim.vehicle.thrusters import (
    DelayLine,
    ThrusterFault,
    common_differential,
    percent_to_thrust,
    thrust_to_percent,
    thrusts_from_modes,
)

TP = ThrusterParams()


def test_static_map_full_command_dead_zone_and_saturation():
    """100 % -> 1.77778e-6 (45 * 100)^2 = 36.0 N; below 8.6 % nothing; beyond 100 % clipped."""
    f = percent_to_thrust(np.array([100.0, -100.0, 150.0, 8.5, -8.5, 8.6, 50.0]), TP)
    assert f[0] == pytest.approx(36.0, rel=1e-5)
    assert f[1] == pytest.approx(-36.0, rel=1e-5)
    assert f[2] == f[0]
    assert f[3] == 0.0 and f[4] == 0.0
    assert f[5] == pytest.approx(1.77778e-6 * (45 * 8.6) ** 2)
    assert f[6] == pytest.approx(36.0 / 4, rel=1e-5)  # force is quadratic in the command
    np.testing.assert_allclose(thrust_to_percent(f[[0, 1, 6]], TP), [100.0, -100.0, 50.0])


def test_modes_eq_2_18_and_inverse():
    """tau_u = F_p + F_s, tau_r = l (F_p - F_s), and thrusts_from_modes inverts it exactly."""
    fp, fs = np.array([10.0, -3.0]), np.array([4.0, 7.0])
    tau_u, tau_r = common_differential(fp, fs, 0.15)
    np.testing.assert_allclose(tau_u, [14.0, 4.0])
    np.testing.assert_allclose(tau_r, [0.9, -1.5])
    back = thrusts_from_modes(tau_u, tau_r, 0.15)
    np.testing.assert_allclose(back, (fp, fs))


def test_delivered_thrust_delay_lag_and_steady_value(one_vehicle):
    """A 100 % step at t = 0: nothing before the 0.345 s delay, 1 - 1/e of 36 N one time
    constant (1 / 7.2115 s) later, 36 N after the lag has settled (10 time constants)."""
    plant = one_vehicle(timestep_s=0.001)
    plant.command_percent(np.array([[100.0, 100.0]]))
    plant.run_until(0.344)
    assert np.all(plant.thrust_n == 0.0)
    plant.run_until(TP.delay_s + TP.lag_time_constant_s)
    assert plant.thrust_n[0, 0] == pytest.approx(36.0 * (1 - math.exp(-1)), rel=2e-3)
    plant.run_until(TP.delay_s + 12 * TP.lag_time_constant_s)
    np.testing.assert_allclose(plant.thrust_n, 36.0, rtol=1e-5)


def test_dead_zone_and_saturation_in_the_plant(one_vehicle):
    """In newtons as in percent: a command under the dead-zone thrust gives nothing, 50 N gives
    the 36 N limit."""
    plant = one_vehicle()
    plant.command_thrust(np.array([[0.2, 50.0]]))
    plant.run_until(3.0)
    assert plant.thrust_n[0, 0] == 0.0
    assert plant.thrust_n[0, 1] == pytest.approx(TP.max_thrust_n, rel=1e-6)


def test_delay_line_switch_times_and_output():
    """A switch from 0 to 1 at 0.3 s, delayed 0.345 s, shows at 0.645 s, and only there."""
    line = DelayLine(0.345, 1)
    line.push(0.3, np.array([1.0]))
    assert line.switch_times(0.6, 0.7) == [pytest.approx(0.645)]
    assert line.switch_times(0.65, 0.7) == []
    assert line.output(0.64)[0] == 0.0
    assert line.output(0.65)[0] == 1.0


def test_delay_line_looks_ahead_and_back_until_it_forgets():
    """The plant plans a period ahead, and may plan it again from its start: the line answers
    for any time, in any order, until it is told that no output before t will be asked for; then
    it keeps only what outputs from t on can give (the input held at t - delay and the later
    ones, whose switch times it still gives), and refuses to answer before the oldest kept
    input's delayed time."""
    line = DelayLine(0.345, 1)
    for k in range(1, 6):
        line.push(0.1 * k, np.array([float(k)]))
    assert line.output(0.9)[0] == 5.0 and line.output(0.5)[0] == 1.0 and line.output(0.3)[0] == 0.0
    line.forget(0.6)  # outputs from 0.6 s on read the inputs pushed from 0.2 s (the one then held)
    assert line.output(0.6)[0] == 2.0 and line.output(0.95)[0] == 5.0
    assert line.kept == 4  # 0.2, 0.3, 0.4, 0.5 s
    assert line.switch_times(0.6, 0.9) == [pytest.approx(0.645), pytest.approx(0.745), pytest.approx(0.845)]
    assert line.output(0.55)[0] == 2.0  # before t, but still given by a kept input
    with pytest.raises(ValueError, match="forgotten"):
        line.output(0.5)


def test_plant_steps_exactly_to_a_delayed_switch_inside_a_step(one_vehicle):
    """A 10 N command at 0.3 s reaches the lag at 0.645 s, inside the step [0.64, 0.65]: the
    plant cuts that step there, so the delivered thrust is the first-order response
    F (1 - exp(-pole (t - 0.645))) to RK4's accuracy (local error (pole dt)^5 / 120 ~ 2e-8
    relative, so 1e-6 over the 35 steps to 1 s). Averaging the command over the step instead
    would be off by about (pole dt)^2 / 8 ~ 6e-4."""
    plant = one_vehicle()
    plant.run_until(0.3)
    plant.command_thrust(np.array([[10.0, 10.0]]))
    plant.run_until(1.0)
    expected = 10.0 * (1.0 - math.exp(-TP.lag_pole_radps * (1.0 - 0.645)))
    np.testing.assert_allclose(plant.thrust_n[0], [expected, expected], rtol=1e-6)


def test_loss_fault_scales_and_stuck_fault_freezes(one_vehicle):
    """From 5 s, port loses 60 % of its thrust; starboard is stuck at what it gave at 5 s."""
    faults = [ThrusterFault("medusa", "port", 5.0, "loss", fraction=0.6),
              ThrusterFault("medusa", "stbd", 5.0, "stuck")]
    plant = one_vehicle(faults=faults)
    plant.command_thrust(np.array([[20.0, 20.0]]))
    plant.run_until(5.0)
    before = plant.thrust_n[0].copy()
    plant.step()
    assert plant.thrust_n[0, 0] == pytest.approx(0.4 * before[0], rel=0.02)
    plant.command_thrust(np.array([[30.0, 0.0]]))
    plant.run_until(15.0)
    assert plant.thrust_n[0, 0] == pytest.approx(0.4 * 30.0, rel=1e-4)
    assert plant.thrust_n[0, 1] == pytest.approx(before[1], rel=1e-9)
    # The scene's model is untouched: a fault-free plant on it has full thrust.
    assert plant.scene.model.actuator_gainprm[0, 0] == 1.0


def test_plant_differential_mode_gives_the_yaw_moment(one_vehicle):
    """command_modes(0, 1.5 N m): F_p = -F_s = 5 N, so r settles where the yaw damping
    4.14 r + 6.23 r^2 equals 1.5 N m (with no surge the Munk moment vanishes)."""
    plant = one_vehicle()
    plant.command_modes(np.array([0.0]), np.array([1.5]))
    plant.run_until(30.0)
    np.testing.assert_allclose(plant.thrust_n[0], [5.0, -5.0], rtol=1e-6)
    r_ss = (-4.14 + math.sqrt(4.14**2 + 4 * 6.23 * 1.5)) / (2 * 6.23)
    assert plant.nu_body[0, 2] == pytest.approx(r_ss, rel=1e-4)
    assert abs(plant.nu_body[0, 0]) < 1e-9
