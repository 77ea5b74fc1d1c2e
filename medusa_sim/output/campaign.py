"""Campaigns: a parameter grid times a range of seeds, thousands of runs, on the local cores or Ray.

A campaign's points are a sweep's grid (``--param NAME=V1,V2,...``, the keys of a scenario file;
:mod:`medusa_sim.output.sweep`) times its seeds (``--seeds A:B``: seeds A to B-1), each run with
the command line's overrides (duration, current, loss, delay, faults, ...). Every grid point's
scenario is built, and so checked, before anything runs; a seed only changes the draws.

Each point runs in a worker (:func:`run_point`): a local process pool by default, or Ray tasks on
a cluster (``executor="ray"``). A point that raises, or that runs past its timeout, is a row
with its error. Rows stream to ``DIR/runs/part-NNNNN.parquet`` as they finish (a part every
:data:`FLUSH_S` seconds or :data:`FLUSH_ROWS` rows, each written to a temporary name and renamed,
so a part is whole or absent), so a campaign that is interrupted or killed keeps what it
finished, and ``resume`` runs only the points without a row (``retry_failed``: and those whose
run failed or timed out, the new row replacing the old). The definition is in
``DIR/campaign.json``; resuming checks that it is the same campaign (the timeout may change).

When the campaign ends (or is interrupted), ``DIR/campaign.parquet`` holds every row in point
order, and ``campaign.md`` / ``campaign.png`` summarise it (:mod:`medusa_sim.output.campaign_report`).

One row per run: ``point`` (its index in grid order), ``key`` (its parameters and seed as JSON),
``param.NAME`` per parameter, ``seed``, ``status`` (ok, failed, timeout), ``error``, ``verdict``
(the worst vehicle's), ``wall_s``, the worst vehicle's, network's and filter's headline figures
(:data:`HEADLINES`), and every metric of ``metrics.json`` flattened to dotted names
(``vehicles.auv0.cross_track_rms_last_quarter_m``); lists are JSON text. Everything but
``wall_s``, ``run.wall_s`` and ``run.realtime_factor`` (:data:`WALL_CLOCK_COLUMNS`) depends only
on the point, never on the executor or the order in which points finish.
"""

from __future__ import annotations

import json
import math
import os
import time
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from medusa_sim.errors import ConfigError, MedusaSimError
from medusa_sim.files import read_json
from medusa_sim.sim.scenario import Scenario
from medusa_sim.vehicle.execution import BackgroundThread, ExecutionFactory, InThread

#: A part file is written at least this often while runs finish [s] ...
FLUSH_S = 5.0
#: ... or when this many rows wait.
FLUSH_ROWS = 64
#: Columns that measure the machine, not the run (they differ between executors and repeats).
WALL_CLOCK_COLUMNS = ("wall_s", "run.wall_s", "run.realtime_factor")
#: Headline figures of a row: the worst vehicle's cross-track RMS, the worst network's
#: coordination error and the worst filter's mean position error over the last half.
HEADLINES = {
    "cross_track_rms_last_quarter_m": ("vehicles", "cross_track_rms_last_quarter_m"),
    "coordination_error_final": ("networks", "coordination_error_final"),
    "filter_error_mean_last_half_m": ("filters", "position_error_mean_last_half_m"),
}
EXECUTORS = ("local", "ray")


