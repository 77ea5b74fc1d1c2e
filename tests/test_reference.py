"""MuJoCo against the independent CasADi/CVODES reference of the same equations."""

from __future__ import annotations

import math
import os

import mujoco
import numpy as np
import pytest

from medusa_sim.vehicle.currents import ConstantCurrent, GaussMarkov, GaussMarkovCurrent
from medusa_sim.vehicle.reference import MANOEUVRE, MANOEUVRE_END_S, simulate_reference, vehicle_ode
from medusa_sim.vehicle.scene import VehicleSpec, build_scene

from .conftest import run_schedule

T_END = MANOEUVRE_END_S


def _errors(one_vehicle, current, dt, tol=1e-13, ref=None):
    """Largest position [m] and heading [rad] errors of the plant at step dt against CVODES,
    and the reference. Given a reference on a finer grid of step dt / k (k whole), its every
    k-th sample is used instead of integrating again."""
    plant = one_vehicle(current=current, timestep_s=dt)
    t, pose = run_schedule(plant, MANOEUVRE[:, 0], MANOEUVRE[:, 1:], T_END)
    if ref is None:
        ref = simulate_reference(plant.scene.params[0], MANOEUVRE[:, 0], MANOEUVRE[:, 1:], t,
                                 current=current, tol=tol)
        ref_pose = ref.pose_ned
    else:
        k = round((len(ref.pose_ned) - 1) / (len(t) - 1))
        assert len(t) == (len(ref.pose_ned) - 1) // k + 1 and np.allclose(t, np.asarray(ref.t_s)[::k], atol=1e-9)
        ref_pose = ref.pose_ned[::k]
    pos = np.hypot(*(pose[:, :2] - ref_pose[:, :2]).T).max()
    psi = np.abs(pose[:, 2] - ref_pose[:, 2]).max()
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
def test_mujoco_matches_cvodes_and_converges_at_fourth_order(one_vehicle, name):
    """Within 0.3 mm / 5e-5 rad of CVODES over 120 s at the default step, and fourth order.

    MuJoCo's RK4 integrates the whole model (the hydrodynamic force is its passive callback,
    evaluated at every stage) and the plant cuts steps at the delayed command switches and the
    current's breakpoints, so the global error is O(dt^4). Measured: about 4e-8 m / 5e-9 rad at
    0.01 s; from 0.04 s to 0.02 s the error falls 14-25x (order 3.9-4.6). The order is taken
    there because at 0.01 s the error is within 2x of the floor that CVODES (tolerance 1e-13)
    and rounding over 12 000 steps leave, ~5e-8 m; we require an order above 3.5 in position
    and heading (a second-order scheme gives 2). The 0.3 mm / 5e-5 rad are the replay's stated accuracy target;
    the scheme is also held to 1e-6 m / 1e-7 rad, 20x that floor, which the earlier second-order
    scheme (0.6 mm) missed by three orders of magnitude.
    """
    current = CURRENTS[name]
    pos_1, psi_1, ref = _errors(one_vehicle, current, None)
    assert np.abs(ref.nu_body[:, 0]).max() > 0.9, "manoeuvre must reach speeds > 0.75 m/s"
    assert ref.nu_body[:, 0].min() < -0.3, "manoeuvre must reverse through u = 0"
    assert pos_1 < 3e-4, f"position error {pos_1:.3e} m"
    assert psi_1 < 5e-5, f"heading error {psi_1:.3e} rad"
    assert pos_1 < 1e-6 and psi_1 < 1e-7, (pos_1, psi_1)
    # the coarse runs are held to the default step's reference, every 4th and 2nd sample (its
    # times are theirs): integrating CVODES again at their own samples gives the same errors
    # within 5 % (the floor, ~2e-8 m, moves with the samples CVODES stops at)
    pos_coarse, psi_coarse, _ = _errors(one_vehicle, current, 0.04, ref=ref)
    pos_fine, psi_fine, _ = _errors(one_vehicle, current, 0.02, ref=ref)
    order_pos, order_psi = math.log2(pos_coarse / pos_fine), math.log2(psi_coarse / psi_fine)
    assert order_pos > 3.5 and order_psi > 3.5, (order_pos, order_psi, pos_coarse, pos_fine)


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


