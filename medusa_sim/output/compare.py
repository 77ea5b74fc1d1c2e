"""Kinematic-versus-dynamic validation and current sweeps."""

from __future__ import annotations

import csv
import json
import math
import os
import traceback
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from medusa_sim.output.metrics import compute
from medusa_sim.output.outputs import check_writable, write_atomically
from medusa_sim.sim.config import make_current
from medusa_sim.sim.dynamic import DYNAMIC_CONTROL_PERIOD_S
from medusa_sim.sim.scenario import Scenario, simulate


def _flat(tree: dict, prefix: str = "") -> dict[str, float | None]:
    """Dotted keys to the numbers of a metrics dictionary's sections."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


SECTIONS = ("vehicles", "networks", "filters", "run")


def _cell(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, (int, str)):
        return str(x)
    return f"{x:.4g}"


def validate(sel: Scenario, out_dir: str | os.PathLike) -> list[Path]:
    """Run the scenario kinematic and dynamic, both with the dynamic mode's 10 Hz control step so
    that the difference is the plant's, and write comparison.md, comparison.json and
    trajectories.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    check_writable(out_dir)
    setup = sel.formation
    kin = simulate(sel.with_overrides(faults=()), "kinematic", control_period_s=DYNAMIC_CONTROL_PERIOD_S)
    dyn = simulate(sel, "dynamic")
    mk, md = compute(kin), compute(dyn)
    fk, fd = (_flat({s: m[s] for s in SECTIONS}) for m in (mk, md))
    rows = [(k, fk.get(k), fd.get(k)) for k in fk]
    table = {"scenario": setup.name, "control_period_s": DYNAMIC_CONTROL_PERIOD_S,
             "kinematic": mk, "dynamic": md}
    md_lines = [f"# {setup.name}: kinematic vs dynamic", "",
                f"Control step {DYNAMIC_CONTROL_PERIOD_S} s in both modes.", "",
                "| metric | kinematic | dynamic |", "|---|---|---|"]
    md_lines += [f"| {k} | {_cell(a)} | {_cell(b)} |" for k, a, b in rows]

    def plot(path: Path) -> None:
        fig, ax = plt.subplots(figsize=(8, 8))
        for res, style in ((kin, "--"), (dyn, "-")):
            pose = res.pose_ned
            for j, name in enumerate(res.names):
                ax.plot(pose[:, j, 1], pose[:, j, 0], style, lw=1,
                        label=f"{name} {res.mode.value}")
        ax.set_xlabel("East [m]")
        ax.set_ylabel("North [m]")
        ax.set_aspect("equal")
        ax.legend(fontsize=7, ncol=2)
        ax.set_title(f"{setup.name}: kinematic (dashed) vs dynamic (solid)")
        fig.savefig(path, dpi=110)
        plt.close(fig)

    return write_atomically(out_dir, {
        "comparison.md": lambda p: p.write_text("\n".join(md_lines) + "\n"),
        "comparison.json": lambda p: p.write_text(json.dumps(table, indent=2) + "\n"),
        "trajectories.png": plot,
    })


def _sweep_one(args: tuple) -> dict:
    scenario, speed, direction, metric = args
    try:
        cur = make_current("sweep", {"speed_mps": speed, "direction_deg": direction}, scenario.formation.seed)
        m = compute(simulate(replace(scenario, current=cur), "dynamic"))
        values = [v[metric] for v in m["vehicles"].values()]
        if any(v is None for v in values):
            worst = None
        else:
            worst = max(values)
        return {"speed_mps": speed, "direction_deg": direction, "ok": True, "value": worst,
                "error": None, "metrics": m}
    except Exception as exc:  # a failed run is reported, not lost
        return {"speed_mps": speed, "direction_deg": direction, "ok": False, "value": None,
                "error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc(limit=3)}


def sweep(sel: Scenario, speeds: list[float], directions: list[float], out_dir: str | os.PathLike,
          metric: str = "pf_error_rms_last_quarter_m", jobs: int = 2) -> list[Path]:
    """Dynamic runs over a grid of constant currents, in parallel processes; writes
    sweep.csv, sweep.md, sweep.json (each run's metrics or its error) and heatmap.png (polar map of
    the worst vehicle's ``metric``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    check_writable(out_dir)
    tasks = [(sel, s, d, metric) for s in speeds for d in directions]
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        results = list(pool.map(_sweep_one, tasks))
    def table(path: Path) -> None:
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)  # quotes an error message's commas and quotes properly
            w.writerow(["speed_mps", "direction_deg", "ok", "value", "error"])
            w.writerows([r["speed_mps"], r["direction_deg"], r["ok"], "" if r["value"] is None else r["value"],
                         r["error"] or ""] for r in results)
    md = [f"# sweep of {sel.name}: worst-vehicle {metric}", "",
          "| speed [m/s] | direction [deg] | value | status |",
          "|---|---|---|---|"]
    md += [f"| {r['speed_mps']} | {r['direction_deg']} | {_cell(r['value'])} | "
           f"{'ok' if r['ok'] else 'FAILED: ' + r['error']} |" for r in results]

    def heatmap(path: Path) -> None:
        grid = np.full((len(speeds), len(directions)), np.nan)
        for r in results:
            if r["value"] is not None:
                grid[speeds.index(r["speed_mps"]), directions.index(r["direction_deg"])] = r["value"]
        fig = plt.figure(figsize=(6, 6))
        ax = fig.add_subplot(projection="polar")
        ax.set_theta_zero_location("N")
        ax.set_theta_direction(-1)  # clockwise from North, as NED
        th = np.radians(directions)
        dth = (2 * math.pi / max(len(directions), 1))
        dr = (max(speeds) - min(speeds)) / max(len(speeds) - 1, 1) if len(speeds) > 1 else max(speeds[0], 0.1)
        finite = grid[np.isfinite(grid)]
        vmin, vmax = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
        cmap = plt.get_cmap("viridis")
        for i, s in enumerate(speeds):
            for j in range(len(directions)):
                v = grid[i, j]
                colour = "red" if not np.isfinite(v) else cmap((v - vmin) / max(vmax - vmin, 1e-12))
                lo = max(s - dr / 2, 0.0)
                ax.bar(th[j], s + dr / 2 - lo, width=dth, bottom=lo, color=colour, edgecolor="k", lw=0.3)
        ax.set_rlim(0.0, max(speeds) + dr / 2)
        sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(vmin, vmax))
        fig.colorbar(sm, ax=ax, label=f"{metric} (worst vehicle); red: failed run", shrink=0.7)
        ax.set_title(f"{sel.name}: current speed (radius) and direction it flows to")
        fig.savefig(path, dpi=110)
        plt.close(fig)

    return write_atomically(out_dir, {
        "sweep.csv": table,
        "sweep.md": lambda p: p.write_text("\n".join(md) + "\n"),
        "sweep.json": lambda p: p.write_text(json.dumps(results, indent=2) + "\n"),
        "heatmap.png": heatmap,
    })
