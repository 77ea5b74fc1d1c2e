"""The score card's files: ``scorecard.json`` (the card itself), ``scorecard.md`` (its tables) and
``scorecard.html`` (the tables and one plot per task, in the style of validate's report.html),
written all or nothing into the benchmark's folder.

Every file depends only on the card: the PNGs are written without matplotlib's version stamp, so
the same card gives the same bytes.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

#: The files of a score card.
CARD_FILES = ("scorecard.json", "scorecard.md", "scorecard.html")


def _num(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def _ci(ci: list[float]) -> str:
    return f"{ci[0]:.2f} - {ci[1]:.2f}"


def _median(values: list[float | None]) -> float | None:
    import numpy as np

    got = [v for v in values if v is not None]
    return float(np.median(got)) if got else None


def task_rows(card: dict[str, Any]) -> list[list[str]]:
    """One row per task: name, score, interval, failed seeds, and each figure's median (design /
    reference)."""
    rows = []
    for name, t in card["tasks"].items():
        figures = "; ".join(
            f"{f} {_num(_median([s['figures'][f] for s in t['seeds']]))} / "
            f"{_num(_median([s['reference'][f] for s in t['seeds']]))}" for f in t["figures"])
        rows.append([name, f"{t['score']:.3f}", _ci(t["ci95"]), f"{t['failed_seeds']} of {len(t['seeds'])}", figures])
    return rows


HEADER = ("task", "score (median)", "95 % interval", "failed seeds", "figure medians: design / reference")


def markdown(card: dict[str, Any]) -> str:
    """scorecard.md."""
    d = card["design"]
    lines = [f"# {card['version']}: {d['name']}", "",
             f"Overall score **{card['score']:.3f}** (95 % interval {_ci(card['ci95'])}): the mean over the tasks "
             f"of each task's median seed score; 1.0 is the reference design ({card['reference']['design']}), "
             f"higher is better, each figure capped at {card['score_cap']:g}. {card['failed_runs']} failed runs "
             "(scored 0).", ""]
    if card["reduced"]:
        lines += ["**A reduced suite** (some tasks, seeds or shorter runs): not a score of record.", ""]
    lines += ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(r) + " |" for r in task_rows(card)]
    failures = [(n, s) for n, t in card["tasks"].items() for s in t["seeds"] if s["failure"]]
    if failures:
        lines += ["", "## Failed runs (score 0)", ""]
        lines += [f"- {n}, seed {s['seed']}: {s['failure']}" for n, s in failures]
    lines += ["", "## The design", "", "```json", json.dumps(d, indent=1), "```", "",
              f"Seeds {card['seeds']}; figures from {card['reference']['figures_from']}; "
              f"task set digest {card['definition_sha256']}.", ""]
    return "\n".join(lines)


def task_plot(name: str, task: dict[str, Any], cap: float, path: Path) -> None:
    """One task's plot: every seed's normalised figures and its score, the reference at 1.0, the
    cap, and the failed seeds at 0 with their reason's first word."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = [s["seed"] for s in task["seeds"]]
    fig, ax = plt.subplots(figsize=(8.0, 3.2))
    for k, f in enumerate(task["figures"]):
        ys = [s["figure_scores"].get(f) for s in task["seeds"]]
        xs = [x + 0.08 * (k - 1) for x, y in zip(seeds, ys, strict=True) if y is not None]
        ax.plot(xs, [y for y in ys if y is not None], "o", ms=4, alpha=0.8, label=f)
    ax.plot(seeds, [s["score"] for s in task["seeds"]], "k_", ms=16, mew=2, label="seed score")
    for s in task["seeds"]:
        if s["failure"]:
            ax.plot([s["seed"]], [0.0], "x", color="#c00", ms=9, mew=2)
            ax.annotate(s["failure"].split(":")[0], (s["seed"], 0.0), textcoords="offset points", xytext=(3, 5),
                        fontsize=7, color="#c00")
    ax.axhline(1.0, color="#888", lw=1, ls="--")
    ax.axhline(task["score"], color="k", lw=1, alpha=0.5)
    ax.axhspan(*task["ci95"], color="k", alpha=0.08)
    ax.set_ylim(-0.1, cap + 0.1)
    ax.set_xticks(seeds)
    ax.set_xlabel("seed")
    ax.set_ylabel("score (1 = reference)")
    ax.set_title(f"{name}: median {task['score']:.3f} (95 % {_ci(task['ci95'])})", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)


def page(card: dict[str, Any], plots: list[tuple[str, Path]]) -> str:
    """scorecard.html: the tables and the plots (embedded PNGs, id ``plot-TASK``)."""
    d = card["design"]
    head = "".join(f"<th>{html.escape(h)}</th>" for h in HEADER)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in task_rows(card))
    figures = []
    for name, path in plots:
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        why = html.escape(card["tasks"][name]["why"])
        figures.append(f'<figure><img id="plot-{name}" alt="{name}" src="data:image/png;base64,{data}">'
                       f"<figcaption>{html.escape(name)}: {why}</figcaption></figure>")
    failures = "".join(f"<li>{html.escape(n)}, seed {s['seed']}: {html.escape(s['failure'])}</li>"
                       for n, t in card["tasks"].items() for s in t["seeds"] if s["failure"])
    reduced = ("<p><strong>A reduced suite</strong> (some tasks, seeds or shorter runs): not a score of "
               "record.</p>" if card["reduced"] else "")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(card['version'])}: {html.escape(d['name'])}</title>
<style>body{{font-family:sans-serif;max-width:1250px;margin:auto}} table{{border-collapse:collapse}}
td,th{{border:1px solid #999;padding:3px 8px}} img{{max-width:100%}}
pre{{background:#f4f4f4;padding:8px;overflow:auto}}</style>
</head><body>
<h1>{html.escape(card['version'])}: {html.escape(d['name'])}</h1>
<p>Overall score <strong>{card['score']:.3f}</strong> (95 % interval {_ci(card['ci95'])}): the mean over the
tasks of each task's median seed score. 1.0 is the reference design ({html.escape(card['reference']['design'])});
higher is better; each figure counts at most {card['score_cap']:g}; a failed run scores 0. How to read it: the
page "The benchmark of record" of medusa-sim's documentation.</p>
{reduced}
<h2>Tasks</h2>
<table id="tasks"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>
<h2>Failed runs</h2>
<ul id="failures">{failures or '<li>none</li>'}</ul>
<h2>Plots</h2>
{''.join(figures)}
<h2>The design</h2>
<pre id="design">{html.escape(json.dumps(d, indent=1))}</pre>
</body></html>
"""


def write_card(card: dict[str, Any], out: Path) -> list[Path]:
    """Write the score card's files into ``out``, all or nothing
    (:func:`medusa_sim.output.outputs.staged_folder`: they appear together, or not at all).

    Returns:
        The paths written.
    """
    import tempfile

    from medusa_sim.output.outputs import staged_folder

    with staged_folder(out, replace_all=False) as stage:
        (stage / "scorecard.json").write_text(json.dumps(card, indent=1, allow_nan=False) + "\n")
        (stage / "scorecard.md").write_text(markdown(card))
        with tempfile.TemporaryDirectory() as tmp:
            plots = []
            for name, task in card["tasks"].items():
                path = Path(tmp) / f"{name}.png"
                task_plot(name, task, card["score_cap"], path)
                plots.append((name, path))
            (stage / "scorecard.html").write_text(page(card, plots))
    return [out / name for name in CARD_FILES]