def _seven_hulls():
    """Seven vehicles with different parameters; the odd ones have X_udot below Y_vdot, so their
    surge added mass does not fit MuJoCo's isotropic armature (S_u != 1) and the thrust
    correction (S - 1) tau is exercised."""
    from medusa_sim.vehicle.params import HydroParams

    return [VehicleSpec(f"v{k}", start_pose=(3.0 * k, 0.0, 0.0), mass_kg=17.0 + k,
                        hydro=HydroParams(x_udot_kg=-20.0 - 30 * (k % 2), y_vdot_kg=-30.0 - 2 * k,
                                          x_uu_kgpm=-25.0 + k)) for k in range(7)]


def _random_state(rng, n):
    pose = rng.normal(size=(n, 3)) * [10, 10, 3]
    vel = rng.normal(size=(n, 3)) * [0.8, 0.8, 0.3]
    thrust = rng.uniform(-30.0, 30.0, size=(n, 2))
    return pose, vel, thrust


def _tau(thrust, arm):
    return np.stack([thrust[:, 0] + thrust[:, 1], np.zeros(len(arm)), arm * (thrust[:, 0] - thrust[:, 1])], axis=1)


def test_compiled_kernel_equals_the_numpy_force():
    """The numba kernel gives the numpy applied_force_ned to 1e-12 (relative), at random states
    of 7 vehicles with different parameters (S_u != 1 for some), with thrust and a current
    that accelerates."""
    from medusa_sim.vehicle.hydro import applied_force_ned
    from medusa_sim.vehicle.hydro_kernel import add_hydro_force, coefficient_block

    scene = build_scene(_seven_hulls())
    coeffs = scene.coeffs
    assert not coeffs.thrust_exact
    arm = np.array([p.rigid.thruster_arm_m for p in scene.params])
    rng = np.random.default_rng(11)
    pose, vel, thrust = _random_state(rng, 7)
    vc, vc_dot = np.array([0.12, -0.07]), np.array([0.003, 0.002])
    want = applied_force_ned(pose, vel, _tau(thrust, arm), vc, vc_dot, coeffs)
    got = np.full((7, 3), 0.5)
    add_hydro_force(pose, vel, thrust, np.ones((14, 10)), vc, vc_dot, coefficient_block(coeffs, arm), got)
    np.testing.assert_allclose(got - 0.5, want, rtol=1e-12, atol=1e-12)


def test_passive_callback_force_equals_the_numpy_force():
    """What MuJoCo's passive callback adds to qfrc_passive equals the numpy applied_force_ned at
    random states (1e-12 relative): the state, the delivered thrust (gain * lag state) and the
    current at the data's time are read through the registration's pointers."""
    from medusa_sim.vehicle.hydro import applied_force_ned
    from medusa_sim.vehicle.plant import MujocoPlant

    current = GaussMarkovCurrent(speed=GaussMarkov(0.3, 0.1, 5.0, 0.0, 0.6),
                                 direction=GaussMarkov(1.0, 0.5, 5.0, -2.0, 4.0), period_s=0.5, seed=4)
    plant = MujocoPlant(build_scene(_seven_hulls()), current=current)
    arm = np.array([p.rigid.thruster_arm_m for p in plant.scene.params])
    rng = np.random.default_rng(5)
    for _ in range(3):
        pose, vel, thrust = _random_state(rng, 7)
        plant.run_until(plant.t_s + float(rng.uniform(0.05, 0.5)))  # a time inside a current piece
        t = plant.t_s
        plant.data.qpos[:] = pose.ravel()
        plant.data.qvel[:] = vel.ravel()
        plant.data.act[:] = thrust.ravel()
        plant._registration.current[:] = [t, *current.sample(t)[0], *current.sample(t)[1]]
        plant._forward()
        vc, vc_dot = current.sample(t)
        want = applied_force_ned(pose, vel, _tau(thrust, arm), vc, vc_dot, plant.scene.coeffs)
        np.testing.assert_allclose(plant.data.qfrc_passive.reshape(7, 3), want, rtol=1e-12, atol=1e-12)


