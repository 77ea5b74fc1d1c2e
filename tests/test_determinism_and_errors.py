"""Bit-identical reruns, and clear errors on bad input or a diverging run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from medusa_sim.errors import ConfigError, DivergenceError
from medusa_sim.vehicle.currents import ConstantCurrent, GaussMarkov, GaussMarkovCurrent
from medusa_sim.vehicle.execution import BackgroundThread, InThread
from medusa_sim.vehicle.params import HydroParams, ThrusterParams
from medusa_sim.vehicle.plant import MujocoPlant
from medusa_sim.vehicle.replay import read_commands
from medusa_sim.vehicle.scene import VehicleSpec, build_scene


def _gm_current(seed):
    return GaussMarkovCurrent(GaussMarkov(0.2, 0.1, 10.0, 0.0, 0.4),
                              GaussMarkov(1.0, 0.4, 15.0, 0.0, 2.0), period_s=1.0, seed=seed)


def _run(seed):
    scene = build_scene([VehicleSpec("a"), VehicleSpec("b", role="auv", depth_m=3.0)])
    plant = MujocoPlant(scene, current=_gm_current(seed))
    out = []
    for k in range(30):
        plant.command_percent(np.array([[50 + k, 40.0], [30.0, 70 - k]]))
        plant.run_until(plant.t_s + 1.0)
        out.append(np.concatenate([plant.pose_ned.ravel(), plant.vel_ned.ravel()]))
    return np.array(out)


def test_same_inputs_and_seed_are_bit_identical():
    """Same commands and current seed: identical bits; another seed: a different trajectory."""
    a, b, c = _run(5), _run(5), _run(6)
    assert a.tobytes() == b.tobytes()
    assert not np.array_equal(a, c)


def test_gauss_markov_current_is_bounded_and_reproducible():
    """Speed and direction stay within their bounds; the draws do not depend on query order."""
    cur = _gm_current(1)
    t = np.linspace(0, 2000, 4001)
    v = np.array([cur.sample(x)[0] for x in t])
    speed = np.hypot(v[:, 0], v[:, 1])
    assert speed.max() <= 0.4 + 1e-12 and speed.min() >= 0.0
    jumped = _gm_current(1)  # queried far ahead first, then back: same draws
    late, early = jumped.sample(1500.3)[0], jumped.sample(10.0)[0]
    np.testing.assert_array_equal(late, cur.sample(1500.3)[0])
    np.testing.assert_array_equal(early, v[20])


@pytest.mark.parametrize(("make", "field"), [
    (lambda: VehicleSpec("x", role="rov"), "role"),
    (lambda: VehicleSpec("x", mass_kg=-17.0), "mass_kg"),
    (lambda: VehicleSpec("x", role="auv", depth_m=0.0), "depth_m"),
    (lambda: HydroParams(x_u_kgps=0.2), "hydro.x_u_kgps"),
    (lambda: HydroParams(n_rr_kgm2=float("nan")), "hydro.n_rr_kgm2"),
    (lambda: ThrusterParams(lag_pole_radps=-1.0), "thruster.lag_pole_radps"),
    (lambda: ConstantCurrent(speed_mps=-0.1), "current.speed_mps"),
    (lambda: build_scene([VehicleSpec("a"), VehicleSpec("a")]), "unique"),
])
def test_bad_configuration_names_the_field(make, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        make()


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_thrust_is_refused(bad):
    plant = MujocoPlant(build_scene([VehicleSpec("a"), VehicleSpec("b")]))
    with pytest.raises(ConfigError, match=r"thrust_stbd_n of vehicle 'b' at t = 0\.000 s"):
        plant.command_thrust(np.array([[1.0, 2.0], [3.0, bad]]))
    with pytest.raises(ConfigError, match=r"thrust_port_pct of vehicle 'a'"):
        plant.command_percent(np.array([[bad, 2.0], [3.0, 4.0]]))


@pytest.mark.parametrize(("text", "message"), [
    ("t_s,thrust_port_n\n0,1\n", "missing columns"),
    ("t_s,port_pct,stbd_pct\n0,1,1\n2,1,1\n2,3,3\n", "row 4, column t_s"),
    ("t_s,port_pct,stbd_pct\n0,1,1\n3,1,1\n2,3,3\n", "not increasing"),
    ("t_s,port_pct,stbd_pct\n0,1,abc\n", "row 2, column stbd_pct: not a number"),
    ("t_s,thrust_port_n,thrust_stbd_n\n0,1,nan\n", "not finite"),
    ("t_s,thrust_port_n,thrust_stbd_n\n-1,1,1\n", "must be >= 0"),
    ("", "empty"),
])
def test_malformed_command_csv(tmp_path, text, message):
    path = tmp_path / "cmd.csv"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        read_commands(path)


@pytest.mark.filterwarnings("ignore:overflow encountered", "ignore:invalid value encountered")
def test_diverging_run_names_vehicle_and_time():
    """A state that overflows (1e200 m/s: the quadratic damping is inf) stops the run with the
    vehicle's name and the time, instead of MuJoCo silently resetting it."""
    scene = build_scene([VehicleSpec("calm"), VehicleSpec("wild", start_velocity=(1e200, 0, 0))])
    plant = MujocoPlant(scene)
    with pytest.raises(DivergenceError, match=r"vehicle 'wild': state became non-finite at t = 0"):
        plant.run_until(1.0)
    assert math.isfinite(plant.t_s)


