"""Paths with known curvature: geometry, periodicity, closest point, bad input."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from controllers.paths import Arc, CompositePath, Lemniscate, Line, circle, lawn_mower
from medusa_sim.errors import ConfigError

PATHS = {
    "line": Line((1.0, 2.0), 0.7, 80.0),
    "circle_cw": circle((10.0, 5.0), 25.0),
    "circle_ccw": circle((0.0, 0.0), 12.0, clockwise=False),
    "arc": Arc((0.0, 0.0), 10.0, 0.3, -2.0),
    "lawn_mower": lawn_mower((0.0, 0.0), 60.0, 20.0, 4, heading_rad=0.4),
    "lemniscate": Lemniscate((3.0, -4.0), 30.0),
}


@pytest.mark.parametrize("name", list(PATHS))
def test_tangent_and_curvature_match_finite_differences(name):
    """d p/ds is the unit tangent at theta_c and d theta_c / ds is the curvature (to 1e-5),
    checked away from the lawn-mower's curvature jumps."""
    path = PATHS[name]
    h = 1e-4
    for s in np.linspace(0.013, path.length * 0.987, 37):
        x0, y0, th0, k0 = path.point(s - h)
        x1, y1, th1, k1 = path.point(s + h)
        if abs(k1 - k0) > 1e-6 and name == "lawn_mower":
            continue
        _, _, th, kappa = path.point(s)
        assert math.hypot(x1 - x0, y1 - y0) / (2 * h) == pytest.approx(1.0, abs=1e-5)
        assert math.remainder(math.atan2(y1 - y0, x1 - x0) - th, 2 * math.pi) == pytest.approx(0, abs=1e-5)
        assert math.remainder(th1 - th0, 2 * math.pi) / (2 * h) == pytest.approx(kappa, abs=1e-4)


@pytest.mark.parametrize("name", list(PATHS))
def test_frame_carries_the_tangent_direction(name):
    """frame(s) is point(s) plus (cos theta_c, sin theta_c), which each path forms without
    trigonometry of theta_c (an arc from its polar angle, the lemniscate from its derivative):
    equal to math.cos / math.sin of theta_c to 1e-12 (rounding of a few operations on O(1)
    numbers), on the path and beyond an open path's ends (its straight extensions)."""
    path = PATHS[name]
    for s in np.linspace(-0.2 * path.length, 1.2 * path.length, 53):
        frame = path.frame(float(s))
        assert frame[:4] == path.point(float(s))
        assert frame[4] == pytest.approx(math.cos(frame[2]), abs=1e-12)
        assert frame[5] == pytest.approx(math.sin(frame[2]), abs=1e-12)


def test_lengths_and_signs():
    """Lengths from geometry; a clockwise NED circle (x towards y) turns to starboard (+)."""
    assert PATHS["circle_cw"].length == pytest.approx(2 * math.pi * 25)
    assert PATHS["circle_cw"].curvature(3.0) == pytest.approx(1 / 25)
    assert PATHS["circle_ccw"].curvature(3.0) == pytest.approx(-1 / 12)
    assert PATHS["lawn_mower"].length == pytest.approx(4 * 60 + 3 * math.pi * 10)
    # the lemniscate's length is 5.2441151 a (the lemniscate constant times 2 a)
    assert PATHS["lemniscate"].length == pytest.approx(5.2441151085 * 30.0, rel=1e-7)
    x, y = PATHS["circle_cw"].position(0.0)
    assert (x, y) == pytest.approx((10.0, -20.0))  # SPEC 6: starts at (cx, cy - R)


@pytest.mark.parametrize("name", ["circle_cw", "lemniscate"])
def test_closed_paths_are_periodic(name):
    path = PATHS[name]
    for s in (0.0, 7.3, 55.5):
        np.testing.assert_allclose(path.point(s + path.length), path.point(s), atol=1e-9)
        np.testing.assert_allclose(path.point(s - 2 * path.length), path.point(s), atol=1e-9)


@pytest.mark.parametrize("name", list(PATHS))
def test_closest_point_is_the_foot_of_the_perpendicular(name):
    """For points near the path, the closest s is where (q - p(s)) is normal to the tangent,
    and no sampled point of the path is closer."""
    path = PATHS[name]
    rng = np.random.default_rng(4)
    dense = path.sample(20000)
    for s_true in rng.uniform(0.05 * path.length, 0.95 * path.length, 8):
        x, y, th, _ = path.point(s_true)
        q = (x - 1.5 * math.sin(th), y + 1.5 * math.cos(th))
        s = path.closest(*q)
        px, py, th_c, _ = path.point(s)
        d = math.hypot(q[0] - px, q[1] - py)
        assert d <= np.hypot(dense[:, 0] - q[0], dense[:, 1] - q[1]).min() + 1e-6
        assert abs((q[0] - px) * math.cos(th_c) + (q[1] - py) * math.sin(th_c)) < 1e-6


def test_bad_paths_are_refused():
    with pytest.raises(ConfigError, match="path length"):
        Line((0, 0), 0.0, 0.0)
    with pytest.raises(ConfigError, match="radius"):
        Arc((0, 0), -1.0, 0.0, 1.0)
    with pytest.raises(ConfigError, match="unknown section type"):
        CompositePath([Line((0, 0), 0.0, 5.0), "arc"])
    with pytest.raises(ConfigError, match="do not join"):
        CompositePath([Line((0, 0), 0.0, 5.0), Line((9, 0), 0.0, 5.0)])


def test_controllers_do_not_import_mujoco_or_rerun():
    """The same controller objects must run without the simulator (layout rule)."""
    code = ("import sys, controllers.paths, controllers.pf, controllers.cpf, controllers.etc, "
            "controllers.kinematics, controllers.formation, controllers.interface, controllers.filters, "
            "controllers.mpf, controllers.cmfc, inner_loops; "
            "print(any(m.split('.')[0] in ('mujoco', 'rerun', 'dm_control') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("name", sorted(PATHS))
def test_vectorised_distance_equals_a_dense_brute_force(name):
    """Path.distance (closed forms for lines and arcs, the nearest section of a composite, a
    polyline for the lemniscate) against the minimum over 200 001 points of the path, for points
    up to 15 m from it. The brute force's nearest point is within half its spacing h of the true
    foot, so it exceeds the true distance by at most h / 2; the lemniscate's polyline adds its
    chord error kappa_max h_poly^2 / 8 (3 / a (L / 4000)^2 / 8, 2e-5 m here)."""
    path = PATHS[name]
    rng = np.random.default_rng(3)
    s = rng.uniform(0.0, path.length, 60)
    base = np.array([path.position(v) for v in s])
    xy = base + rng.uniform(-15.0, 15.0, base.shape)
    dense = np.array([path.position(v) for v in np.linspace(0.0, path.length, 200_001)])
    brute = np.array([np.min(np.hypot(*(dense - p).T)) for p in xy])
    h = path.length / 200_000
    chord = path.max_curvature * (path.length / 4000) ** 2 / 8 if name == "lemniscate" else 0.0
    gap = brute - path.distance(xy)
    assert np.all(gap >= -chord - 1e-12) and np.all(gap <= h / 2 + chord + 1e-12), gap
