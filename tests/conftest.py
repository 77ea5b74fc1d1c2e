"""Shared fixtures and helpers for the physics regressions, and the guard that keeps one test's
changes to the process (MuJoCo's callbacks, signal handlers, CPU affinity, environment) from
reaching the next."""

from __future__ import annotations

import os
import signal

import mujoco
import numpy as np
import pytest

from medusa_sim.vehicle.execution import InThread
from medusa_sim.vehicle.plant import MujocoPlant
from medusa_sim.vehicle.scene import VehicleSpec, build_scene

#: MuJoCo's process-wide callback slots (mjcb_passive, mjcb_control, ...): one for every getter
#: the bindings have, so that a slot added in a later MuJoCo is guarded too.
CALLBACKS = sorted(name[len("get_"):] for name in dir(mujoco)
                   if name.startswith("get_mjcb_") and hasattr(mujoco, "set_" + name[len("get_"):]))
#: The signals whose Python-level handler can be read and set (SIGKILL and SIGSTOP cannot).
SIGNALS = sorted(set(signal.valid_signals()) - {signal.SIGKILL, signal.SIGSTOP})


def _process_state() -> dict[str, object]:
    """What a test may change in the process that outlives it, by kind."""
    state: dict[str, object] = {f"mujoco.{name}": getattr(mujoco, "get_" + name)() for name in CALLBACKS}
    for sig in SIGNALS:
        try:
            state[f"signal handler of {signal.Signals(sig).name}"] = signal.getsignal(sig)
        except (ValueError, OSError):
            continue
    state["blocked signals"] = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    if hasattr(os, "sched_getaffinity"):
        state["CPU affinity"] = os.sched_getaffinity(0)
    state["environment"] = {k: v for k, v in os.environ.items() if k != "PYTEST_CURRENT_TEST"}  # pytest's own
    return state


def _restore(what: str, value: object) -> None:
    """Put one item of :func:`_process_state` back."""
    if what.startswith("mujoco."):
        getattr(mujoco, "set_" + what[len("mujoco."):])(value)
    elif what.startswith("signal handler of "):
        if value is not None:  # None: a handler set outside Python, which Python cannot set again
            signal.signal(signal.Signals[what[len("signal handler of "):]], value)
    elif what == "blocked signals":
        signal.pthread_sigmask(signal.SIG_SETMASK, value)
    elif what == "CPU affinity":
        os.sched_setaffinity(0, value)
    elif what == "environment":
        for name in set(os.environ) - set(value) - {"PYTEST_CURRENT_TEST"}:
            del os.environ[name]
        os.environ.update(value)


def _differences(before: dict[str, object], after: dict[str, object]) -> list[str]:
    """One line for each item that changed (an environment variable named by itself)."""
    lines = []
    for what, old in before.items():
        new = after.get(what)
        if what == "environment":
            changed = sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k))
            lines += [f"environment variable {k}: {old.get(k)!r} -> {new.get(k)!r}" for k in changed]
        elif new is not old and new != old:
            lines.append(f"{what}: {old!r} -> {new!r}")
    return lines


@pytest.fixture(autouse=True)
def process_state_restored():
    """Each test leaves the process as it found it: MuJoCo's callbacks (one left installed made
    every later model compilation fail: the callback ran in the compiler and raised), the
    signal handlers and mask, the CPU affinity and the environment. What a test changed and did
    not put back is restored here (so that the tests after it run as they would alone) and the
    test fails, naming each item, since the leak is its bug (or the library's)."""
    before = _process_state()
    yield
    after = _process_state()
    leaked = _differences(before, after)
    for what, value in before.items():
        if what in after and (after[what] is not value and after[what] != value):
            _restore(what, value)
    if leaked:
        pytest.fail("the test left the process changed (now restored): " + "; ".join(leaked), pytrace=False)


@pytest.fixture(scope="session")
def survey_dynamic():
    """The registered survey (seed 0, its whole 1100 s) on the hulls: one run, read by
    tests/test_scenarios.py (coordination and path following in its current) and by
    tests/test_survey.py (the filters' criterion), which each simulated it before."""
    from medusa_sim.sim.scenario import simulate
    from medusa_sim.sim.scenarios import get

    return simulate(get("survey"), "dynamic")


@pytest.fixture(scope="session")
def cmfc_filters_kinematic():
    """The registered cmfc_filters (seed 0, default profile, 1000 s) on the unicycles: one run,
    read by tests/test_formation.py (the thesis run's coordination and filter RMS) and by
    tests/test_filter_profiles.py (the default profile's filters, seed 0), which each simulated
    it before."""
    from medusa_sim.sim.scenario import simulate
    from medusa_sim.sim.scenarios import get

    return simulate(get("cmfc_filters"))


def run_schedule(plant: MujocoPlant, times_s: np.ndarray, thrust_n: np.ndarray,
                 t_end_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Drive vehicle 0 with held thrust commands issued at the given times.

    Returns:
        (t, pose) sampled at every physics step including t = 0: shapes (K,), (K, 3).
    """
    dt = plant.dt
    n = int(round(t_end_s / dt))
    pose = np.empty((n + 1, 3))
    pose[0] = plant.pose_ned[0]
    j = 0
    for k in range(n):
        while j < len(times_s) and times_s[j] < (k + 1) * dt - 1e-12:
            plant.command_thrust(thrust_n[j][None, :], at_s=max(float(times_s[j]), plant.t_s))
            j += 1
        plant.step()
        pose[k + 1] = plant.pose_ned[0]
    return np.arange(n + 1) * dt, pose


@pytest.fixture
def one_vehicle():
    """Factory of a one-vehicle plant: one_vehicle(**spec_kwargs, current=..., timestep_s=...,
    execution=...)."""

    def make(current=None, timestep_s=None, faults=(), execution=InThread, **spec):
        scene = build_scene([VehicleSpec("medusa", **spec)], timestep_s=timestep_s)
        return MujocoPlant(scene, current=current, faults=faults, execution=execution)

    return make
