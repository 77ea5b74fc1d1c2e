"""Kinematic-versus-dynamic validation of one scenario, and its report.

``validate`` runs the scenario on both plants with the dynamic mode's 10 Hz control step (so that
the difference is the plant's), computes each AUV's loop margins (``medusa_sim.sim.margins``),
and writes, together or not at all:

- ``report.html``: one self-contained page (plots embedded): the verdict and margin table, the
  trajectories of both modes with the reference paths and start markers, kinematic-against-
  dynamic time series (cross-track error, yaw rate and its command, surge and its command,
  coordination errors, filter errors), and the scenario's parameters;
- the same plots as PNGs beside it (``trajectories.png``, ``cross_track.png``, ``yaw_rate.png``,
  ``surge.png``, and ``coordination.png`` / ``filters.png`` where the scenario has them);
- ``comparison.json`` (both runs' metrics, the verdicts, the margins, the parameters) and
  ``comparison.md`` (the same as tables).

Every plot gives each vehicle one colour (its index in the scenario), kinematic dashed and
dynamic solid.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from medusa_sim.output import json_text
from medusa_sim.output.colours import NETWORK_COLOURS, unit_rgb, vehicle_colour
from medusa_sim.output.folders import writes_folder
from medusa_sim.output.metrics import compute, cross_track_series, filter_errors, network_coordination
from medusa_sim.output.outputs import check_writable, staged_folder, write_files
from medusa_sim.output.verdict import VERDICTS, SlowMode, Verdict
from medusa_sim.sim.dynamic_setup import DYNAMIC_CONTROL_PERIOD_S
from medusa_sim.sim.loop import RunResult
from medusa_sim.sim.scenario import Scenario, simulate

SECTIONS = ("vehicles", "networks", "filters", "run")
#: the networks' colours (not a vehicle's)
#: the coordination plots' lower limit (the exact zeros of the first instant would stretch a log
#: axis to 1e-16) [gamma units]
COORDINATION_FLOOR = 1e-6
#: kinematic dashed, dynamic solid
STYLES = {"kinematic": "--", "dynamic": "-"}
#: Below this distance to the path [m] the cross-track plots' axis is linear (symlog): a run on
#: its path reads as a floor, not as a log axis falling without end.
CROSS_TRACK_LINEAR_M = 0.01


def _flat(tree: dict, prefix: str = "") -> dict[str, Any]:
    """Dotted keys to the numbers of a metrics dictionary's sections."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _cell(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, (bool, int, str)):
        return str(x)
    return f"{x:.4g}"


def colour(j: int) -> tuple[float, float, float]:
    """Vehicle j's colour in every plot (:func:`medusa_sim.output.colours.vehicle_colour`)."""
    return unit_rgb(vehicle_colour(j))


def scenario_parameters(sc: Scenario) -> dict:
    """The scenario's parameters, as plain data: its scenario-file keys (docs/scenario-file.md)."""
    return sc.to_table()


def verdict_table(mk: dict, md: dict, margins: dict[str, dict]) -> list[dict]:
    """One row per vehicle: both verdicts with their figures, the predicted ones and the margins."""
    rows = []
    for name in md["vehicles"]:
        row = {"vehicle": name, "kinematic": mk["vehicles"][name]["verdict"],
               "kinematic_figures": mk["vehicles"][name]["verdict_figures"],
               "dynamic": md["vehicles"][name]["verdict"],
               "dynamic_figures": md["vehicles"][name]["verdict_figures"]}
        for mode in ("kinematic", "dynamic"):
            m = margins[mode].get(name)
            row[f"{mode}_margins"] = None if m is None else m.as_dict()
        rows.append(row)
    return rows


def _verdict_text(figures: dict | None) -> str:
    return "-" if figures is None else Verdict.from_dict(figures).summary()


