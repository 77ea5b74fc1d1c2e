"""The experiments of the command line as Python functions returning plain data.

Each is what a command does, without parsing: ``validate`` is ``medusa-sim validate``, ``sweep``
is ``medusa-sim sweep`` and ``campaign`` is ``medusa-sim campaign``, taking a
:class:`medusa_sim.Scenario` (or a registry name, or a scenario file) and the grid as a mapping of
scenario-file keys to values. They are reached from the package root::

    from medusa_sim import campaign, load_run, scenarios, simulate, sweep, validate, write_run

``validate`` returns a :class:`medusa_sim.output.compare.Validation` (the runs, metrics and loop
margins), ``sweep`` a list of :class:`SweepPoint`, ``campaign`` a :class:`CampaignResult`; each
writes the command's folder as well when given one (``out``), all or nothing, as the command does.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from medusa_sim.errors import ConfigError
from medusa_sim.output.compare import Validation
from medusa_sim.sim.scenario import Scenario


def _scenario(scenario: Scenario | str) -> Scenario:
    """A scenario: as given, or the registry scenario or scenario file it names."""
    if isinstance(scenario, Scenario):
        return scenario
    from medusa_sim.sim.config import load

    return load(str(scenario))


def validate(scenario: Scenario | str, out: str | os.PathLike | None = None) -> Validation:
    """The scenario run on both plants and judged (``medusa-sim validate``).

    Args:
        scenario: a scenario, a registry name or a scenario file.
        out: a folder to write the report into (report.html, comparison.json, ...), or None.

    Returns:
        The validation: verdicts, metrics and loop margins per mode (``explain()``,
        ``assert_verdict``, ``assert_margin_deg``).

    Raises:
        ConfigError: a bad scenario or an unwritable folder (before anything runs).
    """
    from medusa_sim.output.compare import validate as write_report
    from medusa_sim.output.compare import validation
    from medusa_sim.output.folders import exclusive

    sc = _scenario(scenario)
    if out is None:
        return validation(sc)
    with exclusive(out):  # a second writer is refused before the runs, not after
        result = validation(sc)
        write_report(sc, out, result=result)
    return result


@dataclass(frozen=True)
class SweepPoint:
    """One run of a sweep (a row of sweep.csv, with its metrics).

    Attributes:
        params: the point's parameter values, by scenario-file key.
        ok: the run finished.
        error: why it did not (None when ok).
        verdict: the worst vehicle's verdict (converged < offset < limit_cycle < diverged).
        verdicts: each vehicle's.
        cross_track_rms_last_quarter_m: the worst vehicle's cross-track RMS over the last quarter [m].
        pf_error_rms_last_quarter_m: the worst vehicle's distance to its reference point, RMS over
            the last quarter [m].
        cross_track_max_last_quarter_m: the worst vehicle's largest cross-track error over the
            last quarter [m].
        metrics: the run's metrics (metrics.json's dictionary; None when it failed).
    """

    params: dict[str, Any]
    ok: bool
    error: str | None
    verdict: str | None
    verdicts: dict[str, str | None]
    cross_track_rms_last_quarter_m: float | None
    pf_error_rms_last_quarter_m: float | None
    cross_track_max_last_quarter_m: float | None
    metrics: dict | None

    @classmethod
    def of(cls, row: dict) -> SweepPoint:
        """A point from a row of :func:`medusa_sim.output.sweep.run_grid`."""
        return cls(row["params"], row["ok"], row["error"], row.get("verdict"), row.get("verdicts") or {},
                   row.get("cross_track_rms_last_quarter_m"), row.get("pf_error_rms_last_quarter_m"),
                   row.get("cross_track_max_last_quarter_m"), row.get("metrics"))


def _params(params: Mapping[str, Iterable]):
    from medusa_sim.output.sweep import Param

    if not isinstance(params, Mapping):
        raise ConfigError(f"params = {params!r}: expected a mapping of scenario-file keys to lists of values")
    out = []
    for name, values in params.items():
        values = (values,) if isinstance(values, (str, bytes)) else tuple(values)
        if not values:
            raise ConfigError(f"params[{name!r}]: no values")
        out.append(Param(str(name), values))
    return out


def sweep(scenario: Scenario | str, params: Mapping[str, Iterable], *, mode: str = "dynamic", jobs: int = 1,
          out: str | os.PathLike | None = None, title: str | None = None) -> list[SweepPoint]:
    """One run per point of a grid over scenario-file keys (``medusa-sim sweep``).

    Args:
        scenario: the scenario the grid starts from (a scenario, a registry name or a file).
        params: {key: values}, e.g. ``{"auv[*].law_args.lookahead_m": [2, 4, 8]}``; the grid is
            their product, the first key varying slowest.
        mode: "dynamic" or "kinematic".
        jobs: worker processes (the results do not depend on it).
        out: a folder for sweep.csv, sweep.json and sweep.png, or None.
        title: the map's title (default: the scenario's name and the mode).

    Returns:
        The points, in grid order.

    Raises:
        ConfigError: a bad key or value (naming it), bad jobs, or, with ``out``, every run failed
            (nothing is then written).
    """
    from medusa_sim.output.folders import exclusive
    from medusa_sim.output.sweep import check_grid, grid_scenarios, run_grid, write_sweep

    sc = _scenario(scenario)
    swept = _params(params)
    tasks = grid_scenarios(sc, swept, f"sweep of {sc.name}")
    check_grid(tasks, mode, jobs)
    if out is None:
        return [SweepPoint.of(r) for r in run_grid(tasks, mode, jobs)]
    with exclusive(out):
        rows = run_grid(tasks, mode, jobs)
        if not any(r["ok"] for r in rows):
            raise ConfigError(f"sweep: all {len(rows)} runs failed; the first with {rows[0]['params']}: "
                              f"{rows[0]['error']}")
        write_sweep(rows, swept, out, title if title is not None else f"{sc.name} ({mode})")
    return [SweepPoint.of(r) for r in rows]


@dataclass(frozen=True)
class CampaignRun:
    """One run of a campaign (a row of campaign.parquet).

    Attributes:
        point: its index in grid order (grid point, then seed).
        params: its parameter values, by scenario-file key.
        seed: its seed.
        status: "ok", "failed" or "timeout".
        error: why it failed (None when ok).
        verdict: the worst vehicle's verdict (None when it failed).
        wall_s: the wall time it took [s].
        values: every other column: the headline figures and the metrics flattened to dotted
            names (``vehicles.auv0.cross_track_rms_last_quarter_m``).
    """

    point: int
    params: dict[str, Any]
    seed: int
    status: str
    error: str | None
    verdict: str | None
    wall_s: float
    values: dict[str, Any]

    @classmethod
    def of(cls, row: dict) -> CampaignRun:
        """A run from a row of :func:`medusa_sim.output.campaign.execute`."""
        params = {k[len("param."):]: v for k, v in row.items() if k.startswith("param.")}
        own = {"point", "key", "seed", "status", "error", "verdict", "wall_s", "trace"}
        values = {k: v for k, v in row.items() if k not in own and not k.startswith("param.")}
        return cls(int(row["point"]), params, int(row["seed"]), row["status"], row.get("error"), row.get("verdict"),
                   float(row["wall_s"]), values)


@dataclass(frozen=True)
class CampaignResult:
    """A campaign's runs and files.

    Attributes:
        runs: every run, in point order.
        files: what was written (campaign.parquet, campaign.md, campaign.png).
    """

    runs: list[CampaignRun]
    files: list[Path]

    @property
    def failed(self) -> list[CampaignRun]:
        """The runs that failed or timed out."""
        return [r for r in self.runs if r.status != "ok"]


def campaign(scenario: Scenario | str, out: str | os.PathLike, *, params: Mapping[str, Iterable] | None = None,
             seeds: Sequence[int] = range(1), mode: str = "dynamic", jobs: int | None = None,
             timeout_s: float | None = None, resume: bool = False, retry_failed: bool = False) -> CampaignResult:
    """A grid of scenario-file keys times a range of seeds, on the local cores (``medusa-sim
    campaign``); rows stream to ``out`` as runs finish, so a killed campaign keeps them and
    ``resume=True`` runs the rest.

    Args:
        scenario: the scenario the grid starts from (a scenario, a registry name or a file).
        out: the campaign's folder (campaign.json, runs/, campaign.parquet, campaign.md, campaign.png).
        params: {key: values} of the grid (None: the scenario alone).
        seeds: the seeds every point runs (``range(20)``).
        mode: "dynamic" or "kinematic".
        jobs: worker processes (None: one per core).
        timeout_s: a run's wall-time limit [s] (None: none).
        resume: finish the campaign already in ``out`` (it must be the same campaign).
        retry_failed: with ``resume``, run the failed and timed-out points again.

    Returns:
        The runs and the files written.

    Raises:
        ConfigError: a bad key, value or seed, or a folder holding another campaign.
    """
    from medusa_sim.output.campaign import SEED_LIMIT, Campaign, execute
    from medusa_sim.output.sweep import grid_scenarios
    from medusa_sim.sim.progress import Progress

    sc = _scenario(scenario)
    swept = _params(params or {})
    seeds = list(seeds)
    bad = [s for s in seeds if not isinstance(s, int) or isinstance(s, bool) or not 0 <= s < SEED_LIMIT]
    if bad or not seeds:
        raise ConfigError(f"seeds = {seeds[:5]!r}: expected integers 0 <= seed < 2^63 (e.g. range(20))")
    if any(p.name == "seed" for p in swept):
        raise ConfigError("campaign: seeds are given with seeds=, not params['seed']")
    if retry_failed and not resume:
        raise ConfigError("campaign: retry_failed goes with resume=True")
    grid = grid_scenarios(sc, swept, f"campaign of {sc.name}")
    # the scenario's digest: a resume after it changed is refused, as after a scenario file changed
    digest = hashlib.sha256(json.dumps(sc.to_table(), sort_keys=True, default=str).encode()).hexdigest()
    plugins = {origin["spec"]: origin for _, point in grid for origin in point.plugin_origins().values()}
    c = Campaign(sc.name, mode, {p.name: list(p.values) for p in swept}, seeds, {}, timeout_s, grid, digest, plugins)
    with Progress(c.size, f"campaign {sc.name} ({mode})", "runs") as bar:
        rows, files = execute(c, out, jobs=jobs, resume=resume, retry_failed=retry_failed, progress=bar)
    return CampaignResult([CampaignRun.of(r) for r in rows], files)
