"""Benchmark (not a test): the whole closed loop on cmfc_filters, in one run.

Run: ``python -m medusa_sim.benchmarks run [--duration 1000] [--repeats 3]``. Prints wall time and real-time factor
of cmfc_filters in kinematic mode (at the thesis code's 20 Hz grid and at the vehicles' 10 Hz)
and dynamic mode, without and with the Rerun log, and the dynamic
run's cost as a multiple of bare ``mj_step`` over the same number of physics steps on the same
five-vehicle model (measured in the same process, since these machines are noisy: one bare run
after each dynamic run, taking turns, so both meet the same minutes' noise). Every row, and
bare ``mj_step``, is the best of ``--repeats`` runs (the usual benchmark statistic: noise only ever
adds time) with the median beside it; a 5 s warm-up run first takes the imports and first calls out
of the figures. Targets: dynamic with logging under 10 s for 1000 s (100x real time),
kinematic under 2 s; dynamic at most 2.0x bare ``mj_step``. Last, where the dynamic run's time goes: one
more run with timers around its phases (the plant, the inner loops, the hulls' sensors, the
control stack), each as a multiple of bare ``mj_step``. With ``--baseline REV`` (e.g. the
tree before the simulation loop, :data:`~medusa_sim.benchmarks.baseline.PRE_LOOP_REV`), first the
same figures for this tree and REV in fresh interpreters taking turns, and their ratio
(:mod:`medusa_sim.benchmarks.baseline`).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import mujoco

from medusa_sim.benchmarks import run_benchmark
from medusa_sim.benchmarks.baseline import BENCH_CURRENT, PRE_LOOP_REV, compare
from medusa_sim.output.rerun_log import write_rrd
from medusa_sim.sim.dynamic import vehicle_specs
from medusa_sim.sim.run_settings import CurrentSetup
from medusa_sim.sim.scenario import simulate
from medusa_sim.sim.scenarios import get
from medusa_sim.vehicle.scene import build_scene


def _timed(scenario, mode: str, dt: float | None, repeats: int,
           between=None) -> tuple[list[float], float, object, list[float]]:
    """Wall times of `repeats` runs (sorted), the Rerun-log time of the last, its result, and
    what ``between(result)`` (if given) returned after each run, taking turns with them."""
    walls, turns = [], []
    for _ in range(repeats):
        res = simulate(scenario, mode, control_period_s=dt)
        walls.append(res.wall_s)
        if between is not None:
            turns.append(between(res))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_rrd(res, Path(tmp) / "run.rrd")
        log_s = time.perf_counter() - t0
    return sorted(walls), log_s, res, turns


def _bare_of(res, duration_s: float) -> float:
    """Seconds of bare ``mj_step`` over duration_s of physics steps, on the run's own model."""
    model = build_scene(vehicle_specs(res.vehicles)).model
    return _bare_seconds(model, int(round(duration_s / model.opt.timestep)))


