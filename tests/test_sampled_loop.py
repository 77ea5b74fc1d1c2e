"""The exact sampled-data model of the cross-track loop (medusa_sim.sim.sampled_loop) against
references built without it: a fine-step integration of the same continuous system, a known
discrete system's impulse response, and the independent audit's figures for Table 3.1's
Lapierre (SPEC 9)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from medusa_sim.sim import margins, sampled_loop
from medusa_sim.sim.config import apply_overrides
from medusa_sim.sim.dynamic_setup import DYNAMIC_CONTROL_PERIOD_S, PFFeedback
from medusa_sim.sim.scenarios import get

#: A stable, lightly coupled 3-state continuous system with two inputs (its poles about -0.5,
#: -1.3 +/- 0.9j): enough structure that a wrong ordering of the delay's two pieces shows.
A_C = np.array([[-0.5, 0.2, 0.0], [0.0, -1.3, 0.9], [0.1, -0.9, -1.3]])
B_C = np.array([[1.0, 0.0], [0.0, 0.5], [0.3, 1.0]])


def _integrate_delayed_zoh(a, b, period_s, delay_s, u, x0):
    """x_k at each period start of x_dot = A x + B u(t - tau_d), u held over each period (u_j = 0
    before the first), by DOP853 over each interval where the delayed input is constant."""
    n_steps = len(u)
    switches = sorted({j * period_s + delay_s for j in range(n_steps)} | {k * period_s for k in range(n_steps + 1)})
    x, out, t_now = np.array(x0, dtype=float), [np.array(x0, dtype=float)], 0.0
    for t_next in switches:
        if t_next <= t_now + 1e-12:
            continue
        mid = 0.5 * (t_now + t_next)
        j = math.floor((mid - delay_s) / period_s + 1e-12)  # the command the hull gets in between
        uj = u[j] if 0 <= j < n_steps else np.zeros(b.shape[1])
        sol = solve_ivp(lambda _t, xx, uj=uj: a @ xx + b @ uj, (t_now, t_next), x, method="DOP853",
                        rtol=1e-12, atol=1e-14)
        x, t_now = sol.y[:, -1], t_next
        if abs(t_now / period_s - round(t_now / period_s)) < 1e-9:
            out.append(x.copy())
    return np.array(out[:n_steps + 1])


@pytest.mark.parametrize("delay_s", [0.0, 0.2, 0.345])
def test_delayed_zoh_matches_a_fine_integration(delay_s):
    """x_k+1 = Phi x_k + sum_j Gamma_j u_k-j (delayed_zoh: the delay as whole periods plus a
    fraction, the two pieces of each period by matrix exponentials) against DOP853 at rtol 1e-12
    through every switch of the delayed, held input, T = 0.1 s, 40 random commands: the
    thrusters' 0.345 s (3 periods + 0.045 s), a whole number of periods (0.2 s: the fraction
    zero), and no delay. Within 1e-10 of the state's size (the integrator's tolerance, not the
    formula's: a misplaced fraction is an error of order 1e-2)."""
    rng = np.random.default_rng(7)
    period = 0.1
    u = rng.normal(size=(40, 2))
    x0 = np.array([0.3, -0.2, 0.1])
    phi, gammas = sampled_loop.delayed_zoh(A_C, B_C, period, delay_s)
    assert set(gammas) == ({round(delay_s / period)} if delay_s in (0.0, 0.2) else {3, 4})
    x, xs = x0.copy(), [x0.copy()]
    for k in range(len(u)):
        x = phi @ x + sum(g @ u[k - j] for j, g in gammas.items() if k - j >= 0)
        xs.append(x.copy())
    reference = _integrate_delayed_zoh(A_C, B_C, period, delay_s, u, x0)
    assert np.abs(np.array(xs) - reference).max() < 1e-10 * np.abs(reference).max()


