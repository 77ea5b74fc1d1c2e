"""Benchmark (not a test): the learning environments' steps against bare ``mj_step`` of their models.

Run: ``python -m medusa_sim.benchmarks envs [--worlds 64] [--steps 200] [--repeats 5]``. On
``pf_line`` at 10 Hz with random actions, on one core (the process pinned to one CPU for the run,
and put back after; ``--all-cores`` leaves it), each measured against its baseline in the same
run, the figures taken as the best of the repeats, baseline and environment in turn:

- the single dynamic environment (``PathFollowing-v0``, ``mode="dynamic"``): a step's time
  against the bare physics of one control period of its one-hull model (``mj_step`` of as many
  steps, the hydrodynamic callback installed): target at most TARGETS["single_dynamic_ratio"];
- the dynamic vector env of N worlds (:class:`medusa_sim.envs.DynamicVectorEnv`, its worlds in
  models of ``DEFAULT_WORLDS_PER_MODEL`` hulls) against the bare physics of its models: target at
  most TARGETS["vector_dynamic_ratio"], and at least TARGETS["vector_dynamic_steps_per_s"]
  environment steps per second; beside it the same worlds in one model of N hulls;
- the kinematic vector env (:class:`medusa_sim.envs.KinematicVectorEnv`): at least
  TARGETS["vector_kinematic_steps_per_s"] environment steps per second, beside Gymnasium's
  ``SyncVectorEnv`` of N single environments (the same worlds, bit for bit).

A shared machine's other load slows both sides of a ratio alike over a run; the seconds move
with it. Compare the ratios.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import time
from collections.abc import Callable

import mujoco
import numpy as np

from medusa_sim.benchmarks import run_benchmark
from medusa_sim.vehicle.hydro_kernel import coefficient_block
from medusa_sim.vehicle.passive import Registration, installed

#: The targets: (figure, at most or at least, value).
TARGETS = {"single_dynamic_ratio": ("<=", 2.5), "vector_dynamic_ratio": ("<=", 1.5),
           "vector_dynamic_steps_per_s": (">=", 15_000.0), "vector_kinematic_steps_per_s": (">=", 100_000.0)}
#: The environments' settings: long enough that no episode ends within the measured steps.
SETTINGS = {"scenario": "pf_line", "duration_s": 600.0, "control_period_s": 0.1}


def _best(run: Callable[[], float], repeats: int) -> float:
    """The shortest of ``repeats`` timings [s] (the least disturbed by other load)."""
    return min(run() for _ in range(repeats))


def _best_in_turn(baseline: Callable[[], float], measured: Callable[[], float], repeats: int) -> tuple[float, float]:
    """The shortest of ``repeats`` timings of each, taken in turn (so that a spell of other load
    falls on both)."""
    pairs = [(baseline(), measured()) for _ in range(repeats)]
    return min(p[0] for p in pairs), min(p[1] for p in pairs)


def vector_seconds_per_step(vec, n_steps: int) -> Callable[[], float]:
    """A timing of n_steps batched steps of a vector env under random actions: seconds per step."""
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (n_steps, vec.num_envs, 2))

    def run() -> float:
        vec.reset(seed=0)
        vec.step(actions[0])  # warm-up: the kernels compiled or loaded
        t0 = time.perf_counter()
        for a in actions:
            vec.step(a)
        return (time.perf_counter() - t0) / n_steps

    return run


def single_seconds_per_step(env, n_steps: int) -> Callable[[], float]:
    """A timing of n_steps steps of a single environment under random actions: seconds per step."""
    actions = np.random.default_rng(0).uniform(-1, 1, (n_steps, 2))

    def run() -> float:
        env.reset(seed=0)
        env.step(actions[0])
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        return (time.perf_counter() - t0) / n_steps

    return run


class BarePhysics:
    """A timing of bare ``mj_step`` of an environment's models of hulls: ``physics_steps`` steps a
    control period (one call a model), the hydrodynamic callback installed, the thrusters held at
    a steady command; seconds per period. The baseline: the physics alone, with nothing of an
    environment."""

    def __init__(self, scene, models, n_steps: int, physics_steps: int) -> None:
        """Args:
            scene: the scene of the models' hulls (:class:`medusa_sim.vehicle.scene.Scene`; its
                hydrodynamic parameters, the same for each model's hulls).
            models: the environment's models (with their options), copied here.
            n_steps: control periods of a timing.
            physics_steps: physics steps of a period.
        """
        self.models = [copy.copy(m) for m in models]
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.registrations = []
        for model, data in zip(self.models, self.datas, strict=True):
            hulls = model.nv // 3
            arm = np.array([scene.params[0].rigid.thruster_arm_m] * hulls)
            coeffs = coefficient_block(type(scene.coeffs).from_params([scene.params[0]] * hulls), arm)
            self.registrations.append(Registration(model, data, coeffs))
        self.n_steps, self.physics_steps = n_steps, physics_steps

    def __call__(self) -> float:
        pairs = list(zip(self.models, self.datas, strict=True))
        for model, data in pairs:
            mujoco.mj_resetData(model, data)
            data.ctrl[:] = 10.0
        with installed():
            for model, data in pairs:
                mujoco.mj_step(model, data, self.physics_steps)
            t0 = time.perf_counter()
            for _ in range(self.n_steps):
                for model, data in pairs:
                    mujoco.mj_step(model, data, self.physics_steps)
            return (time.perf_counter() - t0) / self.n_steps

    def release(self) -> None:
        """Free the callback's table rows."""
        for r in self.registrations:
            r.release()


