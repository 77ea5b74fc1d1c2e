"""A verdict per vehicle and run: did it converge, settle off the path, limit-cycle or diverge,
or is the run too short to say?

The verdict reads the judging window W, the last quarter of the run, split in two halves, the
earlier E and the later L, on the cross-track distance d(t) (unsigned, to the vehicle's own
path) and the yaw rate r(t). Where the metrics know the vehicle's law they also pass the law's
own steady distance in the run's current along the window, ``expected_m`` (what the law settles
at where the vehicle is: :mod:`medusa_sim.output.offsets`), and the largest steady distance
anywhere along the path in that current, ``steady_peak_m``. The transient is what d does beyond
the steady distance, e = |d - expected_m| (e = d without one).

- ``diverged``: d is not finite, or its peak over L exceeds 1.5 x its peak over E plus
  ``GROWTH_FLOOR_M`` (growing; the floor keeps a path's late turns, with their steady offsets of
  a few tenths of a metre after straight legs, from reading as growth), or its mean over L
  exceeds ``DIVERGED_M`` and grew by more than ``DRIFT_RATIO`` since E (drifting away);
- ``converged``: the peak of d over L is below ``CONVERGED_M`` and so is ``steady_peak_m``
  (a circle in a current whose window happens to hold the arc where the current runs along the
  path is not converged: the law settles ``steady_peak_m`` off where it crosses);
- ``undecided``: the run does not show what the vehicle settles to, for one of two reasons, each
  with the run length that would decide (``decide_after_s``, rounded up to 10 s; the longest
  where both apply):

  * the transient's envelope is still decaying: the maxima of e over chunks of the window (one
    period of the oscillation seen each, within W / 10 to W / 3) fitted by a decaying
    exponential shrink by more than 1 - ``DECAY_RATIO`` across W, the largest of the last
    third's chunks is below ``DECAY_RATIO`` x the largest of the first third's (a noisy
    envelope's fit alone can tilt), and the fit still stands above ``RIPPLE_M`` at the window's
    end. Such a window can read as a limit cycle (a decaying oscillation) or an offset (a
    vehicle still closing in); the run that decides is the one at whose end the envelope has
    fallen to ``RIPPLE_M`` (the fit extrapolated; with a predicted slowest mode, its decay rate
    instead of the fit's);
  * too few periods: the window would call a limit cycle (the rule below) but holds fewer than
    ``MIN_PERIODS`` periods of it, too few to tell a sustained oscillation from a decaying one;
    or, with a predicted slowest closed-loop mode (``slowest_mode``), e swings (half its
    peak-to-peak over L at least ``RIPPLE_M``) and W holds fewer than ``MIN_PERIODS`` of its
    periods. The run that decides is 4 x ``MIN_PERIODS`` periods long (the window is a quarter);
- ``limit_cycle``: otherwise, if the yaw rate oscillates regularly about its trend (the path's
  curvature times the speed): at least ``MIN_CROSSINGS`` zero crossings of r minus its linear
  fit over W, evenly spaced (the half-periods' coefficient of variation below
  ``REGULARITY_CV``: the yaw-rate kicks of a formation's speed changes or of a filter's fixes
  are not), with an amplitude above ``OSCILLATION_RADPS`` that is not decaying (the L half's at
  least ``SUSTAINED_RATIO`` of the E half's), and d itself swinging (a chatter of the inner loop
  over a steady offset is no limit cycle). Its figures: amplitude = the peak of d over L [m],
  period = twice the mean spacing of the crossings [s], and the yaw-rate amplitude [rad/s];
- ``offset``: otherwise, a steady error: its size is the mean of d over W [m]; the metrics add
  its parts (:class:`OffsetParts`: the law's steady offset in the current, the sideslip's, the
  navigation's).

A vehicle already within ``CONVERGED_M`` over L is converged however short the window: the
length rules decide between the verdicts a vehicle off its path can take.

The thresholds are module constants, described in docs/reading-a-validation.md and tested on
synthetic signals and on runs.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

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
#: Smallest swing of d (half its peak-to-peak) in a limit cycle, and the transient's envelope
#: below which it no longer matters [m].
RIPPLE_M = 0.5 * CONVERGED_M
#: Growth of the cross-track peak from E to L beyond 1.5 x that counts as diverging [m].
GROWTH_FLOOR_M = 1.0
#: Smallest yaw-rate oscillation amplitude that counts as a limit cycle [rad/s].
OSCILLATION_RADPS = 0.01
#: Zero crossings of the detrended yaw rate for an oscillation (three half-periods).
MIN_CROSSINGS = 4
#: Largest coefficient of variation of the half-periods of a limit cycle.
REGULARITY_CV = 0.35
#: A sustained oscillation keeps at least this fraction of its yaw-rate amplitude from E to L.
SUSTAINED_RATIO = 0.7
#: The transient's envelope is still decaying when its fit shrinks below this fraction across W.
DECAY_RATIO = 0.8
#: Periods of the slowest oscillation (seen or predicted) the window must hold to call a verdict.
MIN_PERIODS = 3
#: The verdicts, best to worst: a run's worst vehicle names it (``medusa_sim.output.sweep``).
#: ``undecided`` ranks above ``converged`` (a run with one undecided vehicle cannot be called
#: converged) and below every finding off the path: an offset, a limit cycle or a divergence
#: seen in one vehicle is a result, an undecided one only a request for a longer run.
#: Largest steady cross-track error sought for a law's steady state in a current [m] (beyond it
#: the law does not hold the path; :mod:`medusa_sim.output.offsets`).
STEADY_SEARCH_M = 20.0
VERDICTS = ("converged", "undecided", "offset", "limit_cycle", "diverged")
#: The runs that decide are rounded up to this [s].
DECIDE_STEP_S = 10.0


@dataclass(frozen=True)
class SlowMode:
    """The slowest closed-loop mode predicted for a vehicle (e.g. from the linearised loop).

    Attributes:
        decay_rate_per_s: its decay rate sigma (the envelope goes as exp(-sigma t)) [1/s].
        period_s: its damped period 2 pi / omega_d [s] (inf for a real pole).
    """

    decay_rate_per_s: float
    period_s: float = math.inf

    def __post_init__(self) -> None:
        if not (math.isfinite(self.decay_rate_per_s) and self.decay_rate_per_s >= 0):
            raise ValueError(f"SlowMode.decay_rate_per_s = {self.decay_rate_per_s!r}: a finite rate >= 0 [1/s]")
        if not self.period_s > 0:
            raise ValueError(f"SlowMode.period_s = {self.period_s!r}: a period > 0 [s] (inf for a real pole)")


@dataclass(frozen=True)
class OffsetParts:
    """What a vehicle's offset is made of, over the judging window (metrics.json's
    ``verdict_figures.offset_parts``; :mod:`medusa_sim.output.offsets`).

    Attributes:
        current_m: the law's own steady distance from the path in the run's current where the
            vehicle was, mean over W [m] (0 for a law with integral action; NaN, null in JSON,
            where the law has no steady state somewhere in W).
        current_mps: the current's mean speed over W [m/s].
        integral_action: the law removes a steady offset itself (its steady state in a current
            is on the path).
        steady_peak_m: the largest steady distance anywhere along the path in that current [m]
            (NaN, null in JSON, where the law has no steady state somewhere along it).
        sideslip_m: what the hull's sideslip adds when the law is fed the heading: the steady
            distance with the sideslip's normal velocity less without, mean over W [m] (0
            kinematic or fed the course).
        navigation_m: mean distance between the true position and the estimate the vehicle
            navigates on, over W [m] (0 on the truth).
    """

    current_m: float
    current_mps: float
    integral_action: bool
    steady_peak_m: float
    sideslip_m: float = 0.0
    navigation_m: float = 0.0

    def text(self) -> str:
        """The parts in words, e.g. ``0.47 m from the 0.05 m/s current (the law has no integral
        action; up to 0.50 m along the path), sideslip 0.005 m, navigation 0.11 m``."""
        if self.integral_action:
            cur = f"0 m from the {self.current_mps:.2f} m/s current (the law's integral action removes it)"
        elif self.current_mps > 0 and not math.isfinite(self.current_m):
            cur = (f"no steady state in the {self.current_mps:.2f} m/s current (across the path it is as fast "
                   f"as the vehicle, or the law's steady offset lies beyond {STEADY_SEARCH_M:g} m)")
        elif self.current_mps > 0:
            along = (f"up to {self.steady_peak_m:.2f} m along the path" if math.isfinite(self.steady_peak_m)
                     else "with no steady state somewhere along the path")
            cur = (f"{self.current_m:.2f} m from the {self.current_mps:.2f} m/s current (the law has no integral "
                   f"action; {along})")
        else:
            cur = "no current"
        return f"{cur}, sideslip {self.sideslip_m:.3f} m, navigation {self.navigation_m:.2f} m"


@dataclass(frozen=True)
class Verdict:
    """One vehicle's verdict and its figures (None where they do not apply).

    Attributes:
        verdict: one of :data:`VERDICTS`.
        cross_track_peak_m: peak of d over the last eighth [m].
        offset_m: mean of d over the last quarter [m].
        amplitude_m: limit-cycle amplitude (the peak of d) [m].
        period_s: limit-cycle period [s].
        yaw_rate_amplitude_radps: amplitude of the yaw-rate oscillation [rad/s].
        reason: why it is undecided (None otherwise).
        decide_after_s: the run length that would decide an undecided verdict [s].
        decay_rate_per_s: the decay rate fitted to the transient's envelope over the window
            (positive: decaying) [1/s] (None where too few chunks to fit).
        offset_parts: what the offset is made of (where the metrics know the vehicle's law).
    """

    verdict: str
    cross_track_peak_m: float | None
    offset_m: float | None
    amplitude_m: float | None = None
    period_s: float | None = None
    yaw_rate_amplitude_radps: float | None = None
    reason: str | None = None
    decide_after_s: float | None = None
    decay_rate_per_s: float | None = None
    offset_parts: OffsetParts | None = None

    def as_dict(self) -> dict:
        """The verdict as metrics.json holds it."""
        return asdict(self)

    @classmethod
    def from_dict(cls, figures: dict) -> Verdict:
        """The verdict back from metrics.json's ``verdict_figures`` (unknown keys ignored)."""
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in figures.items() if k in names}
        if isinstance(kw.get("offset_parts"), dict):
            kw["offset_parts"] = OffsetParts(**kw["offset_parts"])
        return cls(**kw)

    def summary(self) -> str:
        """One phrase, every figure named, e.g. ``limit_cycle (amplitude 2.10 m, period 16.2 s)``,
        ``offset (mean 0.51 m: 0.49 m from the 0.05 m/s current (...), ...)`` or ``undecided
        (envelope still decaying, 0.030 /s; run >= 320 s)``."""
        if self.verdict == "limit_cycle":
            return f"limit_cycle (amplitude {self.amplitude_m:.2f} m, period {self.period_s:.1f} s)"
        if self.verdict == "offset":
            parts = "" if self.offset_parts is None else f": {self.offset_parts.text()}"
            return f"offset (mean {self.offset_m:.2f} m{parts})"
        if self.verdict == "undecided":
            return f"undecided ({self.reason}; run >= {self.decide_after_s:.0f} s)"
        if self.verdict == "converged" and self.cross_track_peak_m is not None:
            return f"converged (peak {self.cross_track_peak_m:.3f} m)"
        return self.verdict