def test_two_plants_step_in_turn_and_a_plain_model_sees_no_force(one_vehicle):
    """Two plants with different hulls, stepped in turn a control period at a time, give what each
    gives alone (bit for bit): each finds its own row of the callback's table. A plain MuJoCo
    model stepped between them has its own Python callback called (four RK4 stages a step) and
    never the plants'; stepped while the compiled callback is installed (as another thread
    would see it while a plant steps) it gets no force (free coasting: velocity unchanged to the
    bit). The user's callback is in place again at the end."""
    from medusa_sim.vehicle import passive
    from medusa_sim.vehicle.params import HydroParams

    def make(k):
        hull = HydroParams(x_u_kgps=-0.2 - 3.0 * k, n_r_kgm2ps=-4.0 - k)
        return one_vehicle(hydro=hull)

    def drive(plant, periods):
        for _ in range(periods):
            plant.command_thrust(np.array([[20.0, 12.0]]))
            plant.advance(10)

    alone = []
    for k in range(2):
        plant = make(k)
        drive(plant, 300)
        alone.append(plant.pose_ned)
    a, b = make(0), make(1)
    plain = mujoco.MjModel.from_xml_string(
        "<mujoco><option gravity='0 0 0' integrator='RK4'/><worldbody><body><joint name='x' type='slide'"
        " axis='1 0 0'/><geom size='0.1' mass='1'/></body></worldbody></mujoco>")
    plain_data = mujoco.MjData(plain)
    plain_data.qvel[0] = 0.5
    calls = []

    def users_callback(model, data):
        calls.append(model.nq)

    mujoco.set_mjcb_passive(users_callback)
    try:
        for _ in range(300):
            drive(a, 1)
            mujoco.mj_step(plain, plain_data, 10)
            drive(b, 1)
        assert mujoco.get_mjcb_passive() is users_callback
        assert calls == [1] * 4 * 3000
        with passive.installed():
            mujoco.mj_step(plain, plain_data, 100)
    finally:
        mujoco.set_mjcb_passive(None)
    assert np.array_equal(a.pose_ned, alone[0]) and np.array_equal(b.pose_ned, alone[1])
    assert not np.array_equal(alone[0], alone[1])
    assert plain_data.qvel[0] == 0.5 and plain_data.qpos[0] == pytest.approx(0.5 * 3100 * plain.opt.timestep, rel=1e-12)


def test_plants_sharing_a_scene_step_correctly_in_threads():
    """Two plants built from one scene, stepped at once in two threads (mj_step releases the GIL),
    give bit for bit what one gives alone: each plant steps its own copy of the model, so the
    cut steps' changed timestep never reaches the other. A 0.03 s step and a current sampled every
    0.1 s put breakpoints inside steps."""
    import threading

    def gauss_markov():
        return GaussMarkovCurrent(speed=GaussMarkov(0.2, 0.08, 20.0, 0.0, 0.4),
                                  direction=GaussMarkov(1.0, 0.5, 30.0, -1.0, 3.0), period_s=0.1, seed=7)

    def drive(plant):
        for k in range(400):
            plant.command_thrust(np.array([[10 + 5 * math.sin(0.1 * k), 8 + 5 * math.cos(0.07 * k)]]))
            plant.advance(7)
        return plant.pose_ned

    from medusa_sim.vehicle.plant import MujocoPlant

    scene = build_scene([VehicleSpec("medusa")], timestep_s=0.03)
    alone = drive(MujocoPlant(scene, current=gauss_markov()))
    got = {}

    def work(i):
        got[i] = drive(MujocoPlant(scene, current=gauss_markov()))

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert np.array_equal(got[0], alone) and np.array_equal(got[1], alone)
    assert scene.model.opt.timestep == 0.03


def _fleet_plant(current, execution=None, compiled=True):
    from medusa_sim.vehicle.execution import InThread
    from medusa_sim.vehicle.plant import MujocoPlant

    specs = [VehicleSpec(f"v{i}", "auv" if i < 3 else "asv", 2.0 if i < 3 else 0.0, (5.0 * i, 0.0, 0.3 * i))
             for i in range(5)]
    return MujocoPlant(build_scene(specs), current=current, execution=execution or InThread, compiled=compiled)


