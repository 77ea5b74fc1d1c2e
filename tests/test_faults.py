"""Thruster faults with an end: the syntax, the plant's thrusters during and after a
fault, motors off on the unicycle, and the thesis code's extreme case, cmfc_filters_motor_loss."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from medusa_sim.cli import _fault_arg
from medusa_sim.output.metrics import compute, filter_errors, network_coordination
from medusa_sim.output.verdict import LOST_M
from medusa_sim.sim.config import apply_overrides
from medusa_sim.sim.scenario import simulate, with_fault_free_plan
from medusa_sim.sim.scenarios import get
from medusa_sim.vehicle.currents import ConstantCurrent
from medusa_sim.vehicle.thrusters import ThrusterFault


def test_fault_syntax() -> None:
    """VEHICLE:THRUSTER:START[-END]:KIND[:VALUE]: VALUE is the lost fraction of a loss and the
    held thrust of a stuck thruster; no END is a fault that never ends."""
    assert _fault_arg("auv1:both:500-700:loss") == {"vehicle": "auv1", "thruster": "both", "kind": "loss",
                                                    "t_start_s": 500.0, "t_end_s": 700.0}
    assert _fault_arg("asv0:stbd:50:stuck:10") == {"vehicle": "asv0", "thruster": "stbd", "kind": "stuck",
                                                   "t_start_s": 50.0, "stuck_thrust_n": 10.0}
    sc = apply_overrides(get("cpf"), faults=[_fault_arg("auv0:port:1.5:loss:0.25")])
    assert sc.faults == (ThrusterFault("auv0", "port", 1.5, "loss", 0.25),)
    assert math.isinf(sc.faults[0].t_end_s)


def test_thrusters_heal_when_a_fault_ends(one_vehicle) -> None:
    """Both thrusters commanded 20 N; a total loss from 2 to 4 s and a port thruster stuck at 5 N
    from 6 to 8 s. Delivered thrust: the command before, zero within the loss (the gain is 0, so
    exactly), 5 N on port after the stuck thruster's lag, and the command again once each fault
    has ended. Tolerance 1e-3 N: the slowest settling here is the start, 1.9 s less the 0.345 s
    delay of a 0.14 s lag, 20 N exp(-1.555 / 0.14) = 3e-4 N."""
    plant = one_vehicle(faults=[ThrusterFault("medusa", "both", 2.0, "loss", 1.0, t_end_s=4.0),
                                ThrusterFault("medusa", "port", 6.0, "stuck", stuck_thrust_n=5.0, t_end_s=8.0)])
    plant.command_thrust(np.array([[20.0, 20.0]]))
    seen = {}
    for t_probe in (1.9, 3.9, 5.9, 7.9, 9.9):
        plant.run_until(t_probe)
        seen[t_probe] = plant.thrust_n[0].copy()
    np.testing.assert_allclose(seen[1.9], [20.0, 20.0], atol=1e-3)
    np.testing.assert_array_equal(seen[3.9], [0.0, 0.0])
    np.testing.assert_allclose(seen[5.9], [20.0, 20.0], atol=1e-3)
    np.testing.assert_allclose(seen[7.9], [5.0, 20.0], atol=1e-3)
    np.testing.assert_allclose(seen[9.9], [20.0, 20.0], atol=1e-3)


def test_motors_off_stop_the_unicycle() -> None:
    """Kinematic motors off (both thrusters, total loss) from 10 to 20 s: the vehicle only drifts
    with the current (its displacement is the current times the window, to rounding) and keeps
    its heading; the record shows no speed through the water; after 20 s it moves through the
    water again (at pf's 0.8 m/s, so over the last 10 s it leaves the current's drift by more
    than half of 8 m, allowing for the arc of its circle)."""
    sc = apply_overrides(get("pf"), duration_s=30.0, faults=[_fault_arg("auv0:both:10-20:loss")],
                         current={"speed_mps": 0.1, "direction_deg": 90.0})
    res = simulate(sc, "kinematic")
    t, dt = res.t_s, res.dt_s
    k0, k1 = math.floor(10.0 / dt + 0.5), math.floor(20.0 / dt + 0.5)  # the nearest control steps
    drift = res.pose_ned[k1, 0, :2] - res.pose_ned[k0, 0, :2]
    vc = ConstantCurrent.from_degrees(0.1, 90.0).sample(0.0)[0]
    np.testing.assert_allclose(drift, vc * (t[k1] - t[k0]), atol=1e-9)
    assert res.pose_ned[k1, 0, 2] == pytest.approx(res.pose_ned[k0, 0, 2], abs=1e-12)
    assert np.all(res.nu_r_body[k0:k1, 0, 0] == 0.0)
    assert np.all(res.nu_r_body[k1:, 0, 0] > 0.0)
    own = res.pose_ned[-1, 0, :2] - res.pose_ned[k1, 0, :2] - vc * (t[-1] - t[k1])
    assert np.hypot(*own) > 4.0, own
    forever = simulate(apply_overrides(sc, faults=[_fault_arg("auv0:both:10:loss")]), "kinematic")
    assert np.all(forever.nu_r_body[k0:, 0, 0] == 0.0)  # a fault without an end stops it for good


def test_partial_faults_need_the_dynamic_plant() -> None:
    """A unicycle has no thrusters: only motors off has a kinematic meaning."""
    from medusa_sim.errors import ConfigError

    sc = apply_overrides(get("pf"), duration_s=5.0, faults=[_fault_arg("auv0:both:1:loss:0.5")])
    with pytest.raises(ConfigError, match="need --mode dynamic"):
        simulate(sc, "kinematic")


@pytest.fixture(scope="module")
def motor_loss_dynamic():
    """cmfc_filters_motor_loss on the hulls, its whole 1000 s (the recovery after 700 s is what
    it shows); the fault-free plan is run only by the test that reads it."""
    return simulate(get("cmfc_filters_motor_loss"), "dynamic")


def test_motor_loss_recovers_after_700_s(motor_loss_dynamic) -> None:
    """The thesis code's extreme case on the dynamics: AUV 1's motors off from 500 to 700 s. The
    DVL measures the stopped hull (not the commanded speed, as the thesis code's did), so the
    CKFs stay found through the stall (below LOST_M = 5 m; no fixes are sent then, so they
    dead-reckon: 1.7-3.4 m measured); after 700 s every CKF and EKF error returns below 0.5 m
    (checked over the last 100 s) and the AUVs' and the circle - elected AUV coordination errors
    are below 0.01 by the end (the issue's thresholds; measured 0.41 m, 1.0e-3 and 1.1e-3)."""
    res = motor_loss_dynamic
    late = res.t_s >= res.t_s[-1] - 100.0
    during = (res.t_s >= 500.0) & (res.t_s < 700.0)
    assert filter_errors(res, "ckf")[during].max() < LOST_M
    for kind in ("ekf", "ckf"):
        err = filter_errors(res, kind)
        assert err[late].max() < 0.5, (kind, err[late].max(axis=0))
    coordination = network_coordination(res)
    assert coordination["auv"][-1] < 0.01 and coordination["cmfc"][-1] < 0.01, {
        k: v[-1] for k, v in coordination.items()}
    # motors off: the hull coasts down under its quadratic damping (u ~ 1 / t: 0.05 m/s at 520 s)
    stopped = (res.t_s >= 501.0) & (res.t_s < 700.0)
    surge = res.nu_r_body[stopped, 1, 0]
    assert np.all(np.diff(surge) <= 1e-9) and surge[-1] < 0.01, surge[[0, -1]]


def test_progress_shows_the_stalled_mission(motor_loss_dynamic) -> None:
    """progress is the gamma gained against the same scenario without its faults. AUV 1 stalls
    for 200 s; coordination spreads the deficit over the three AUVs (the CPF corrections move
    gammas towards each other, not ahead of the plan), so each ends at least 200 s / 3 behind,
    progress at most 1 - 66.7 / 1000 < 0.95, and none loses more than the stall itself (after it
    they run at up to their SCPF speeds; measured 136-142 s). The plan against itself reads 1
    and no time lost, exactly."""
    planned = with_fault_free_plan(motor_loss_dynamic)
    m = compute(planned)["vehicles"]
    for name in ("auv0", "auv1", "auv2"):
        assert m[name]["progress"] < 0.95, m[name]
        assert 200.0 / 3 < m[name]["mission_time_lost_s"] < 200.0, m[name]
    plan = planned.events["fault_free_gamma"]
    itself = replace(planned, control=planned.control.replace(gamma=plan))
    for v in list(compute(itself)["vehicles"].values())[:3]:
        assert v["progress"] == 1.0 and v["mission_time_lost_s"] == 0.0
    assert compute(simulate(get("cmfc_filters", duration_s=20.0), "kinematic"))["vehicles"]["auv0"]["progress"] is None


def test_sweep_of_a_faulty_scenario_measures_progress_against_its_plan(tmp_path):
    """Each sweep point with a fault carries its progress against the fault-free plan, as run and
    campaign do (sweep ran no plan, so its progress was null): auv0's motors off for 20 of 80 s
    leave it between 0 and 1 of its plan (measured 0.60-0.65 kinematic, 0.80-0.84 dynamic)."""
    import json

    from medusa_sim.cli import main

    out = tmp_path / "sweep"
    assert main(["--quiet", "sweep", "cpf", "--param", "pf.gamma=0.3,0.5", "--mode", "kinematic", "--duration", "80",
                 "--fault", "auv0:both:10-30:loss", "--out", str(out)]) == 0
    rows = json.loads((out / "sweep.json").read_text())
    assert all(0.0 < r["metrics"]["vehicles"]["auv0"]["progress"] < 1.0 for r in rows)
