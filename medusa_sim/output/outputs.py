"""Writing a run's outputs all or nothing: an output folder is built in a staging folder beside
it and replaces it whole only once every file (the video included) is complete."""

from __future__ import annotations

import math
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from medusa_sim.errors import ConfigError, Interrupted
from medusa_sim.output import json_text
from medusa_sim.output.metrics import compute, trajectory_columns, trajectory_table
from medusa_sim.sim.control_record import ControlRecord
from medusa_sim.sim.loop import RunResult


def check_writable(out_dir: str | os.PathLike) -> Path:
    """Fail early, before a long run, if the output folder could not be written (nothing is
    created: a run that fails leaves no folder behind).

    Returns:
        The folder to write: ``out_dir``, or where it points if it is a symbolic link (replacing
        the link itself would leave the folder it named as it was).

    Raises:
        ConfigError: naming the folder and the reason.
    """
    if not str(out_dir).strip():
        raise ConfigError("--out '': give an output folder (an empty name would write into the current one)")
    out = Path(out_dir)
    if out.is_symlink():  # the folder the link names is written, the link kept
        if not out.exists():
            raise ConfigError(f"--out {out}: a symbolic link to nothing ({os.readlink(out)}); remove it, "
                              "or give a folder")
        out = out.resolve()
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: cannot write there (it exists and is not a folder)")
    if out.exists():
        return out
    parent = out.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {out}: cannot write there ({parent} is not a writable folder)")
    return out


@contextmanager
def staged_folder(out_dir: str | os.PathLike, replace_all: bool = True) -> Iterator[Path]:
    """Write into an output folder all or nothing: the block writes into a staging folder, whose
    files reach the folder only when the block succeeds. ``replace_all``: the staging folder,
    beside the output folder, replaces it whole (no file of an older run survives); otherwise
    (a video added to a run folder, a replay's trajectory) the staging folder is inside it and
    its files are moved in, replacing only same-named ones. On an error, SIGINT or SIGTERM the
    staging folder is removed and the folder is left exactly as it was. The whole folder is
    replaced in one atomic exchange (:func:`medusa_sim.output.folders.replace_folder`); the
    block holds the folder's lock (:func:`medusa_sim.output.folders.exclusive`: a second writer
    is refused, a killed run's leftovers are cleaned up, new parents go if nothing is written);
    files added to a folder take no lock (the command that adds them takes the folder's if it
    needs one: ``video DIR`` does, a command writing one file into a folder needs none, the
    file's replacement being one rename).

    Args:
        out_dir: the output folder (created with its parents if needed).
        replace_all: replace the whole folder, or add the block's files to it.

    Yields:
        The staging folder to write into.

    Raises:
        ConfigError: the folder cannot be written, or another process is writing it.
        Interrupted: SIGTERM during the block.
    """
    from medusa_sim.output.folders import exclusive, replace_folder

    with sigterm_raises(), exclusive(out_dir) if replace_all else _made(out_dir) as out:
        stage = Path(tempfile.mkdtemp(dir=out.parent if replace_all else out, prefix=f".{out.name}.staging-"))
        umask = os.umask(0)
        os.umask(umask)
        stage.chmod(0o777 & ~umask)  # a folder as mkdir would make it (mkdtemp's is private)
        try:
            yield stage
            with signals_held():
                if replace_all:
                    replace_folder(stage, out)  # the old folder, if any, is now at stage
                else:
                    for path in stage.iterdir():
                        os.replace(path, out / path.name)
        finally:
            shutil.rmtree(stage, ignore_errors=True)


@contextmanager
def _made(out_dir: str | os.PathLike) -> Iterator[Path]:
    """The folder, checked and created with its parents (files are added to it)."""
    out = check_writable(out_dir).absolute()
    out.mkdir(parents=True, exist_ok=True)
    yield out


