"""Benchmark (not a test): peak memory of whole runs against simulated duration.

Run: ``python -m medusa_sim.benchmarks memory [--durations 1000,10000] [--scenario cpf]``. Each row is
one ``medusa-sim run SCENARIO --mode MODE --duration D`` (simulation and every output: metrics,
trajectory CSV, Rerun log, summary figure) in a fresh process, which reports its own peak
resident set size (``ru_maxrss``). A 10 s run of the same mode is the baseline, measured in the
same invocation: the imports and compiled code every run carries. The table gives each run's
peak, its excess over the baseline and that excess per 1000 s simulated, which stays flat when
memory is bounded by the records (about 4.5 MB per 1000 s of dynamic cpf) and not by the outputs.
Target: 10 000 s of dynamic cpf below 500 MB.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile

from medusa_sim.benchmarks import run_benchmark

CHILD = """
import resource, sys
from medusa_sim.cli import main
code = main(sys.argv[1:])
print("PEAK_KB", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, code)
"""


def peak_mb(scenario: str, mode: str, duration_s: float) -> float:
    """Peak RSS [MB] of one run in a fresh process.

    Raises:
        RuntimeError: the run failed.
    """
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-c", CHILD, "--quiet", "run", scenario, "--mode", mode,
                              "--duration", f"{duration_s:g}", "--out", f"{tmp}/run"],
                             capture_output=True, text=True, check=False)
    line = next((ln for ln in out.stdout.splitlines() if ln.startswith("PEAK_KB")), None)
    if line is None or line.split()[2] != "0":
        raise RuntimeError(f"{scenario} {mode} {duration_s} s failed: {out.stderr.strip()[-400:]}")
    return int(line.split()[1]) / 1024


def main(argv: list[str] | None = None) -> dict:
    """Print the table; return its figures."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks memory", description=__doc__)
    parser.add_argument("--scenario", default="cpf")
    parser.add_argument("--durations", default="1000,10000", help="simulated durations [s]")
    parser.add_argument("--modes", default="kinematic,dynamic")
    args = parser.parse_args(argv)
    figures: dict = {"scenario": args.scenario, "runs": []}
    durations = [float(d) for d in args.durations.split(",")]
    print(f"{args.scenario}: peak RSS of a whole run (simulation and outputs), each in a fresh process")
    print(f"{'mode':>10} {'duration [s]':>13} {'peak [MB]':>10} {'over 10 s [MB]':>15} {'per 1000 s [MB]':>16}")
    for mode in args.modes.split(","):
        base = peak_mb(args.scenario, mode, 10.0)
        print(f"{mode:>10} {10:>13.0f} {base:>10.0f} {'(baseline)':>15} {'':>16}")
        figures["runs"].append({"mode": mode, "duration_s": 10.0, "peak_mb": base, "baseline": True})
        for d in durations:
            peak = peak_mb(args.scenario, mode, d)
            excess = peak - base
            print(f"{mode:>10} {d:>13.0f} {peak:>10.0f} {excess:>15.0f} {1000.0 * excess / d:>16.1f}")
            figures["runs"].append({"mode": mode, "duration_s": d, "peak_mb": peak, "over_baseline_mb": excess})
    print("target: 10 000 s of dynamic cpf below 500 MB")
    return figures


if __name__ == "__main__":
    raise SystemExit(run_benchmark("memory", sys.argv[1:]))