def test_era_realises_a_known_discrete_system():
    """realise (the eigensystem realisation algorithm) on 60 Markov parameters of a known 3-state,
    two-input discrete system with a feedthrough: a 3-state realisation (the Hankel matrix's rank)
    with the same eigenvalues (to 1e-9), the same impulse response (to 1e-12) and the same
    transfer function at points on and off the unit circle (to 1e-10): a similarity transform
    of the original."""
    a = np.array([[0.9, 0.2, 0.0], [-0.2, 0.9, 0.1], [0.0, 0.0, 0.5]])
    b = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, -0.3]])
    c = np.array([[0.4, -0.1, 0.7]])
    d = np.array([[0.2, -0.6]])
    known = sampled_loop.DiscreteSystem(a, b, c, d)
    h = sampled_loop.impulse(known, sampled_loop.MARKOV_STEPS)
    found = sampled_loop.realise(h)
    assert found.order == 3
    assert np.sort_complex(np.linalg.eigvals(found.a)) == pytest.approx(np.sort_complex(np.linalg.eigvals(a)), abs=1e-9)
    assert np.abs(sampled_loop.impulse(found, 80) - sampled_loop.impulse(known, 80)).max() < 1e-12
    for z in (np.exp(0.3j), np.exp(2.0j), 1.7 + 0.2j):
        def tf(s, z=z):
            return s.c @ np.linalg.solve(z * np.eye(s.order) - s.a, s.b) + s.d
        assert np.abs(tf(found) - tf(known)).max() < 1e-10


def test_a_memoryless_law_realises_as_its_gains():
    """Table 3.1's Lapierre on a straight path has no memory the loop sees: its realisation is
    the feedthrough alone, omega = -(0.556 theta + 0.896 y1) (SPEC 9's linearisation), to 1e-6."""
    pf = get("pf")
    law = sampled_loop.law_state_space(margins._law_maker(pf.formation.auv[0], pf.formation), 0.8,
                                       DYNAMIC_CONTROL_PERIOD_S)
    assert law.order == 0
    assert law.d[0] == pytest.approx([-0.896, -0.556], abs=1e-6)


@pytest.fixture(scope="module")
def table_3_1():
    """The exact sampled-data margins of pf's Lapierre on the hulls at 10 Hz, fed the heading and
    fed the course."""
    pf = get("pf")
    return {f: margins.scenario_margins(apply_overrides(pf, pf_feedback=f.value), "dynamic")["auv0"]
            for f in (PFFeedback.HEADING, PFFeedback.COURSE_WATER)}


def test_table_3_1_fed_the_course_matches_the_independent_audit(table_3_1):
    """SPEC 9's audit, its own model of the same loop (0.345 s = 3 periods + 0.045 s, the lag,
    the yaw PI with its feedforward and the Munk term on the measured sway, the sway dynamics):
    fed the course -16.2 deg at 0.918 rad/s, a growth of about 0.12 1/s. This model: -15.9 deg at
    0.911 rad/s, +0.128 1/s. Tolerance 0.5 deg: the two models differ in small choices that move
    the loop's phase at the crossover by some 0.3 deg (an effective thruster lag of 0.148 s in
    place of the vehicle file's 1 / 7.2115 = 0.139 s reproduces the audit's figures to 0.1 deg,
    0.0005 1/s and 0.002 rad/s: test below); 0.5 deg is 10 ms of loop delay at 0.9 rad/s, a
    tenth of a control period, far less than a structural error of the model would move it (a
    period's delay misplaced is 5 deg, the feedforward's half period 2.5 deg). Not
    ill-conditioned: the margin's sign is robust."""
    m = table_3_1[PFFeedback.COURSE_WATER]
    assert m.model == "sampled"
    assert m.phase_margin_deg == pytest.approx(-16.2, abs=0.5)
    assert m.crossover_radps == pytest.approx(0.918, abs=0.01)
    assert m.pole_rate_per_s == pytest.approx(0.12, abs=0.012)
    assert not m.ill_conditioned and m.predicted == "limit_cycle"


