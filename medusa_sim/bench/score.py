"""The benchmark's figures of a run, its failure rules, and the scores: each figure normalised
against the reference design's on the same task and seed, and the medians over seeds with their
bootstrap 95 % intervals.

Every figure is lower-is-better and is taken after the task's settling time (but the energy and
the broadcasts, over the whole run, and the mission time lost, at its end). A seed's score on a
task is the mean over the task's figures of ``min(cap, (reference + floor) / (design + floor))``:
1.0 is the reference design's own figure, 2.0 (the cap) twice as good or better, 0.5 twice as
bad. A run that failed scores 0 and carries its reason: it raised, it ran past the time limit, a
vehicle diverged, a filter was lost, or a scored figure is missing or not finite.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: The figures a run yields (the row's ``bench.NAME`` columns): name -> what it is.
FIGURES = {
    "cross_track_rms_m": "the worst AUV's RMS distance to its path after the settling time [m]",
    "cross_track_peak_m": "the worst AUV's largest distance to its path after the settling time [m]",
    "tracker_cross_track_rms_m": "the worst ASV's RMS distance to its circle in the moving frame after the "
                                 "settling time [m]",
    "auv_coordination_rms": "RMS of the AUV network's coordination error max |L_D gamma| after the settling "
                            "time [gamma units]",
    "asv_coordination_rms": "RMS of the trackers' coordination error after the settling time [gamma units]",
    "broadcasts_per_min": "every network's broadcasts over the run, per minute of run [1/min]",
    "energy_kj": "every vehicle's propulsive work over the run [kJ]",
    "navigation_error_rms_m": "the worst navigation filter's (the CKF where there is one, else the EKF) RMS "
                              "position error after the settling time [m]",
    "mission_time_lost_s": "the worst vehicle's mission time lost against the fault-free plan [s]",
}
#: Figures that read the run only when it has what they need (None otherwise).
PREFIX = "bench."
#: The failure figure: the worst filter's time lost (error above LOST_M) after the settling time [s].
FILTER_LOST = "filter_lost_after_settle_s"


def run_figures(res, metrics: dict, settle_s: dict[str, float]) -> dict[str, Any]:
    """The benchmark's columns of a run (a campaign's ``figures`` function: module level, so it
    travels to the workers; bound to the settling times with functools.partial).

    Args:
        res: the run (:class:`medusa_sim.sim.loop.RunResult`).
        metrics: its metrics.json dictionary.
        settle_s: {scenario name: the task's settling time [s]}.

    Returns:
        {``bench.NAME``: value or None} for every figure of :data:`FIGURES`, the lost filter
        time and ``bench.diverged`` (the diverged vehicles' names, comma-separated, or "").
    """
    from controllers.interface import Role
    from medusa_sim.output.metrics import cross_track_series, filter_errors, network_coordination
    from medusa_sim.output.verdict import LOST_M

    t = res.t_s
    dt = res.dt_s if len(t) > 1 else 0.0
    k0 = int(np.searchsorted(t, settle_s.get(res.scenario.name, 0.0)))
    k0 = min(k0, len(t) - 1)
    cross = cross_track_series(res, k0)
    auv = [j for j, v in enumerate(res.vehicles) if v.role is Role.AUV]
    asv = [j for j, v in enumerate(res.vehicles) if v.role is Role.ASV]

    def rms(x: np.ndarray) -> float | None:
        return _finite(np.sqrt(np.mean(x**2))) if x.size and np.isfinite(x).all() else None

    def worst(columns: list[int], of) -> float | None:
        values = [of(cross[:, j]) for j in columns if np.isfinite(cross[:, j]).any()]
        return None if not values or any(v is None for v in values) else max(values)

    out: dict[str, Any] = {
        "cross_track_rms_m": worst(auv, rms),
        "cross_track_peak_m": worst(auv, lambda c: _finite(np.max(c)) if np.isfinite(c).all() else None),
        "tracker_cross_track_rms_m": worst(asv, rms),
    }
    coordination = network_coordination(res)
    for net in ("auv", "asv"):
        eps = coordination.get(net)
        out[f"{net}_coordination_rms"] = None if eps is None else rms(eps[k0:])
    networks = metrics.get("networks", {})
    fired = sum(sum(n["broadcasts"].values()) for n in networks.values())
    minutes = (float(t[-1]) + dt) / 60.0
    out["broadcasts_per_min"] = fired / minutes if networks and minutes > 0 else None
    energy = [v["energy_j"] for v in metrics["vehicles"].values()]
    out["energy_kj"] = None if any(e is None for e in energy) else float(sum(energy)) / 1000.0
    navigation = filter_errors(res, "ckf")
    if navigation is None:
        navigation = filter_errors(res, "ekf")
    out["navigation_error_rms_m"] = (None if navigation is None else
                                     max((rms(navigation[k0:, i]) or math.inf) for i in range(navigation.shape[1])))
    lost = [0.0]
    for kind in ("ekf", "ckf"):
        e = filter_errors(res, kind)
        if e is not None:
            lost += [float(np.count_nonzero(~(e[k0:, i] <= LOST_M)) * dt) for i in range(e.shape[1])]
    lost_time = [v["mission_time_lost_s"] for v in metrics["vehicles"].values() if v["mission_time_lost_s"] is not None]
    out["mission_time_lost_s"] = max(lost_time) if lost_time else None
    row = {PREFIX + k: (None if v is None or not math.isfinite(v) else float(v)) for k, v in out.items()}
    row[PREFIX + FILTER_LOST] = max(lost)
    row[PREFIX + "diverged"] = ",".join(n for n, v in metrics["vehicles"].items() if v["verdict"] == "diverged")
    # (the verdicts judged diverged; score.failure keeps those that were also far from their path)
    return row


def _finite(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def failure(row: dict[str, Any], figures: tuple[str, ...], max_filter_lost_s: float,
            diverged_min_m: float) -> str | None:
    """Why a run scores 0 (None: it does not): it raised, ran past the time limit, a vehicle
    diverged (its verdict, and farther than ``diverged_min_m`` from its path in the last quarter),
    a filter was lost for longer than ``max_filter_lost_s`` after the settling time, or a scored
    figure is missing or not finite."""
    if row.get("status") == "timeout":
        return f"time limit: {row.get('error')}"
    if row.get("status") != "ok":
        return f"failed: {row.get('error')}"
    diverged = [name for name in (row.get(PREFIX + "diverged") or "").split(",") if name
                and not (row.get(f"vehicles.{name}.cross_track_max_last_quarter_m") or math.inf) <= diverged_min_m]
    if diverged:
        return f"diverged: {','.join(diverged)}"
    lost = row.get(PREFIX + FILTER_LOST) or 0.0
    if lost > max_filter_lost_s:
        return f"filter lost: {lost:.1f} s with a position error above 5 m after the settling time"
    for name in figures:
        value = row.get(PREFIX + name)
        if value is None or not math.isfinite(value):
            return f"no figure: {name} is missing or not finite in this run"
    return None


def normalised(design: float, reference: float, floor: float, cap: float) -> float:
    """One figure's score: min(cap, (reference + floor) / (design + floor)) (lower-is-better figures)."""
    return min(cap, (reference + floor) / (design + floor))


def seed_score(row: dict[str, Any], reference: dict[str, float], figures: tuple[str, ...], floors: dict[str, float],
               cap: float, max_filter_lost_s: float, diverged_min_m: float
               ) -> tuple[float, dict[str, float], str | None]:
    """A run's score on its task against the reference's figures of the same task and seed.

    Returns:
        (score, {figure: its normalised score}, the reason it failed or None); a failed run
        scores 0 and has no figure scores.
    """
    why = failure(row, figures, max_filter_lost_s, diverged_min_m)
    if why is not None:
        return 0.0, {}, why
    parts = {f: normalised(row[PREFIX + f], reference[f], floors[f], cap) for f in figures}
    return float(np.mean(list(parts.values()))), parts, None


def medians_with_intervals(scores: np.ndarray, resamples: int, seed: int) -> tuple[np.ndarray, np.ndarray, float,
                                                                                    tuple[float, float]]:
    """Medians over seeds and their bootstrap 95 % intervals, per task and for the overall score.

    The seeds are resampled with replacement, jointly for every task (a seed is one draw of the
    world for all of them), ``resamples`` times from numpy's generator seeded with ``seed``, so
    the intervals are the same on every run. The overall score is the mean over tasks of their
    medians; its interval is the same statistic's over the same resamples.

    Args:
        scores: (tasks, seeds) seed scores.
        resamples: bootstrap resamples.
        seed: the generator's seed.

    Returns:
        (medians (tasks,), intervals (tasks, 2), overall, overall's interval): percentile
        intervals, 2.5 % and 97.5 %.
    """
    scores = np.asarray(scores, dtype=float)
    medians = np.median(scores, axis=1)
    rng = np.random.default_rng(seed)
    n = scores.shape[1]
    picks = rng.integers(0, n, size=(resamples, n))
    boot = np.median(scores[:, picks], axis=2)  # (tasks, resamples)
    intervals = np.percentile(boot, [2.5, 97.5], axis=1).T
    overall_boot = boot.mean(axis=0)
    lo, hi = np.percentile(overall_boot, [2.5, 97.5])
    return medians, intervals, float(medians.mean()), (float(lo), float(hi))