def _amplitude(x: np.ndarray) -> float:
    """Half the peak-to-peak of a signal."""
    return 0.5 * float(np.max(x) - np.min(x)) if x.size else 0.0


def _round_up(t_s: float) -> float:
    return DECIDE_STEP_S * math.ceil(t_s / DECIDE_STEP_S - 1e-9)


def envelope_decay(t_s: np.ndarray, e_m: np.ndarray, chunk_s: float) -> tuple[float, float, list[float]] | None:
    """The exponential fitted to the maxima of e over consecutive chunks of the window.

    Args:
        t_s: (K,) times [s].
        e_m: (K,) the transient's size, >= 0 [m].
        chunk_s: chunk length [s] (an oscillation period: each chunk holds one peak).

    Returns:
        (decay rate [1/s], positive decaying; the fitted envelope at the window's end [m]; the
        chunks' maxima [m]), or None with fewer than three chunks.
    """
    span = float(t_s[-1] - t_s[0]) + (float(t_s[1] - t_s[0]) if t_s.size > 1 else 0.0)
    n = int(span / chunk_s + 1e-9)
    if n < 3 or t_s.size < 2 * n:
        return None
    times, peaks = [], []
    for part in np.array_split(np.arange(t_s.size), n):
        k = int(part[0] + np.argmax(e_m[part]))
        times.append(t_s[k])
        peaks.append(max(float(e_m[k]), 1e-6))
    slope, intercept = np.polyfit(np.asarray(times) - t_s[-1], np.log(peaks), 1)
    return -float(slope), float(np.exp(intercept)), peaks


