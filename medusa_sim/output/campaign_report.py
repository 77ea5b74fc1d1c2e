"""A campaign's summary: ``campaign.md`` (tables) and ``campaign.png`` (distributions).

Per parameter value (all seeds and all other parameters' values pooled), the distributions of the
headline figures (:data:`medusa_sim.output.campaign.HEADLINES`: the worst vehicle's cross-track
RMS, the worst network's final coordination error, the worst filter's mean error over the last
half) and the fraction of each verdict (the worst vehicle's; ``failed`` for a run that raised or
timed out). A campaign without parameters (seeds only) is one group.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from medusa_sim.output.sweep import VERDICT_COLOURS
from medusa_sim.output.verdict import VERDICTS

#: Labels of the headline figures, in the tables and panels.
LABELS = {"cross_track_rms_last_quarter_m": "cross-track RMS, last quarter [m]",
          "coordination_error_final": "coordination error, final",
          "filter_error_mean_last_half_m": "filter error, mean over last half [m]"}
OUTCOMES = (*VERDICTS, "failed")


def groups(campaign, rows: list[dict[str, Any]]) -> list[tuple[str, list[tuple[str, list[dict]]]]]:
    """[(parameter name, [(value label, rows)])]; one group "all runs" without parameters.

    A row's parameter values are read from its ``key`` (the point's values as given), not from
    its ``param.NAME`` cells, which may hold JSON text (a column of mixed kinds).
    """
    if not campaign.params:
        return [("all runs", [("all", rows)])]
    points = [json.loads(r["key"]) for r in rows]
    out = []
    for name, values in campaign.params.items():
        out.append((name, [(str(v), [r for r, p in zip(rows, points, strict=True) if _same(p[name], v)])
                           for v in values]))
    return out


def _same(a: Any, b: Any) -> bool:
    """Equal as the point's key writes them (0 and 0.0 are different points; JSON text)."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def outcome(row: dict[str, Any]) -> str:
    """The row's verdict, or "failed"."""
    return row["verdict"] if row["status"] == "ok" and row["verdict"] is not None else "failed"


def _values(rows: list[dict], key: str) -> np.ndarray:
    return np.array([r[key] for r in rows if r.get(key) is not None], dtype=float)


def _stats(values: np.ndarray) -> str:
    if not values.size:
        return "-"
    return f"{np.median(values):.3g} / {np.percentile(values, 90):.3g}"


def write_summary(campaign, rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """Write campaign.md and campaign.png.

    Args:
        campaign: the :class:`medusa_sim.output.campaign.Campaign`.
        rows: every finished row.
        out: the campaign folder.

    Returns:
        The two paths.
    """
    from medusa_sim.output.outputs import labels_as_written

    with labels_as_written():
        return [_markdown(campaign, rows, out / "campaign.md"), _figure(campaign, rows, out / "campaign.png")]


def _markdown(campaign, rows: list[dict[str, Any]], path: Path) -> Path:
    failed = [r for r in rows if r["status"] != "ok"]
    wall = sum(r["wall_s"] for r in rows)
    lines = [f"# Campaign: {campaign.scenario} ({campaign.mode})", "",
             f"{len(rows)} of {campaign.size} runs finished, {len(failed)} failed "
             f"({sum(r['status'] == 'timeout' for r in rows)} timed out); "
             f"{wall:.0f} s of run time in all, {wall / max(len(rows), 1):.2f} s a run.", "",
             f"Seeds: {campaign.seeds[0]} to {campaign.seeds[-1]} ({len(campaign.seeds)}). "
             f"Figures: median / 90th percentile over the runs of each value.", ""]
    for name, members in groups(campaign, rows):
        lines += [f"## {name}", "",
                  "| value | runs | " + " | ".join(OUTCOMES) + " | " + " | ".join(LABELS.values()) + " |",
                  "|---" * (2 + len(OUTCOMES) + len(LABELS)) + "|"]
        for label, members_rows in members:
            n = len(members_rows)
            fractions = [f"{sum(outcome(r) == o for r in members_rows) / n:.2f}" if n else "-" for o in OUTCOMES]
            figures = [_stats(_values(members_rows, k)) for k in LABELS]
            lines.append(f"| {label} | {n} | " + " | ".join(fractions) + " | " + " | ".join(figures) + " |")
        lines.append("")
    if failed:
        lines += ["## Failed runs", ""]
        first = sorted(failed, key=lambda r: r["point"])[:50]
        lines += [f"- point {r['point']} ({r['key']}): {r['error']}" for r in first]
        lines.append("")
    path.write_text("\n".join(lines))
    return path


def _figure(campaign, rows: list[dict[str, Any]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = groups(campaign, rows)
    fig, axes = plt.subplots(len(table), len(LABELS) + 1, figsize=(4.2 * (len(LABELS) + 1), 3.4 * len(table)),
                             squeeze=False)
    for row_axes, (name, members) in zip(axes, table, strict=True):
        labels = [label for label, _ in members]
        for ax, (key, title) in zip(row_axes, LABELS.items(), strict=False):
            data = [_values(m, key) for _, m in members]
            if any(d.size for d in data):
                ax.boxplot([d if d.size else [np.nan] for d in data], tick_labels=labels, showfliers=True)
            else:
                ax.text(0.5, 0.5, "not in this scenario", ha="center", va="center", transform=ax.transAxes)
                ax.set_xticks([])
                ax.set_yticks([])
            ax.set_title(title, fontsize=9)
            ax.set_xlabel(name)
            ax.tick_params(axis="x", labelrotation=30, labelsize=8)
        ax = row_axes[-1]
        bottom = np.zeros(len(members))
        for o in OUTCOMES:
            frac = np.array([sum(outcome(r) == o for r in m) / max(len(m), 1) for _, m in members])
            ax.bar(range(len(members)), frac, bottom=bottom, color=VERDICT_COLOURS[o], label=o)
            bottom += frac
        ax.set_xticks(range(len(members)), labels, rotation=30, fontsize=8)
        ax.set_ylim(0, 1)
        ax.set_title("verdict (worst vehicle), fraction of runs", fontsize=9)
        ax.set_xlabel(name)
    axes[0, -1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.suptitle(f"{campaign.scenario} ({campaign.mode}): {len(rows)} runs, seeds {campaign.seeds[0]}-"
                 f"{campaign.seeds[-1]}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
