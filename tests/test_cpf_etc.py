"""Cooperative path following, event-triggered communications, and the thesis reproductions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.cpf import ContinuousCPF, CPFParams, Graph
from controllers.etc import Channel, TimeTrigger
from controllers.formation import AUVComm, AUVNetwork, AUVSetup, Comms, FormationSetup
from controllers.path_specs import CircleSpec, LawnMowerSpec
from medusa_sim.errors import ConfigError
from medusa_sim.output.metrics import coordination_error
from medusa_sim.sim import scenarios as sc
from medusa_sim.sim.loop import RunResult
from medusa_sim.sim.run_settings import Integration, RunSettings
from medusa_sim.sim.scenario import Scenario, simulate

TRIANGLE = np.ones((3, 3)) - np.eye(3)


def _na(r: RunResult) -> int:
    return len(r.scenario.formation.auv)


def _auv_gamma(r: RunResult) -> np.ndarray:
    """(K, Na) the AUVs' coordination states."""
    return r.control.gamma[:, :_na(r)]


def _auv_pf_error(r: RunResult) -> np.ndarray:
    """(K, Na) each AUV's distance to its virtual target [m]."""
    return r.control.pf_error_m[:, :_na(r)]


def _auv_speed(r: RunResult) -> np.ndarray:
    """(K, Na) the AUVs' surge commands [m/s]."""
    return r.surge_cmd_mps[:, :_na(r)]


def _auv_coordination_error(r: RunResult) -> np.ndarray:
    """(K, Na) true coordination error L_D gamma of the AUV network (gamma units)."""
    return coordination_error(_auv_gamma(r), r.scenario.formation.auv_network.adjacency)


def _three(network: AUVNetwork | None = None, duration_s: float = 250.0, comms: Comms | None = None,
           seed: int = 0):
    """Three vehicles on paths of different lengths (circles R 15 and 25, a lawn-mower), all at
    the same nominal rate gamma_dot = 0.003 /s, from different starts, on a complete graph
    (continuous CPF unless ``network`` says otherwise)."""
    paths = (CircleSpec((0.0, 0.0), 15.0), CircleSpec((0.0, 0.0), 25.0), LawnMowerSpec((-60, -40), 80, 20, 3))
    starts = ((-5.0, -20.0, 0.0), (10.0, -30.0, math.degrees(1.0)), (-70.0, -30.0, math.degrees(0.5)))
    rate = 0.003
    auvs = tuple(AUVSetup(p, start, rate * p.build().length, 0.15, s0_m=s0)
                 for p, start, s0 in zip(paths, starts, (0.0, 20.0, 5.0), strict=True))
    network = network or AUVNetwork(comm=AUVComm.CONTINUOUS, adjacency=TRIANGLE)
    return simulate(Scenario(FormationSetup(name="three", auv=auvs, auv_network=network, comms=comms or Comms()),
                             RunSettings(duration_s=duration_s, dt_s=0.05, method=Integration.EXACT, seed=seed)))


def test_graph_matrices_of_eq_4_1():
    g = Graph(TRIANGLE)
    np.testing.assert_allclose(g.laplacian, [[2, -1, -1], [-1, 2, -1], [-1, -1, 2]])
    np.testing.assert_allclose(g.normalised_laplacian, g.laplacian / 2)
    assert g.connected and g.lambda2 == pytest.approx(3.0)
    assert not Graph(np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0]])).connected


def test_continuous_cpf_three_vehicles_coordinate():
    """Coordination error (gamma units) below 1e-3 and speeds back on their profiles (1e-3 m/s)
    before the end, with every vehicle on its path."""
    r = _three()
    assert r.settle_time(_auv_coordination_error(r), 1e-3) < 200.0
    vp = np.array([a.speed_mps for a in r.scenario.formation.auv])
    assert np.abs(_auv_speed(r)[-1] - vp).max() < 1e-3
    assert _auv_pf_error(r)[-1].max() < 0.05


def test_disconnected_graph_refuses_to_start():
    params = CPFParams((0.5, 0.5, 0.5), (0.1,) * 3, (10.0,) * 3)
    with pytest.raises(ConfigError, match="disconnected"):
        ContinuousCPF(Graph(np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0]])), params)
    with pytest.raises(ConfigError, match="disconnected"):
        _three(AUVNetwork(comm=AUVComm.CONTINUOUS, adjacency=np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0.0]])))


def _etc(**run):
    return _three(AUVNetwork(comm=AUVComm.ETC, adjacency=TRIANGLE, trigger=TimeTrigger(0.002, 0.5, 1.0)),
                  duration_s=300.0, **run)


