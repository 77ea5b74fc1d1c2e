"""Benchmark (not a test): cost of the hydrodynamics against bare ``mj_step``, and fidelity, in one run.

Run: ``python -m medusa_sim.benchmarks plant [--sim-seconds 100]``. Prints, for 1 and 5 vehicles, the wall
time per simulated second of bare ``mj_step`` on the same compiled model, of the plant
(hydrodynamics in MuJoCo's passive callback, thruster delay line, current; a new command every
0.1 s control period, ten physics steps per ``advance``) in a constant and a Gauss-Markov
current, their ratios to bare ``mj_step``, and the cost of one evaluation of the hydrodynamics
for all vehicles, in the readable numpy form and in the compiled kernel. Each figure is the best
of three repeats, since this machine is noisy; compare ratios, not seconds.

Then the replay's error against the CasADi/CVODES reference over the 120 s manoeuvre of
tests/test_reference.py in a 0.2 m/s current, at three physics steps, and the convergence order
between them (RK4: 4).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import mujoco
import numpy as np

from medusa_sim.benchmarks import run_benchmark
from medusa_sim.vehicle.currents import ConstantCurrent, GaussMarkov, GaussMarkovCurrent
from medusa_sim.vehicle.hydro import applied_force_ned
from medusa_sim.vehicle.hydro_kernel import add_hydro_force, coefficient_block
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
        period = 10

        def run():
            for k in range(steps // period):
                plant.command_percent(cmd + k % 2)  # a new command every control period
                plant.advance(period)
        return run

    const = _best(plant_run(ConstantCurrent.from_degrees(0.3, 45.0))) / sim_s
    gm = _best(plant_run(_gm())) / sim_s
    plant = MujocoPlant(scene, current=ConstantCurrent.from_degrees(0.3, 45.0))
    vc = plant.current.sample(0.0)[0]
    pose, vel = plant.pose_ned, np.tile([0.8, 0.1, 0.05], (n_vehicles, 1))
    n_eval = 20000
    hydro = _best(lambda: [applied_force_ned(pose, vel, None, vc, None, scene.coeffs)
                           for _ in range(n_eval)]) / n_eval
    block = coefficient_block(scene.coeffs, np.array([p.rigid.thruster_arm_m for p in scene.params]))
    act, gain = np.zeros((n_vehicles, 2)), np.ones((2 * n_vehicles, 10))
    out, zero = np.zeros((n_vehicles, 3)), np.zeros(2)
    kernel = _best(lambda: [add_hydro_force(pose, vel, act, gain, vc, zero, block, out)
                            for _ in range(n_eval)]) / n_eval
    return {"bare": bare, "const": const, "gm": gm, "hydro_us": hydro * 1e6, "kernel_us": kernel * 1e6,
            "steps_per_s": steps / sim_s}


def main(argv: list[str] | None = None) -> dict:
    """Print the table; return its figures."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks plant", description=__doc__)
    parser.add_argument("--sim-seconds", type=float, default=100.0)
    args = parser.parse_args(argv)
    figures: dict = {"sim_seconds": args.sim_seconds, "vehicles": {}, "replay_vs_cvodes": []}
    print(f"{'vehicles':>8} {'bare mj_step':>14} {'plant, const':>14} {'ratio':>6} "
          f"{'plant, GM':>12} {'ratio':>6} {'numpy hydro':>12} {'kernel':>8} {'1000 s run':>11}")
    print(f"{'':>8} {'[ms/sim s]':>14} {'[ms/sim s]':>14} {'':>6} {'[ms/sim s]':>12} {'':>6} "
          f"{'[us/step]':>12} {'[us]':>8} {'[s, const]':>11}")
    for n in (1, 5):
        r = bench(n, args.sim_seconds)
        figures["vehicles"][str(n)] = {
            "bare_s_per_sim_s": r["bare"], "plant_constant_s_per_sim_s": r["const"],
            "plant_gauss_markov_s_per_sim_s": r["gm"], "ratio_constant": r["const"] / r["bare"],
            "ratio_gauss_markov": r["gm"] / r["bare"], "numpy_hydro_us": r["hydro_us"], "kernel_us": r["kernel_us"]}
        print(f"{n:>8} {1e3 * r['bare']:>14.2f} {1e3 * r['const']:>14.2f} "
              f"{r['const'] / r['bare']:>6.2f} {1e3 * r['gm']:>12.2f} {r['gm'] / r['bare']:>6.2f} "
              f"{r['hydro_us']:>12.1f} {r['kernel_us']:>8.2f} {1000 * r['const']:>11.2f}")
    print("\nreplay against CVODES, 120 s manoeuvre, 0.2 m/s current")
    print(f"{'step [s]':>9} {'position [m]':>13} {'heading [rad]':>14} {'order (pos, psi)':>17}")
    previous = None
    for dt, pos, psi in fidelity():
        order = "" if previous is None else (f"{math.log(previous[1] / pos, previous[0] / dt):.1f}, "
                                             f"{math.log(previous[2] / psi, previous[0] / dt):.1f}")
        print(f"{dt:>9} {pos:>13.2e} {psi:>14.2e} {order:>17}")
        previous = (dt, pos, psi)
        figures["replay_vs_cvodes"].append({"step_s": dt, "position_error_m": pos, "heading_error_rad": psi})
    return figures


def fidelity(steps_s: tuple[float, ...] = (0.04, 0.02, 0.01)) -> list[tuple[float, float, float]]:
    """Replay error against CVODES (tolerance 1e-13) over the reference manoeuvre, 0.2 m/s current.

    Args:
        steps_s: physics steps [s].

    Returns:
        (step [s], max position error [m], max heading error [rad]) per step.
    """
    from medusa_sim.vehicle.reference import MANOEUVRE, MANOEUVRE_END_S, simulate_reference
    from medusa_sim.vehicle.replay import CommandTable, replay

    last = np.array([[MANOEUVRE_END_S, *MANOEUVRE[-1, 1:]]])  # a replay lasts to its last row's time
    table = np.vstack([MANOEUVRE, last])
    times, thrust = table[:, 0], table[:, 1:]
    current = ConstantCurrent.from_degrees(0.2, 60.0)
    rows = []
    for dt in steps_s:
        traj = replay(CommandTable(times, thrust, "n"), current=current, timestep_s=dt)
        t_s, pose = traj.column("t_s"), traj.table[:, 1:4]
        ref = simulate_reference(build_scene([VehicleSpec("medusa")]).params[0], times, thrust, t_s,
                                 current=current, tol=1e-13)
        pos = float(np.hypot(*(pose[:, :2] - ref.pose_ned[:, :2]).T).max())
        rows.append((dt, pos, float(np.abs(pose[:, 2] - ref.pose_ned[:, 2]).max())))
    return rows


if __name__ == "__main__":
    raise SystemExit(run_benchmark("plant", sys.argv[1:]))