def _drive_fleet(plant, overlapped, periods=200, seed=3, prepare=None):
    """Random thrust commands each 0.1 s period (10 steps); the full state after each period.

    ``overlapped``: each period advanced first and its command given after, at its start (as the
    dynamic adapter does; on a plant with a background thread the period runs meanwhile).
    ``prepare``: None (a plant with a thread plans the next period itself, as the time is read),
    or "used" (the next period planned explicitly), or "dropped" (planned for 20 steps instead:
    the advance plans its 10 again, reading the delay line at times before those the dropped
    plan read it at)."""
    rng = np.random.default_rng(seed)
    states = np.empty((periods, 3 * 15 + 10 + 1))
    for k in range(periods):
        command, t = rng.uniform(-25.0, 35.0, (5, 2)), plant.t_s
        if overlapped:
            plant.advance(10)
            plant.command_thrust(command, at_s=t)  # acts 0.345 s later: after the period advanced
            if prepare is not None:
                plant.prepare(10 if prepare == "used" else 20)
        else:
            plant.command_thrust(command)
            plant.advance(10)
        t_end = plant.t_s
        d = plant.data
        states[k] = np.concatenate([d.qpos, d.qvel, d.qacc, d.act, [t_end]])
    return states


@pytest.mark.parametrize("name", ["constant", "gauss_markov"])
def test_compiled_and_threaded_advance_equal_the_python_advance(name):
    """The compiled advance (native_step.run_pieces) and the same on the plant's thread make the
    same mj_step calls on the same inputs as the Python advance, so five hulls under random
    commands agree to the bit (state, accelerations, thruster states, time) over 20 s; the
    0.345 s delay cuts a step every period and the Gauss-Markov current (1 s pieces) more."""
    from medusa_sim.vehicle.execution import BackgroundThread
    from medusa_sim.vehicle.readout import Evaluated

    python_plant, in_python = _fleet_plant(CURRENTS[name], compiled=False), []
    run = python_plant._python.run
    python_plant._python.run = lambda *args: in_python.append(args) or run(*args)
    want = _drive_fleet(python_plant, overlapped=False)
    assert len(in_python) == 200  # every period advanced by the readable PythonStepper
    compiled_plant = _fleet_plant(CURRENTS[name])
    compiled = _drive_fleet(compiled_plant, overlapped=False)
    assert compiled_plant._readout.evaluated is Evaluated.SAMPLE  # the compiled kernel ran
    threaded_plant = _fleet_plant(CURRENTS[name], BackgroundThread)
    threaded = _drive_fleet(threaded_plant, overlapped=True)
    thread = threaded_plant._execution.thread
    assert thread is not None and thread.alive  # it did run on the thread
    threaded_plant.close()
    assert np.array_equal(compiled, want) and np.array_equal(threaded, want)
    assert np.abs(want[-1, :10]).max() > 1.0


@pytest.mark.parametrize("name", ["constant", "gauss_markov"])
@pytest.mark.parametrize("prepare", [None, "used", "dropped"])
def test_a_period_planned_while_the_last_runs_gives_the_same_bits(name, prepare):
    """The next period is planned while one runs on the thread, into the other plan buffer: by
    the plant itself before it waits (as long as the last), or by MujocoPlant.prepare. Used, or
    dropped because the advance asks for another number of steps (it then plans again, reading
    the delay line at times before those the dropped plan read): the same bits as advancing in
    turn, over 20 s of random commands."""
    from medusa_sim.vehicle.execution import BackgroundThread

    want = _drive_fleet(_fleet_plant(CURRENTS[name]), overlapped=False)
    plant = _fleet_plant(CURRENTS[name], BackgroundThread)
    planned, plan = [], plant._compiled_plan
    plant._compiled_plan = lambda *args: planned.append(args) or plan(*args)
    got = _drive_fleet(plant, overlapped=True, prepare=prepare)
    assert plant._execution.thread is not None
    plant.close()
    assert np.array_equal(got, want)
    # planned ahead and used: the first period is planned at its start, every other one ahead
    assert len(planned) == (1 + 2 * 200 - 1 if prepare == "dropped" else 1 + 200)


#: What goes into a plan, changed between prepare and the advance: a command acting inside the
#: prepared steps (0.345 s into 0.5 s), the delay line rewritten, everything reset.
INPUT_CHANGES = {
    "command": lambda plant: plant.command_thrust(np.full((5, 2), 20.0)),
    "set_thrust_state": lambda plant: plant.set_thrust_state(np.full((5, 2), -10.0)),
    "reset": lambda plant: plant.reset(),
}


