"""Whether a survey's localisation holds over many seeds: every EKF and CKF within
``MEAN_LIMIT_M`` on average over the run's second half, and none lost (error above
``medusa_sim.output.verdict.LOST_M``) after the first ``metrics.LOST_AFTER_S`` seconds.

    python -m medusa_sim.tools.survey_check [--scenario survey|FILE] [--seeds 0-9] [--mode dynamic]

Runs the seeds (at most ``--workers`` at a time, one process each), prints one row per seed and
filter (mean error over the last half, maximum after ``LOST_AFTER_S``, time lost after it) and
exits 1 when any filter of any seed fails, 0 when all pass (2 for a bad argument).
docs/survey-example.md shows the table of the example and of the registered scenario.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from medusa_sim.vehicle.execution import BackgroundThread, ExecutionFactory, InThread

#: The criterion's bound on each filter's mean position error over the run's second half [m]
#: (the survey example's acceptance: well below the 5 m at which a filter counts as lost).
MEAN_LIMIT_M = 1.0


@dataclass(frozen=True)
class FilterRow:
    """One filter of one seed's run.

    Attributes:
        seed: the run's seed.
        name: "ekf/auv0", "ckf/auv1", ...
        mean_last_half_m: mean position error over the second half [m].
        max_after_m: largest position error after ``metrics.LOST_AFTER_S`` [m].
        lost_after_s: time with the error above ``LOST_M`` after ``metrics.LOST_AFTER_S`` [s].
        min_crossing_deg: the smallest angle at which the ranging trackers' range lines cross
            at the filter's AUV after ``metrics.LOST_AFTER_S`` (:func:`crossing_sines`; 0 with
            one tracker) [deg].
    """

    seed: int
    name: str
    mean_last_half_m: float
    max_after_m: float
    lost_after_s: float
    min_crossing_deg: float

    @property
    def passes(self) -> bool:
        """Within the criterion: mean below MEAN_LIMIT_M and never lost after the approach."""
        return self.mean_last_half_m < MEAN_LIMIT_M and self.lost_after_s == 0.0


def parse_seeds(text: str) -> list[int]:
    """``A-B`` -> seeds A to B (both included); ``A:B``, ``S`` or ``A,B,C`` as the campaign's
    --seeds (:func:`medusa_sim.output.campaign.parse_seeds`).

    Raises:
        ConfigError: not one of those forms.
    """
    from medusa_sim.output.campaign import parse_seeds as campaign_seeds

    first, dash, last = text.partition("-")
    if dash and first.isdigit() and last.isdigit():
        return campaign_seeds(f"{int(first)}:{int(last) + 1}")
    return campaign_seeds(text)


def crossing_sines(res) -> np.ndarray:
    """(K, Na) |sine| of the angle between the range lines (the bearings) from the ranging ASVs
    to each AUV, the best pair's where more than two range: 1 when they cross at right angles,
    0 when the AUV lies on the line through two trackers (between them the ranges fix nothing
    across that line, and the fix and its mirror image across it merge), and 0 throughout with
    one tracker. A two-range fix's position error grows as 1 / sine.

    Args:
        res: a run (``medusa_sim.sim.loop.RunResult``) with ranges.
    """
    from controllers.interface import Role

    auv = [j for j, v in enumerate(res.vehicles) if v.role is Role.AUV]
    asv = [j for j, v in enumerate(res.vehicles) if v.role is Role.ASV]
    trackers = [asv[i] for i in res.scenario.sensors.ranging_asvs]
    xy = res.pose_ned[:, :, :2]
    best = np.zeros((len(res.t_s), len(auv)))
    for a in range(len(trackers)):
        for b in range(a + 1, len(trackers)):
            ua, ub = (xy[:, auv] - xy[:, [trackers[k]]] for k in (a, b))
            cross = ua[..., 0] * ub[..., 1] - ua[..., 1] * ub[..., 0]
            norms = np.maximum(np.linalg.norm(ua, axis=2) * np.linalg.norm(ub, axis=2), 1e-12)
            best = np.maximum(best, np.abs(cross) / norms)
    return best


def run_seed(scenario: str, seed: int, mode: str, duration_s: float | None = None,
             execution: ExecutionFactory = BackgroundThread) -> list[FilterRow]:
    """One run of ``scenario`` (a registry name or a .toml file) with ``seed``: its filters' rows.

    Args:
        scenario: registry name or scenario file.
        seed: the run's seed.
        mode: "dynamic" or "kinematic".
        duration_s: a shorter (or longer) run than the scenario's (None: its own).
        execution: where the plant's periods run (``InThread`` in a pool's worker, which has one
            core).
    """
    from medusa_sim.sim.config import load
    from medusa_sim.sim.scenario import simulate

    sc = load(scenario).with_overrides(seed=seed)
    if duration_s is not None:
        sc = sc.with_overrides(duration_s=duration_s)
    return filter_rows(simulate(sc, mode, execution=execution), seed)


def filter_rows(res, seed: int) -> list[FilterRow]:
    """The filters' rows of a finished run (:func:`run_seed` without the run).

    Args:
        res: the run (a ``RunResult``).
        seed: its seed, for the rows.
    """
    from medusa_sim.output.metrics import LOST_AFTER_S, compute, filter_errors

    figures = compute(res)["filters"]
    after = res.t_s >= LOST_AFTER_S
    sines = crossing_sines(res)[after]
    rows = []
    for kind in ("ekf", "ckf"):
        errors = filter_errors(res, kind)
        if errors is None:
            continue
        for i, name in enumerate(n for n in figures if n.startswith(f"{kind}/")):
            m = figures[name]
            rows.append(FilterRow(seed, name, float(m["position_error_mean_last_half_m"]),
                                  float(np.max(errors[after, i])) if after.any() else math.nan,
                                  float(m["lost_after_200s_s"]),
                                  math.degrees(math.asin(min(1.0, float(sines[:, i].min())))) if after.any()
                                  else math.nan))
    return rows


def _run_job(job: tuple[str, int, str, float | None]) -> list[FilterRow]:
    """A pool worker's run (one core: the plant steps in the worker's own thread)."""
    return run_seed(*job, execution=InThread)


def check(scenario: str, seeds: Sequence[int], mode: str = "dynamic", workers: int = 2,
          duration_s: float | None = None) -> list[FilterRow]:
    """Every seed's filter rows, in seed order (``workers`` processes; 1 runs them here)."""
    jobs = [(scenario, s, mode, duration_s) for s in seeds]
    if workers <= 1 or len(jobs) == 1:
        return [row for job in jobs for row in run_seed(*job)]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(min(workers, len(jobs)), multiprocessing.get_context("spawn")) as pool:
        return [row for rows in pool.map(_run_job, jobs) for row in rows]


