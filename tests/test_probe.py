"""The probe: each design's predicted dominant pole (the exact sampled-data model) against the
rate a run on the hulls shows from 0.2 m off a straight path."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from medusa_sim.output.compare import probe_lines
from medusa_sim.sim import margins
from medusa_sim.sim.margins import PROBE_ABS_TOL_PER_S, PROBE_REL_TOL


@pytest.fixture(scope="module")
def rows():
    """Every case of margins.probe_cases probed once (one short dynamic run each, its length the
    shortest that the prediction says decides: 30 s for a fast decay, 234 s for the thin-margin
    Lapierre's 64 s time constant, 14 s for a growth that leaves the small-signal range)."""
    return {name: p for name, _, p in margins.probe_rows()}


def test_the_cases_are_every_built_in_law_farols_and_the_example(rows):
    """Six built-in laws (the registry's), the example plug-in law, farol's design, and a growing
    error (Table 3.1's Lapierre fed the course)."""
    from controllers.pf import LawName

    assert set(rows) == {law.value for law in LawName} | {"CourseLOS (example)", "pf_farol",
                                                          "lapierre fed the course"}
    assert len(LawName) == 6


@pytest.mark.parametrize("case", [
    "lapierre", "los_enclosure", "los_lookahead", "los_circular", "ilos", "micaelli_samson", "CourseLOS (example)",
    "pf_farol", "lapierre fed the course"])
def test_the_probe_rate_is_the_predicted_one(rows, case):
    """The fitted rate (the slowest strong mode of the run's cross-track error, by the matrix
    pencil from the run alone; the envelope's rate for a growth that leaves the small-signal
    range within two periods) within PROBE_REL_TOL (20 %) of the dominant pole's real part, or
    PROBE_ABS_TOL_PER_S (0.005 1/s). Measured: every decay within 2 % (Lapierre's thin margin,
    -0.0154 against -0.0157 1/s: its error is fitted once halved, where the large-signal
    slowing has passed), the growth within 8 % (+0.1175 against +0.1278 1/s: from 0.2 m it
    leaves 1 m within 13 s, so its window starts at 5 s, before the start's faster modes have
    died out; not amplitude: from 0.02 m, over 8-27 s up to the same 1 m, the pencil and the
    envelope both give +0.127, and from 2 mm +0.1278). The sign and, for an oscillating pole,
    the frequency are the model's too (within 5 %)."""
    p = rows[case]
    predicted = p.margins.pole_rate_per_s
    assert abs(p.fitted_rate_per_s - predicted) <= max(PROBE_REL_TOL * abs(predicted), PROBE_ABS_TOL_PER_S)
    assert p.agrees and p.ratio == pytest.approx(p.fitted_rate_per_s / predicted)
    assert math.copysign(1.0, p.fitted_rate_per_s) == math.copysign(1.0, predicted)
    if p.method == "pencil" and p.margins.pole_freq_radps > 0:
        assert p.fitted_freq_radps == pytest.approx(p.margins.pole_freq_radps, rel=0.05)
    assert p.method == ("envelope" if predicted > 0 else "pencil")
    assert p.window_s[1] > p.window_s[0]


def test_the_thin_margin_is_ill_conditioned_and_the_poles_decide(rows):
    """Table 3.1's Lapierre fed the heading: +2.2 deg, ill-conditioned, predicted "converged"
    from its decaying poles, and the probe decays (a margin-only verdict, "marginal", could not
    have said which)."""
    m = rows["lapierre"].margins
    assert m.ill_conditioned and m.predicted == "converged"
    assert rows["lapierre"].fitted_rate_per_s < 0
    assert not any(rows[c].margins.ill_conditioned for c in rows if c != "lapierre")


def test_the_probe_table_and_lines(rows):
    """probe_table has a row per case with the predicted pole and the fitted rate as printed in
    ProbeResult.summary; validate's lines (compare.probe_lines) say "agrees" for each."""
    cases = list(rows)
    text = margins.probe_table([(c, "heading", rows[c]) for c in cases])
    lines = text.splitlines()
    assert len(lines) == 2 + len(cases)
    for c, line in zip(cases, lines[2:], strict=True):
        assert line.startswith(f"| {c} |") and f"{rows[c].fitted_rate_per_s:+.4f}" in line
    printed = probe_lines(rows)
    assert len(printed) == len(cases) and all(line.endswith("agrees") for line in printed)
    assert json.dumps(rows["lapierre"].as_dict())  # JSON-safe


def test_dominant_mode_fit_recovers_known_modes():
    """The matrix pencil on a synthetic free response (no model): 0.2 exp(-0.05 t) cos(0.8 t) plus
    a fast 0.5 exp(-0.6 t), sampled at 10 Hz over 60 s: the slowest strong mode is -0.05 +
    0.8j to 1e-6, though the fast one starts larger; a line through the peaks of |y| is the
    slow decay where it dominates (after 20 s) to 1 %."""
    t = np.arange(0.0, 60.0, 0.1)
    y = 0.2 * np.exp(-0.05 * t) * np.cos(0.8 * t) + 0.5 * np.exp(-0.6 * t)
    mode, _, _ = margins.dominant_mode_fit(t, y)
    assert mode.real == pytest.approx(-0.05, abs=1e-6) and mode.imag == pytest.approx(0.8, abs=1e-6)
    rate, peaks, _ = margins.envelope_rate(t, y, 20.0, 60.0)
    assert peaks >= 3 and rate == pytest.approx(-0.05, rel=0.01)


def test_farols_crossover_pair_is_in_the_run():
    """pf_farol's exact margin (19.5 deg, against the continuous model's 31 deg) comes from a
    lightly damped pair near the crossover, -0.277 +/- 1.910j (damping 0.14), not the dominant
    real pole the probe checks. The run shows it: the matrix pencil on its cross-track error over
    3-23 s (before that pair has decayed into the floor) finds a mode within 3 % of it in rate
    and 1 % in frequency, and the slower pair -0.413 +/- 0.496j likewise."""
    from medusa_sim.sim.loop import Mode
    from medusa_sim.sim.scenarios import get

    sc = get("pf_farol")
    loop, _, _ = margins.vehicle_loops(sc, "dynamic")["auv0"]
    z = loop.closed_loop_poles()
    poles = np.log(z[np.abs(z) > 1e-9]) / loop.period_s
    t, pose = margins._run_probe(margins._probe_scenario(sc, 25.0), Mode.DYNAMIC, None)
    sel = (t >= 3.0) & (t <= 23.0)
    _, modes, _ = margins.dominant_mode_fit(t[sel], pose[sel, 0, 1])
    for freq in (1.910, 0.496):
        pole = poles[np.argmin(np.abs(poles.imag - freq))]
        assert pole.imag == pytest.approx(freq, abs=0.001)
        found = modes[np.argmin(np.abs(modes - pole))]
        assert found.real == pytest.approx(pole.real, rel=0.03) and found.imag == pytest.approx(pole.imag, rel=0.01)


def test_validate_probe_prints_and_records_the_probes(tmp_path, capsys):
    """``medusa-sim validate pf_line --pf-law los_lookahead --probe`` (a fast decay: a 31 s probe):
    a line per AUV with the predicted and fitted rates, the method and the comparison's verdict;
    comparison.json's "probes" and comparison.md carry the same (the probe plans its own run,
    whatever --duration gives the main runs)."""
    from medusa_sim.cli import main

    out = tmp_path / "val"
    assert main(["--quiet", "validate", "pf_line", "--pf-law", "los_lookahead", "--duration", "20", "--out", str(out),
                 "--probe"]) == 0
    printed = capsys.readouterr().out
    line = next(ln for ln in printed.splitlines() if ln.strip().startswith("probe auv0:"))
    assert "predicted -0.1478 1/s" in line and "(pencil, ratio 1.00" in line and line.endswith("agrees")
    table = json.loads((out / "comparison.json").read_text())
    p = table["probes"]["auv0"]
    assert p["agrees"] and p["method"] == "pencil"
    assert p["predicted_rate_per_s"] == pytest.approx(table["margins"]["dynamic"]["auv0"]["pole_rate_per_s"])
    assert "probe auv0:" in (out / "comparison.md").read_text()