@pytest.mark.parametrize("change", INPUT_CHANGES)
def test_a_prepared_plan_is_dropped_when_what_it_read_changes(change):
    """A plan prepared for the next 50 steps, then a command, set_thrust_state or reset: the
    advance plans again (the prepared plan would have delivered the 30 N given before), with the
    same bits as a plant that never prepared; the plant keeps no prepared plan after."""
    plants = [_fleet_plant(CURRENTS["gauss_markov"]) for _ in range(2)]
    for plant, prepared in zip(plants, (False, True), strict=True):
        plant.command_thrust(np.full((5, 2), 30.0))
        if prepared:
            plant.prepare(50)
            assert plant._plans.prepared is not None
        INPUT_CHANGES[change](plant)
        plant.advance(50)
    states = [np.concatenate([p.data.qpos, p.data.qvel, p.data.qacc, p.data.act, [p.data.time]]) for p in plants]
    assert np.array_equal(states[0], states[1]) and plants[1]._plans.prepared is None
    assert np.abs(plants[1].thrust_n - 30.0).min() > 1.0  # not what the dropped plan held


def test_a_current_replaced_between_periods_acts_from_then_on():
    """Replacing plant.current between periods drops the period planned meanwhile and gives the
    callback the new current: on the thread, with each next period prepared, the same bits as
    the Python advance given the same replacement; with the thrusters idle, 60 s later the hulls
    drift with the new current: within 0.05 m/s of it (the quadratic damping leaves a relative
    speed that decays as 1/t, 0.02 m/s after 60 s here), where the old one is 0.49 m/s away."""
    from medusa_sim.vehicle.execution import BackgroundThread

    python = _fleet_plant(CURRENTS["constant"], compiled=False)
    threaded = _fleet_plant(CURRENTS["constant"], BackgroundThread)
    for plant, overlapped in ((python, False), (threaded, True)):
        _drive_fleet(plant, overlapped=overlapped, periods=30, prepare="used" if overlapped else None)
        plant.current = ConstantCurrent.from_degrees(0.3, -90.0)  # flowing West
        plant.command_thrust(np.zeros((5, 2)))
        for _ in range(600):
            plant.advance(10)
            if overlapped:
                plant.prepare(10)
    threaded.close()
    assert np.array_equal(python.data.qpos, threaded.data.qpos) and np.array_equal(python.data.qvel, threaded.data.qvel)
    drift = threaded.vel_ned[:, :2]
    assert np.abs(drift - threaded.current.velocity_ned).max() < 0.05
    assert np.linalg.norm(drift - CURRENTS["constant"].velocity_ned, axis=1).min() > 0.4


def test_a_period_in_flight_refuses_commands_that_would_change_it(one_vehicle):
    """While a period runs on the thread, the plant refuses a command before the period's start
    and one that would act inside it (0.5 s of steps against the 0.345 s delay), and takes one
    that acts after it; an advance, or a read, waits for the period first. The user's passive
    callback is back once the period is waited for, and a plant collected in flight ends its
    thread and gives the callback back."""
    import gc

    from medusa_sim.errors import ConfigError
    from medusa_sim.vehicle.execution import BackgroundThread

    def users_callback(model, data):
        pass

    plant = one_vehicle(execution=BackgroundThread)
    mujoco.set_mjcb_passive(users_callback)
    try:
        plant.advance(50)
        try:
            assert plant.in_flight, "the period did not go to the thread: nothing tested"
            with pytest.raises(ConfigError, match="before the plant time"):
                plant.command_thrust(np.array([[5.0, 5.0]]), at_s=-0.1)
            with pytest.raises(ConfigError, match="inside the period running"):
                plant.command_thrust(np.array([[5.0, 5.0]]), at_s=0.0)
            plant.command_thrust(np.array([[5.0, 5.0]]), at_s=0.2)  # acts at 0.545 s: after it
            assert plant.in_flight
            plant.advance(1)  # waits for the 50 steps, then one more
        finally:
            plant.wait()
        assert mujoco.get_mjcb_passive() is users_callback
        assert plant.t_s == pytest.approx(0.51, abs=1e-12)
        thread = plant._execution.thread._thread
        plant.advance(10)
        del plant
        gc.collect()
        thread.join(timeout=10.0)
        assert not thread.is_alive() and mujoco.get_mjcb_passive() is users_callback
    finally:
        mujoco.set_mjcb_passive(None)


