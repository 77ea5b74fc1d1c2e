"""Inner loops on the MuJoCo vehicle: step responses, saturation, currents, profile tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.kinematics import TurnRateLimit
from controllers.paths import circle
from controllers.pf import LapierrePF
from inner_loops.design import design
from inner_loops.loops import Allocator, InnerLoops, LoopSettings, RateLimiter
from medusa_sim.errors import ConfigError
from medusa_sim.sim.kinematic import KinematicPlant
from medusa_sim.vehicle.currents import ConstantCurrent
from medusa_sim.vehicle.params import RigidBody, VehicleParams
from medusa_sim.vehicle.plant import MujocoPlant
from medusa_sim.vehicle.scene import VehicleSpec, build_scene
from medusa_sim.vehicle.tracking import Profile, control_substeps, loop_model, track

MODEL = loop_model(VehicleParams(RigidBody(17.0, 1.541475, 0.15, -0.25)))


def _settle(t, y, target, tol, t0):
    k = t >= t0
    bad = np.flatnonzero(np.abs(y[k] - target) > tol)
    return 0.0 if bad.size == 0 else t[k][bad[-1] + 1] - t0 if bad[-1] + 1 < k.sum() else math.inf


def test_design_is_reproducible_with_margins():
    """The gains come from one function; the sampled loops (lag, delay, hold) keep at least 45 deg
    of phase margin and 6 dB of gain margin."""
    a, b = design(MODEL), design(MODEL)
    assert a == b
    for m in (a.surge, a.yaw):
        assert m.phase_deg >= 45.0 and m.gain_db >= 6.0
    # the PI gains put the linearised closed loop m s^2 + (d + K_p) s + K_i at the stated
    # (w_n, zeta) = (0.6, 1) for surge at 0.5 m/s and (0.7, 1) for yaw rate: a double real pole
    d_u = MODEL.d_u_lin + 2 * MODEL.d_u_quad * 0.5
    for mass, damp, kp, ki, wn in ((MODEL.m_u, d_u, a.kp_u, a.ki_u, 0.6),
                                   (MODEL.m_r, MODEL.d_r_lin, a.kp_r, a.ki_r, 0.7)):
        np.testing.assert_allclose(np.roots([mass, damp + kp, ki]), [-wn, -wn], rtol=1e-6)


def test_surge_step():
    """0.2 -> 0.8 m/s with lag and delay on: within 2 % in <= 10 s, overshoot <= 10 %, no
    steady-state error (0.5 %)."""
    r = track(Profile(np.array([0.0, 5.0]), np.array([0.2, 0.8]), np.zeros(2)), 40.0,
              initial_speed_mps=0.2)
    u = r.nu_r[:, 0]
    assert _settle(r.t_s, u, 0.8, 0.02 * 0.8, 5.0) <= 10.0
    assert (u.max() - 0.8) / 0.6 <= 0.10
    assert abs(u[-1] - 0.8) <= 0.005 * 0.8


def test_yaw_rate_step():
    """0 -> 0.2 rad/s at 0.5 m/s: within 5 % in <= 6 s."""
    r = track(Profile(np.array([0.0, 5.0]), np.full(2, 0.5), np.array([0.0, 0.2])), 25.0,
              initial_speed_mps=0.5)
    assert _settle(r.t_s, r.nu_r[:, 2], 0.2, 0.05 * 0.2, 5.0) <= 6.0
    assert abs(r.nu_r[-1, 0] - 0.5) < 0.01  # the surge loop holds speed through the turn


@pytest.mark.parametrize(("psi0_deg", "psi1_deg"), [(0.0, 90.0), (135.0, -135.0)])
def test_heading_step_the_short_way(psi0_deg, psi1_deg):
    """A 90 degree step at 0.5 m/s: within 2 deg in <= 20 s, overshoot <= 10 deg; from 135 to
    -135 deg it turns +90 through 180 (the short way across the wrap), never the 270 deg way."""
    psi0, psi1 = math.radians(psi0_deg), math.radians(psi1_deg)
    r = track(Profile(np.array([0.0, 5.0]), np.full(2, 0.5), np.array([psi0, psi1]), "heading"),
              40.0, initial_speed_mps=0.5, spec=VehicleSpec("medusa", start_pose=(0, 0, psi0)))
    turned = np.unwrap(r.pose[:, 2]) - psi0
    assert _settle(r.t_s, turned, math.pi / 2, math.radians(2), 5.0) <= 20.0
    assert turned.max() - math.pi / 2 <= math.radians(10)
    assert turned.min() >= -math.radians(1)


def test_straight_running_at_1_mps_holds_heading():
    """At 1.0 m/s the open-loop vehicle is directionally unstable (SPEC 3): from a 0.01 rad/s yaw
    disturbance, held thrust lets the heading wander past 20 deg in 60 s; the loops hold it within
    1 deg for 120 s."""
    spec = VehicleSpec("medusa", start_velocity=(1.0, 0.0, 0.01))
    plant = MujocoPlant(build_scene([spec]))
    f = MODEL.surge_damping_force(1.0) / 2
    plant.set_thrust_state(np.array([[f, f]]))
    plant.command_thrust(np.array([[f, f]]))
    plant.run_until(60.0)
    assert abs(plant.pose_ned[0, 2]) > math.radians(20)
    r = track(Profile(np.array([0.0]), np.array([1.0]), np.array([0.0]), "heading"), 120.0,
              spec=spec, initial_speed_mps=1.0)
    assert np.abs(r.pose[:, 2]).max() < math.radians(1)


def test_saturation_without_windup():
    """2.0 m/s is beyond the 1.69 m/s that 72 N gives: the thrusters saturate and the speed
    settles at the maximum; back at 0.8 m/s the error is within 2 % in <= 10 s (no windup)."""
    assert MODEL.max_speed_mps == pytest.approx(1.693, abs=1e-3)
    r = track(Profile(np.array([0.0, 5.0, 45.0]), np.array([0.8, 2.0, 0.8]), np.zeros(3)), 75.0,
              initial_speed_mps=0.8)
    k = (r.t_s > 30) & (r.t_s < 44.5)
    assert r.saturated[k].all()
    assert r.nu_r[k, 0][-1] == pytest.approx(MODEL.max_speed_mps, rel=2e-3)
    assert _settle(r.t_s, r.nu_r[:, 0], 0.8, 0.016, 45.0) <= 10.0


def test_cross_current_tracking_and_heading_drift():
    """In a 0.2 m/s current across the track (to the East, vehicle heading North at 0.8 m/s):
    the surge loop holds 0.8 m/s through the water, the yaw-rate loop a 0.1 rad/s turn, and the
    heading loop holds the heading (within 1 deg) while the course over ground drifts by
    atan(0.2 / 0.8) = 14.0 deg: the heading loop does not compensate drift (the guidance does)."""
    current = ConstantCurrent.from_degrees(0.2, 90.0)
    r = track(Profile(np.array([0.0]), np.array([0.8]), np.array([0.0]), "heading"), 60.0,
              current=current, initial_speed_mps=0.8)
    assert abs(r.nu_r[-1, 0] - 0.8) < 0.004
    assert np.abs(r.pose[-100:, 2]).max() < math.radians(1)
    course = math.atan2(r.vel_ned[-1, 1], r.vel_ned[-1, 0])
    assert math.degrees(course) == pytest.approx(math.degrees(math.atan2(0.2, 0.8)), abs=0.5)
    r = track(Profile(np.array([0.0, 5.0]), np.full(2, 0.8), np.array([0.0, 0.1])), 40.0,
              current=current, initial_speed_mps=0.8)
    assert abs(r.nu_r[-1, 2] - 0.1) < 0.005 and abs(r.nu_r[-1, 0] - 0.8) < 0.008


def _pf_profile():
    """(v, omega) of a kinematic Lapierre run, 8 m off a R 25 m circle, at 10 Hz, with the turn
    rate clipped to 0.3 rad/s so that the profile is one the vehicle can fly at 0.5 m/s."""
    path = circle((0.0, 0.0), 25.0)
    law = LapierrePF(path)
    plant = KinematicPlant(np.array([[0.0, -33.0, 0.4]]), TurnRateLimit("clip", 0.3))
    dt, n = 0.1, 900
    u, w = np.full(n, 0.5), np.empty(n)
    for k in range(n):
        out = law.step(*plant.pose[0], 0.5, dt)
        w[k] = plant.step(np.array([0.5]), np.array([out.omega]), dt)[0]
    return Profile(np.arange(n) * dt, u, w)


def test_tracks_a_kinematic_pf_profile():
    """RMS tracking errors of a kinematic PF command profile, with bounds from the latency.

    The thrusters answer L = delay + lag ~ 0.5 s (5 control periods) after a command, and the
    loops are designed so the vehicle reproduces the reference delayed by L. So: (1) the
    latency-aligned yaw-rate error RMS(r_ref(t - L) - r(t)) stays under 10 % of RMS(r_ref) (the
    residual is the sway-yaw coupling and the reference's rate limit); (2) the plain RMS error
    is at most 1.25 L RMS(d r_ref / dt), what a pure delay L would leave, plus 25 %; (3) the
    speed, commanded constant, stays within 0.01 m/s RMS through the turns.
    """
    prof = _pf_profile()
    r = track(prof, 90.0, initial_speed_mps=0.5, spec=VehicleSpec("m", start_pose=(0.0, -33.0, 0.4)))
    rms_u, rms_r = r.rms()
    lag = 5
    aligned = r.yaw_rate_ref[:-lag] - r.nu_r[lag:, 2]
    ref_rms = np.sqrt(np.mean(r.yaw_rate_ref**2))
    rate_rms = np.sqrt(np.mean((np.diff(r.yaw_rate_ref) / 0.1) ** 2))
    assert rms_u < 0.01
    assert np.sqrt(np.mean(aligned**2)) < 0.1 * ref_rms
    assert rms_r < 1.25 * (lag * 0.1) * rate_rms


def test_allocation_gives_yaw_priority():
    alloc = Allocator(MODEL)
    thrust, tau_u, tau_r = alloc.allocate(np.array([80.0, 10.0]), np.array([3.0, 0.0]))
    assert tau_r[0] == pytest.approx(3.0) and tau_u[0] == pytest.approx(2 * 36.000045 - 20.0)
    assert np.abs(thrust).max() <= MODEL.max_thrust_n + 1e-12
    np.testing.assert_allclose(thrust[1], [5.0, 5.0])


def test_bad_input_is_refused():
    loops = InnerLoops(MODEL, design(MODEL), 1)
    with pytest.raises(ConfigError, match=r"surge command is not finite at t = 2\.000 s"):
        loops.surge_yaw_rate(np.array([np.nan]), np.array([0.0]), np.zeros((1, 3)), 2.0)
    with pytest.raises(ConfigError, match="heading command"):
        loops.surge_heading(np.array([0.5]), np.array([np.inf]), np.array([0.0]), np.zeros((1, 3)))
    with pytest.raises(ConfigError, match="rate limit"):
        RateLimiter(-0.5)
    with pytest.raises(ConfigError, match="period_s"):
        LoopSettings(period_s=-0.1)
    with pytest.raises(ConfigError, match="whole multiple"):
        control_substeps(0.005, 0.01)  # a loop faster than the physics
    with pytest.raises(ConfigError, match="whole multiple"):
        control_substeps(0.015, 0.01)
    with pytest.raises(ConfigError, match="r_max"):
        InnerLoops(MODEL, design(MODEL), 1, LoopSettings(r_max=-1.0))


def test_one_batch_for_a_mixed_fleet_equals_the_two_kinds_of_loop():
    """surge_steered on 4 vehicles, two steered by yaw rate and two by heading, gives bit for bit
    what surge_yaw_rate and surge_heading give on those rows alone, over 50 periods of random
    references and measurements (every operation is row by row, so batching changes nothing)."""
    gains = design(MODEL)
    batch, rate, heading = InnerLoops(MODEL, gains, 4), InnerLoops(MODEL, gains, 2), InnerLoops(MODEL, gains, 2)
    by_heading = np.array([False, True, False, True])
    rng = np.random.default_rng(8)
    for k in range(50):
        u_ref, r_ref = rng.uniform(0.2, 1.0, 4), rng.uniform(-0.3, 0.3, 4)
        psi_ref, psi = rng.uniform(-3, 3, 4), rng.uniform(-3, 3, 4)
        nu_r = np.column_stack([rng.uniform(0, 1, 4), rng.uniform(-0.1, 0.1, 4), rng.uniform(-0.3, 0.3, 4)])
        got = batch.surge_steered(u_ref, r_ref, np.where(by_heading, psi_ref, np.nan), psi, nu_r, by_heading, k)
        want_rate = rate.surge_yaw_rate(u_ref[~by_heading], r_ref[~by_heading], nu_r[~by_heading], k)
        want_heading = heading.surge_heading(u_ref[by_heading], psi_ref[by_heading], psi[by_heading],
                                             nu_r[by_heading], k)
        assert np.array_equal(got[~by_heading], want_rate) and np.array_equal(got[by_heading], want_heading)


SETTINGS_CASES = {
    "defaults": LoopSettings(),
    "every option": LoopSettings(surge_accel_limit=0.3, yaw_accel_limit=0.7, r_max=0.3, min_turn_radius_m=4.0,
                                 surge_ref_max_mps=0.7, yaw_error_clamp_radps=0.05, yaw_moment_limit_nm=14.0),
    "no rate limits": LoopSettings(surge_accel_limit=None, yaw_accel_limit=None, period_s=0.05),
}


@pytest.mark.parametrize("name", list(SETTINGS_CASES))
def test_compiled_loops_equal_the_readable_loops_bit_for_bit(name):
    """CompiledInnerLoops runs InnerLoops.surge_steered's equations row by row in one kernel: the
    same IEEE operations in the same order, so over 400 periods of random commands (steps big
    enough to saturate the thrusters and freeze the integrators, two heading-steered rows with
    NaN yaw-rate commands, two yaw-rate rows with NaN heading commands) the thrusts and the
    references agree to the bit, for the defaults, every option on, and no rate limits."""
    from inner_loops.compiled import CompiledInnerLoops

    settings = SETTINGS_CASES[name]
    model = MODEL
    gains = design(model, period_s=settings.period_s)
    readable, compiled = InnerLoops(model, gains, 4, settings), CompiledInnerLoops(model, gains, 4, settings)
    by_heading = np.array([True, False, True, False])
    rng = np.random.default_rng(11)
    saturated = 0
    for k in range(400):
        u_ref = rng.uniform(-0.3, 2.5, 4)
        r_ref = np.where(by_heading, np.nan, rng.uniform(-1.0, 1.0, 4))
        psi_ref = np.where(by_heading, rng.uniform(-7.0, 7.0, 4), np.nan)
        psi = rng.uniform(-4.0, 4.0, 4)
        nu_r = rng.normal(0.0, [0.8, 0.2, 0.3], (4, 3))
        want = readable.surge_steered(u_ref, r_ref, psi_ref, psi, nu_r, by_heading, 0.1 * k)
        got = compiled.surge_steered(u_ref, r_ref, psi_ref, psi, nu_r, by_heading, 0.1 * k)
        assert np.array_equal(got, want), k
        assert all(np.array_equal(a, b) for a, b in zip(compiled.last_refs, readable.last_refs, strict=True)), k
        saturated += int(np.any(np.abs(want) >= model.max_thrust_n - 1e-9))
    assert saturated > 20  # the limits and the anti-windup were exercised
    assert np.array_equal(compiled._state[2], readable.surge.state.integral)
    assert np.array_equal(compiled._state[3], readable.yaw.state.integral)


@pytest.mark.parametrize("name", list(SETTINGS_CASES))
def test_a_restarted_row_of_the_compiled_loops_runs_as_new_loops_and_the_others_go_on(name):
    """restart() gives one vehicle's loops a fresh start (what a batch of independent episodes
    needs when one episode ends): from then on its thrusts and references equal, to the bit,
    those of new one-vehicle loops fed the same inputs, at every step, including the first
    periods while its reference history fills (shorter than the others'); the rows not
    restarted equal loops that were never restarted. Row by row the kernel's operations are the
    same, so equality is exact."""
    from inner_loops.compiled import CompiledInnerLoops

    settings = SETTINGS_CASES[name]
    gains = design(MODEL, period_s=settings.period_s)
    batch, untouched = (CompiledInnerLoops(MODEL, gains, 3, settings) for _ in range(2))
    fresh, differs = None, 0
    by_heading = np.array([False, True, False])
    rng = np.random.default_rng(5)
    for k in range(60):
        if k in (17, 41):  # row 2 restarts twice, once before its history was full again
            batch.restart([2])
            fresh = CompiledInnerLoops(MODEL, gains, 1, settings)
        args = (rng.uniform(-0.3, 2.5, 3), np.where(by_heading, np.nan, rng.uniform(-1.0, 1.0, 3)),
                np.where(by_heading, rng.uniform(-7.0, 7.0, 3), np.nan), rng.uniform(-4.0, 4.0, 3),
                rng.normal(0.0, [0.8, 0.2, 0.3], (3, 3)))
        got = batch.surge_steered(*args, by_heading)
        if fresh is None:
            assert np.array_equal(got, untouched.surge_steered(*args, by_heading)), k
            continue
        want_others = untouched.surge_steered(*args, by_heading)
        assert np.array_equal(got[:2], want_others[:2]), k
        differs += int(not np.array_equal(got[2], want_others[2]))
        want_row = fresh.surge_steered(*(a[2:3] for a in args), by_heading[2:3])
        assert np.array_equal(got[2:3], want_row), k
        assert np.array_equal(batch.last_refs[0][2:3], fresh.last_refs[0]), k
        assert np.array_equal(batch.last_refs[1][2:3], fresh.last_refs[1]), k
    assert differs > 10  # the restart changed row 2's thrusts


def test_compiled_loops_refuse_what_the_readable_loops_refuse():
    """The compiled loops name a non-finite input as the readable ones do, and change no state:
    a NaN yaw-rate command on a yaw-rate row, a NaN heading on a heading row, a NaN velocity;
    NaN where a row does not use the value is fine."""
    from inner_loops.compiled import CompiledInnerLoops

    model = MODEL
    gains = design(model)
    by_heading = np.array([True, False])
    good = (np.array([1.0, 1.0]), np.array([np.nan, 0.1]), np.array([0.3, np.nan]), np.zeros(2), np.zeros((2, 3)))
    for index, name in ((1, "yaw-rate command"), (2, "heading command"), (4, "velocity measurement")):
        args = [a.copy() for a in good]
        args[index][1 if index == 1 else 0] = np.nan
        loops = CompiledInnerLoops(model, gains, 2)
        with pytest.raises(ConfigError, match=f"inner loops: {name} is not finite at t = 2.500 s"):
            loops.surge_steered(*args, by_heading, 2.5)
        with pytest.raises(ConfigError, match=f"inner loops: {name} is not finite"):
            InnerLoops(model, gains, 2).surge_steered(*args, by_heading, 2.5)
        assert not loops._counters.any() and not loops._state[:4].any()
    readable, compiled = InnerLoops(model, gains, 2), CompiledInnerLoops(model, gains, 2)
    assert np.array_equal(compiled.surge_steered(*good, by_heading), readable.surge_steered(*good, by_heading))
