"""``python -m medusa_sim.benchmarks [NAME [--json FILE] [OPTIONS]]``: list the benchmarks, or run
one (see the package docstring)."""

from __future__ import annotations

import argparse
import sys

from medusa_sim.benchmarks import BENCHMARKS, run_benchmark


def main(argv: list[str] | None = None) -> int:
    """List the benchmarks, or run the one named with the rest of the options."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks", add_help=False,
                                     description="Run one benchmark: its table printed, its figures as JSON.")
    parser.add_argument("name", nargs="?", choices=sorted(BENCHMARKS), metavar="NAME")
    parser.add_argument("--json", metavar="FILE", default=None, help="where the figures go [bench-NAME.json]")
    args, rest = parser.parse_known_args(argv)
    if args.name is None:
        if rest in ([], ["-h"], ["--help"]):
            print(parser.format_usage().rstrip())
            for name, line in BENCHMARKS.items():
                print(f"  {name:<13} {line}")
            return 0
        parser.error(f"unknown options {rest}")
    return run_benchmark(args.name, rest, args.json)


if __name__ == "__main__":  # the guard the video benchmark's spawned drawing processes need
    sys.exit(main())
