"""Path-following laws of Chapter 3 on the kinematic plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.kinematics import TurnRateLimit
from controllers.paths import Lemniscate, Line, circle, lawn_mower
from controllers.pf import (
    CircularLOS,
    EnclosureLOS,
    LapierrePF,
    LookaheadLOS,
    MauryaILOS,
    MicaelliSamson,
)
from medusa_sim.errors import ConfigError
from medusa_sim.sim.kinematic import KinematicPlant

DT = 0.05  # the thesis's control step


def _run(law, pose, v=0.8, duration=300.0, current=(0.0, 0.0)):
    plant = KinematicPlant(np.array([pose]), current_ned=current)
    n = int(round(duration / DT))
    dist, lyap, cross = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        out = law.step(*plant.pose[0], v, DT)
        dist[k], lyap[k], cross[k] = out.distance, out.lyapunov, out.y1
        plant.step(np.array([v]), np.array([out.omega]), DT)
    return dist, lyap, cross


def _settle(series, threshold):
    bad = np.flatnonzero(np.abs(series) >= threshold)
    return 0.0 if bad.size == 0 else (bad[-1] + 1) * DT


PATHS = {
    "line": Line((0.0, 0.0), 0.3, 2000.0),
    "circle": circle((10.0, 5.0), 25.0),
    "lawn_mower": lawn_mower((0.0, 0.0), 120.0, 40.0, 3),
    "lemniscate": Lemniscate((0.0, 0.0), 40.0),
}


def _away_starts(path, offsets=(50.0, 30.0, -50.0)):
    """Starts up to 50 m off the path, at the normal through s = 5 m, heading straight away."""
    x, y, th, _ = path.point(5.0)
    nx, ny = -math.sin(th), math.cos(th)
    return [(x + d * nx, y + d * ny, math.atan2(d * ny, d * nx)) for d in offsets]


@pytest.mark.parametrize("name", list(PATHS))
def test_lapierre_converges_from_far_and_v1_never_grows(name):
    """Distance to the virtual target falls below 0.05 m and stays (before 250 s of 300 s),
    and V1 (Eq. 3.66) never increases between control steps by more than the integration error.

    The plant is integrated exactly under held commands; only the virtual target is Euler-stepped
    and the commands are held, so the one-step change of V1 is the exact V1_dot <= 0 (Eq. 3.69)
    plus an O(dt^2) remainder: we bound each increase by dt^2 max|V1''| measured on the run.
    """
    path = PATHS[name]
    for pose in _away_starts(path):
        dist, lyap, _ = _run(LapierrePF(path), pose)
        assert _settle(dist, 0.05) < 250.0, (name, pose)
        v_ddot = np.abs(np.diff(lyap, 2)).max() / DT**2
        assert np.diff(lyap).max() <= DT**2 * v_ddot + 1e-12


@pytest.mark.parametrize("law_name", ["enclosure", "lookahead", "circular"])
@pytest.mark.parametrize("path_name", ["line", "circle"])
def test_los_laws_converge(law_name, path_name):
    """Each LOS law brings the cross-track error below 0.05 m on a line and on a circle
    (circular LOS follows the vehicle's projection, so it is defined on the line too, where it is
    lookahead LOS)."""
    path = PATHS[path_name]
    if law_name == "enclosure":
        law = EnclosureLOS(path, radius=8.0)
    elif law_name == "lookahead":
        law = LookaheadLOS(path, lookahead_m=6.0)
    else:
        law = CircularLOS(path, lookahead_m=6.0)
    start = (path.point(5.0)[0] + 12.0, path.point(5.0)[1] - 9.0, 1.0)
    _, _, cross = _run(law, start, duration=200.0)
    assert _settle(cross, 0.05) < 150.0


def test_integral_los_removes_the_cross_current_offset():
    """A 0.2 m/s current across a North-going line at 0.8 m/s: plain lookahead LOS settles at the
    offset where U sin(atan(-e/Delta)) + v_c = 0, i.e. e = Delta tan(asin(v_c / U)) (within 1 %);
    Maurya's integral LOS drives the same offset below 5 cm by crabbing into the current."""
    line = Line((0.0, 0.0), 0.0, 5000.0)
    u, vc, delta = 0.8, 0.2, 6.0
    _, _, e_plain = _run(LookaheadLOS(line, lookahead_m=delta), (0, 3, 0), u, 400.0, (0.0, vc))
    expected = delta * math.tan(math.asin(vc / u))
    assert e_plain[-1] == pytest.approx(expected, rel=0.01)
    _, _, e_ilos = _run(MauryaILOS(line, k1=0.2, k2=0.01, speed_mps=u), (0, 3, 0), u, 400.0, (0.0, vc))
    assert abs(e_ilos[-1]) < 0.05 and _settle(e_ilos, 0.05) < 350.0


def test_micaelli_samson_converges_inside_its_tube_and_refuses_outside():
    """On a R 25 m circle (c_max = 0.04 /m) from 15 m outside and 20 m inside the circle the
    cross-track error converges and V (Eq. 3.44) does not grow; from 30 m outside
    (|y| > 1/c_max, where g_y of Eq. 3.53 is undefined) the law refuses to start."""
    path = PATHS["circle"]
    for offset in (-15.0, 20.0):
        x, y, th, _ = path.point(0.0)
        nx, ny = -math.sin(th), math.cos(th)
        law = MicaelliSamson(path, c_max=1 / 25)
        _, lyap, cross = _run(law, (x + offset * nx, y + offset * ny, th + 0.5), duration=200.0)
        assert _settle(cross, 0.05) < 150.0
        assert np.diff(lyap).max() < 1e-3
    x, y, th, _ = path.point(0.0)
    with pytest.raises(ConfigError, match="outside the tube"):
        MicaelliSamson(path, c_max=1 / 25).step(x, y - 30.0, th, 0.8, DT)


def test_turn_rate_limits():
    plant = KinematicPlant(np.zeros((2, 3)), [TurnRateLimit("clip", 0.5), TurnRateLimit("tanh", math.pi / 4)])
    w = plant.step(np.array([1.0, 1.0]), np.array([2.0, 2.0]), 0.1)
    np.testing.assert_allclose(w, [0.5, math.pi / 4 * math.tanh(2.0)])


def test_exact_plant_follows_a_circle_exactly():
    """Held v and omega trace a circle of radius v / omega whatever the step."""
    plant = KinematicPlant(np.array([[0.0, 0.0, 0.0]]))
    for _ in range(100):
        plant.step(np.array([1.0]), np.array([0.1]), 0.7)
    x, y, _ = plant.pose[0]
    assert math.hypot(x - 0.0, y - 10.0) == pytest.approx(10.0, abs=1e-9)


@pytest.mark.parametrize("bad", [dict(k2=-0.3), dict(theta_a=4.0), dict(delta_form="book")])
def test_bad_gains_are_refused(bad):
    from controllers.pf import LapierreParams
    with pytest.raises(ConfigError, match="lapierre"):
        LapierreParams(**bad)


def test_nan_pose_is_refused():
    law = LapierrePF(PATHS["circle"])
    with pytest.raises(ConfigError, match="lapierre: pose or speed is not finite"):
        law.step(float("nan"), 0.0, 0.0, 0.8, DT)
