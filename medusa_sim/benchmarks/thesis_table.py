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
from pathlib import Path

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


PAGE_HEAD = """# The thesis code's figures

Every thesis scenario that has a counterpart in the thesis code ([The thesis and its
code](thesis.md)), its figures beside the thesis code's own, figure by figure: pf is the
code's `Simulations/lib/sim1`, cpf sim2, cpf_etc sim3, mpf sim5, cmpf sim6, ekf sim8_2, ckf
sim10, cmfc sim11 and cmfc_filters sim12 (its other simulations are drafts of these: sim4 an MPF
test with two AUVs, sim7 one tracker, sim8_1 three targets, sim9 the first complementary
filter). The code's figures are from its commit 89d3823 (the version delivered with the
thesis), run headless by

<!-- skip: next "the thesis code's nine simulations, 21 runs of 10 s to 2 min each, need a checkout of it" -->
```sh
git clone https://github.com/franciscobranco/Thesis && git -C Thesis checkout 89d3823
python -m medusa_sim.tools.thesis_code_figures --code Thesis --out tests/data/thesis_code_figures.json
```

and stored in `tests/data/thesis_code_figures.json` with that command and commit; ours are
kinematic runs under `--profile thesis-code`. The table is written by

<!-- skip: next "27 runs of ours, about three minutes" -->
```sh
python -m medusa_sim.benchmarks thesis_table --page docs/thesis-code.md
```

and one scenario's rows are printed by (a few seconds)

```sh
python -m medusa_sim.benchmarks thesis_table --scenarios pf
```

`tests/test_thesis_code.py` holds every scenario's figures.

**How the figures are read.** Both codes' runs go through the one function
(`medusa_sim.tools.thesis_code_figures.figures`): for each vehicle the time after which its
distance to its virtual target stays below 0.5 m and 0.1 m, that distance at the end and its
RMS over the last quarter; for each network (`auv`, `asv`, `cmfc`: the virtual circle and the
elected AUV) the largest wrapped gamma difference of two members at the end and RMS over the
last quarter, the time after which it stays below 0.01, the broadcasts of the network and of
each member and each member's first broadcast; for each filter the mean, RMS and maximum of its
position error over the second half. The code's path followers record the distance from the
vehicle before a step to the target after it (v dt, 0.04 m at 0.8 m/s, more than at one
instant); its figures are taken at one instant, from its recorded positions and gammas.

**Seeds.** `ekf`, `ckf` and `cmfc_filters` draw range and DVL noise; the two codes draw
different noise, so their figures are compared as the mean over seeds 0-4 (each seed's values
in the last column). A run is lost when one of its filters' mean error over the second half is
above 5 m: its EKF took the mirror of the two range circles' crossings, which neither code's
memoryless EKF recovers from, and the formation follows it (the thesis code's own cmfc_filters
seed 4 is: its AUV 0 ends 98 m off and its AUVs broadcast 549 times; none of ours in seeds 0-9).
A lost run is another mode, not noise about the same mean: the row `lost_runs` counts them, and
every other figure is the mean over the runs that are not lost. The others' runs are the same
whatever the seed: seed 0, figure by figure.

**Verdicts.** *within 10 %* of the code's value; *both at the floor*, both below what either
record resolves (path-following distances 5 cm: which step a position is paired with moves it
by up to v dt; a network's steady coordination error 0.01: c0 of Table 4.1, the trigger does
not act on a gap below it); *within 10 % of the threshold*, a settle time whose error hovers
about its threshold, so that the threshold 10 % lower and higher give overlapping spans of
times (the spans are in the reason); *within the seeds' spread*, a noisy figure whose two means
differ by less than twice the standard error of their difference (from each side's spread over
its runs: a maximum over the last half, or a settle time the noise decides, varies from seed to
seed by more than 10 %; the count of lost runs too, each seed's run being lost or not);
*explained*, with the cause found in the code; *open*, a difference
whose cause is not yet found (what is seen).

"""


def page(table: list[tc.Row]) -> str:
    """The docs page: its text, the table and the counts."""
    counts: dict[str, int] = {}
    for r in table:
        counts[r.verdict] = counts.get(r.verdict, 0) + 1
    summary = ", ".join(f"{n} {v}" for v, n in counts.items())
    return PAGE_HEAD + f"{len(table)} figures: {summary}.\n\n" + markdown(table) + "\n"


def main(argv: list[str] | None = None) -> dict:
    """Print the table (Markdown); return its rows and counts."""
    ap = argparse.ArgumentParser(prog="python -m medusa_sim.benchmarks thesis_table",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", default="", help="comma-separated (default: every stored one)")
    ap.add_argument("--seeds", default="", help="of the stored seeds, these only (e.g. 0-2)")
    ap.add_argument("--page", default="", help="also write the docs page (docs/thesis-code.md) there")
    a = ap.parse_args(argv or [])
    table = rows([n for n in a.scenarios.split(",") if n] or None, tc._seeds(a.seeds) if a.seeds else None)
    print(markdown(table))
    if a.page:
        Path(a.page).write_text(page(table), encoding="utf-8")
    counts: dict[str, int] = {}
    for r in table:
        counts[r.verdict] = counts.get(r.verdict, 0) + 1
    print("\n" + ", ".join(f"{n} {v}" for v, n in counts.items()))
    return {"counts": counts, "rows": [{"scenario": r.scenario, "figure": r.figure, "thesis_code": r.code,
                                        "medusa_sim": r.ours, "verdict": r.verdict, "reason": r.reason}
                                       for r in table]}


if __name__ == "__main__":
    raise SystemExit(run_benchmark("thesis_table", sys.argv[1:]))
