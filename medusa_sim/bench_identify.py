"""Benchmark (not a test): identification wall time and accuracy from 600 s of log.

Run: ``python -m medusa_sim.bench_identify [--duration 600] [--seed 1]``. The excitation of
``medusa-sim excite`` is replayed on a vehicle whose Table 2.2 derivatives are changed by up to
+-40 %; noise (position 0.05 m, heading 0.01 rad, u and v 0.02 m/s, r 0.01 rad/s) is added. Two
logs are identified: the replay's own 100 Hz rows, the same decimated to 10 Hz (the issue's
case), and that 10 Hz log without its command columns (no lag and delay identified: the thrust
inside an interval is then a straight line between rows, a bias of some 6 standard errors on the
added masses, 0.7 %). The baseline, measured in the same run, is the replay of the
same 600 s: the table gives each identification's wall time, its ratio to the replay's, and
each parameter's error in standard errors and percent. Target (issue 16): the 10 Hz log
identified in under 30 s here.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from medusa_sim.identify.excite import excite
from medusa_sim.identify.fit import HYDRO_NAMES
from medusa_sim.identify.logs import VehicleLog
from medusa_sim.identify.run import IdentifyOptions, identify_logs
from medusa_sim.vehicle.params import HydroParams
from medusa_sim.vehicle.replay import CommandTable, replay
from medusa_sim.vehicle.scene import VehicleSpec

NOISE_STD = np.array([0.05, 0.05, 0.01, 0.02, 0.02, 0.01])


def main() -> None:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    base = HydroParams()
    truth = HydroParams(**{n: getattr(base, n) * f for n, f in zip(HYDRO_NAMES, 1 + rng.uniform(-0.4, 0.4, 9),
                                                                    strict=True)})
    t, thrust, _ = excite(args.duration)
    wall = time.perf_counter()
    table = replay(CommandTable(t, thrust, "n"), spec=VehicleSpec("medusa", hydro=truth)).table
    baseline = time.perf_counter() - wall
    table[:, 1:7] += rng.normal(size=(len(table), 6)) * NOISE_STD
    print(f"baseline: replay of {args.duration:g} s (100 Hz physics): {baseline:.2f} s")
    print("log                | wall [s] | x baseline | held-out RMS [m] | verdict "
          "| worst |error| / stderr | worst error [%]")
    for label, stride, commands in (("100 Hz", 1, True), ("10 Hz", 10, True), ("10 Hz, no commands", 10, False)):
        rows = table[::stride]
        log = VehicleLog(f"bench_{label}", rows[:, 0], rows[:, 1:7], rows[:, 7:9],
                         rows[:, 9:11] if commands else None, "n" if commands else None)
        wall = time.perf_counter()
        ident = identify_logs([log], IdentifyOptions())
        spent = time.perf_counter() - wall
        found = [e for e in ident.fit.estimates if e.identified]
        z = max(abs(e.value - getattr(truth, e.name)) / e.stderr for e in found)
        pct = max(abs(e.value / getattr(truth, e.name) - 1) * 100 for e in found)
        print(f"{label:18s} | {spent:8.1f} | {spent / baseline:10.1f} | {ident.holdout.position_rms_m:16.3f} | "
              f"{ident.verdict:7s} | {z:24.1f} | {pct:15.2f}")
        for e in ident.fit.estimates:
            ref = getattr(truth, e.name)
            state = (f"{e.value:10.4f} +- {e.stderr:.3g} ({(e.value - ref) / e.stderr:+.1f} se, "
                     f"{(e.value / ref - 1) * 100:+.2f} %)" if e.identified else "not identified")
            print(f"    {e.name:12s} truth {ref:10.4f}  {state}")


if __name__ == "__main__":
    main()