def table(rows: Sequence[FilterRow]) -> str:
    """The rows as a Markdown table, with a last line saying how many filters pass."""
    from medusa_sim.output.metrics import LOST_AFTER_S

    after = f"{LOST_AFTER_S:g} s"
    lines = [f"| seed | filter | mean error, last half [m] | max error after {after} [m] | lost after {after} [s] "
             f"| smallest crossing angle after {after} [deg] | |",
             "| ---: | --- | ---: | ---: | ---: | ---: | --- |"]
    for r in rows:
        lines.append(f"| {r.seed} | {r.name} | {r.mean_last_half_m:.2f} | {r.max_after_m:.2f} | "
                     f"{r.lost_after_s:.1f} | {r.min_crossing_deg:.0f} | {'pass' if r.passes else 'FAIL'} |")
    worst = max(rows, key=lambda r: r.mean_last_half_m)
    lines.append("")
    lines.append(f"{sum(r.passes for r in rows)} of {len(rows)} filters pass (mean < {MEAN_LIMIT_M:g} m, never "
                 f"lost after {after}); worst mean {worst.mean_last_half_m:.2f} m ({worst.name}, seed {worst.seed}), "
                 f"largest error after {after} {max(r.max_after_m for r in rows):.2f} m")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module docstring); returns the exit status."""
    from medusa_sim.errors import ConfigError

    parser = argparse.ArgumentParser(prog="python -m medusa_sim.tools.survey_check",
                                     description="run a survey over seeds and check its filters")
    parser.add_argument("--scenario", default="survey", help="registry name or scenario .toml file (default survey)")
    parser.add_argument("--seeds", default="0-9", help="A-B (both included), A:B (B excluded) or a list (default 0-9)")
    parser.add_argument("--mode", choices=("dynamic", "kinematic"), default="dynamic")
    parser.add_argument("--workers", type=int, default=2, help="runs at a time (default 2)")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="simulated time (default the "
                        "scenario's)")
    args = parser.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds)
        rows = check(args.scenario, seeds, args.mode, args.workers, args.duration)
    except ConfigError as exc:
        print(f"survey_check: {exc}", file=sys.stderr)
        return 2
    print(f"{args.scenario}, {args.mode}, seeds {args.seeds}")
    print(table(rows))
    return 0 if all(r.passes for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
