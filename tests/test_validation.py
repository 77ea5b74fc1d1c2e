"""Dynamic validation that explains itself (issue 13): verdicts, loop margins, and the predicted
verdict against the simulated one."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from medusa_sim.output.metrics import compute
from medusa_sim.output.verdict import CONVERGED_M, classify
from medusa_sim.sim.config import apply_overrides
from medusa_sim.sim.dynamic import PFFeedback
from medusa_sim.sim.margins import SPEC_FORM, frequency_margins, scenario_margins
from medusa_sim.sim.scenario import simulate
from medusa_sim.sim.scenarios import get

T = np.arange(0.0, 100.0, 0.1)


@pytest.mark.parametrize(("name", "d", "r", "expected"), [
    ("decaying", 0.5 * np.exp(-T / 10.0) * np.abs(np.cos(0.8 * T)), 0.2 * np.exp(-T / 10.0) * np.sin(0.8 * T),
     "converged"),
    ("offset", 0.3 + 0.0 * T, 0.032 + 0.0 * T, "offset"),
    ("sustained", 2.0 * np.abs(np.sin(0.4 * T)), 0.4 * np.sin(0.4 * T), "limit_cycle"),
    ("growing", 0.1 * np.exp(T / 15.0) * np.abs(np.sin(0.4 * T)), 0.01 * np.exp(T / 15.0) * np.sin(0.4 * T),
     "diverged"),
])
def test_verdict_on_synthetic_signals(name, d, r, expected):
    """Four last quarters (100 s at 10 Hz): an oscillation decaying with a 10 s time constant
    ends below CONVERGED_M; a steady 0.3 m with a steady turn rate is an offset of 0.3 m; a
    sustained +-2 m oscillation at 0.4 rad/s is a limit cycle of 2 m and 2 pi / 0.4 = 15.7 s
    (to the sampling and the crossings' spacing, 2 %); one growing e-fold every 15 s diverges."""
    v = classify(T, d, r)
    assert v.verdict == expected
    if expected == "offset":
        assert v.offset_m == pytest.approx(0.3)
    if expected == "limit_cycle":
        assert v.amplitude_m == pytest.approx(2.0, rel=0.01)
        assert v.period_s == pytest.approx(2 * math.pi / 0.4, rel=0.02)
    if expected == "converged":
        assert v.cross_track_peak_m < CONVERGED_M


def test_margins_of_an_integrator_with_a_delay():
    """L = K exp(-s tau) / s, K = 0.8 /s, tau = 0.5 s, by hand: crossover omega_c = K, phase
    margin 90 deg - K tau (rad) = 67.08 deg, phase crossover pi / (2 tau) = 3.1416 rad/s, gain
    margin pi / (2 tau K) = 3.927 (11.88 dB). From the frequency response on the module's grid
    (20 001 points over 5 decades): within 0.05 deg, 0.01 dB and 0.1 %."""
    from medusa_sim.sim.margins import OMEGA_RADPS

    k, tau = 0.8, 0.5
    jw = 1j * OMEGA_RADPS
    pm, gm_db, w_gc, w_pc = frequency_margins(k * np.exp(-jw * tau) / jw)
    assert pm == pytest.approx(90.0 - math.degrees(k * tau), abs=0.05)
    assert gm_db == pytest.approx(20 * math.log10(math.pi / (2 * tau * k)), abs=0.01)
    assert w_gc == pytest.approx(k, rel=1e-3)
    assert w_pc == pytest.approx(math.pi / (2 * tau), rel=1e-3)


def test_margins_of_table_3_1_at_0_8_mps():
    """pf's Lapierre (Table 3.1, delta in the code's form) at 0.8 m/s. Kinematic, no hold: the
    linearised law omega = -(0.556 theta + 0.896 y1) gives 36.2 deg at 0.94 rad/s by hand
    (SPEC 8: about 36 deg at 0.9); with the 20 Hz hold 34.8 deg. SPEC 8's dynamic figures are the
    loop without the sideslip on the cross-track and with T = the thrusters' delay and lag:
    7.4 deg fed the heading (SPEC: about 7), -21.0 deg fed the course (SPEC: -21), each within
    1.5 deg. The full model (the cross-track integrates the course, and the inner loop's late
    Munk cancellation) is -17 deg fed the course, still unstable, and -1.4 deg fed the heading,
    within the marginal band (the run converges, slowly: test below)."""
    pf = get("pf")
    no_hold = scenario_margins(pf.with_overrides(dt=1e-4), "kinematic")["auv0"]
    assert no_hold.phase_margin_deg == pytest.approx(36.2, abs=0.3)
    assert no_hold.crossover_radps == pytest.approx(0.94, abs=0.01)
    assert scenario_margins(pf, "kinematic")["auv0"].phase_margin_deg == pytest.approx(34.8, abs=0.3)
    heading, course = (apply_overrides(pf, pf_feedback=f.value) for f in (PFFeedback.HEADING, PFFeedback.COURSE_WATER))
    assert scenario_margins(heading, "dynamic", form=SPEC_FORM)["auv0"].phase_margin_deg == pytest.approx(7.0, abs=1.5)
    assert scenario_margins(course, "dynamic", form=SPEC_FORM)["auv0"].phase_margin_deg == pytest.approx(-21.0, abs=1.5)
    full_course = scenario_margins(course, "dynamic")["auv0"]
    assert full_course.phase_margin_deg < -10 and full_course.predicted == "limit_cycle"
    assert scenario_margins(heading, "dynamic")["auv0"].predicted == "marginal"


def test_predicted_verdict_agrees_with_the_simulated_one_over_a_gain_grid():
    """pf_line on the hulls from 0.2 m off the path (the small-signal regime the margins speak
    of), 200 s, over gamma in {0.3, 1, 2} x k_delta in {0.25, 0.5, 1} x heading / course fed:
    wherever the model calls it (|PM| > 3 deg: 17 of the 18 points, PM from -44 to +45 deg), the
    simulated verdict is the predicted one (converged / limit_cycle; measured: all agree). Both
    verdicts occur, so the test can fail either way."""
    base = get("pf_line")
    x, y, theta = base.formation.auv_paths[0].frame(0.0)[:3]
    called, kinds = 0, set()
    for feedback in ("heading", "course-water"):
        for gamma in (0.3, 1.0, 2.0):
            for k_delta in (0.25, 0.5, 1.0):
                sc = base.with_overrides(auv_starts=((x, y + 0.2, theta),), duration_s=200.0,
                                         pf=replace(base.formation.pf, gamma=gamma, k_delta=k_delta))
                sc = apply_overrides(sc, pf_feedback=feedback)
                predicted = scenario_margins(sc, "dynamic")["auv0"].predicted
                if predicted == "marginal":
                    continue
                simulated = compute(simulate(sc, "dynamic"))["vehicles"]["auv0"]["verdict"]
                assert simulated == predicted, (feedback, gamma, k_delta)
                called += 1
                kinds.add(predicted)
    assert called >= 16 and kinds == {"converged", "limit_cycle"}


def test_pf_fed_the_course_limit_cycles_and_its_margin_says_so():
    """validate pf's dynamic half with the thesis gains fed the course: the run's verdict is a
    limit cycle (measured 3.0 m, 20 s) and the predicted phase margin is negative."""
    sc = apply_overrides(get("pf"), pf_feedback="course-water")
    v = compute(simulate(sc, "dynamic"))["vehicles"]["auv0"]
    assert v["verdict"] == "limit_cycle"
    assert v["verdict_figures"]["amplitude_m"] > 1.0
    assert scenario_margins(sc, "dynamic")["auv0"].phase_margin_deg < 0