def _margin_text(m: dict | None) -> str:
    if m is None:
        return "-"
    gm = "inf" if m["gain_margin_db"] is None else f"{m['gain_margin_db']:.1f}"
    fragile = ", fragile" if m["fragile"] else ""
    ill = " (ill-conditioned: the poles decide)" if m.get("ill_conditioned") else ""
    rate, freq = m.get("pole_rate_per_s"), m.get("pole_freq_radps")
    poles = "" if rate is None else f", poles {rate:.3f}{f' +/- {freq:.2f}j' if freq else ''} 1/s"
    return (f"PM {m['phase_margin_deg']:.1f} deg at {m['crossover_radps']:.2f} rad/s{ill}, GM {gm} dB{poles}"
            f" -> {m['predicted']}{fragile}")


def probe_lines(probes: dict | None) -> list[str]:
    """``validate --probe``'s lines: per AUV, the predicted and fitted rates
    (:class:`medusa_sim.sim.margins.ProbeResult`)."""
    return [] if not probes else [f"probe {name}: {p.summary()}" for name, p in probes.items()]


VERDICT_HEADER = ["vehicle", "kinematic verdict", "kinematic margin (predicted)", "dynamic verdict",
                  "dynamic margin (predicted)"]


def verdict_cells(row: dict) -> list[str]:
    return [row["vehicle"], _verdict_text(row["kinematic_figures"]), _margin_text(row["kinematic_margins"]),
            _verdict_text(row["dynamic_figures"]), _margin_text(row["dynamic_margins"])]