def test_diverging_period_on_the_thread_names_vehicle_and_its_step():
    """On the plant's thread the velocity is checked after every step: the divergence is named
    with the vehicle and the time of the very step (the first, 0.01 s), raised by wait(); the
    plant can be read again after it."""
    scene = build_scene([VehicleSpec("calm"), VehicleSpec("wild", start_velocity=(1e200, 0, 0))])
    plant = MujocoPlant(scene, execution=BackgroundThread)
    plant.advance(100)
    assert plant._execution.thread is not None, "the period did not go to the thread: nothing tested"
    with pytest.raises(DivergenceError, match=r"vehicle 'wild': state became non-finite at t = 0.010 s"):
        plant.wait()
    assert not plant.in_flight and plant.t_s == pytest.approx(0.01, abs=1e-12)


def test_dynamic_run_is_the_same_on_the_thread_here_and_in_python(monkeypatch):
    """A dynamic cmfc_filters run (five hulls, filters, event-triggered networks, Gauss-Markov
    current) gives the same bits with each period's physics on the plant's thread while the
    controller computes (the default), in the caller's thread, and in Python: the thread changes
    when the physics runs, never what it computes."""
    import functools

    from medusa_sim.sim import dynamic, scenarios
    from medusa_sim.sim.run_settings import CurrentModel, CurrentSetup
    from medusa_sim.sim.scenario import simulate

    current = CurrentSetup(CurrentModel.GAUSS_MARKOV, 0.2, 60.0, speed_std_mps=0.1, direction_std_deg=25.0, tau_s=10.0)
    scenario = scenarios.get("cmfc_filters", duration_s=20.0, seed=3).with_overrides(current=current)

    def run(execution=BackgroundThread):
        res = simulate(scenario, "dynamic", execution=execution)
        return np.concatenate([res.pose_ned.ravel(), res.thrust_n.ravel(), res.nu_r_body.ravel(),
                               *(np.asarray(v, dtype=float).ravel() for _, v in res.control.arrays())])

    threaded = run()
    here = run(InThread)
    monkeypatch.setattr(dynamic, "MujocoPlant", functools.partial(MujocoPlant, compiled=False))
    python = run(InThread)
    assert np.array_equal(threaded, here, equal_nan=True)
    # the Python leg computes the body velocities with numpy's cos and sin, the compiled one with
    # the C library's: equal on this machine (so equal bits), a last-bit difference elsewhere,
    # which a 20 s closed loop keeps far below 1e-9
    np.testing.assert_allclose(python, threaded, rtol=0, atol=1e-9)


def test_a_run_stopped_by_its_controller_leaves_no_period_running(monkeypatch):
    """A controller that raises in the middle of a dynamic run (its period's physics already on
    the thread) stops the run with its own error, and the loop ends the plant's thread: MuJoCo's
    passive callback is back to what it was (none) and no physics thread is left."""
    import threading

    import mujoco

    from controllers.formation import FormationController
    from medusa_sim.sim import scenarios
    from medusa_sim.sim.scenario import simulate

    original = FormationController.step

    def failing(self, t, m):
        if t >= 1.0:
            raise ValueError("controller failed at 1 s")
        return original(self, t, m)

    monkeypatch.setattr(FormationController, "step", failing)
    assert mujoco.get_mjcb_passive() is None
    with pytest.raises(ValueError, match="controller failed at 1 s"):
        simulate(scenarios.get("cpf_etc", duration_s=5.0), "dynamic")
    assert mujoco.get_mjcb_passive() is None
    assert not [t for t in threading.enumerate() if t.name == "medusa-physics"]


def test_runs_and_plants_ended_any_way_give_mujocos_callback_back(monkeypatch):
    """However a dynamic run or a plant ends (KeyboardInterrupt as in a notebook, or an error,
    from the controller at different points of the run, the physics of its period on the thread
    or not; a plant dropped in the middle of a period and collected), MuJoCo's process-wide
    passive callback is the user's again after each, with no physics thread left; then, the
    user's callback taken away, a clean run and a model compilation work (a callback left
    installed made every later compilation fail)."""
    import ctypes
    import gc
    import threading

    import mujoco

    from controllers.formation import FormationController
    from medusa_sim.sim import scenarios
    from medusa_sim.sim.scenario import simulate

    original = FormationController.step
    stop_at: list = [None, None]  # the time and the exception the controller raises there

    def stopping(self, t, m):
        if t >= stop_at[0]:
            raise stop_at[1]
        return original(self, t, m)

    # the user's own callback, a C one (a Python callback makes MuJoCo's model compiler fail,
    # so no scene could be built under it)
    users_callback = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(lambda model, data: None)
    monkeypatch.setattr(FormationController, "step", stopping)
    mujoco.set_mjcb_passive(users_callback)
    try:
        for when, exc in [(0.0, KeyboardInterrupt()), (0.3, KeyboardInterrupt()), (0.75, ValueError("stop")),
                          (1.2, KeyboardInterrupt()), (1.9, RuntimeError("stop"))]:
            stop_at[:] = when, exc
            with pytest.raises(type(exc)):
                simulate(scenarios.get("cpf_etc", duration_s=3.0), "dynamic")
            assert mujoco.get_mjcb_passive() is users_callback, f"stopped at {when} s"
            assert not [t for t in threading.enumerate() if t.name == "medusa-physics"], f"stopped at {when} s"
        for _ in range(3):  # a plant dropped with its period in flight
            plant = MujocoPlant(build_scene([VehicleSpec("a"), VehicleSpec("b")]), execution=BackgroundThread)
            plant.advance(500)
            del plant
            gc.collect()
            assert mujoco.get_mjcb_passive() is users_callback
    finally:
        mujoco.set_mjcb_passive(None)
    monkeypatch.setattr(FormationController, "step", original)
    res = simulate(scenarios.get("cpf_etc", duration_s=3.0), "dynamic")
    assert res.t_s[-1] == pytest.approx(3.0) and mujoco.get_mjcb_passive() is None
    mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>")