def test_etc_coordinates_with_few_broadcasts():
    """With the time trigger (c0 = 0.002) coordination reaches |eps| < 0.005 (gamma units; the
    trigger floor bounds what estimates can resolve) with far fewer broadcasts than control
    steps: under 2 % of the 3 x 6001 vehicle-steps."""
    r = _etc()
    assert r.settle_time(_auv_coordination_error(r), 0.005) < 250.0
    steps = r.control.broadcasts_auv.size
    assert r.control.broadcasts_auv.sum() < 0.02 * steps
    assert _auv_pf_error(r)[-1].max() < 0.05


def test_etc_with_loss_and_delay_still_coordinates_slower():
    """30 % message loss and a 2 s delay on every link: coordination still settles, later."""
    clean = _etc()
    lossy = _etc(comms=Comms(loss=0.3, delay_s=2.0), seed=11)
    t_clean = clean.settle_time(_auv_coordination_error(clean), 0.005)
    t_lossy = lossy.settle_time(_auv_coordination_error(lossy), 0.005)
    assert t_lossy < 290.0 and t_lossy >= t_clean
    lost = lossy.events["deliveries_auv"][:, 4] == 0
    assert 0.2 < lost.mean() < 0.4  # the seeded draws honour the 30 %
    delivered = lossy.events["deliveries_auv"][~lost]
    np.testing.assert_allclose(delivered[:, 1] - delivered[:, 0], 2.0)


def test_etc_dead_link_vehicles_follow_paths_on_estimates():
    """Vehicle 2 hears nothing (loss 1 on both links to it): everyone still follows its path,
    the two connected vehicles still coordinate with each other, and 2 keeps its estimates."""
    loss = np.zeros((3, 3))
    loss[:, 2] = loss[2, :] = 1.0
    r = _etc(comms=Comms(loss=loss))
    assert _auv_pf_error(r)[-1].max() < 0.05
    pair = _auv_gamma(r)[:, 0] - _auv_gamma(r)[:, 1]
    assert abs(pair[-1]) < 0.01


def test_gamma_wrap_on_a_closed_path_gives_no_error_spike():
    """Two coordinated vehicles on circles run past gamma = 1: gamma stays unwrapped and the
    coordination error never jumps (|eps| stays at its converged value)."""
    cpf = sc.get("cpf")
    r = simulate(cpf.with_keys({"auv[0].start": [0.0, -25.0, 0.0], "auv[1].start": [0.0, -20.0, 0.0],
                                "duration_s": 400.0, "method": "exact"}))
    assert _auv_gamma(r)[-1].min() > 1.1
    assert np.abs(_auv_coordination_error(r)).max() < 1e-3
    assert np.abs(np.diff(_auv_coordination_error(r), axis=0)).max() < 1e-4


def test_reproduction_pf_thesis_setup():
    """Section 3.2.3 with the thesis code's step and Euler integration: converges."""
    r = simulate(sc.get("pf"))
    assert r.scenario.run.grid("pf") == pytest.approx((200 / 3999, 4000))
    assert r.settle_time(_auv_pf_error(r), 0.05) < 100.0
    assert _auv_pf_error(r)[-1, 0] < 1e-3


def test_reproduction_cpf_etc_broadcasts():
    """Section 4.2.2 with the thesis-code setup: both vehicles on their paths, coordinated within
    the time trigger's floor c0 = 0.01, speeds back on their profiles, and a broadcast total
    within 15 % of the thesis's 107."""
    r = simulate(sc.get("cpf_etc"))
    total = int(r.control.broadcasts_auv.sum())
    assert abs(total - 107) <= 0.15 * 107, r.control.broadcasts_auv.sum(axis=0)
    assert _auv_pf_error(r)[-1].max() < 0.01
    assert np.abs(_auv_coordination_error(r)[len(r.t_s) // 2:]).max() < 0.01
    np.testing.assert_allclose(_auv_speed(r)[-1], [a.speed_mps for a in r.scenario.formation.auv], atol=1e-3)


@pytest.mark.parametrize(("make", "message"), [
    (lambda: Graph(np.array([[0, 1], [0, 0]])), "not symmetric"),
    (lambda: CPFParams((0.5,), (-0.1,), (10.0,)), r"cpf\.gains\[0\]"),
    (lambda: Channel(2, loss=1.5), "loss"),
    (lambda: sc.get("nope"), "unknown scenario"),
    (lambda: sc.get("pf", warp_speed=9), r"unknown field\(s\) \['warp_speed'\]"),
    (lambda: TimeTrigger(c0=-1.0), "time_trigger.c0"),
])
def test_bad_input_names_the_field(make, message):
    with pytest.raises(ConfigError, match=message):
        make()


def test_same_seed_same_run():
    a = _etc(comms=Comms(loss=0.3), seed=5)
    b = _etc(comms=Comms(loss=0.3), seed=5)
    na = _na(a)
    assert a.pose_ned[:, :na].tobytes() == b.pose_ned[:, :na].tobytes()
    assert np.array_equal(a.control.broadcasts_auv, b.control.broadcasts_auv)
    assert math.isfinite(a.settle_time(_auv_pf_error(a), 0.05))
