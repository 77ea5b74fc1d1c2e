"""Benchmark (not a test): cost of the hydrodynamics against bare ``mj_step``, in one run.

Run: ``python -m medusa_sim.bench [--sim-seconds 100]``. Prints, for 1 and 5 vehicles, the wall
time per simulated second of bare ``mj_step`` on the same compiled model, of the full plant step
(hydrodynamics, thruster delay line, current) in a constant and a Gauss-Markov current, their
ratios to bare ``mj_step``, and the cost of one evaluation of the hydrodynamics for all vehicles,
in the readable numpy form and in the compiled kernel the plant steps with. Each figure
is the best of three repeats, since this machine is noisy; compare ratios, not seconds.
"""

from __future__ import annotations

import argparse
import math
import time

import mujoco
import numpy as np

from medusa_sim.vehicle.currents import ConstantCurrent, GaussMarkov, GaussMarkovCurrent
from medusa_sim.vehicle.hydro import applied_force_ned
from medusa_sim.vehicle.hydro_kernel import applied_force_ned_kernel
from medusa_sim.vehicle.plant import MujocoPlant
from medusa_sim.vehicle.scene import VehicleSpec, build_scene


def _best(fn, repeats: int = 3) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _specs(n: int) -> list[VehicleSpec]:
    return [VehicleSpec(f"v{k}", role="auv" if k else "asv", depth_m=2.0 if k else 0.0,
                        start_pose=(0.0, 5.0 * k, 0.0)) for k in range(n)]


def _gm() -> GaussMarkovCurrent:
    return GaussMarkovCurrent(GaussMarkov(0.2, 0.05, 60.0, 0.0, 0.4),
                              GaussMarkov(1.0, 0.3, 120.0, 0.0, 2.0), period_s=1.0, seed=0)


def bench(n_vehicles: int, sim_s: float) -> dict[str, float]:
    """Wall seconds per simulated second for one scene size.

    Args:
        n_vehicles: number of vehicles.
        sim_s: simulated seconds per repeat.

    Returns:
        Figures keyed by name.
    """
    scene = build_scene(_specs(n_vehicles))
    steps = int(round(sim_s / scene.model.opt.timestep))
    cmd = np.tile([[55.0, 45.0]], (n_vehicles, 1))

    data = mujoco.MjData(scene.model)
    data.ctrl[:] = 10.0
    bare = _best(lambda: mujoco.mj_step(scene.model, data, steps)) / sim_s

    def plant_run(current):
        plant = MujocoPlant(scene, current=current)
        plant.command_percent(cmd)
        return lambda: [plant.step() for _ in range(steps)]

    const = _best(plant_run(ConstantCurrent.from_degrees(0.3, 45.0))) / sim_s
    gm = _best(plant_run(_gm())) / sim_s
    plant = MujocoPlant(scene, current=ConstantCurrent.from_degrees(0.3, 45.0))
    vc = plant.current.sample(0.0)[0]
    pose, vel = plant.pose_ned, np.tile([0.8, 0.1, 0.05], (n_vehicles, 1))
    n_eval = 20000
    hydro = _best(lambda: [applied_force_ned(pose, vel, None, vc, None, scene.coeffs)
                           for _ in range(n_eval)]) / n_eval
    c, out = scene.coeffs, np.empty((n_vehicles, 3))
    kernel = _best(lambda: [applied_force_ned_kernel(pose, vel, vc[0], vc[1], c.added_mass, c.lin_damping,
                                                     c.quad_damping, c.axis_scale, out)
                            for _ in range(n_eval)]) / n_eval
    return {"bare": bare, "const": const, "gm": gm, "hydro_us": hydro * 1e6, "kernel_us": kernel * 1e6,
            "steps_per_s": steps / sim_s}


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sim-seconds", type=float, default=100.0)
    args = parser.parse_args()
    print(f"{'vehicles':>8} {'bare mj_step':>14} {'plant, const':>14} {'ratio':>6} "
          f"{'plant, GM':>12} {'ratio':>6} {'numpy hydro':>12} {'kernel':>8} {'1000 s run':>11}")
    print(f"{'':>8} {'[ms/sim s]':>14} {'[ms/sim s]':>14} {'':>6} {'[ms/sim s]':>12} {'':>6} "
          f"{'[us/step]':>12} {'[us]':>8} {'[s, const]':>11}")
    for n in (1, 5):
        r = bench(n, args.sim_seconds)
        print(f"{n:>8} {1e3 * r['bare']:>14.2f} {1e3 * r['const']:>14.2f} "
              f"{r['const'] / r['bare']:>6.2f} {1e3 * r['gm']:>12.2f} {r['gm'] / r['bare']:>6.2f} "
              f"{r['hydro_us']:>12.1f} {r['kernel_us']:>8.2f} {1000 * r['const']:>11.2f}")


if __name__ == "__main__":
    main()