def test_table_3_1_fed_the_heading_matches_the_independent_audit(table_3_1):
    """Fed the heading the audit gives +2.3 deg at 0.794 rad/s, dominant poles -0.0172 +/-
    0.791j, and the phase within -185..-174 deg over 0.05-1.5 rad/s (ill-conditioned: the poles
    decide). This model: +2.2 deg at 0.791 rad/s, -0.0157 +/- 0.788j, ill-conditioned, so
    "converged" (fragile). The margin within 0.5 deg (as fed the course); the rate within 0.002
    1/s: near a margin of zero the rate moves some 0.01 1/s per degree of phase at the
    crossover, so the audit's 0.3 deg of phase difference is 0.0015 1/s here (the plant itself
    decides between the two: a probe from 0.02 m off the line fits -0.0157 1/s, and
    tests/test_probe.py holds the probe to this model); the frequency within 0.01 rad/s."""
    m = table_3_1[PFFeedback.HEADING]
    assert m.phase_margin_deg == pytest.approx(2.3, abs=0.5)
    assert m.crossover_radps == pytest.approx(0.794, abs=0.01)
    assert m.pole_rate_per_s == pytest.approx(-0.0172, abs=0.002)
    assert m.pole_freq_radps == pytest.approx(0.791, abs=0.01)
    assert m.damping_ratio == pytest.approx(-m.pole_rate_per_s / abs(complex(m.pole_rate_per_s, m.pole_freq_radps)))
    assert m.time_constant_s == pytest.approx(1.0 / abs(m.pole_rate_per_s))
    assert m.ill_conditioned and m.predicted == "converged" and m.fragile


def test_the_audits_figures_are_this_model_with_a_slower_lag():
    """What separates the two models is about 0.3 deg of phase at the crossover, which a
    thruster lag 7 % longer (0.148 s) supplies: with it this model gives the audit's -16.2 deg at
    0.918 rad/s fed the course and +2.3 deg at 0.794 rad/s with poles -0.0172 +/- 0.791j fed
    the heading, to 0.1 deg (the audit quotes tenths), 0.0005 1/s and 0.002 rad/s."""
    from dataclasses import replace

    pf = get("pf")
    slow = replace(margins.medusa_loop_model(pf.hull()), lag_s=0.148)
    heading, course = (margins.scenario_margins(apply_overrides(pf, pf_feedback=f.value), "dynamic", model=slow)["auv0"]
                       for f in (PFFeedback.HEADING, PFFeedback.COURSE_WATER))
    assert course.phase_margin_deg == pytest.approx(-16.2, abs=0.1)
    assert course.crossover_radps == pytest.approx(0.918, abs=0.002)
    assert heading.phase_margin_deg == pytest.approx(2.3, abs=0.1)
    assert heading.crossover_radps == pytest.approx(0.794, abs=0.002)
    assert heading.pole_rate_per_s == pytest.approx(-0.0172, abs=0.0005)
    assert heading.pole_freq_radps == pytest.approx(0.791, abs=0.002)


def test_the_kinematic_loop_sampled_at_10_hz_matches_the_audit():
    """The unicycle on the exact arc with the 10 Hz hold: the audit's 33.5 deg (36.2 deg
    continuous, 34.8 at 20 Hz: tests/test_validation.py), within 0.3 deg; the thesis code's
    explicit Euler step at the same rate lags half a period more on the cross-track path
    (31.4 deg)."""
    from medusa_sim.sim.run_settings import Integration

    pf = get("pf")
    arc = margins.scenario_margins(pf.with_overrides(method=Integration.EXACT), "kinematic", period_s=0.1)["auv0"]
    euler = margins.scenario_margins(pf, "kinematic", period_s=0.1)["auv0"]
    assert arc.phase_margin_deg == pytest.approx(33.5, abs=0.3)
    assert euler.phase_margin_deg == pytest.approx(31.4, abs=0.3)


def test_ill_conditioned_needs_a_decade_near_minus_180():
    """ill_conditioned on synthetic responses: a phase of -178 deg flat over 0.01-100 rad/s is
    ill-conditioned at any crossover in it; a phase through -180 deg at 1 rad/s with a slope of
    45 deg per decade leaves the 10 deg band within half a decade (not), and so does a loop
    without a crossover (NaN)."""
    w = np.logspace(-2, 2, 2001)
    flat = np.exp(1j * np.radians(-178.0)) * np.ones_like(w) / w
    assert margins.ill_conditioned(flat, w, 1.0)
    sloped = np.exp(1j * np.radians(-180.0 - 45.0 * np.log10(w))) / w
    assert not margins.ill_conditioned(sloped, w, 1.0)
    assert not margins.ill_conditioned(flat, w, math.nan)