def classify(t_s: np.ndarray, cross_track_m: np.ndarray, yaw_rate_radps: np.ndarray, *,
             expected_m: np.ndarray | None = None, steady_peak_m: float | None = None,
             slowest_mode: SlowMode | None = None) -> Verdict:
    """The verdict from the judging window, the last quarter of a run (module docstring).

    Args:
        t_s: (K,) times of the window [s].
        cross_track_m: (K,) distance to the path over it [m].
        yaw_rate_radps: (K,) yaw rate over it [rad/s].
        expected_m: (K,) the law's steady distance in the run's current along the window [m]
            (None: 0).
        steady_peak_m: the largest steady distance anywhere along the path [m] (None: not
            known, not used).
        slowest_mode: the predicted slowest closed-loop mode (None: only what the run shows).

    Returns:
        The verdict and its figures.
    """
    d = np.asarray(cross_track_m, dtype=float)
    r = np.asarray(yaw_rate_radps, dtype=float)
    if d.size < 4 or not (np.isfinite(d).all() and np.isfinite(r).all()):
        return Verdict("diverged", None, None)
    half = d.size // 2
    early, late = d[:half], d[half:]
    peak, mean = float(np.max(late)), float(np.mean(d))
    drifting = float(np.mean(late)) > DIVERGED_M and float(np.mean(late)) > (1.0 + DRIFT_RATIO) * float(np.mean(early))
    if drifting or peak > 1.5 * float(np.max(early)) + GROWTH_FLOOR_M:
        return Verdict("diverged", peak, mean)
    if peak < CONVERGED_M and (steady_peak_m is None or steady_peak_m < CONVERGED_M):
        return Verdict("converged", peak, mean)
    t = np.asarray(t_s, dtype=float)
    window_s = float(t[-1] - t[0]) + (float(t[1] - t[0]) if t.size > 1 else 0.0)
    trend = np.polyval(np.polyfit(t - t[0], r, 1), t - t[0])
    wobble = r - trend
    crossings = np.flatnonzero(np.signbit(wobble[1:]) != np.signbit(wobble[:-1]))
    halves = np.diff(t[crossings])
    seen_period = 2.0 * float(np.mean(halves)) if halves.size else None
    e = np.abs(d - (0.0 if expected_m is None else np.asarray(expected_m, dtype=float)))
    swinging = _amplitude(e[half:]) >= RIPPLE_M
    amp_early, amp_late = _amplitude(wobble[:half]), _amplitude(wobble[half:])
    chunk = min(max(seen_period or 0.0, window_s / 10.0), window_s / 3.0)
    fit = envelope_decay(t, e, chunk)
    rate = None if fit is None else fit[0]
    # the run lengths that would decide, by rule
    decide: list[tuple[float, str]] = []
    if fit is not None and _decaying(fit, window_s):
        sigma = fit[0]
        if slowest_mode is not None and slowest_mode.decay_rate_per_s > 0:
            sigma = slowest_mode.decay_rate_per_s
        t_quiet = float(t[-1]) + math.log(fit[1] / RIPPLE_M) / sigma
        decide.append((t_quiet, f"envelope still decaying, {fit[0]:.3f} /s, {fit[1]:.2f} m at the end"))
    regular = halves.size >= MIN_CROSSINGS - 1 and float(np.std(halves)) < REGULARITY_CV * float(np.mean(halves))
    cycling = regular and swinging and amp_late > OSCILLATION_RADPS and amp_late >= SUSTAINED_RATIO * amp_early
    predicted = None if slowest_mode is None else slowest_mode.period_s
    for period, what, applies in ((seen_period, "the oscillation seen", cycling),
                                  (predicted, "the slowest mode", swinging)):
        if applies and period is not None and math.isfinite(period) and window_s < MIN_PERIODS * period:
            decide.append((4.0 * MIN_PERIODS * period, f"window {window_s:.0f} s holds {window_s / period:.2f} "
                           f"periods of {period:.1f} s ({what}), fewer than {MIN_PERIODS}"))
    if decide:
        after, why = max(decide)
        return Verdict("undecided", peak, mean, period_s=seen_period, reason=why,
                       decide_after_s=_round_up(max(after, float(t[-1]))), decay_rate_per_s=rate)
    if cycling:
        return Verdict("limit_cycle", peak, mean, peak, seen_period, amp_late, decay_rate_per_s=rate)
    return Verdict("offset", peak, mean, decay_rate_per_s=rate)


