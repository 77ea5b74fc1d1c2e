"""Benchmark (not a test): identification wall time and accuracy from 600 s of log, against a
baseline tree in the same run.

Run: ``python -m medusa_sim.benchmarks identify [--baseline-tree DIR] [--duration 600] [--seed 1]
[--repeat 1] [--logs 10hz]``. The excitation of ``medusa-sim excite`` is replayed on a vehicle
whose Table 2.2 derivatives are changed by up to +-40 %; noise (position 0.05 m, heading 0.01
rad, u and v 0.02 m/s, r 0.01 rad/s) is added. The logs (``--logs``, comma-separated): ``10hz``,
the replay decimated to 10 Hz with its command columns (so the lag and delay are identified
too); ``100hz``, the replay's own rows; ``10hz-nocmd``, the 10 Hz log without commands (the
thrust inside an interval is then a straight line between rows, a bias of some 6 standard errors
on the added masses, 0.7 %).

Each identification runs in a fresh interpreter on a tree (this one, and ``--baseline-tree``,
e.g. a ``git worktree add /tmp/ident-base <commit>``), through :func:`identify_logs`, which both
trees have; only that call is timed. With ``--repeat`` the trees take turns, and each tree's
best time is kept (the turns meet the same minutes' noise on a shared machine). The table gives
each tree's wall time, the ratio, the held-out RMS, each derivative's error in its standard
errors, and how far the two trees' estimates are apart in standard errors.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import medusa_sim
from medusa_sim.benchmarks import run_benchmark
from medusa_sim.identify.excite import excite
from medusa_sim.identify.fit import HYDRO_NAMES
from medusa_sim.vehicle.params import HydroParams
from medusa_sim.vehicle.replay import CommandTable, replay
from medusa_sim.vehicle.scene import VehicleSpec

NOISE_STD = np.array([0.05, 0.05, 0.01, 0.02, 0.02, 0.01])
#: The logs, by name: (decimation of the 100 Hz replay, whether the command columns are kept).
LOGS = {"10hz": (10, True), "100hz": (1, True), "10hz-nocmd": (10, False)}
#: Identifies one log in the interpreter it runs in (the tree on its PYTHONPATH) and prints
#: the figures as JSON: only the APIs every compared tree has.
WORKER = """
import json, sys, time
import numpy as np
from medusa_sim.identify.logs import VehicleLog
from medusa_sim.identify.run import IdentifyOptions, identify_logs
data = np.load(sys.argv[1])
rows, commands = data["rows"], bool(data["commands"])
log = VehicleLog("bench", rows[:, 0], rows[:, 1:7], rows[:, 7:9], rows[:, 9:11] if commands else None,
                 "n" if commands else None)
wall = time.perf_counter()
ident = identify_logs([log], IdentifyOptions())
spent = time.perf_counter() - wall
print(json.dumps({"wall_s": spent, "holdout_rms_m": ident.holdout.position_rms_m, "verdict": ident.verdict,
                  "status": ident.fit.ipopt_status,
                  "estimates": {e.name: [e.value, e.stderr] for e in ident.fit.estimates if e.identified}}))
"""


def identify_in(tree: Path, log_file: Path) -> dict:
    """One identification in a fresh interpreter on ``tree``; its figures."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", WORKER, str(log_file)], env=env, cwd=tree, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> dict:
    """Print the table; return its figures (each log's runs per tree, and the truth)."""
    ap = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks identify", description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-tree", type=Path, default=None, help="a checkout to compare with (its root)")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=1, help="turns of each tree; the best time is kept")
    ap.add_argument("--logs", default="10hz", help=f"comma-separated, of {', '.join(LOGS)}")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    base = HydroParams()
    truth = HydroParams(**{n: getattr(base, n) * f for n, f in zip(HYDRO_NAMES, 1 + rng.uniform(-0.4, 0.4, 9),
                                                                    strict=True)})
    t, thrust, _ = excite(args.duration)
    table = replay(CommandTable(t, thrust, "n"), spec=VehicleSpec("medusa", hydro=truth)).table
    table[:, 1:7] += rng.normal(size=(len(table), 6)) * NOISE_STD
    trees = {"this": Path(medusa_sim.__file__).resolve().parent.parent}
    if args.baseline_tree is not None:
        trees["baseline"] = args.baseline_tree.resolve()
    figures: dict = {"duration_s": args.duration, "seed": args.seed,
                     "truth": {n: getattr(truth, n) for n in HYDRO_NAMES}, "logs": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.logs.split(","):
            stride, commands = LOGS[name]
            log_file = Path(tmp) / f"{name}.npz"
            np.savez(log_file, rows=table[::stride], commands=commands)
            runs: dict[str, dict] = {}
            for _ in range(args.repeat):
                for tree_name, tree in trees.items():
                    got = identify_in(tree, log_file)
                    if tree_name not in runs or got["wall_s"] < runs[tree_name]["wall_s"]:
                        runs[tree_name] = got
            _print(name, args.duration, runs, truth, trees)
            figures["logs"][name] = runs
    return figures


def _print(name: str, duration_s: float, runs: dict[str, dict], truth: HydroParams, trees: dict[str, Path]) -> None:
    """One log's table."""
    print(f"\n{name} log, {duration_s:g} s:")
    for tree_name, got in runs.items():
        est = got["estimates"]
        z = max(abs(v - getattr(truth, n)) / se for n, (v, se) in est.items())
        print(f"  {tree_name:8s} {trees[tree_name]!s:32s} {got['wall_s']:7.2f} s  held-out RMS "
              f"{got['holdout_rms_m']:.4f} m  {got['verdict']:8s} {got['status']:26s} worst |error| / stderr {z:.2f}")
    if "baseline" in runs:
        new, old = runs["this"], runs["baseline"]
        print(f"  ratio this / baseline: {new['wall_s'] / old['wall_s']:.3f} ({old['wall_s'] / new['wall_s']:.1f}x "
              "faster)")
    print(f"  {'derivative':12s} {'truth':>10s} " + " ".join(f"{t:>30s}" for t in runs)
          + ("   this - baseline [se]" if "baseline" in runs else ""))
    for n in HYDRO_NAMES:
        ref = getattr(truth, n)
        cells = []
        for got in runs.values():
            if n in got["estimates"]:
                v, se = got["estimates"][n]
                cells.append(f"{v:10.4f} +- {se:7.4f} ({(v - ref) / se:+5.2f} se)")
            else:
                cells.append(f"{'not identified':>30s}")
        line = f"  {n:12s} {ref:10.4f} " + " ".join(cells)
        if "baseline" in runs and n in runs["this"]["estimates"] and n in runs["baseline"]["estimates"]:
            (v1, se1), (v0, _) = runs["this"]["estimates"][n], runs["baseline"]["estimates"][n]
            line += f"   {(v1 - v0) / se1:+.3f}"
        print(line)


if __name__ == "__main__":
    raise SystemExit(run_benchmark("identify", sys.argv[1:]))