@dataclass(frozen=True)
class Campaign:
    """What a campaign runs: its definition (``campaign.json``) and its points' scenarios.

    Attributes:
        scenario: the registry name or scenario file it started from.
        mode: "kinematic" or "dynamic".
        params: {name: values} of the grid, in grid order (the first varies slowest).
        seeds: the seeds, in order (every grid point runs each).
        options: the command line's overrides, as given (part of the definition).
        timeout_s: a run's wall-time limit [s] (None: none).
        grid: [(parameter values, scenario)] from :func:`medusa_sim.output.sweep.grid_scenarios`.
        scenario_sha256: the scenario file's digest (None for a registry scenario), so that a
            resume after the file changed is refused.
        plugins: the plug-ins its runs use, by spec, each with its file's SHA-256
            (:meth:`Scenario.plugin_origins`), so that a resume after one changed is refused.
    """

    scenario: str
    mode: str
    params: dict[str, list[Any]]
    seeds: list[int]
    options: dict[str, Any] = field(default_factory=dict)
    timeout_s: float | None = None
    grid: list[tuple[dict, Scenario]] = field(default_factory=list, repr=False, compare=False)
    scenario_sha256: str | None = None
    plugins: dict[str, dict] = field(default_factory=dict)

    @property
    def definition(self) -> dict[str, Any]:
        """The JSON-able definition (what ``resume`` compares)."""
        d = asdict(self)
        d.pop("grid")
        return d

    def points(self) -> Iterator[tuple[int, str, dict, int, Scenario]]:
        """(index, key, parameter values, seed, scenario) of every point, in grid order."""
        index = 0
        for values, scenario in self.grid:
            for seed in self.seeds:
                key = json.dumps({**values, "seed": seed}, sort_keys=True)
                yield index, key, values, seed, scenario
                index += 1

    @property
    def size(self) -> int:
        """Number of points."""
        return len(self.grid) * len(self.seeds)


#: Seeds are below this: the results table (Parquet) stores them as signed 64-bit integers.
SEED_LIMIT = 2**63
#: The most seeds one --seeds gives (checked before they are listed: 0:10**12 would fill the memory).
MAX_SEEDS = 1_000_000


def parse_seeds(text: str) -> list[int]:
    """``A:B`` -> seeds A to B-1; ``S`` -> [S]; ``A,B,C`` -> those.

    Raises:
        ConfigError: not that form, a seed outside 0 <= seed < 2**63, more than MAX_SEEDS seeds,
            a repeated seed or an empty range.
    """
    try:
        if ":" in text:
            start, _, stop = text.partition(":")
            seeds = range(int(start), int(stop))
        else:
            seeds = [int(s) for s in text.split(",")]
    except ValueError:
        raise ConfigError(f"--seeds {text!r}: expected A:B (seeds A to B-1), e.g. 0:100, or a list 1,5,9") from None
    count = max(0, seeds.stop - seeds.start) if isinstance(seeds, range) else len(seeds)  # len() overflows
    if count > MAX_SEEDS:
        raise ConfigError(f"--seeds {text!r}: {count} seeds, at most {MAX_SEEDS}")
    if seeds and (min(seeds) < 0 or max(seeds) >= SEED_LIMIT):
        raise ConfigError(f"--seeds {text!r}: seeds are 0 <= seed < 2**63 (the results table stores them as "
                          "64-bit integers)")
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds {text!r}: need at least one seed, all >= 0 and distinct")
    return list(seeds)


class PointTimeoutError(MedusaSimError):
    """A run went past its campaign's timeout."""


class _Deadline:
    """A progress hook (``update(t_s)``, called every control step) that stops a run at a wall time."""

    def __init__(self, timeout_s: float | None) -> None:
        self.timeout_s = timeout_s
        self.end = math.inf if timeout_s is None else time.perf_counter() + timeout_s

    def update(self, t_s: float) -> None:
        if time.perf_counter() > self.end:
            raise PointTimeoutError(f"run stopped at t = {t_s:.1f} s: past the campaign's {self.timeout_s:g} s timeout")


def flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    """Nested metrics as dotted names; lists as JSON text (a Parquet cell holds a scalar)."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out |= flatten(v, name + ".")
        elif isinstance(v, (list, tuple)):
            out[name] = json.dumps(v)
        else:
            out[name] = v
    return out


def _headlines(metrics: dict) -> dict[str, float | None]:
    """The worst figure of each kind over the vehicles, networks and filters that have it."""
    from medusa_sim.output.sweep import worst_of

    return {name: worst_of(metrics, group, key) for name, (group, key) in HEADLINES.items()}


def run_point(task: tuple[int, str, dict, int, Scenario, str, float | None],
              figures: Callable[[Any, dict], dict[str, Any]] | None = None,
              execution: ExecutionFactory = BackgroundThread) -> dict[str, Any]:
    """Run one point and return its row (never raises for the run's own failure).

    Args:
        task: (index, key, parameter values, seed, scenario, mode, timeout [s] or None).
        figures: a module-level function (it travels to the workers) of the run's
            :class:`RunResult` and its metrics that returns more columns for the row (the
            benchmark's own figures); it raising fails the row as the run raising does.
        execution: where the plant's periods run (``InThread`` in a worker that has one core:
            the physics thread would take a second core from the next worker).

    Returns:
        The row (module docstring).
    """
    from medusa_sim.output.metrics import compute
    from medusa_sim.output.sweep import worst_verdict
    from medusa_sim.sim.config import apply_overrides
    from medusa_sim.sim.scenario import simulate, with_fault_free_plan

    index, key, values, seed, scenario, mode, timeout_s = task
    row: dict[str, Any] = {"point": index, "key": key, **{f"param.{k}": _cell(v) for k, v in values.items()},
                           "seed": seed, "status": "ok", "error": None, "verdict": None}
    wall = time.perf_counter()
    deadline = _Deadline(timeout_s)
    try:
        res = simulate(apply_overrides(scenario, seed=seed), mode, progress=deadline, execution=execution)
        res = with_fault_free_plan(res, progress=deadline, execution=execution)  # a faulty run's plan, as run's
        metrics = compute(res)
        extra = {} if figures is None else figures(res, metrics)
    except PointTimeoutError as exc:
        row |= {"status": "timeout", "error": str(exc)}
    except Exception as exc:  # a failed run is a row with its reason, not a lost campaign
        row |= {"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                "trace": traceback.format_exc(limit=4)}
    else:
        row["verdict"] = worst_verdict([v["verdict"] for v in metrics["vehicles"].values()])
        row |= _headlines(metrics) | flatten(metrics) | extra
    row["wall_s"] = time.perf_counter() - wall
    return row


def run_point_on_one_core(task: tuple, figures: Callable | None = None) -> dict[str, Any]:
    """:func:`run_point` in a worker that has one core (a Ray task's ``num_cpus=1``, a pool's
    process): the plant steps in the run's own thread."""
    return run_point(task, figures, execution=InThread)


def _cell(value: Any) -> Any:
    """A parameter value as a Parquet cell (arrays and tables as JSON text)."""
    return json.dumps(value) if isinstance(value, (list, dict)) else value


# ----------------------------------------------------------------------------------------------
# the results folder
def runs_folder(out_dir: Path) -> Path:
    """Where the part files are."""
    return out_dir / "runs"


def read_rows(out_dir: Path) -> list[dict[str, Any]]:
    """The rows the part files hold, one per point: a point run again (``retry_failed``) is
    its latest row (parts are numbered in the order they were written)."""
    import pyarrow.parquet as pq

    latest: dict[str, dict[str, Any]] = {}
    for part in sorted(runs_folder(out_dir).glob("part-*.parquet")):
        for row in pq.read_table(part).to_pylist():
            latest[row["key"]] = row
    return list(latest.values())


class PartWriter:
    """Buffers finished rows and writes them as numbered Parquet parts (each whole or absent)."""

    def __init__(self, out_dir: Path) -> None:
        self.folder = runs_folder(out_dir)
        self.folder.mkdir(parents=True, exist_ok=True)
        taken = [int(p.stem.split("-")[1]) for p in self.folder.glob("part-*.parquet")]
        self.next = max(taken, default=-1) + 1
        self.buffer: list[dict[str, Any]] = []
        self.last = time.monotonic()

    def add(self, row: dict[str, Any] | None) -> None:
        """Keep a row (None: none, a tick); write a part when enough wait or enough time passed."""
        if row is not None:
            self.buffer.append(row)
        if len(self.buffer) >= FLUSH_ROWS or time.monotonic() - self.last >= FLUSH_S:
            self.flush()

    def flush(self) -> None:
        """Write what waits as one part (temporary name, then rename)."""
        import pyarrow.parquet as pq

        self.last = time.monotonic()
        if not self.buffer:
            return
        path = self.folder / f"part-{self.next:05d}.parquet"
        tmp = path.with_suffix(".tmp")
        pq.write_table(_arrow(self.buffer), tmp)
        os.replace(tmp, path)
        self.next += 1
        self.buffer = []


def write_table(rows: list[dict[str, Any]], path: Path) -> None:
    """All rows as one Parquet table in point order (columns: the union over the rows)."""
    import pyarrow.parquet as pq

    tmp = path.with_suffix(".tmp")
    pq.write_table(_arrow(sorted(rows, key=lambda r: r["point"])), tmp)
    os.replace(tmp, path)


def _arrow(rows: list[dict[str, Any]]):
    """Rows as an Arrow table whose columns are the union of their keys (a failed run's row
    lacks the metrics; pyarrow would take the first row's keys as the schema)."""
    import pyarrow as pa

    columns = list(dict.fromkeys(k for r in rows for k in r))
    return pa.table({c: _column([r.get(c) for r in rows]) for c in columns})


def _column(values: list[Any]) -> list[Any]:
    """A column's cells as one Arrow type: numbers (ints and floats together are floats), or, when
    the kinds are mixed (a parameter swept over ``false,0.3``, say), every cell as JSON text."""
    kinds = {type(v) for v in values if v is not None}
    if len(kinds) <= 1 or kinds <= {int, float}:
        return values
    return [None if v is None else json.dumps(v) for v in values]


#: Definition fields a resume may change: they decide whether a run finishes, not what it gives.
RESUME_MAY_CHANGE = ("timeout_s",)


def prepare_folder(campaign: Campaign, out_dir: str | os.PathLike, resume: bool,
                   retry_failed: bool = False) -> tuple[Path, set[str]]:
    """Check the output folder and return it with the keys of the points already finished
    (``retry_failed``: only those that finished ok, so failed and timed-out points run again).

    Raises:
        ConfigError: a new campaign into a folder that holds files, a resume of a folder that
            holds no campaign, or of a different one (naming what differs).
    """
    out = Path(out_dir)
    definition_file = out / "campaign.json"
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: is a file, not a folder")
    if not resume:
        if out.exists() and any(out.iterdir()):
            what = "a campaign; add --resume to finish it" if definition_file.exists() else "files"
            raise ConfigError(f"--out {out}: already holds {what} (or choose an empty folder)")
        out.mkdir(parents=True, exist_ok=True)
        tmp = definition_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(campaign.definition, indent=2, default=str) + "\n")
        os.replace(tmp, definition_file)
        return out, set()
    if not definition_file.exists():
        raise ConfigError(f"--resume: {out} holds no campaign (no campaign.json)")
    saved = read_json(definition_file, "a campaign's definition")
    current = json.loads(json.dumps(campaign.definition, default=str))
    differ = sorted(k for k in set(saved) | set(current)  # as text: 0 and 0.0 are different points
                    if k not in RESUME_MAY_CHANGE
                    and json.dumps(saved.get(k), sort_keys=True) != json.dumps(current.get(k), sort_keys=True))
    if differ:
        raise ConfigError(f"--resume: {out} holds a different campaign ({', '.join(differ)} differ: "
                          f"{', '.join(f'{k}={saved.get(k)!r}' for k in differ)})")
    keys = {key for _, key, *_ in campaign.points()}
    return out, {r["key"] for r in read_rows(out) if not (retry_failed and r["status"] != "ok")} & keys