class PlantAlone:
    """A timing of the single world's plant alone (:class:`medusa_sim.vehicle.plant.MujocoPlant`:
    a thrust command and one control period's ``advance`` a period, random commands): seconds
    per period. What the plant's own planning costs over bare ``mj_step``, without the adapter,
    the inner loops or the environment."""

    def __init__(self, scene, n_steps: int, physics_steps: int) -> None:
        from medusa_sim.vehicle.plant import MujocoPlant

        self.plant = MujocoPlant(scene)
        self.plant.threaded = False
        rng = np.random.default_rng(0)
        self.commands = rng.uniform(-20.0, 20.0, (n_steps, len(scene.names), 2))
        self.physics_steps = physics_steps

    def __call__(self) -> float:
        p = self.plant
        p.reset()
        t0 = time.perf_counter()
        for c in self.commands:
            p.command_thrust(c)
            p.advance(self.physics_steps)
        return (time.perf_counter() - t0) / len(self.commands)


def seconds_per_call(function, model, repeats: int, calls: int = 200) -> float:
    """The shortest of ``repeats`` timings of a MuJoCo pipeline function on a model's data (its
    state evaluated first): seconds per call."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            function(model, data)
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def _met(name: str, value: float) -> str:
    how, target = TARGETS[name]
    ok = value <= target if how == "<=" else value >= target
    return f"target {how} {target:g}: {'met' if ok else 'MISSED'}"


def main(argv: list[str] | None = None) -> dict:
    """Print the table; return its figures."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks envs", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", type=int, default=64, help="worlds of the vector envs [64]")
    parser.add_argument("--steps", type=int, default=200, help="steps of each timing [200]")
    parser.add_argument("--repeats", type=int, default=5, help="timings of each, the best taken [5]")
    parser.add_argument("--all-cores", action="store_true", help="do not pin the process to one CPU")
    args = parser.parse_args(argv)
    pinned = None
    if not args.all_cores and hasattr(os, "sched_setaffinity"):
        pinned = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(pinned)})
    try:
        return _measure(args)
    finally:
        if pinned is not None:
            os.sched_setaffinity(0, pinned)


