"""A verdict per vehicle and run: did it converge, settle off the path, limit-cycle or diverge?

From the late cross-track distance d(t) (unsigned, to the vehicle's own path) and the yaw rate
r(t), over the last quarter of the run split in two halves, the earlier E and the later L:

- ``diverged``: d is not finite, or its peak over L exceeds 1.5 x its peak over E plus
  ``GROWTH_FLOOR_M`` (growing; the floor keeps a path's late turns, with their steady offsets of
  a few tenths of a metre after straight legs, from reading as growth), or its mean over L
  exceeds ``DIVERGED_M`` and grew by more than ``DRIFT_RATIO`` since E (drifting away); a
  vehicle far off but steady or closing in is an ``offset`` (or a ``limit_cycle``), its size
  saying how far;
- ``converged``: the peak of d over L is below ``CONVERGED_M``;
- ``limit_cycle``: otherwise, if the yaw rate oscillates regularly about its trend (the path's
  curvature times the speed): at least ``MIN_CROSSINGS`` zero crossings of r minus its linear
  fit over the last quarter, evenly spaced (the half-periods' coefficient of variation below
  ``REGULARITY_CV``: the yaw-rate kicks of a formation's speed changes or of a filter's fixes
  are not), with an amplitude above ``OSCILLATION_RADPS`` that is not decaying (the L half's at
  least ``SUSTAINED_RATIO`` of the E half's), and d itself swinging (half its peak-to-peak over
  L at least ``RIPPLE_M``: a chatter of the inner loop over a steady offset is no limit cycle).
  Its figures: amplitude = the peak of d over L
  [m], period = twice the mean spacing of the crossings [s], and the yaw-rate amplitude [rad/s];
- ``offset``: otherwise (a steady error, or one still creeping in): its size is the mean of d
  over L [m].

The thresholds are module constants, documented in the README and tested on synthetic signals
and on runs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

#: Below this cross-track peak the vehicle is on its path [m] ("converges, below 0.1 m").
CONVERGED_M = 0.1
#: A distance beyond which a vehicle, or a filter's estimate of it, is lost [m] (the filters'
#: "time lost" in metrics.json, and the verdict's drift threshold).
LOST_M = 5.0
#: Above this mean cross-track distance a vehicle that keeps drifting away has diverged [m].
DIVERGED_M = LOST_M
#: Growth of the mean distance from E to L that counts as drifting away.
DRIFT_RATIO = 0.05
#: Smallest swing of d (half its peak-to-peak) in a limit cycle [m].
RIPPLE_M = 0.5 * CONVERGED_M
#: Growth of the cross-track peak from E to L beyond 1.5 x that counts as diverging [m].
GROWTH_FLOOR_M = 1.0
#: Smallest yaw-rate oscillation amplitude that counts as a limit cycle [rad/s].
OSCILLATION_RADPS = 0.01
#: Zero crossings of the detrended yaw rate for an oscillation (three half-periods: a period and
#: a half; pf's 200 s run holds 1.5 periods of its slowest limit cycles, gamma = 2, in its last
#: quarter).
MIN_CROSSINGS = 4
#: Largest coefficient of variation of the half-periods of a limit cycle.
REGULARITY_CV = 0.35
#: A sustained oscillation keeps at least this fraction of its amplitude from E to L.
SUSTAINED_RATIO = 0.7
#: The verdicts.
VERDICTS = ("converged", "offset", "limit_cycle", "diverged")


@dataclass(frozen=True)
class Verdict:
    """One vehicle's verdict and its figures (None where they do not apply).

    Attributes:
        verdict: one of :data:`VERDICTS`.
        cross_track_peak_m: peak of d over the last eighth [m].
        offset_m: mean of d over the last eighth [m].
        amplitude_m: limit-cycle amplitude (the peak of d) [m].
        period_s: limit-cycle period [s].
        yaw_rate_amplitude_radps: amplitude of the yaw-rate oscillation [rad/s].
    """

    verdict: str
    cross_track_peak_m: float | None
    offset_m: float | None
    amplitude_m: float | None = None
    period_s: float | None = None
    yaw_rate_amplitude_radps: float | None = None

    def as_dict(self) -> dict:
        """The verdict as metrics.json holds it."""
        return asdict(self)

    def summary(self) -> str:
        """One phrase for the run summary, e.g. ``limit_cycle (2.1 m, 16.2 s)``."""
        if self.verdict == "limit_cycle":
            return f"limit_cycle ({self.amplitude_m:.2f} m, {self.period_s:.1f} s)"
        if self.verdict == "offset":
            return f"offset ({self.offset_m:.2f} m)"
        return self.verdict


def _amplitude(x: np.ndarray) -> float:
    """Half the peak-to-peak of a signal."""
    return 0.5 * float(np.max(x) - np.min(x)) if x.size else 0.0


def classify(t_s: np.ndarray, cross_track_m: np.ndarray, yaw_rate_radps: np.ndarray) -> Verdict:
    """The verdict from the last quarter of a run (see the module docstring).

    Args:
        t_s: (K,) times of the last quarter [s].
        cross_track_m: (K,) distance to the path over it [m].
        yaw_rate_radps: (K,) yaw rate over it [rad/s].

    Returns:
        The verdict and its figures.
    """
    d = np.asarray(cross_track_m, dtype=float)
    r = np.asarray(yaw_rate_radps, dtype=float)
    if d.size < 4 or not (np.isfinite(d).all() and np.isfinite(r).all()):
        return Verdict("diverged", None, None)
    half = d.size // 2
    early, late = d[:half], d[half:]
    peak, mean = float(np.max(late)), float(np.mean(late))
    drifting = mean > DIVERGED_M and mean > (1.0 + DRIFT_RATIO) * float(np.mean(early))
    if drifting or peak > 1.5 * float(np.max(early)) + GROWTH_FLOOR_M:
        return Verdict("diverged", peak, mean)
    if peak < CONVERGED_M:
        return Verdict("converged", peak, mean)
    t = np.asarray(t_s, dtype=float)
    trend = np.polyval(np.polyfit(t - t[0], r, 1), t - t[0])
    wobble = r - trend
    crossings = np.flatnonzero(np.signbit(wobble[1:]) != np.signbit(wobble[:-1]))
    amp_early, amp_late = _amplitude(wobble[:half]), _amplitude(wobble[half:])
    halves = np.diff(t[crossings])
    regular = halves.size >= MIN_CROSSINGS - 1 and float(np.std(halves)) < REGULARITY_CV * float(np.mean(halves))
    swinging = _amplitude(late) >= RIPPLE_M
    if regular and swinging and amp_late > OSCILLATION_RADPS and amp_late >= SUSTAINED_RATIO * amp_early:
        period = 2.0 * float(np.mean(halves))
        return Verdict("limit_cycle", peak, mean, peak, period, amp_late)
    return Verdict("offset", peak, mean)


def verdict_of_run(t_s: np.ndarray, cross_track_last_quarter: np.ndarray, yaw_rate_radps: np.ndarray) -> list[Verdict]:
    """Every vehicle's verdict (NaN columns, vehicles without a path, get none).

    Args:
        t_s: (K,) the run's times [s].
        cross_track_last_quarter: (K4, N) distance to the path over the last quarter [m].
        yaw_rate_radps: (K, N) yaw rate over the run [rad/s].

    Returns:
        (N,) verdicts, None for a vehicle without a path.
    """
    k0 = len(t_s) - cross_track_last_quarter.shape[0]
    out: list[Verdict | None] = []
    for j in range(cross_track_last_quarter.shape[1]):
        d = cross_track_last_quarter[:, j]
        out.append(None if np.isnan(d).all() else classify(t_s[k0:], d, yaw_rate_radps[k0:, j]))
    return out