# ----------------------------------------------------------------------------------------------
# executors: each yields finished rows, and None at least every FLUSH_S (so that rows waiting in
# the writer's buffer reach a part file while a long run goes on)
class WorkerLostError(MedusaSimError):
    """Worker processes died (killed, out of memory, a crash in native code): their runs have no row."""


def _local(tasks: list[tuple], jobs: int, lost: list[int], figures: Callable | None = None
           ) -> Iterator[dict[str, Any] | None]:
    """Rows as they finish, from a pool of ``jobs`` processes (in this process for one job); the
    points whose worker died go to ``lost``."""
    if jobs <= 1:
        for t in tasks:
            yield run_point(t, figures)
        return
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    from medusa_sim.vehicle.workers import pool_worker

    pool = ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), initializer=pool_worker, initargs=(os.getpid(),))
    try:
        pending = {pool.submit(run_point_on_one_core, t, figures): t[0] for t in tasks}
        while pending:
            done, _ = wait(pending, timeout=FLUSH_S, return_when=FIRST_COMPLETED)
            for f in done:
                point = pending.pop(f)
                try:
                    yield f.result()
                except Exception:  # the worker died (BrokenProcessPool): no row, resume reruns it
                    lost.append(point)
            if not done:
                yield None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _ray(tasks: list[tuple], jobs: int, lost: list[int], figures: Callable | None = None
         ) -> Iterator[dict[str, Any] | None]:
    """Rows as they finish, from Ray tasks on the connected cluster (at most twice its CPUs in
    flight); the points whose worker died go to ``lost``."""
    import ray

    remote = ray.remote(num_cpus=1, max_retries=0)(run_point_on_one_core)
    in_flight = max(2 * int(ray.cluster_resources().get("CPU", jobs)), 1)
    queue, pending = list(reversed(tasks)), {}
    try:
        while queue or pending:
            while queue and len(pending) < in_flight:
                task = queue.pop()
                pending[remote.remote(task, figures)] = task[0]
            done, _ = ray.wait(list(pending), num_returns=1, timeout=FLUSH_S)
            for ref in done:
                point = pending.pop(ref)
                try:
                    yield ray.get(ref)
                except Exception:  # a worker crash (run_point itself never raises)
                    lost.append(point)
            if not done:
                yield None
    finally:
        for ref in pending:  # interrupted: stop what still runs
            ray.cancel(ref, force=True)


