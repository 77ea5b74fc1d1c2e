"""Sensors: in dynamic mode the filters' inputs are MuJoCo's MJCF sensors plus the drawn noise.

Reference: the plant's own state (qpos / qvel through medusa_sim.vehicle.frames) and the noise
re-drawn from a generator with the same seed in the documented order (ranges AUV by AUV, then
the DVL). Agreement to 1e-9: the sensors are evaluated at the same state; only rounding differs
(the attachment frame's rotation, the velocimeter's frame change).
"""

from __future__ import annotations

import numpy as np
import pytest

from controllers.interface import Commands
from medusa_sim.sim.dynamic import MujocoAdapter
from medusa_sim.sim.scenarios import get
from medusa_sim.sim.sensors import SensorSetup, SensorSuite


def test_dynamic_sensor_readings_are_the_plant_state_plus_the_drawn_noise() -> None:
    sc = get("ckf")
    setup = sc.formation
    vehicles = setup.vehicles()
    sensors = SensorSetup(ranges=True, range_period_s=0.1, range_std_m=0.3, dvl=True, dvl_std_mps=0.07)
    suite = SensorSuite(sensors, [0], [1, 2], 0.1, seed=5)
    starts = np.array(setup.starts_rad())
    limits = setup.turn_limits
    plant = MujocoAdapter(vehicles, starts, [limits.auv, limits.asv, limits.asv], 0.1,
                          sc.current_field(), suite)
    cmd = Commands.of([0.3, 0.5, 0.5], [0.05, 0.0, 0.0], [np.nan, 0.3, -0.2])
    for _ in range(30):
        plant.advance(cmd)
    pose = plant.plant.pose_ned  # the state measure() reads (it then advances the next period's physics)
    vel = plant.plant.vel_ned
    t_s = plant.plant.t_s
    m = plant.measure(30)
    assert plant.physics_at_measure and plant.plant.t_s == pytest.approx(t_s + 0.1, abs=1e-9)
    plant.close()
    rng = np.random.default_rng(5)
    d = np.hypot(pose[0, 0] - pose[1:, 0], pose[0, 1] - pose[1:, 1])
    expected_ranges = d + 0.3 * rng.standard_normal(2)
    expected_dvl = vel[0, :2] - sc.current_field().sample(t_s)[0][:2] + 0.07 * rng.standard_normal(2)
    np.testing.assert_allclose(m.ranges.ranges_m[0], expected_ranges, atol=1e-9)
    np.testing.assert_allclose(m.ranges.trackers_ned, pose[1:, :2], atol=1e-9)
    np.testing.assert_allclose(m.dvl_water_ned[0], expected_dvl, atol=1e-9)
    assert np.isnan(m.dvl_water_ned[1:]).all()  # no DVL on the ASVs
    np.testing.assert_allclose(m.yaw_rate_radps, vel[:, 2], atol=1e-9)  # the gyro, noiseless here
    assert abs(vel[0, 2]) > 0.01 and np.hypot(*vel[0, :2]) > 0.1  # the hull moves: a real check
