"""``python -m medusa_sim.bench.leaderboard``: the baselines' score cards and their leaderboard.

The baselines (:data:`BASELINES`) are the six built-in path-following laws with their bench
gains, the real MEDUSA stack's (farol's) Lapierre gains and inner loops, and the package's two
examples: the example law (``my_law.py:CourseLOS``) and the example controller
(``own_controller.py:WaypointLOS``, a waypoint line-of-sight controller of one line, given the
line of the line tasks). Each is benchmarked into ``OUT/NAME`` (resumed where a folder holds its
campaign), then the table of their scores is written to ``OUT/leaderboard.md`` and, with
``--page``, between the markers of a documentation page.
"""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path
from typing import Any

from medusa_sim.bench.run import Design, benchmark
from medusa_sim.bench.suite import load
from medusa_sim.output.campaign import parse_seeds


def _farol() -> Design:
    """Lapierre with farol's gains and inner loops (the pf_farol scenario's ``pf`` and
    ``dynamics`` tables, as design keys)."""
    from medusa_sim.sim.scenarios import get

    table = get("pf_farol").to_table()
    keys = {f"{group}.{k}": v for group in ("pf", "dynamics") for k, v in table[group].items()}
    return Design(pf_law="lapierre", keys=keys, name="farol (MEDUSA stack's Lapierre and inner loops)")


#: The baselines, by name.
BASELINES: dict[str, Any] = {
    "lapierre": lambda: Design(pf_law="lapierre"),
    "ilos": lambda: Design(pf_law="ilos"),
    "los_circular": lambda: Design(pf_law="los_circular"),
    "los_enclosure": lambda: Design(pf_law="los_enclosure"),
    "los_lookahead": lambda: Design(pf_law="los_lookahead"),
    "micaelli_samson": lambda: Design(pf_law="micaelli_samson"),
    "farol": _farol,
    "example_law": lambda: Design(pf_law="medusa_sim.examples.my_law:CourseLOS", name="example law (CourseLOS)"),
    "example_controller": lambda: Design(controller="medusa_sim.examples.own_controller:WaypointLOS",
                                         controller_args={"a": [0.0, 0.0], "b": [300.0, 0.0]},
                                         name="example controller (WaypointLOS, the line's waypoints)"),
}
#: The markers of the page's generated table.
BEGIN, END = "<!-- leaderboard: begin -->", "<!-- leaderboard: end -->"
#: The command that regenerates it.
COMMAND = "python -m medusa_sim.bench.leaderboard --seeds 0:3 --jobs 2 --out out/leaderboard --page docs/benchmark.md"


def table(cards: dict[str, dict[str, Any]], walls_s: dict[str, float]) -> str:
    """The leaderboard as Markdown, best overall score first."""
    first = next(iter(cards.values()))
    tasks = list(first["tasks"])
    head = ["design", "score (95 %)", *tasks, "failed runs", "wall [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, card in sorted(cards.items(), key=lambda kv: -kv[1]["score"]):
        cells = [f"`{name}`", f"**{card['score']:.3f}** ({card['ci95'][0]:.2f} - {card['ci95'][1]:.2f})"]
        cells += [f"{card['tasks'][t]['score']:.2f}" for t in tasks]
        cells += [str(card["failed_runs"]), f"{walls_s[name]:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    seeds = first["seeds"]
    lines += ["", f"{first['version']}, seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} per task), "
              f"{'a reduced set' if first['reduced'] else 'the full set'}; each cell a task's median seed score "
              "(1 = the reference design); wall: the whole benchmark of that design on this machine."]
    return "\n".join(lines) + "\n"


def run(out: Path, seeds: list[int] | None, jobs: int | None, names: list[str]) -> tuple[dict, dict]:
    """Benchmark each baseline named; their cards and wall times [s]."""
    suite = load()
    if seeds is not None:
        suite = suite.with_seeds(seeds)
    cards, walls = {}, {}
    for name in names:
        folder = out / name
        wall = time.perf_counter()
        cards[name], _ = benchmark(BASELINES[name](), folder, suite=suite, jobs=jobs,
                                   resume=(folder / "campaign.json").is_file())
        walls[name] = time.perf_counter() - wall
        print(f"{name}: {cards[name]['score']:.3f} ({walls[name]:.0f} s)", flush=True)
    return cards, walls


def write_page(page: Path, text: str) -> None:
    """Replace the page's generated table (between :data:`BEGIN` and :data:`END`)."""
    body = page.read_text(encoding="utf-8")
    pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
    if not pattern.search(body):
        raise SystemExit(f"{page}: no {BEGIN} ... {END} markers")
    page.write_text(pattern.sub(lambda _: f"{BEGIN}\n\n{text}\n{END}", body), encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    """Benchmark the baselines and write the leaderboard."""
    parser = argparse.ArgumentParser(prog="python -m medusa_sim.bench.leaderboard", description=__doc__)
    parser.add_argument("--out", required=True, help="a folder per baseline, and leaderboard.md")
    parser.add_argument("--seeds", default=None, help="only these of the version's seeds (A:B or a list)")
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--only", default=",".join(BASELINES), help="the baselines to run (comma-separated)")
    parser.add_argument("--page", default=None, help="a page whose leaderboard markers receive the table")
    args = parser.parse_args(argv)
    out = Path(args.out)
    cards, walls = run(out, None if args.seeds is None else parse_seeds(args.seeds), args.jobs,
                       [n for n in args.only.split(",") if n])
    text = table(cards, walls)
    out.mkdir(parents=True, exist_ok=True)
    (out / "leaderboard.md").write_text(text)
    if args.page:
        write_page(Path(args.page), text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