@contextmanager
def _ray_session(jobs: int, address: str | None) -> Iterator[None]:
    """Connected to a Ray cluster for the block (a local one without ``address``). A cluster
    started here is shut down after it, its processes ended if this one dies first
    (:func:`_start_reaper`), and the environment variables Ray set are taken back.

    Raises:
        ConfigError: Ray is not installed, or the cluster cannot be reached.
    """
    environment = dict(os.environ)  # Ray's import and init set variables (PYTHONBREAKPOINT: Ray's debugger)
    try:
        import ray
    except ImportError:
        raise ConfigError("--executor ray: Ray is not installed (pip install 'medusa-sim[cluster]')") from None
    started = not ray.is_initialized()
    reaper = _start_reaper() if started and address is None else None
    try:
        if started:
            try:
                if address is None:
                    ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False)
                else:
                    ray.init(address=address, log_to_driver=False)
            except Exception as exc:  # ConnectionError, a bad address, a version mismatch ...
                raise ConfigError(f"--executor ray{'' if address is None else f' --address {address}'}: "
                                  f"cannot start or reach the cluster: {exc}") from None
            if reaper is not None:
                reaper.stdin.write(b"\n")  # Ray's processes are up: look at them now
                reaper.stdin.flush()
        try:
            yield
        finally:
            if started:
                ray.shutdown()
    finally:
        if reaper is not None:
            reaper.stdin.close()  # Ray is shut down: the watchdog exits, killing nothing
            reaper.wait()
        if started:  # the process's environment as it was (a breakpoint() would have gone to Ray's debugger)
            for name in set(os.environ) - set(environment):
                del os.environ[name]
            os.environ.update(environment)