def test_in_thread_execution_starts_no_thread():
    """A plant built with InThread (what a campaign's or sweep's worker asks for) starts no
    thread: each advance runs at once in the caller's thread, taking the commands given after it
    at its start as a plant with a thread does, with the same bits."""
    from medusa_sim.vehicle.execution import InThread

    want = _drive_fleet(_fleet_plant(CURRENTS["constant"]), overlapped=False, periods=50)
    plant = _fleet_plant(CURRENTS["constant"], InThread)
    got = _drive_fleet(plant, overlapped=True, periods=50)
    assert not hasattr(plant._execution, "thread") and np.array_equal(got, want)


def test_pool_workers_ask_for_the_in_thread_execution(monkeypatch):
    """A campaign's pool or Ray task and a sweep's pool worker run their runs with InThread, by
    argument (the parent's own runs keep the background thread)."""
    import functools

    from medusa_sim.output import campaign, sweep
    from medusa_sim.sim import scenario as scenario_module
    from medusa_sim.sim.scenarios import get
    from medusa_sim.vehicle.execution import BackgroundThread, InThread

    asked = []

    def simulate(*args, execution=BackgroundThread, **kwargs):
        asked.append(execution)
        raise RuntimeError("stop")

    monkeypatch.setattr(scenario_module, "simulate", simulate)
    monkeypatch.setattr(sweep, "simulate", simulate)
    campaign.run_point_on_one_core((0, "k", {}, 0, get("pf_line"), "dynamic", None))
    campaign.run_point((0, "k", {}, 0, get("pf_line"), "dynamic", None))
    functools.partial(sweep._run_one, execution=InThread)(({}, get("pf_line"), "dynamic"))
    assert asked == [InThread, BackgroundThread, InThread]


def test_the_state_the_compiled_advance_evaluates_is_the_python_properties():
    """After a compiled advance the plant answers nu_body, nu_r_body, thrust_n and read_sensors
    from what the kernel evaluated at the end state (native_step._sample); computed again in
    Python from the same state they agree: to the bit where the two do the same multiplications
    (thrust, the sensors' axis swaps), within 1e-15 for the rotations (numpy's and the C
    library's cos and sin may differ in the last bit), under a Gauss-Markov current."""
    from medusa_sim.vehicle.readout import Evaluated

    plant = _fleet_plant(CURRENTS["gauss_markov"])
    rng = np.random.default_rng(8)
    for _ in range(20):
        plant.command_thrust(rng.uniform(-25.0, 35.0, (5, 2)))
        plant.advance(10)
    assert plant._readout.evaluated is Evaluated.SAMPLE
    got = plant.nu_body, plant.nu_r_body, plant.thrust_n, plant.read_sensors()
    plant._readout.evaluated = Evaluated.FORWARD  # the Python properties, from the same data
    want = plant.nu_body, plant.nu_r_body, plant.thrust_n, plant.read_sensors()
    np.testing.assert_allclose(got[0], want[0], rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(got[1], want[1], rtol=1e-15, atol=1e-15)
    assert np.array_equal(got[2], want[2])
    assert all(np.array_equal(a, b) for a, b in zip(got[3], want[3], strict=True))
    assert np.abs(want[1] - want[0]).max() > 0.05  # the current is in nu_r_body


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs two cores and CPU affinity (Linux) to take one away")
def test_no_physics_thread_on_one_core():
    """Confined to one core, a plant with a background thread starts none (it would wait for
    time slices with the caller): each advance runs at once, with the same bits."""
    from medusa_sim.vehicle.execution import BackgroundThread
    from medusa_sim.vehicle.native_step import threads_available

    want = _drive_fleet(_fleet_plant(CURRENTS["constant"]), overlapped=False, periods=30)
    cores = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(cores)})
    try:
        assert not threads_available()
        plant = _fleet_plant(CURRENTS["constant"], BackgroundThread)
        got = _drive_fleet(plant, overlapped=True, periods=30)
    finally:
        os.sched_setaffinity(0, cores)
    assert plant._execution.thread is None and np.array_equal(got, want) and threads_available()


