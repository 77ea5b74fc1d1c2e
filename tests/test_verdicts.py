"""Verdicts that do not depend on the run's length: undecided with the run that decides, an offset
judged against (and split into) the law's own steady offset in the current, and a circle's verdict
whatever arc the window holds."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from controllers.paths import Line
from controllers.pf import LapierreParams, LawSpec, sin_diff_ratio
from medusa_sim.output.compare import Validation
from medusa_sim.output.metrics import compute, cross_track_series
from medusa_sim.output.offsets import has_integral_action, steady_offset
from medusa_sim.output.sweep import worst_verdict
from medusa_sim.output.verdict import CONVERGED_M, MIN_PERIODS, RIPPLE_M, SlowMode, Verdict, classify
from medusa_sim.sim.config import apply_overrides
from medusa_sim.sim.margins import linearise_law
from medusa_sim.sim.scenario import simulate
from medusa_sim.sim.scenarios import get

DT_S = 0.1


def _window(duration_s: float) -> np.ndarray:
    """The judging window's times, the last quarter of a run at 10 Hz [s]."""
    t = np.arange(0.0, duration_s, DT_S)
    return t[3 * len(t) // 4:]


def _decaying(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A transient crossing the path every 6.5 s, its envelope 4 m exp(-0.015 t), under a yaw
    rate that keeps swinging (as cpf_etc's auv1 did: its yaw rate decays slower than d)."""
    omega = 2.0 * math.pi / 13.0
    return 4.0 * np.exp(-0.015 * t) * np.abs(np.sin(omega * t)), 0.3 * np.sin(omega * t)


def test_a_decaying_transient_in_a_short_window_is_undecided_and_the_run_it_names_decides():
    """160 s: the window (120-160 s, three periods of 13 s) holds a transient whose envelope
    falls from 0.66 to 0.36 m (by exp(-0.015 x 40) = 0.55, past DECAY_RATIO), which the window
    alone would call a limit cycle (regular, swinging, its yaw rate sustained). Undecided, with
    the run whose envelope has fallen to RIPPLE_M at its end: ln(4 / 0.05) / 0.015 = 292 s, to
    the fit on the chunks' maxima (a period each, whose edges cut some peaks: 10 %) and rounded
    up to 10 s. That run (measured 290 s) is converged: its last eighth peaks at
    4 exp(-0.015 x 254) = 0.089 m, below CONVERGED_M."""
    t = _window(160.0)
    d, r = _decaying(t)
    v = classify(t, d, r)
    assert v.verdict == "undecided" and "decaying" in v.reason
    assert v.decay_rate_per_s == pytest.approx(0.015, rel=0.1)
    exact = math.log(4.0 / RIPPLE_M) / 0.015
    assert v.decide_after_s == pytest.approx(exact, abs=0.1 * exact + 10.0)
    t2 = _window(v.decide_after_s)
    d2, r2 = _decaying(t2)
    assert classify(t2, d2, r2).verdict == "converged"
    assert v.summary().endswith(f"run >= {v.decide_after_s:.0f} s)")


def test_a_sustained_oscillation_needs_three_periods_in_the_window():
    """A +-2 m oscillation of period 20 s (yaw rate 0.4 rad/s): a 200 s run's window (50 s)
    holds 2.5 periods, fewer than MIN_PERIODS = 3: undecided, decided by a run of 4 x 3 x 20 =
    240 s (the period seen, to its crossings' spacing at 10 Hz: 1 %); a 280 s run's window (70 s,
    3.5 periods) calls it a limit cycle of 2 m and 20 s."""
    omega = 2.0 * math.pi / 20.0
    short = _window(200.0)
    v = classify(short, 2.0 * np.abs(np.sin(omega * short)), 0.4 * np.sin(omega * short))
    assert v.verdict == "undecided" and f"fewer than {MIN_PERIODS}" in v.reason
    assert v.decide_after_s == pytest.approx(4 * MIN_PERIODS * 20.0, abs=10.0)
    long = _window(280.0)
    v = classify(long, 2.0 * np.abs(np.sin(omega * long)), 0.4 * np.sin(omega * long))
    assert v.verdict == "limit_cycle"
    assert v.amplitude_m == pytest.approx(2.0, rel=0.01) and v.period_s == pytest.approx(20.0, rel=0.02)
    assert v.summary() == f"limit_cycle (amplitude {v.amplitude_m:.2f} m, period {v.period_s:.1f} s)"


def test_a_predicted_slow_mode_longer_than_the_window_makes_a_swinging_offset_undecided():
    """0.3 m off with a 0.1 m swing of period 12 s (the yaw rate too small to be a limit cycle):
    over a 50 s window it is an offset of mean 0.3 m; told that the slowest closed-loop mode has
    a 40 s period, the window holds 1.25 of them: undecided, decided after 4 x 3 x 40 = 480 s."""
    t = _window(200.0)
    d = 0.3 + 0.1 * np.sin(2.0 * math.pi * t / 12.0)
    r = 0.005 * np.sin(2.0 * math.pi * t / 12.0)
    plain = classify(t, d, r)
    assert plain.verdict == "offset" and plain.offset_m == pytest.approx(float(np.mean(d)))
    assert plain.summary() == f"offset (mean {plain.offset_m:.2f} m)"
    told = classify(t, d, r, slowest_mode=SlowMode(0.05, 40.0))
    assert told.verdict == "undecided" and told.decide_after_s == 480.0 and "slowest mode" in told.reason


def test_worst_verdict_ranks_undecided_between_converged_and_every_finding():
    """A run with one undecided vehicle is not converged; one with an offset, a limit cycle or a
    divergence anywhere is that."""
    assert worst_verdict(["converged", "undecided"]) == "undecided"
    for finding in ("offset", "limit_cycle", "diverged"):
        assert worst_verdict(["undecided", finding, "converged"]) == finding


def test_verdict_round_trips_through_metrics_json():
    """What metrics.json holds reads back as the same verdict, its offset parts included."""
    from medusa_sim.output.verdict import OffsetParts

    v = Verdict("offset", 0.6, 0.51, offset_parts=OffsetParts(0.47, 0.05, False, 0.5, 0.005, 0.11))
    assert Verdict.from_dict(json.loads(json.dumps(v.as_dict()))) == v
    assert v.summary().startswith("offset (mean 0.51 m: 0.47 m from the 0.05 m/s current (the law has no integral")


def _lapierre_steady_y1(p: LapierreParams, v: float, c_n: float) -> float:
    """Eq. 3.68 at rest on a straight path, written out: theta = -asin(c_n / v) keeps y1 still;
    the law's own y1_dot = v sin(theta) (it does not know the current) drives delta_dot; the
    command theta_dot = delta_dot - gamma y1 v (sin theta - sin delta) / (theta - delta)
    - k2 (theta - delta) is zero. delta = -theta_a tanh(k_delta y1 v) (the code's form)."""
    theta = -math.asin(c_n / v)

    def theta_dot(y1: float) -> float:
        th = math.tanh(p.k_delta * y1 * v)
        delta, d_dy = -p.theta_a * th, -p.theta_a * p.k_delta * v * (1 - th * th)
        return (d_dy * v * math.sin(theta) - p.gamma * y1 * v * sin_diff_ratio(theta, delta)
                - p.k2 * (theta - delta))

    return brentq(theta_dot, -20.0, 20.0, xtol=1e-9)


@pytest.mark.parametrize("speed_mps", [0.16, 0.8])
def test_lapierre_steady_offset_is_its_closed_form(speed_mps):
    """The steady offset solved from the law object's step against Eq. 3.68 written out
    (independent root, 1e-5 m: both solvers' tolerances), and for small currents against the
    linearised law's y1 = (k_theta / k_y) asin(c_n / v), within 5 % for c_n / v up to 0.125 (the
    law's nonlinearity: tanh and the sin ratio, second order in the error)."""
    p = LapierreParams(delta_form="code")
    spec = LawSpec.of("lapierre")

    def make(path, s0):
        return spec.build(path, speed_mps, s0, p)

    k_theta, k_y = linearise_law(spec, speed_mps, p)
    line = Line((0.0, 0.0), 0.3, 2000.0)
    for ratio in (0.02, 0.0625, 0.125, 0.3):
        c_n = ratio * speed_mps
        y1 = steady_offset(make, line, 700.0, speed_mps, 0.0, c_n)
        assert y1 == pytest.approx(_lapierre_steady_y1(p, speed_mps, c_n), abs=1e-5)
        if ratio <= 0.125:
            assert y1 == pytest.approx(k_theta / k_y * math.asin(ratio), rel=0.05)
    assert steady_offset(make, line, 700.0, speed_mps, 0.0, 1.01 * speed_mps) is None  # no steady state


def test_integral_action_is_detected_from_the_law():
    """ILOS (its varsigma) and lookahead LOS with k_i > 0 remove a steady cross current's offset;
    Lapierre and plain lookahead LOS hold it."""
    p = LapierreParams(delta_form="code")
    found = {}
    for name, gains in (("lapierre", {}), ("ilos", {}), ("los_lookahead", {}), ("los_lookahead", {"k_i": 0.01})):
        spec = LawSpec.of(name, **gains)
        found[(name, bool(gains))] = has_integral_action(lambda path, s0, spec=spec: spec.build(path, 0.8, s0, p), 0.8)
    assert found == {("lapierre", False): False, ("ilos", False): True, ("los_lookahead", False): False,
                     ("los_lookahead", True): True}


def test_a_kinematic_line_in_a_cross_current_settles_where_the_law_says():
    """pf_line (North, 0.8 m/s) kinematic in a 0.2 m/s current to the East, 200 s: the mean
    distance over the last quarter is the law's steady offset (Eq. 3.68 at rest: 0.157 m at
    c_n / v = 0.25) within 2 mm (the approach, e-folding in about 5 s, is over by 150 s), and the
    verdict an offset whose parts say so; with a 0.1 m/s current the steady offset is 0.078 m,
    under CONVERGED_M: converged. ILOS in the 0.2 m/s current settles on the path (converged),
    its parts naming the integral action."""
    lapierre = LapierreParams(delta_form="code")
    sc = apply_overrides(get("pf_line"), current={"speed_mps": 0.2, "direction_deg": 90.0})
    v = compute(simulate(sc, "kinematic"))["vehicles"]["auv0"]
    parts = v["verdict_figures"]["offset_parts"]
    assert v["verdict"] == "offset" and not parts["integral_action"]
    assert parts["current_m"] == pytest.approx(_lapierre_steady_y1(lapierre, 0.8, 0.2), abs=1e-4)
    assert v["verdict_figures"]["offset_m"] == pytest.approx(parts["current_m"], abs=0.002)
    assert parts["sideslip_m"] == 0.0 and parts["navigation_m"] == 0.0
    weak = compute(simulate(apply_overrides(sc, current={"speed_mps": 0.1}), "kinematic"))["vehicles"]["auv0"]
    assert weak["verdict"] == "converged"
    assert weak["verdict_figures"]["offset_m"] == pytest.approx(_lapierre_steady_y1(lapierre, 0.8, 0.1), abs=0.002)
    ilos = compute(simulate(apply_overrides(sc, pf_law="ilos"), "kinematic"))["vehicles"]["auv0"]
    assert ilos["verdict"] == "converged" and ilos["verdict_figures"]["offset_parts"]["integral_action"]


def test_a_circle_in_a_current_reads_the_same_whatever_its_direction():
    """pf kinematic in a 0.2 m/s current flowing to 0, 90, 180 and 270 deg: the 200 s run's last
    quarter holds a different arc each time (mean distance 0.05 to 0.14 m), and the window alone
    calls one of them converged; the law's steady offset where the current crosses the circle is
    0.157 m in every direction (to 1 mm: the path's sampling), above CONVERGED_M, so every
    direction reads offset, and the window tracks the steady offset along it (the mean distance
    within 5 mm of the predicted one)."""
    verdicts, peaks, window_only = set(), [], set()
    for direction in (0.0, 90.0, 180.0, 270.0):
        sc = apply_overrides(get("pf"), current={"speed_mps": 0.2, "direction_deg": direction})
        res = simulate(sc, "kinematic")
        v = compute(res)["vehicles"]["auv0"]
        f = v["verdict_figures"]
        verdicts.add(v["verdict"])
        peaks.append(f["offset_parts"]["steady_peak_m"])
        assert f["offset_m"] == pytest.approx(f["offset_parts"]["current_m"], abs=0.005)
        k0 = 3 * len(res.t_s) // 4
        window_only.add(classify(res.t_s[k0:], cross_track_series(res, k0)[:, 0], res.nu_body[k0:, 0, 2]).verdict)
    assert verdicts == {"offset"} and window_only == {"converged", "offset"}
    assert max(peaks) - min(peaks) < 0.001 and min(peaks) > CONVERGED_M


def test_cpf_etc_at_150_s_is_undecided_and_at_300_s_converged():
    """cpf_etc on the hulls: at 150 s auv1's cross-track peaks decay from 2.0 to 0.7 m over the
    window (the earlier rule called it a limit cycle): undecided, its decay rate positive and the
    run it names between 150 and 300 s; the 300 s run converges, both vehicles."""
    short = compute(simulate(get("cpf_etc").with_keys({"duration_s": 150.0}), "dynamic"))["vehicles"]
    f = short["auv1"]["verdict_figures"]
    assert short["auv1"]["verdict"] == "undecided" and f["decay_rate_per_s"] > 0.01
    assert 150.0 < f["decide_after_s"] <= 300.0
    full = compute(simulate(get("cpf_etc"), "dynamic"))["vehicles"]
    assert full["auv0"]["verdict"] == full["auv1"]["verdict"] == "converged"


def test_assert_verdict_names_the_run_that_would_decide():
    """An undecided vehicle's assertion message carries its reason and the run length to use; an
    expected verdict that is none is refused."""
    undecided = Verdict("undecided", 1.1, 0.8, reason="envelope still decaying", decide_after_s=270.0).as_dict()
    converged = Verdict("converged", 0.01, 0.01).as_dict()
    vehicle = {"auv0": {"verdict": "undecided", "verdict_figures": undecided}}
    metrics = {"kinematic": {"vehicles": {"auv0": {"verdict": "converged", "verdict_figures": converged}}},
               "dynamic": {"vehicles": vehicle}}
    val = Validation(get("pf"), {}, metrics, {"kinematic": {}, "dynamic": {}})
    message = r"(?s)undecided \(envelope still decaying; run >= 270 s\).*at least 270 s"
    with pytest.raises(AssertionError, match=message):
        val.assert_verdict("converged")
    with pytest.raises(ValueError, match="one of"):
        val.assert_verdict("fine")


def test_a_validation_judges_with_each_vehicles_predicted_slowest_mode():
    """validate hands each vehicle's dominant decaying pole to its verdict: Table 3.1's Lapierre
    fed the heading on the hulls has poles -0.0157 +/- 0.788j (docs/margins.md), a mode of period
    2 pi / 0.788 = 7.97 s decaying at 0.0157 1/s; a growing pole (fed the course, +0.128 1/s)
    predicts a limit cycle whose period the nonlinearity sets, so it is handed nothing. Checked
    on the margins themselves (the same objects validation() computes), to the printed digits."""
    from medusa_sim.output.compare import slowest_modes
    from medusa_sim.sim.margins import scenario_margins

    base = get("pf_line")
    heading = scenario_margins(base, "dynamic")
    course = scenario_margins(apply_overrides(base, pf_feedback="course-water"), "dynamic")
    modes = slowest_modes({"heading": heading["auv0"], "course": course["auv0"]})
    assert set(modes) == {"heading"}
    assert modes["heading"].decay_rate_per_s == pytest.approx(0.0157, abs=5e-4)
    assert modes["heading"].period_s == pytest.approx(2 * math.pi / 0.788, rel=0.01)
