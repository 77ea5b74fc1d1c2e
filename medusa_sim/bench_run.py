"""Benchmark (not a test): the whole closed loop on cmfc_filters, in one run.

Run: ``python -m medusa_sim.bench_run [--duration 1000]``. Prints wall time and real-time factor
of cmfc_filters in kinematic mode (at the thesis code's 20 Hz grid and at the vehicles' 10 Hz)
and dynamic mode, without and with the Rerun log, and the dynamic
run's cost as a multiple of bare ``mj_step`` over the same number of physics steps on the same
five-vehicle model (measured in the same process, since these machines are noisy). Targets
(issue 6): dynamic with logging under 10 s for 1000 s (100x real time), kinematic under 2 s.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import mujoco

from controllers import formation_scenarios as registry
from medusa_sim.currents import ConstantCurrent
from medusa_sim.rerun_log import write_rrd
from medusa_sim.runner import run_scenario


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=1000.0)
    args = parser.parse_args()
    setup = registry.get("cmfc_filters", duration_s=args.duration)
    current = ConstantCurrent.from_degrees(0.05, 45.0)
    rows = []
    for label, mode, dt in (("kinematic", "kinematic", None), ("kin. 10 Hz", "kinematic", 0.1),
                            ("dynamic", "dynamic", None)):
        res = run_scenario(replace(setup, dt=dt), mode, current)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            write_rrd(res, Path(tmp) / "run.rrd")
            log_s = time.perf_counter() - t0
        rows.append((label, res.wall_s, res.wall_s + log_s, res))
    dyn = rows[2][3].dynamic
    model = dyn.plant.model
    data = mujoco.MjData(model)
    data.ctrl[:] = 10.0
    steps = int(round(args.duration / model.opt.timestep))
    t0 = time.perf_counter()
    mujoco.mj_step(model, data, steps)
    bare = time.perf_counter() - t0
    print(f"cmfc_filters, {args.duration:.0f} s simulated, {len(dyn.plant.names)} vehicles, "
          f"{steps} physics steps of {model.opt.timestep} s")
    print(f"{'mode':>10} {'wall [s]':>9} {'RTF':>7} {'+ Rerun log [s]':>16} {'RTF':>7}")
    for mode, wall, logged, _ in rows:
        sim = args.duration
        print(f"{mode:>10} {wall:>9.2f} {sim / wall:>7.0f} {logged:>16.2f} {sim / logged:>7.0f}")
    print(f"bare mj_step for the same {steps} steps: {bare:.2f} s; dynamic run = {rows[2][1] / bare:.1f}x "
          f"bare mj_step (with logging {rows[2][2] / bare:.1f}x)")
    print(f"targets: dynamic with logging < 10 s: {'met' if rows[2][2] < 10 else 'NOT met'}; "
          f"kinematic < 2 s at the thesis grid (20 Hz): {'met' if rows[0][1] < 2 else 'NOT met'}, "
          f"at the vehicles' 10 Hz: {'met' if rows[1][1] < 2 else 'NOT met'}")


if __name__ == "__main__":
    main()