def _start_reaper():
    """The watchdog that ends the local cluster's processes if this process dies before it shuts
    the cluster down (:mod:`medusa_sim.output.reaper`: Ray's agents outlive a killed driver); a
    Popen whose stdin this process holds, or None where there is no /proc to watch."""
    if not os.path.isdir("/proc/self"):
        return None
    import subprocess
    import sys

    from medusa_sim.output import reaper

    return subprocess.Popen([sys.executable, "-I", reaper.__file__, str(os.getpid())], stdin=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def execute(campaign: Campaign, out_dir: str | os.PathLike, *, executor: str = "local", jobs: int | None = None,
            address: str | None = None, resume: bool = False, retry_failed: bool = False,
            progress=None, figures: Callable[[Any, dict], dict[str, Any]] | None = None
            ) -> tuple[list[dict[str, Any]], list[Path]]:
    """Run the points without a row, streaming rows to the folder; then write the table and summary.

    Args:
        campaign: what to run.
        out_dir: the campaign's folder.
        executor: "local" (a process pool) or "ray".
        jobs: local worker processes, or the CPUs of a local Ray cluster (default: this machine's).
        address: an existing Ray cluster's address (None: start a local one).
        resume: continue the campaign in out_dir.
        retry_failed: with ``resume``, run the failed and timed-out points again too (their new
            rows replace the old; the timeout may be changed for it).
        progress: a bar (``update(n)``, ``step()``) over the points, or None.
        figures: more columns per row from each run (:func:`run_point`).

    Returns:
        (every row in point order, the files written: campaign.parquet, campaign.md, campaign.png).

    Raises:
        ConfigError: a bad executor or jobs, an unreachable Ray cluster, another process
            writing the folder (:func:`medusa_sim.output.folders.exclusive`: two resumes of one
            campaign would run its points twice), or the folder checks of
            :func:`prepare_folder` (all before anything is written).
        WorkerLostError: worker processes died; the other rows are written.
        KeyboardInterrupt, Interrupted: SIGINT or SIGTERM, after the finished rows are written
            (table and summary included).
    """
    from medusa_sim.output.outputs import sigterm_raises

    if executor not in EXECUTORS:
        raise ConfigError(f"--executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    if jobs is None:
        jobs = os.cpu_count() or 1
    if jobs < 1:
        raise ConfigError(f"--jobs {jobs}: need at least 1")
    for values, scenario in campaign.grid:  # a plug-in that cannot take a point's arguments: before any run
        try:
            scenario.check_plugins()
        except ConfigError as exc:
            raise ConfigError(f"campaign point {values}: {exc}") from None
    from medusa_sim.output.folders import exclusive

    with exclusive(out_dir), _ray_session(jobs, address) if executor == "ray" else nullcontext():
        out, finished = prepare_folder(campaign, out_dir, resume, retry_failed)
        tasks = [(i, key, values, seed, sc, campaign.mode, campaign.timeout_s)
                 for i, key, values, seed, sc in campaign.points() if key not in finished]
        writer, lost = PartWriter(out), []
        if progress is not None:
            progress.update(campaign.size - len(tasks))
        with sigterm_raises():
            try:
                source = [] if not tasks else (_local if executor == "local" else _ray)(tasks, jobs, lost, figures)
                for row in source:
                    writer.add(row)
                    if row is not None and progress is not None:
                        progress.step()
            finally:
                writer.flush()
                rows = read_rows(out)
                paths = _summarise(campaign, rows, out)
    if lost:
        raise WorkerLostError(f"campaign: {len(lost)} run(s) lost with their worker process (killed, out of memory "
                              f"or a native crash), e.g. point {sorted(lost)[0]}; the {len(rows)} finished are in "
                              f"{out} (--resume runs the rest)")
    return sorted(rows, key=lambda r: r["point"]), paths


def _summarise(campaign: Campaign, rows: list[dict[str, Any]], out: Path) -> list[Path]:
    from medusa_sim.output.campaign_report import write_summary

    if not rows:
        return []
    table = out / "campaign.parquet"
    write_table(rows, table)
    return [table, *write_summary(campaign, rows, out)]
