"""Benchmark (not a test): how long ``medusa-sim run`` spends before its first control step.

Run: ``python -m medusa_sim.benchmarks startup [--repeats 3]``. Starts ``medusa-sim run cpf`` in a fresh
interpreter per repeat, kinematic and dynamic, and prints the time from the interpreter's first
line to the end of the first control step (imports, scenario building, numba's cached kernels,
and for the dynamic mode the MuJoCo scene and the passive callback's compilation), best and
median of the repeats, and the whole command's wall time. The first repeat warms numba's cache;
the target is the kinematic figure on a warm cache, under 1 s.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time

from medusa_sim.benchmarks import run_benchmark

#: The child: marks the first progress update (made after the first control step) and runs the CLI.
CHILD = """
import time; t0 = time.perf_counter()
import sys
import medusa_sim.sim.progress as progress

class Marking(progress.Progress):
    def update(self, value):
        if not hasattr(Marking, "first_s"):
            Marking.first_s = time.perf_counter() - t0
            print(f"FIRST {Marking.first_s:.4f}", file=sys.stderr)
        super().update(value)

progress.Progress = Marking
from medusa_sim.cli import main
main(["--quiet", "run", "cpf", "--mode", sys.argv[1], "--no-rrd", "--out", sys.argv[2]])
"""


def first_step_s(mode: str, out: str) -> tuple[float, float]:
    """(seconds to the first control step, the command's wall seconds) of one fresh run."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", CHILD, mode, out], capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    line = next(ln for ln in proc.stderr.splitlines() if ln.startswith("FIRST "))
    return float(line.split()[1]), wall


def main(argv: list[str] | None = None) -> dict:
    """Print the table; return its figures."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks startup", description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    figures: dict = {"repeats": args.repeats}
    print(f"{'mode':>10} {'to first step [s]':>20} {'whole command [s]':>18}   (best, median of {args.repeats}; "
          "after one warm-up run)")
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("kinematic", "dynamic"):
            first_step_s(mode, f"{tmp}/warm")  # numba's cache
            runs = sorted(first_step_s(mode, f"{tmp}/{mode}{k}") for k in range(args.repeats))
            walls = sorted(w for _, w in runs)
            mid = len(runs) // 2
            print(f"{mode:>10} {runs[0][0]:>10.2f} ({runs[mid][0]:.2f}) {walls[0]:>11.2f} ({walls[mid]:.2f})")
            figures[mode] = {"first_step_best_s": runs[0][0], "first_step_median_s": runs[mid][0],
                             "command_best_s": walls[0], "command_median_s": walls[mid]}
    print("target: kinematic under 1 s to the first step on a warm cache")
    return figures


if __name__ == "__main__":
    raise SystemExit(run_benchmark("startup", sys.argv[1:]))
