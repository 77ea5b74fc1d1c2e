"""Benchmark (not a test): a 100-run campaign of dynamic cpf_etc (300 s each), on 1 and 2 workers.

Run: ``python -m medusa_sim.benchmarks campaign [--runs 100] [--duration 300] [--workers 1,2]
[--executor local]``. Runs ``medusa-sim campaign cpf_etc --seeds 0:RUNS --duration 300 --mode
dynamic`` through the Python API once per worker count, into a temporary folder, and prints the
wall time, runs per minute and the speed-up over one worker (the baseline, measured in the same
run). Target: 100 runs under 2 minutes on two cores.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from medusa_sim.benchmarks import run_benchmark
from medusa_sim.output.campaign import Campaign, execute
from medusa_sim.output.sweep import grid_scenarios
from medusa_sim.sim.scenarios import get


def campaign_wall_s(runs: int, duration_s: float, workers: int, executor: str, out: Path) -> tuple[float, int]:
    """(wall seconds, failed runs) of one campaign."""
    grid = grid_scenarios(get("cpf_etc", duration_s=duration_s), [], "cpf_etc")
    campaign = Campaign("cpf_etc", "dynamic", {}, list(range(runs)), {"duration": duration_s}, None, grid)
    t0 = time.perf_counter()
    rows, _ = execute(campaign, out, executor=executor, jobs=workers)
    return time.perf_counter() - t0, sum(r["status"] != "ok" for r in rows)


def main(argv: list[str] | None = None) -> dict:
    """Print the table; return its figures."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks campaign", description=__doc__)
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--duration", type=float, default=300.0)
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--executor", choices=("local", "ray"), default="local")
    args = parser.parse_args(argv)
    counts = [int(w) for w in args.workers.split(",")]
    print(f"campaign: {args.runs} runs of dynamic cpf_etc, {args.duration:g} s each ({args.executor} executor)")
    print(f"{'workers':>8} {'wall [s]':>9} {'runs/min':>9} {'speed-up':>9} {'failed':>7}")
    base = None
    figures: dict = {"runs": args.runs, "duration_s": args.duration, "executor": args.executor, "workers": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for w in counts:
            wall, failed = campaign_wall_s(args.runs, args.duration, w, args.executor, Path(tmp) / f"w{w}")
            base = wall if base is None else base
            print(f"{w:>8} {wall:>9.1f} {60 * args.runs / wall:>9.1f} {base / wall:>9.2f} {failed:>7}")
            figures["workers"][str(w)] = {"wall_s": wall, "speed_up": base / wall, "failed": failed}
    print("target: 100 runs under 120 s on two cores")
    return figures


if __name__ == "__main__":
    raise SystemExit(run_benchmark("campaign", sys.argv[1:]))