def _figure_cross_track(runs: dict[str, RunResult], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4))
    for mode, res in runs.items():
        draw_cross_track(ax, res, STYLES[mode], f" {mode}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"distance to the path [m] (linear below {CROSS_TRACK_LINEAR_M:g})")
    ax.legend(fontsize=7, ncol=4)
    ax.set_title("cross-track error (kinematic dashed, dynamic solid)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _figure_commanded(runs: dict[str, RunResult], measured: str, ylabel: str, title: str, path: Path) -> None:
    """A measured series (``"r"`` yaw rate or ``"u"`` surge) against the reference its inner
    loop tracked and the law's command: a column per mode, a row per role (AUVs, ASVs). Each
    row's axis spans its vehicles and references: a law's command beyond the loops' limits runs
    off it."""
    import matplotlib.pyplot as plt

    res0 = next(iter(runs.values()))
    roles = [role for role in ("auv", "asv") if any(n.startswith(role) for n in res0.names)]
    fig, axes = plt.subplots(len(roles), 2, figsize=(12, 3.5 * len(roles)), sharex=True, squeeze=False)
    for row, role in enumerate(roles):
        lo, hi = np.inf, -np.inf
        for ax, (mode, res) in zip(axes[row], runs.items(), strict=True):
            actual = res.nu_body[..., 2] if measured == "r" else res.nu_r_body[..., 0]
            law = res.yaw_rate_cmd_radps if measured == "r" else res.surge_cmd_mps
            ref = res.yaw_rate_ref_radps if measured == "r" else law  # the surge reference is the command
            for j, name in enumerate(res.names):
                if not name.startswith(role):
                    continue
                ax.plot(res.t_s, actual[:, j], "-", color=colour(j), lw=1.2, label=name)
                ax.plot(res.t_s, ref[:, j], "--", color=colour(j), lw=0.8)
                ax.plot(res.t_s, law[:, j], ":", color=colour(j), lw=0.8, alpha=0.6)
                both = np.concatenate([actual[:, j], ref[:, j]])
                both = both[np.isfinite(both)]
                if both.size:
                    lo, hi = min(lo, float(np.percentile(both, 0.5))), max(hi, float(np.percentile(both, 99.5)))
            ax.set_title(f"{role.upper()}s, {mode}")
            ax.set_ylabel(ylabel)
            ax.legend(fontsize=7, ncol=3)
        if np.isfinite(lo) and hi > lo:
            pad = 0.15 * (hi - lo)
            axes[row, 0].set_ylim(lo - pad, hi + pad)
            axes[row, 1].set_ylim(lo - pad, hi + pad)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _figure_trajectories(runs: dict[str, RunResult], sc: Scenario, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 8))
    res0 = next(iter(runs.values()))
    for j, p in enumerate(res0.paths):
        if p is not None:
            xy = p.sample(800)
            ax.plot(xy[:, 1], xy[:, 0], color="0.6", lw=3, alpha=0.5, zorder=0,
                    label="reference paths" if j == 0 else None)
    for mode, res in runs.items():
        draw_tracks(ax, res, STYLES[mode], f" {mode}")
    for j, _ in enumerate(res0.names):
        ax.plot(res0.pose_ned[0, j, 1], res0.pose_ned[0, j, 0], "o", color=colour(j), ms=7, mec="k")
    ax.set_xlabel("East [m]")
    ax.set_ylabel("North [m]")
    ax.set_aspect("equal", adjustable="datalim")  # a long, thin track keeps the panel
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(f"{sc.name}: kinematic (dashed) vs dynamic (solid); circles: starts")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _figure_coordination(runs: dict[str, RunResult], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4))
    for mode, res in runs.items():
        draw_coordination(ax, res, STYLES[mode], f" {mode}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max |L gamma| [gamma units]")
    ax.legend(fontsize=7)
    ax.set_title("coordination error per network (AUVs blue, ASVs orange, circle - elected grey)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _figure_filters(runs: dict[str, RunResult], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4), sharey=True)
    for ax, kind in zip(axes, ("ekf", "ckf"), strict=True):
        for mode, res in runs.items():
            draw_filter_errors(ax, res, kind, STYLES[mode], f" {mode}")
        ax.set_title(f"{kind.upper()} position error")
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7, ncol=2)
    axes[0].set_ylabel("|estimate - truth| [m]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


#: Most points a plotted series keeps: a longer one is reduced to its min-max envelope (a figure
#: has a few thousand pixels across, so the picture is the same; a 10 000 s run's 100 000
#: points per series took 40 MB more to draw).
MAX_PLOT_POINTS = 4000


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = MAX_PLOT_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """A series reduced to the minimum and maximum of each of max_points / 2 buckets, in time
    order (every peak stays); unchanged if it is short enough.

    Args:
        t: (K,) times. y: (K,) values (NaN allowed).
        max_points: the most points returned.

    Returns:
        (t, y) kept.
    """
    n = len(t)
    if n <= max_points:
        return t, y
    size = math.ceil(n / (max_points // 2))
    m = math.ceil(n / size)
    padded = np.full(m * size, np.nan)
    padded[:n] = y
    rows = padded.reshape(m, size)
    finite = np.isfinite(rows)
    lo = np.where(finite, rows, np.inf).argmin(axis=1)
    hi = np.where(finite, rows, -np.inf).argmax(axis=1)
    keep = np.unique(np.concatenate([lo, hi]) + np.tile(np.arange(m) * size, 2))
    keep = keep[keep < n]
    return t[keep], y[keep]


def _thinned(xy: np.ndarray, max_points: int = 5 * MAX_PLOT_POINTS) -> np.ndarray:
    """A trajectory's points, every k-th so that at most max_points remain (and the last)."""
    stride = max(1, math.ceil(len(xy) / max_points))
    return np.concatenate([xy[::stride], xy[-1:]]) if stride > 1 else xy


#: The networks' names in plot legends.
NETWORK_LABELS = {"auv": "AUVs", "asv": "ASVs", "cmfc": "circle - elected"}


def log_axis(ax, **scale) -> None:
    """A log (or symlog, with ``scale``'s ``linthresh``) y axis whose tick labels are plain numbers
    ("0.01", "1", "1e-06"): the figures are drawn with mathematics off (names are labels,
    :func:`medusa_sim.output.outputs.labels_as_written`), where matplotlib's default log labels,
    written in its mathematics markup, would show as ``$\\mathdefault{10^{0}}$``."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    ax.set_yscale("symlog" if scale else "log", **scale)
    ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())


def draw_tracks(ax, res: RunResult, style: str = "-", suffix: str = "") -> None:
    """Each vehicle's track (North up, East right), thinned to at most 5 MAX_PLOT_POINTS points."""
    for j, name in enumerate(res.names):
        track = _thinned(res.pose_ned[:, j, :2])
        ax.plot(track[:, 1], track[:, 0], style, color=colour(j), lw=1, label=f"{name}{suffix}")


def draw_cross_track(ax, res: RunResult, style: str = "-", suffix: str = "") -> None:
    """Each vehicle's distance to its path (min-max envelopes) on a symlog axis, linear below
    ``CROSS_TRACK_LINEAR_M`` (a dotted line there: a curve bends where it crosses it)."""
    cross = cross_track_series(res)
    for j, name in enumerate(res.names):
        if np.isfinite(cross[:, j]).any():
            ax.plot(*envelope(res.t_s, cross[:, j]), style, color=colour(j), lw=1, label=f"{name}{suffix}")
    log_axis(ax, linthresh=CROSS_TRACK_LINEAR_M)
    ax.axhline(CROSS_TRACK_LINEAR_M, color="0.75", lw=0.6, ls=":", zorder=0)  # where the scale turns linear


def draw_coordination(ax, res: RunResult, style: str = "-", suffix: str = "") -> None:
    """Each network's coordination error (min-max envelopes) on a log axis from COORDINATION_FLOOR."""
    for net, eps in network_coordination(res).items():
        ax.plot(*envelope(res.t_s, eps), style, color=unit_rgb(NETWORK_COLOURS[net]), lw=1,
                label=f"{NETWORK_LABELS[net]}{suffix}")
    log_axis(ax)
    ax.set_ylim(bottom=COORDINATION_FLOOR)


def draw_filter_errors(ax, res: RunResult, kind: str, style: str = "-", suffix: str = "", prefix: str = "") -> None:
    """Each AUV's EKF or CKF position error (min-max envelopes) on a log axis (nothing without)."""
    e = filter_errors(res, kind)
    if e is not None:
        for i in range(e.shape[1]):
            ax.plot(*envelope(res.t_s, e[:, i]), style, color=colour(i), lw=1, label=f"{prefix}auv{i}{suffix}")
    log_axis(ax)


def summary_figure(res: RunResult, path: Path) -> None:
    """``summary.png`` of one run: trajectories with the reference paths and starts, cross-track
    errors, coordination errors, filter errors (where the run has them), thrusts (dynamic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = ["cross_track"]
    if network_coordination(res):
        panels.append("coordination")
    if filter_errors(res, "ekf") is not None:
        panels.append("filters")
    if res.mode.value == "dynamic":
        panels.append("thrust")
    fig = plt.figure(figsize=(15, 8))
    grid = fig.add_gridspec(len(panels), 2, width_ratios=[1.1, 1.4])
    ax = fig.add_subplot(grid[:, 0])
    for j, p in enumerate(res.paths):
        if p is not None:
            xy = p.sample(800)
            ax.plot(xy[:, 1], xy[:, 0], color=colour(j), lw=3, alpha=0.25)
        ax.plot(res.pose_ned[0, j, 1], res.pose_ned[0, j, 0], "o", color=colour(j), mec="k")
    draw_tracks(ax, res)
    ax.set_aspect("equal", adjustable="datalim")  # a long, thin track keeps the panel
    ax.set_xlabel("East [m]")
    ax.set_ylabel("North [m]")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(f"{res.scenario.name} ({res.mode.value}): trajectories, paths (wide), starts (circles)")
    for row, panel in enumerate(panels):
        a = fig.add_subplot(grid[row, 1])
        if panel == "cross_track":
            draw_cross_track(a, res)
            a.set_ylabel(f"cross-track [m] (linear below {CROSS_TRACK_LINEAR_M:g})")
        elif panel == "coordination":
            draw_coordination(a, res)
            a.set_ylabel("coordination [gamma]")
        elif panel == "filters":
            for kind, style in (("ekf", "-"), ("ckf", "--")):
                draw_filter_errors(a, res, kind, style, prefix=f"{kind} ")
            a.set_ylabel("filter error [m]")
        else:
            for j, name in enumerate(res.names):
                a.plot(*envelope(res.t_s, res.thrust_n[:, j, 0]), color=colour(j), lw=0.7, label=f"{name} port")
                a.plot(*envelope(res.t_s, res.thrust_n[:, j, 1]), ":", color=colour(j), lw=0.7)
            a.set_ylabel("thrust [N] (dotted: stbd)")
        a.legend(fontsize=6, ncol=4)
        if row == len(panels) - 1:
            a.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _markdown(sc: Scenario, rows: list[dict], mk: dict, md: dict, probes: list[str] = ()) -> str:
    fk, fd = (_flat({s: m[s] for s in SECTIONS}) for m in (mk, md))
    lines = [f"# {sc.name}: kinematic vs dynamic", "", f"Control step {DYNAMIC_CONTROL_PERIOD_S} s in both modes; "
             f"dynamic runs fed the {sc.dynamics.pf_feedback}"
             f"{', latency-compensated' if sc.dynamics.latency_compensation else ''}.", "",
             "| " + " | ".join(VERDICT_HEADER) + " |", "|" + "---|" * len(VERDICT_HEADER)]
    lines += ["| " + " | ".join(verdict_cells(r)) + " |" for r in rows]
    lines += (["", *(f"- {line}" for line in probes)] if probes else [])
    lines += ["", "| metric | kinematic | dynamic |", "|---|---|---|"]
    lines += [f"| {k} | {_cell(fk.get(k))} | {_cell(fd.get(k))} |" for k in fk]
    return "\n".join(lines) + "\n"


def _html(sc: Scenario, rows: list[dict], plots: list[tuple[str, str, Path]], params: dict,
          probes: list[str] = ()) -> str:
    """The report page; each plot is embedded as a base64 PNG with id ``plot-NAME``."""
    from medusa_sim.sim.margins import MARGINAL_DEG, SMALL_MARGIN_DEG  # python-control: validate only
    head = "".join(f"<th>{html.escape(h)}</th>" for h in VERDICT_HEADER)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in verdict_cells(r)) + "</tr>" for r in rows)
    figures = []
    for name, caption, path in plots:
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        figures.append(f'<figure><img id="plot-{name}" alt="{html.escape(caption)}" '
                       f'src="data:image/png;base64,{data}"><figcaption>{html.escape(caption)}</figcaption></figure>')
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(sc.name)}: validation</title>
<style>body{{font-family:sans-serif;max-width:1250px;margin:auto}} table{{border-collapse:collapse}}
td,th{{border:1px solid #999;padding:3px 8px}} img{{max-width:100%}}
pre{{background:#f4f4f4;padding:8px;overflow:auto}}</style>
</head><body>
<h1>{html.escape(sc.name)}: kinematic against dynamic</h1>
<p>Both plants at the {DYNAMIC_CONTROL_PERIOD_S} s control step; the dynamic laws are fed the
{html.escape(sc.dynamics.pf_feedback)}{', latency-compensated' if sc.dynamics.latency_compensation else ''}.
Verdicts from the late cross-track error and yaw rate, an offset with its parts (the law's own
steady offset in the current, the sideslip's, the navigation's), an undecided one with the run
length that would decide; margins of the linearised cross-track loop
(negative: the small-signal loop is unstable; "marginal": within {MARGINAL_DEG:g} deg of zero;
"fragile": under {SMALL_MARGIN_DEG:g} deg). How to read them: the page "Reading a validation"
of medusa-sim's documentation.</p>
<h2>Verdicts and margins</h2>
<table id="verdicts"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>
{''.join(f'<p class="probe">{html.escape(line)}</p>' for line in probes)}
<h2>Plots</h2>
{''.join(figures)}
<h2>Parameters</h2>
<pre id="parameters">{html.escape(json.dumps(params, indent=1))}</pre>
</body></html>
"""


@dataclass(frozen=True)
class Validation:
    """A scenario run on both plants, judged: the runs, their metrics and the loop margins, as
    plain data (what ``validate`` writes, and what the pytest plugin asserts on).

    Attributes:
        scenario: the scenario.
        runs: {"kinematic" | "dynamic": the run} (the kinematic one at the dynamic control
            period, with only the faults a unicycle has: motors off).
        metrics: {mode: :func:`medusa_sim.output.metrics.compute` of its run}.
        margins: {mode: {AUV: :class:`medusa_sim.sim.margins.LoopMargins`}}.
        probes: {AUV: :class:`medusa_sim.sim.margins.ProbeResult`} on the dynamic plant, or
            None (not asked for).
    """

    scenario: Scenario
    runs: dict[str, RunResult]
    metrics: dict[str, dict]
    margins: dict[str, dict]
    probes: dict | None = None

    @property
    def rows(self) -> list[dict]:
        """One row per vehicle: both verdicts with their figures and the margins."""
        return verdict_table(self.metrics["kinematic"], self.metrics["dynamic"], self.margins)

    def verdict(self, vehicle: str, mode: str = "dynamic") -> str:
        """A vehicle's verdict in a mode."""
        return self.metrics[mode]["vehicles"][vehicle]["verdict"]

    def explain(self) -> str:
        """Every vehicle's verdicts and margins, one line each (as ``validate`` prints them)."""
        return "\n".join(" | ".join(verdict_cells(row)) for row in self.rows)

    def assert_verdict(self, expected: str, mode: str = "dynamic", vehicles: list[str] | None = None) -> None:
        """Every (or each named) vehicle's verdict in ``mode`` is ``expected``.

        Raises:
            ValueError: ``expected`` is no verdict.
            AssertionError: naming the vehicles that are not, each with its verdict's figures
                (an undecided one with the run length that would decide), then every verdict
                and margin.
        """
        if expected not in VERDICTS:
            raise ValueError(f"assert_verdict: expected = {expected!r}: one of {list(VERDICTS)}")
        vehicles_m = self.metrics[mode]["vehicles"]
        names = vehicles or list(vehicles_m)
        bad = [f"{n}: {_verdict_text(vehicles_m[n]['verdict_figures'])}" for n in names
               if self.verdict(n, mode) != expected]
        if bad:
            longer = [vehicles_m[n]["verdict_figures"]["decide_after_s"] for n in names
                      if self.verdict(n, mode) == "undecided"]
            hint = (f"\n(undecided: a run of at least {max(longer):.0f} s would decide: duration_s = "
                    f"{max(longer):.0f} in the scenario, or --duration {max(longer):.0f})" if longer else "")
            raise AssertionError(f"{self.scenario.name} ({mode}): expected {expected}, got {'; '.join(bad)}{hint}\n"
                                 f"{' | '.join(VERDICT_HEADER)}\n{self.explain()}")

    def assert_margin_deg(self, min: float, mode: str = "dynamic", vehicles: list[str] | None = None) -> None:
        """Every (or each named) AUV's phase margin in ``mode`` is at least ``min`` [deg].

        Raises:
            AssertionError: naming the AUVs below it (or without a margin), with every margin.
        """
        margins = self.margins[mode]
        names = vehicles or list(margins)
        bad = [f"{n}: {margins[n].phase_margin_deg:.1f} deg" if n in margins else f"{n}: no margin"
               for n in names if n not in margins or margins[n].phase_margin_deg < min]
        if bad or not names:
            raise AssertionError(f"{self.scenario.name} ({mode}): phase margin below {min} deg: "
                                 f"{', '.join(bad) or 'no AUV has a margin'}\n{self.explain()}")


def validation(sel: Scenario, probe: bool = False) -> Validation:
    """Run the scenario on both plants and judge it (see :class:`Validation`; progress bars on
    a terminal); ``probe``: also check each AUV's predicted dominant pole on the dynamic plant
    (:func:`medusa_sim.sim.margins.probe`)."""
    from medusa_sim.sim import margins as loop_margins
    from medusa_sim.sim.margins import scenario_margins  # python-control (1 s of imports): validate only
    from medusa_sim.sim.progress import Progress

    duration = sel.run.duration_s
    with Progress(duration, f"{sel.name} (kinematic)") as bar:
        motors_off = tuple(f for f in sel.faults if f.motors_off)  # the only faults a unicycle has
        kin = simulate(sel.with_overrides(faults=motors_off), "kinematic", progress=bar,
                       control_period_s=DYNAMIC_CONTROL_PERIOD_S)
    with Progress(duration, f"{sel.name} (dynamic)") as bar:
        dyn = simulate(sel, "dynamic", progress=bar)
    margins = {"kinematic": scenario_margins(sel, "kinematic", period_s=DYNAMIC_CONTROL_PERIOD_S),
               "dynamic": scenario_margins(sel, "dynamic")}
    probes = loop_margins.probe(sel, "dynamic") if probe else None
    metrics = {"kinematic": compute(kin, slowest_modes(margins["kinematic"])),
               "dynamic": compute(dyn, slowest_modes(margins["dynamic"]))}
    return Validation(sel, {"kinematic": kin, "dynamic": dyn}, metrics, margins, probes)


def slowest_modes(margins: dict) -> dict[str, SlowMode]:
    """Each vehicle's predicted slowest closed-loop mode, for the verdicts' length rules: its
    loop's dominant pole where that pole decays (a growing one predicts a limit cycle, whose
    period the nonlinearity sets, so the run's own oscillation decides there).

    Args:
        margins: {vehicle: its :class:`medusa_sim.sim.margins.LoopMargins`}.

    Returns:
        {vehicle: its :class:`SlowMode`}, for the vehicles whose dominant pole is known and decays.
    """
    modes = {}
    for name, m in margins.items():
        if math.isfinite(m.pole_rate_per_s) and m.pole_rate_per_s < 0:
            omega = m.pole_freq_radps
            modes[name] = SlowMode(-m.pole_rate_per_s, 2.0 * math.pi / omega if omega > 0 else math.inf)
    return modes


@writes_folder("out_dir")
def validate(sel: Scenario, out_dir: str | os.PathLike, probe: bool = False,
             result: Validation | None = None) -> list[Path]:
    """Run the scenario on both plants and write the report (module docstring).

    Args:
        sel: the scenario.
        out_dir: the report's folder (replaced whole).
        probe: with each AUV's probe (:func:`validation`) in the tables and ``comparison.json``'s
            "probes".
        result: its :func:`validation`, if the caller has it (else it is run here).

    Returns:
        The files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    check_writable(out_dir)
    v = validation(sel, probe) if result is None else result
    runs, mk, md, margins = v.runs, v.metrics["kinematic"], v.metrics["dynamic"], v.margins
    probes = probe_lines(v.probes)
    dyn = runs["dynamic"]
    rows = v.rows
    params = scenario_parameters(sel)
    table = {"scenario": sel.name, "control_period_s": DYNAMIC_CONTROL_PERIOD_S, "verdicts": rows,
             "margins": {mode: {k: v.as_dict() for k, v in m.items()} for mode, m in margins.items()},
             "kinematic": mk, "dynamic": md, "parameters": params}
    if v.probes is not None:
        table["probes"] = {name: p.as_dict() for name, p in v.probes.items()}
    plots: list[tuple[str, str, Path]] = []

    def plot(name: str, caption: str, draw) -> tuple[str, Any]:
        def write(path: Path) -> None:
            draw(path)
            plots.append((name, caption, path))
        return f"{name}.png", write

    entries = [
        plot("trajectories", "Trajectories of both modes with the reference paths and the starts",
             lambda p: _figure_trajectories(runs, sel, p)),
        plot("cross_track", "Cross-track error, kinematic against dynamic", lambda p: _figure_cross_track(runs, p)),
        plot("yaw_rate", "Yaw rate, the reference its loop tracked and the law's command", lambda p: _figure_commanded(
            runs, "r", "yaw rate [rad/s]",
            "yaw rate (solid), the inner loop's reference after its limits (dashed), the law's command (dotted)", p)),
        plot("surge", "Surge speed through the water and its command", lambda p: _figure_commanded(
            runs, "u", "surge u_r [m/s]", "surge through the water (solid) and its command (dashed)", p)),
    ]
    if network_coordination(dyn):
        entries.append(plot("coordination", "Coordination error per network", lambda p: _figure_coordination(runs, p)))
    if filter_errors(dyn, "ekf") is not None:
        entries.append(plot("filters", "EKF and CKF position errors", lambda p: _figure_filters(runs, p)))
    files = dict(entries)
    files["comparison.json"] = lambda p: p.write_text(json_text.dumps(table, indent=2) + "\n")
    files["comparison.md"] = lambda p: p.write_text(_markdown(sel, rows, mk, md, probes))
    files["report.html"] = lambda p: p.write_text(_html(sel, rows, plots, params, probes))  # after the PNGs
    with staged_folder(out_dir) as stage:
        written = write_files(stage, files)
    return [Path(out_dir) / name for name in written]