def _measure(args) -> dict:
    """The measurements of :func:`main` (the process already pinned)."""
    import gymnasium

    import medusa_sim.envs as envs
    from medusa_sim.envs.dynamic_vector import DEFAULT_WORLDS_PER_MODEL

    n, steps, repeats = args.worlds, args.steps, args.repeats
    figures: dict = {"worlds": n, "steps": steps, "repeats": repeats, "one_core": not args.all_cores}
    # the single dynamic environment against its one-hull model's bare physics
    single = envs.PathFollowingEnv(mode="dynamic", **SETTINGS)
    single.reset(seed=0)
    plant = single._plant.plant
    scene_1, sub = plant.scene, round(single.dt_s / plant.dt)
    bare = BarePhysics(scene_1, [plant.model], steps, sub)
    bare_1, env_1 = _best_in_turn(bare, single_seconds_per_step(single, steps), repeats)
    single.close()
    bare.release()
    figures.update(single_dynamic_s_per_step=env_1, single_bare_s_per_period=bare_1,
                   single_dynamic_ratio=env_1 / bare_1)
    # the dynamic vector env (models of ``DEFAULT_WORLDS_PER_MODEL`` hulls) against its models' bare
    # physics; and the same worlds in one model of N hulls
    small = min(DEFAULT_WORLDS_PER_MODEL, n)
    vectors, rows = {}, {}
    for per in (small, n):
        vec = vectors[per] = envs.DynamicVectorEnv(n, **SETTINGS, worlds_per_model=per)
        bare = BarePhysics(vec.scene, vec.models, steps, sub)
        rows[per] = _best_in_turn(bare, vector_seconds_per_step(vec, steps), repeats)
        bare.release()
    (bare_v, env_v), (bare_n, env_n) = rows[small], rows[n]
    figures.update(vector_dynamic_s_per_step=env_v, vector_bare_s_per_period=bare_v,
                   vector_dynamic_ratio=env_v / bare_v, vector_dynamic_steps_per_s=n / env_v,
                   one_model_dynamic_s_per_step=env_n, one_model_bare_s_per_period=bare_n,
                   one_model_dynamic_ratio=env_n / bare_n, one_model_dynamic_steps_per_s=n / env_n)
    # where the time goes: the single world's plant alone; the N-hull model's physics per hull
    # against a model of DEFAULT_WORLDS_PER_MODEL hulls, and MuJoCo's actuator transmission in it
    plant_alone = PlantAlone(scene_1, steps, sub)
    bare = BarePhysics(scene_1, [scene_1.model], steps, sub)
    bare_p, plant_p = _best_in_turn(bare, plant_alone, repeats)
    bare.release()
    plant_alone.plant.close()
    figures["single_plant_alone_ratio"] = plant_p / bare_p
    model_s, model_n = vectors[small].models[0], vectors[n].models[0]
    per_hull = {small: bare_v / (n * sub), n: bare_n / (n * sub)}
    transmission = {small: seconds_per_call(mujoco.mj_transmission, model_s, repeats) / small,
                    n: seconds_per_call(mujoco.mj_transmission, model_n, repeats) / n}
    forward = {small: seconds_per_call(mujoco.mj_forward, model_s, repeats) / small,
               n: seconds_per_call(mujoco.mj_forward, model_n, repeats) / n}
    for vec in vectors.values():
        vec.close()
    for size in (small, n):
        figures[f"bare_us_per_hull_step_{size}_hulls"] = per_hull[size] * 1e6
        figures[f"mj_forward_us_per_hull_{size}_hulls"] = forward[size] * 1e6
        figures[f"mj_transmission_us_per_hull_{size}_hulls"] = transmission[size] * 1e6
    # the kinematic vector env, and a SyncVectorEnv of single environments
    vec = envs.KinematicVectorEnv(n, **SETTINGS)
    kin = _best(vector_seconds_per_step(vec, steps), repeats)
    vec.close()
    sync = gymnasium.vector.SyncVectorEnv([lambda: envs.PathFollowingEnv(**SETTINGS)] * n)
    slow = _best(vector_seconds_per_step(sync, max(steps // 10, 5)), repeats)
    sync.close()
    figures.update(vector_kinematic_steps_per_s=n / kin, sync_kinematic_steps_per_s=n / slow)

    print(f"{'':<44} {'step [ms]':>10} {'bare [ms]':>10} {'ratio':>6} {'env steps/s':>12}")
    print(f"{'single dynamic env':<44} {env_1 * 1e3:>10.3f} {bare_1 * 1e3:>10.3f} {env_1 / bare_1:>6.2f} "
          f"{1 / env_1:>12.0f}   ratio {_met('single_dynamic_ratio', env_1 / bare_1)}")
    print(f"{f'dynamic vector env, {n} worlds, models of {small}':<44} {env_v * 1e3:>10.3f} {bare_v * 1e3:>10.3f} "
          f"{env_v / bare_v:>6.2f} {n / env_v:>12.0f}   ratio {_met('vector_dynamic_ratio', env_v / bare_v)}; "
          f"steps/s {_met('vector_dynamic_steps_per_s', n / env_v)}")
    print(f"{f'  the same in one model of {n} hulls':<44} {env_n * 1e3:>10.3f} {bare_n * 1e3:>10.3f} "
          f"{env_n / bare_n:>6.2f} {n / env_n:>12.0f}")
    print(f"{f'kinematic vector env, {n} worlds':<44} {kin * 1e3:>10.3f} {'':>10} {'':>6} {n / kin:>12.0f}   "
          f"steps/s {_met('vector_kinematic_steps_per_s', n / kin)}")
    print(f"{f'SyncVectorEnv, {n} kinematic worlds':<44} {slow * 1e3:>10.3f} {'':>10} {'':>6} {n / slow:>12.0f}")
    print(f"where the time goes: the single world's plant alone (command and advance) "
          f"{figures['single_plant_alone_ratio']:.2f}x bare mj_step;")
    print(f"  bare physics per hull and step: {per_hull[small] * 1e6:.2f} us in models of {small} hulls, "
          f"{per_hull[n] * 1e6:.2f} us in one of {n}; per hull, mj_forward {forward[small] * 1e6:.2f} "
          f"against {forward[n] * 1e6:.2f} us, of which mj_transmission {transmission[small] * 1e6:.2f} "
          f"against {transmission[n] * 1e6:.2f} us")
    figures["targets_met"] = {name: _met(name, figures[name]).endswith(": met") for name in TARGETS}
    return figures


if __name__ == "__main__":
    raise SystemExit(run_benchmark("envs", __import__("sys").argv[1:]))