@contextmanager
def sigterm_raises() -> Iterator[None]:
    """SIGTERM raises :class:`Interrupted` inside the block (in the main thread; elsewhere
    nothing changes), so that every ``finally`` on the way out runs; the previous handler is put
    back after it."""
    previous = _raise_on_sigterm()
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


@contextmanager
def signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held off (delivered after the block), so that a move, or the taking of
    a folder's lock, is never cut."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _raise_on_sigterm():
    """Make SIGTERM raise :class:`Interrupted` (main thread only); the previous handler, or None."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise Interrupted(f"signal {signum}")

    return signal.signal(signal.SIGTERM, handler)


@contextmanager
def labels_as_written() -> Iterator[None]:
    """Figures drawn in the block show their text as written: names are labels, and matplotlib
    would read a ``$`` in one as the start of mathematics (a name such as ``bad $\\x{$ n`` would
    fail the plot, after the simulation). Only for the block: the process's settings are left
    alone."""
    import matplotlib

    with matplotlib.rc_context({"text.parse_math": False}):
        yield


def write_files(folder: Path, writers: dict[str, Callable[[Path], None]]) -> list[str]:
    """Write files into a (staging) folder, a progress bar over them.

    Args:
        folder: the folder.
        writers: file name -> function writing that file at the path it is given (figures with
            their text as written: :func:`labels_as_written`).

    Returns:
        The names written.
    """
    from medusa_sim.sim.progress import Progress

    with Progress(len(writers), "writing", "files") as bar, labels_as_written():
        for name, write in writers.items():
            bar.bar.set_postfix_str(name)
            write(folder / name)
            bar.step()
    return list(writers)


def write_metrics(metrics: dict, path: Path) -> None:
    """metrics.json, from :func:`medusa_sim.output.metrics.compute`."""
    path.write_text(json_text.dumps(metrics, indent=2) + "\n")


#: Control steps of trajectory.csv formatted at a time (bounds the memory writing takes).
CSV_CHUNK_STEPS = 8_192


def trajectory_arrow(res: RunResult, k0: int = 0, k1: int | None = None):
    """The run as an Arrow table: trajectory.csv's columns (:func:`metrics.trajectory_columns`: the
    vehicles' and the declared telemetry channels'), one row per control step and vehicle,
    control steps k0 to k1 (default: all); non-finite values null.

    Returns:
        A ``pyarrow.Table`` (``.to_pandas()`` where pandas is installed).
    """
    import pyarrow as pa

    chunk = trajectory_table(res, k0, len(res.t_s) if k1 is None else k1)
    blank = ~np.isfinite(chunk)
    columns = [pa.array(chunk[:, j], mask=blank[:, j]) for j in range(chunk.shape[1])]
    columns.insert(1, pa.array(np.tile(np.asarray(res.names), len(chunk) // max(len(res.names), 1))))
    return pa.table(columns, names=list(trajectory_columns(res)))


def write_trajectory(res: RunResult, path: Path) -> None:
    """trajectory.csv: one row per control step and vehicle (columns of metrics.trajectory_columns),
    numbers in their shortest form that reads back exactly (Arrow's CSV writer), non-finite
    values as empty cells; made and written CSV_CHUNK_STEPS control steps at a time, so the
    memory it takes stays bounded whatever the duration."""
    import pyarrow.csv as pa_csv

    options = pa_csv.WriteOptions(include_header=False, quoting_style="none")
    with path.open("wb") as fh:
        fh.write((",".join(trajectory_columns(res)) + "\n").encode())
        for k0 in range(0, len(res.t_s), CSV_CHUNK_STEPS):
            pa_csv.write_csv(trajectory_arrow(res, k0, k0 + CSV_CHUNK_STEPS), fh, options)


def write_scenario_toml(scenario, path: Path) -> None:
    """The scenario as a scenario file: every key, the command line's overrides included, so
    that running the file gives the same run. A vehicle file or a plug-in file given by a
    relative path (a scenario built in Python names them relative to the working folder, where
    the run found them) is written absolute, so that the file finds them from its own folder."""
    import tomli_w

    from medusa_sim.sim.plugins import resolve

    table = scenario.to_table()
    if isinstance(table.get("vehicle"), str):
        table["vehicle"] = str(Path(table["vehicle"]).expanduser().resolve())
    for auv in table.get("auv", []):
        auv["law"] = resolve(auv["law"], None)
    if isinstance(table.get("controller"), dict):
        table["controller"]["spec"] = resolve(table["controller"]["spec"], None)
    header = (f"# The scenario {scenario.name!r} as run, every key (each described by\n"
              "# `python -m medusa_sim.sim.config --reference FILE.md`).\n"
              "# `medusa-sim run THIS_FILE` runs it again, with the same seed.\n")
    path.write_text(header + tomli_w.dumps(table))


#: The run folder's format, in metrics.json's ``run_format``: :func:`load_run` reads folders of
#: this format and older (a folder without the key is of format 1).
RUN_FORMAT = 1


def write_run(res: RunResult, out_dir: str | os.PathLike, rrd: bool = True,
              metrics: dict | None = None, video: dict | bool | None = None) -> list[Path]:
    """run.rrd, metrics.json, trajectory.csv, summary.png, scenario.json (what ``video DIR``
    draws) and scenario.toml (the scenario as run: ``medusa-sim run DIR/scenario.toml`` runs it
    again) of a run, and video.mp4 if ``video`` is given: a new folder, all or nothing
    (:func:`staged_folder`); :func:`load_run` reads it back.

    Args:
        res: the run.
        out_dir: the output folder (replaced whole).
        rrd: write the Rerun log.
        metrics: the run's :func:`medusa_sim.output.metrics.compute`, if the caller has it.
        video: True (the default options), options of :func:`medusa_sim.output.video.render`,
            or None / False for no video.

    Returns:
        The paths written.
    """
    from medusa_sim.output.compare import summary_figure
    from medusa_sim.output.rerun_log import write_rrd
    from medusa_sim.output.video import render, video_data, write_scenario_json

    m = metrics if metrics is not None else compute(res)
    video = {} if video is True else (None if video is False else video)
    drawn = video_data(res)
    writers: dict[str, Callable[[Path], None]] = {
        "metrics.json": lambda p: write_metrics({"run_format": RUN_FORMAT, **m}, p),
        "trajectory.csv": lambda p: write_trajectory(res, p),
        "summary.png": lambda p: summary_figure(res, p),
        "scenario.json": lambda p: write_scenario_json(drawn, p),
        "scenario.toml": lambda p: write_scenario_toml(res.scenario, p),
    }
    if rrd:
        writers["run.rrd"] = lambda p: write_rrd(res, p)
    if video is not None:
        writers["video.mp4"] = lambda p: render(drawn, p, **video)
    with staged_folder(out_dir) as stage:
        names = write_files(stage, writers)
    return [Path(out_dir) / name for name in names]


def load_run(run_dir: str | os.PathLike) -> RunResult:
    """A run folder (:func:`write_run`, ``medusa-sim run``) read back as a :class:`RunResult`.

    What the folder stores comes back bit for bit: the times, poses, body velocities over ground,
    thrusts, gamma, the surge and yaw-rate commands and the telemetry channels (trajectory.csv,
    written in the shortest form that reads back exactly), the scenario (scenario.toml), the mode,
    the controller and the wall time (metrics.json). What it does not store is NaN (the yaw-rate
    references, the current, the velocities through the water, the power, the heading commands;
    ``saturated`` False), and of the controller's telemetry only ``gamma`` is kept: the run's
    metrics are metrics.json's, not :func:`medusa_sim.output.metrics.compute` of this result.

    Args:
        run_dir: the run folder.

    Returns:
        The run.

    Raises:
        ConfigError: the folder is not a run folder (a file missing or malformed) or is of a
            newer format than this medusa-sim reads, naming the folder and the file.
    """
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    from medusa_sim.files import read_json
    from medusa_sim.output.metrics import TRAJECTORY_COLUMNS
    from medusa_sim.sim.config import load_file
    from medusa_sim.sim.loop import Mode

    d = Path(run_dir)
    if not d.is_dir():
        raise ConfigError(f"{d}: not a run folder (no such folder)")
    missing = [name for name in ("metrics.json", "trajectory.csv", "scenario.toml") if not (d / name).is_file()]
    if missing:
        raise ConfigError(f"{d}: not a run folder (no {', '.join(missing)}; `medusa-sim run` and write_run make one)")
    metrics = read_json(d / "metrics.json", "the run's metrics")
    if not isinstance(metrics, dict) or not {"mode", "controller", "run"} <= set(metrics):
        raise ConfigError(f"{d}/metrics.json: not a run's metrics (no mode, controller and run)")
    fmt = metrics.get("run_format", 1)
    if not isinstance(fmt, int) or fmt > RUN_FORMAT:
        raise ConfigError(f"{d}: a run folder of format {fmt!r}, newer than this medusa-sim reads (up to "
                          f"{RUN_FORMAT}); upgrade medusa-sim to read it")
    scenario = load_file(d / "scenario.toml")
    mode = Mode.parse(metrics["mode"])
    vehicles = scenario.formation.vehicles()
    names = [v.name for v in vehicles]
    n = len(names)
    try:
        header = (d / "trajectory.csv").open().readline().strip().split(",")
        channels = header[len(TRAJECTORY_COLUMNS):]
        if tuple(header[:len(TRAJECTORY_COLUMNS)]) != TRAJECTORY_COLUMNS:
            raise ValueError(f"its columns {header[:len(TRAJECTORY_COLUMNS)]} are not {list(TRAJECTORY_COLUMNS)}")
        types = {c: pa.float64() for c in header} | {"vehicle": pa.string()}
        table = pa_csv.read_csv(d / "trajectory.csv", convert_options=pa_csv.ConvertOptions(column_types=types))
    except (OSError, UnicodeDecodeError, ValueError, pa.ArrowException) as exc:
        raise ConfigError(f"{d}/trajectory.csv: not a run's trajectory ({exc})") from None
    if table.num_rows % max(n, 1) or table.column("vehicle").to_pylist() != names * (table.num_rows // max(n, 1)):
        raise ConfigError(f"{d}/trajectory.csv: its rows are not those of the vehicles {names} of scenario.toml, "
                          "one per vehicle and control step")

    def column(name: str) -> np.ndarray:
        return table.column(name).to_numpy(zero_copy_only=False).astype(float).reshape(-1, n)

    k = table.num_rows // n
    nan = np.full((k, n), np.nan)
    units = {c: (metrics.get("telemetry", {}).get(c) or {}).get("unit", "") for c in channels}
    gamma = column("gamma")
    setup = scenario.formation
    return RunResult(
        scenario, mode, vehicles, setup.auv_paths() + (None,) * len(setup.asv), column("t_s")[:, 0].copy(),
        pose_ned=np.stack([column(c) for c in ("x_m", "y_m", "psi_rad")], axis=2),
        yaw_rate_ref_radps=nan.copy(), current_ned=np.full((k, 2), np.nan), nu_r_body=np.full((k, n, 3), np.nan),
        nu_body=np.stack([column(c) for c in ("u_mps", "v_mps", "r_radps")], axis=2),
        thrust_n=np.stack([column(c) for c in ("thrust_port_n", "thrust_stbd_n")], axis=2),
        saturated=np.zeros((k, n), dtype=bool), power_w=nan.copy(), surge_cmd_mps=column("surge_cmd_mps"),
        yaw_rate_cmd_radps=column("yaw_rate_cmd_radps"), heading_cmd_rad=nan.copy(),
        control=ControlRecord(gamma=gamma if np.isfinite(gamma).any() else None),
        wall_s=float(metrics["run"].get("wall_s", math.nan)), controller=str(metrics["controller"]),
        channels={c: column(c) for c in channels}, channel_units=units)
