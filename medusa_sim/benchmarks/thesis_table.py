"""The table of the thesis's scenarios: the thesis code's figures beside this project's under
``--profile thesis-code``, kinematic, figure by figure and seed by seed.

    python -m medusa_sim.benchmarks thesis_table [--scenarios pf,cpf] [--seeds 0-4]

The thesis code's figures are stored in tests/data/thesis_code_figures.json (its commit, the
command that produced them and each seed's figures; ``python -m
medusa_sim.tools.thesis_code_figures`` regenerates them from a checkout of the code). This
command runs ours for the same seeds (noisy scenarios: each stored seed, compared as the mean
over them; the others: seed 0, the same whatever the seed) and prints the Markdown table
(about three minutes on one core): each figure's two values, their ratio and whether it is
within 10 %, both at the floor, or explained (with the reason found in the code).
"""

from __future__ import annotations

import argparse
import sys

from medusa_sim.benchmarks import run_benchmark
from medusa_sim.tools import thesis_code_figures as tc


def _fmt(x: float | None) -> str:
    if x is None:
        return "-"
    if x == 0 or 1e-3 <= abs(x) < 1e4:
        return f"{x:.4g}"
    return f"{x:.2e}"


def rows(scenarios: list[str] | None = None, seeds: tuple[int, ...] | None = None) -> list[tc.Row]:
    """The rows of every scenario stored (or of ``scenarios``), ours run for the stored seeds
    (or those of them in ``seeds``)."""
    data = tc.load()["scenarios"]
    out = []
    for name in scenarios or list(data):
        stored = data[name]["seeds"]
        keep = {s: v for s, v in stored.items() if seeds is None or int(s) in seeds}
        ours = {s: tc.our_figures(name, int(s)) for s in keep}
        out += tc.compare(name, keep, ours)
    return out


def markdown(table: list[tc.Row]) -> str:
    """The table as Markdown."""
    lines = ["| scenario | figure | thesis code | medusa-sim | ratio | verdict | per seed (code / ours) |",
             "|---|---|---|---|---|---|---|"]
    for r in table:
        verdict = r.verdict + (f": {r.reason}" if r.reason else "")
        seeds = "; ".join(f"{_fmt(c)} / {_fmt(o)}" for c, o in zip(r.code_seeds, r.ours_seeds, strict=True))
        ratio = "-" if r.ratio is None else f"{r.ratio:.3f}"
        lines.append(f"| {r.scenario} | {r.figure} | {_fmt(r.code)} | {_fmt(r.ours)} | {ratio} | {verdict} | {seeds} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    """Print the table (Markdown); return its rows and counts."""
    ap = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks thesis_table",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", default="", help="comma-separated (default: every stored one)")
    ap.add_argument("--seeds", default="", help="of the stored seeds, these only (e.g. 0-2)")
    a = ap.parse_args(argv or [])
    table = rows([n for n in a.scenarios.split(",") if n] or None, tc._seeds(a.seeds) if a.seeds else None)
    print(markdown(table))
    counts: dict[str, int] = {}
    for r in table:
        counts[r.verdict] = counts.get(r.verdict, 0) + 1
    print("\n" + ", ".join(f"{n} {v}" for v, n in counts.items()))
    return {"counts": counts, "rows": [{"scenario": r.scenario, "figure": r.figure, "thesis_code": r.code,
                                        "medusa_sim": r.ours, "verdict": r.verdict, "reason": r.reason}
                                       for r in table]}


if __name__ == "__main__":
    raise SystemExit(run_benchmark("thesis_table", sys.argv[1:]))