def _decaying(fit: tuple[float, float, list[float]], window_s: float) -> bool:
    """The envelope shrinks across the window (the fit by more than 1 - DECAY_RATIO, and the
    largest chunk maximum of its last third below DECAY_RATIO x that of its first: a noisy
    envelope's fit alone can tilt) and still matters at its end (above RIPPLE_M)."""
    rate, end, peaks = fit
    third = max(1, len(peaks) // 3)
    return (math.exp(-rate * window_s) < DECAY_RATIO and end > RIPPLE_M
            and max(peaks[-third:]) < DECAY_RATIO * max(peaks[:third]))


def verdict_of_run(t_s: np.ndarray, cross_track_last_quarter: np.ndarray, yaw_rate_radps: np.ndarray,
                   expected_m: list[np.ndarray | None] | None = None, steady_peak_m: list[float | None] | None = None,
                   slowest_modes: list[SlowMode | None] | None = None) -> list[Verdict | None]:
    """Every vehicle's verdict (NaN columns, vehicles without a path, get none).

    Args:
        t_s: (K,) the run's times [s].
        cross_track_last_quarter: (K4, N) distance to the path over the last quarter [m].
        yaw_rate_radps: (K, N) yaw rate over the run [rad/s].
        expected_m: per vehicle, (K4,) its law's steady distance over the last quarter, or None.
        steady_peak_m: per vehicle, the largest steady distance along its path, or None.
        slowest_modes: per vehicle, its predicted slowest closed-loop mode, or None.

    Returns:
        (N,) verdicts, None for a vehicle without a path.
    """
    k0 = len(t_s) - cross_track_last_quarter.shape[0]
    n = cross_track_last_quarter.shape[1]
    expected_m = expected_m or [None] * n
    steady_peak_m = steady_peak_m or [None] * n
    slowest_modes = slowest_modes or [None] * n
    out: list[Verdict | None] = []
    for j in range(n):
        d = cross_track_last_quarter[:, j]
        out.append(None if np.isnan(d).all() else classify(
            t_s[k0:], d, yaw_rate_radps[k0:, j], expected_m=expected_m[j], steady_peak_m=steady_peak_m[j],
            slowest_mode=slowest_modes[j]))
    return out