def test_an_interrupted_wait_leaves_the_period_to_be_waited_for(monkeypatch):
    """Ctrl-C (SIGINT, to the main thread) during the caller's wait for a period on the thread
    raises KeyboardInterrupt there and leaves the period running and counted, its end not taken:
    the plant still refuses a command that would act inside it, the next wait takes the end (the
    state is the whole period's, as without the signal), the user's callback is back, and the
    thread ends on close.

    Nothing here depends on how fast the machine is: the period is handed to the thread only
    once the interrupt has been taken (until then the thread has nothing to finish), the signal
    is sent once the caller is inside its wait, and sent again until the handler has run (one
    that lands between the wait's tries and its sleep is taken by the handler's flag, not by the
    sleep, which the next one cuts). SIGINT's handler is the test's own: a terminal's
    KeyboardInterrupt, raised once (a background job starts with SIGINT ignored)."""
    import ctypes
    import signal
    import threading

    from medusa_sim.errors import ConfigError
    from medusa_sim.vehicle import native_step
    from medusa_sim.vehicle.execution import BackgroundThread

    def users_callback(model, data):
        pass

    want = _fleet_plant(CURRENTS["constant"])
    want.advance(2_000)
    plant = _fleet_plant(CURRENTS["constant"], BackgroundThread)
    held_back, in_wait, interrupted = [], threading.Event(), threading.Event()

    def post_later(semaphores, go, header, n_pieces, buffer):  # counted as posted, the thread not woken
        header[native_step.COMMAND], header[native_step.N_PIECES] = native_step.RUN, n_pieces
        header[native_step.BUFFER] = buffer
        header[native_step.POSTED] += 1
        held_back.append(go)

    real_take_end = native_step._take_end

    def take_end(*args):
        in_wait.set()
        return real_take_end(*args)

    def handler(signum, frame):
        if not interrupted.is_set():
            interrupted.set()
            raise KeyboardInterrupt

    def interrupt():
        in_wait.wait()
        while not interrupted.is_set():
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
            interrupted.wait(0.01)  # the resend's pace, not a synchronisation

    monkeypatch.setattr(native_step, "_post_period", post_later)
    monkeypatch.setattr(native_step, "_take_end", take_end)
    sender = threading.Thread(target=interrupt, daemon=True)
    mujoco.set_mjcb_passive(users_callback)
    previous = signal.signal(signal.SIGINT, handler)
    try:
        plant.advance(2_000)
        physics = plant._execution.thread
        assert physics is not None and held_back, "the period did not go to the thread: nothing tested"
        sender.start()
        with pytest.raises(KeyboardInterrupt):
            plant.wait()
        sender.join()
        assert plant.in_flight and physics.running  # the period's end is not taken yet
        with pytest.raises(ConfigError, match="inside the period running"):
            plant.command_thrust(np.zeros((5, 2)), at_s=0.0)
        ctypes.CDLL(None).sem_post(ctypes.c_void_p(held_back.pop()))  # the thread runs the period now
        plant.wait()
        assert np.array_equal(plant.data.qpos, want.data.qpos) and plant.t_s == want.t_s
        assert mujoco.get_mjcb_passive() is users_callback
        thread = physics._thread
        plant.close()
        assert not thread.is_alive()
    finally:
        interrupted.set()
        in_wait.set()
        if held_back:  # a failure before the period was let go: let it go, or closing would wait for ever
            ctypes.CDLL(None).sem_post(ctypes.c_void_p(held_back.pop()))
        signal.signal(signal.SIGINT, previous)
        mujoco.set_mjcb_passive(None)


def test_a_period_that_start_advances_at_once_keeps_its_own_sample():
    """A period too long to compile in one plan (more than MAX_PIECES pieces) is advanced at
    once, in Python, even on a plant that has a thread: the values read after it are that
    period's, not the last threaded period's."""
    from medusa_sim.vehicle.execution import BackgroundThread

    plant = _fleet_plant(CURRENTS["constant"], BackgroundThread)
    plant.command_thrust(np.full((5, 2), 20.0))
    plant.advance(10)
    plant.wait()  # a threaded period: its sample is filled
    assert plant._execution.thread is not None
    for k in range(70):  # 70 command switches inside the next period: 141 pieces
        plant.command_thrust(np.full((5, 2), 5.0 + k % 7), at_s=plant.t_s + 0.01 * k + 0.005)
    plant.advance(100)
    assert not plant.in_flight
    got = plant.nu_body, plant.thrust_n
    plant._forward()  # the Python properties of the same state
    want = plant.nu_body, plant.thrust_n
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