def _bare_seconds(model: mujoco.MjModel, steps: int) -> float:
    """Seconds of ``mj_step(model, data, steps)`` from the model's start, thrusters at 10 N."""
    data = mujoco.MjData(model)
    data.ctrl[:] = 10.0
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, steps)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> dict:
    """Print the table; return its figures."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks run", description=__doc__)
    parser.add_argument("--duration", type=float, default=1000.0)
    parser.add_argument("--repeats", type=int, default=3,
                        help="runs per kinematic row (best and median printed) [3]")
    parser.add_argument("--baseline", metavar="REV", default=None,
                        help="also time kinematic and dynamic cmfc_filters against revision REV, in fresh "
                             f"interpreters taking turns (e.g. {PRE_LOOP_REV}, before the simulation loop)")
    args = parser.parse_args(argv)
    figures: dict = {"duration_s": args.duration, "repeats": args.repeats}
    if args.baseline is not None:
        figures["baseline"] = compare(args.baseline, repeats=args.repeats, duration=args.duration)
    speed_mps, direction_deg = BENCH_CURRENT
    scenario = get("cmfc_filters", duration_s=args.duration).with_overrides(
        current=CurrentSetup(speed_mps=speed_mps, direction_deg=direction_deg))
    simulate(scenario.with_overrides(duration_s=5.0), "kinematic")  # imports and first calls
    rows, bares = [], []
    for label, mode, dt, repeats in (("kinematic", "kinematic", None, args.repeats),
                                     ("kin. 10 Hz", "kinematic", 0.1, args.repeats),
                                     ("dynamic", "dynamic", None, args.repeats)):
        # bare mj_step taking turns with the dynamic runs: both meet the same minutes' noise
        bare_turn = partial(_bare_of, duration_s=args.duration) if mode == "dynamic" else None
        walls, log_s, res, turns = _timed(scenario, mode, dt, repeats, bare_turn)
        rows.append((label, walls, log_s, res))
        bares += turns
    specs = vehicle_specs(rows[2][3].vehicles)
    model = build_scene(specs).model  # the same five-vehicle model, bare
    steps = int(round(args.duration / model.opt.timestep))
    bare = min(bares)
    sim = args.duration
    print(f"cmfc_filters, {sim:.0f} s simulated, {len(specs)} vehicles, "
          f"{steps} physics steps of {model.opt.timestep} s; every row and bare mj_step: best of "
          f"{args.repeats} (median in brackets)")
    print(f"{'mode':>10} {'wall [s]':>16} {'RTF':>6} {'+ Rerun log [s]':>16} {'RTF':>6}")
    for label, walls, log_s, _ in rows:
        best, med = walls[0], walls[len(walls) // 2]
        wall = f"{best:.2f} ({med:.2f})" if len(walls) > 1 else f"{best:.2f}"
        print(f"{label:>10} {wall:>16} {sim / best:>6.0f} {best + log_s:>16.2f} {sim / (best + log_s):>6.0f}")
        figures[label.replace(". ", "_").replace(" ", "_")] = {"best_wall_s": best, "median_wall_s": med,
                                                              "rerun_log_s": log_s, "real_time_factor": sim / best}
    dyn_walls = rows[2][1]
    dyn_wall, dyn_median, dyn_log = dyn_walls[0], dyn_walls[len(dyn_walls) // 2], dyn_walls[0] + rows[2][2]
    print(f"bare mj_step for the same {steps} steps: {bare:.2f} s; dynamic run = {dyn_wall / bare:.2f}x "
          f"bare mj_step (with logging {dyn_log / bare:.2f}x; its median run {dyn_median / bare:.2f}x the best bare)")
    kin, kin10 = rows[0][1][0], rows[1][1][0]
    print(f"targets: dynamic with logging < 10 s: {'met' if dyn_log < 10 else 'NOT met'}; "
          f"kinematic < 2 s at the thesis grid (20 Hz): {'met' if kin < 2 else 'NOT met'}, "
          f"at the vehicles' 10 Hz: {'met' if kin10 < 2 else 'NOT met'}; "
          f"dynamic at most 2.0x bare mj_step: {'met' if dyn_wall / bare <= 2.0 else 'NOT met'}")
    figures |= {"bare_mj_step_s": bare, "physics_steps": steps, "dynamic_x_bare": dyn_wall / bare,
                "dynamic_with_log_x_bare": dyn_log / bare}
    parts, wall = dynamic_breakdown(scenario)
    print(f"where the dynamic run's {wall:.2f} s go (timed again, with timers on; x bare mj_step):")
    for label, seconds in parts:
        print(f"  {label:<52} {seconds:>6.2f} s {seconds / bare:>5.2f}x")
    figures["dynamic_breakdown_s"] = dict(parts)
    return figures


#: The dynamic run's phases, timed by wrapping these functions (module or class path, name,
#: label). A phase's time excludes the phases it calls.
PHASES = (
    ("medusa_sim.vehicle.plant.MujocoPlant", "advance", "plant: planning a period now, handing it to the thread"),
    ("medusa_sim.vehicle.plant.MujocoPlant", "prepare", "plant: planning the next period (physics running)"),
    ("medusa_sim.vehicle.execution.BackgroundThread", "wait", "plant: waiting for the thread (physics not hidden)"),
    ("medusa_sim.vehicle.execution", "run_here", "plant: physics in the caller's thread"),
    ("inner_loops.compiled.CompiledInnerLoops", "surge_steered", "inner loops (one compiled call for the fleet)"),
    ("medusa_sim.sim.dynamic.MujocoAdapter", "measure", "hull sensors and navigation (measure)"),
    ("medusa_sim.sim.dynamic.MujocoAdapter", "advance", "adapter's own bookkeeping (records, power, commands)"),
    ("controllers.formation.FormationController", "step", "control stack (the formation controller)"),
)


def dynamic_breakdown(scenario) -> tuple[list[tuple[str, float]], float]:
    """Time one dynamic run with timers around the phases of :data:`PHASES`.

    Returns:
        ([(label, seconds)] of the run's main thread: each phase without the phases it calls, and
        the loop's rest; the run's wall time).
    """
    import importlib

    spent = {label: 0.0 for _, _, label in PHASES}
    nested: list[float] = []  # per phase running now (innermost last): the time of the phases it called
    originals = []
    for path, name, label in PHASES:
        module, owner_name = path.rsplit(".", 1)
        owner = getattr(importlib.import_module(module), owner_name)
        original = getattr(owner, name)
        originals.append((owner, name, original))

        def timed(*args, _original=original, _label=label, **kwargs):
            t0 = time.perf_counter()
            nested.append(0.0)
            try:
                return _original(*args, **kwargs)
            finally:
                total = time.perf_counter() - t0
                spent[_label] += total - nested.pop()
                if nested:
                    nested[-1] += total

        setattr(owner, name, timed)
    try:
        res = simulate(scenario, "dynamic")
    finally:
        for owner, name, original in originals:
            setattr(owner, name, original)
    rest = res.wall_s - sum(spent.values())
    return [*spent.items(), ("the loop's rest (records, command checks)", rest)], res.wall_s


if __name__ == "__main__":
    raise SystemExit(run_benchmark("run", sys.argv[1:]))
