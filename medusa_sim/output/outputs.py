"""Writing a run's outputs all-or-nothing: files are made in a temporary folder beside the
output folder and moved in only once every one of them is complete."""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from medusa_sim.errors import ConfigError
from medusa_sim.output.metrics import TRAJECTORY_COLUMNS, compute, trajectory_table
from medusa_sim.sim.loop import RunResult


def check_writable(out_dir: str | os.PathLike) -> Path:
    """Fail early, before a long run, if the output folder cannot be created or written.

    Raises:
        ConfigError: naming the folder and the reason.
    """
    if not str(out_dir).strip():
        raise ConfigError("--out '': give an output folder (an empty name would write into the current one)")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out, prefix=".probe-", delete=True)
        probe.close()
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write there ({exc.strerror or exc})") from exc
    return out


def write_atomically(out_dir: str | os.PathLike, writers: dict[str, Callable[[Path], None]]) -> list[Path]:
    """Write several files into out_dir, all or none (a progress bar over the files).

    Args:
        out_dir: the folder.
        writers: file name -> function writing that file at the path it is given.

    Returns:
        The paths written.
    """
    from medusa_sim.sim.progress import Progress

    out = check_writable(out_dir)
    tmp = Path(tempfile.mkdtemp(dir=out, prefix=".partial-"))
    try:
        with Progress(len(writers), "writing", "files") as bar:
            for name, write in writers.items():
                bar.bar.set_postfix_str(name)
                write(tmp / name)
                bar.step()
        done = []
        for name in writers:
            os.replace(tmp / name, out / name)
            done.append(out / name)
        return done
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_metrics(metrics: dict, path: Path) -> None:
    """metrics.json, from :func:`medusa_sim.output.metrics.compute`."""
    path.write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")


def write_trajectory(res: RunResult, path: Path) -> None:
    """trajectory.csv: one row per control step and vehicle (columns of metrics.TRAJECTORY_COLUMNS),
    numbers written to round-trip exactly."""
    table, names = trajectory_table(res)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRAJECTORY_COLUMNS)
        fmt = np.vectorize(lambda x: "" if not np.isfinite(x) else repr(float(x)), otypes=[str])
        text = fmt(table)
        for row, name in zip(text, names, strict=True):
            w.writerow([row[0], name, *row[1:]])


def write_run(res: RunResult, out_dir: str | os.PathLike, rrd: bool = True,
              metrics: dict | None = None) -> list[Path]:
    """run.rrd, metrics.json, trajectory.csv, summary.png and scenario.json (what ``video DIR``
    draws) of a run, all or nothing
    (``metrics``: the run's :func:`medusa_sim.output.metrics.compute`, if the caller has it)."""
    from medusa_sim.output.compare import summary_figure
    from medusa_sim.output.rerun_log import write_rrd
    from medusa_sim.output.video import video_data, write_scenario_json

    m = metrics if metrics is not None else compute(res)
    writers: dict[str, Callable[[Path], None]] = {
        "metrics.json": lambda p: write_metrics(m, p),
        "trajectory.csv": lambda p: write_trajectory(res, p),
        "summary.png": lambda p: summary_figure(res, p),
        "scenario.json": lambda p: write_scenario_json(video_data(res), p),
    }
    if rrd:
        writers["run.rrd"] = lambda p: write_rrd(res, p)
    return write_atomically(out_dir, writers)
