"""Benchmark (not a test): environment steps per second of the learning environments.

Run: ``python -m medusa_sim.benchmarks envs [--worlds 1 8 64] [--steps 300]``. Steps the kinematic
vector env (:class:`medusa_sim.envs.KinematicVectorEnv`: N worlds, one kernel call for every
unicycle) against its baseline measured in the same run, Gymnasium's ``SyncVectorEnv`` of N
single ``PathFollowing-v0`` environments (the same worlds, bit for bit), on ``pf_line`` at 10 Hz
with random actions; and one dynamic world for scale. Compare the ratios, not the seconds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from medusa_sim.benchmarks import run_benchmark


def steps_per_s(vec, n_steps: int, n: int) -> float:
    """World steps per second of a vector env over n_steps batched steps (after a warm-up)."""
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (n_steps, n, 2))
    vec.reset(seed=0)
    vec.step(actions[0])  # warm-up: the kernels compiled or loaded
    t0 = time.perf_counter()
    for a in actions:
        vec.step(a)
    return n * n_steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> dict:
    """Print the table; return its figures."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks envs", description=__doc__)
    parser.add_argument("--worlds", type=int, nargs="+", default=[1, 8, 64])
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args(argv)
    import gymnasium

    import medusa_sim.envs as envs

    settings = {"scenario": "pf_line", "duration_s": 60.0, "control_period_s": 0.1}
    figures: dict = {"steps": args.steps}
    print(f"{'worlds':>7} {'vector env [steps/s]':>21} {'SyncVectorEnv [steps/s]':>24} {'ratio':>6}")
    for n in args.worlds:
        vec = envs.KinematicVectorEnv(n, **settings)
        fast = steps_per_s(vec, args.steps, n)
        vec.close()
        sync = gymnasium.vector.SyncVectorEnv([lambda: envs.PathFollowingEnv(**settings)] * n)
        slow = steps_per_s(sync, args.steps, n)
        sync.close()
        print(f"{n:>7} {fast:>21.0f} {slow:>24.0f} {fast / slow:>6.2f}")
        figures[f"vector_steps_per_s_{n}"] = fast
        figures[f"sync_steps_per_s_{n}"] = slow
    dyn = gymnasium.vector.SyncVectorEnv([lambda: envs.PathFollowingEnv(mode="dynamic", **settings)])
    figures["dynamic_steps_per_s_1"] = steps_per_s(dyn, args.steps, 1)
    dyn.close()
    print(f"one dynamic world: {figures['dynamic_steps_per_s_1']:.0f} steps/s")
    return figures


if __name__ == "__main__":
    raise SystemExit(run_benchmark("envs", __import__("sys").argv[1:]))
