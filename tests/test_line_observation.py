"""The compiled observation of one AUV on a line (medusa_sim.envs.line_observation) gives the
readable Observer.observe's bits, field by field, and leaves the observer in the same state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.interface import Measurements
from medusa_sim.envs.task import Observer, RewardWeights, auvs_only, resolve_scenario

#: The default weights, others, and negative ones (a weight of either sign times a zero error).
WEIGHTS = (RewardWeights(), RewardWeights(2.0, 0.5, 0.01, 3.0), RewardWeights(-1.0, -2.0, -0.5, -4.0))


def _measurements(rng, line_start, scale):
    pose = np.array([[line_start[0] + scale * rng.normal(), line_start[1] + scale * rng.normal(),
                      rng.uniform(-20.0, 20.0)]])
    return Measurements(pose, rng.normal(0.0, 1.0, (1, 2)), rng.normal(0.0, 0.3, 1), None, None)


@pytest.mark.parametrize("scenario", ["pf_line"])
def test_the_compiled_line_observation_is_the_readable_one_to_the_bit(scenario):
    """Over 3000 instants of random positions about the line (before its start, past its end,
    either side), headings far outside [-pi, pi), and now and then a position that is not
    finite: the same observation, reward (under several weights) and arc length, progress,
    gamma and cross-track error as the readable form."""
    sc = auvs_only(resolve_scenario(scenario), 0)
    fast, readable = Observer(sc), Observer(sc, compiled=False)
    assert fast._line is not None and readable._line is None
    rng = np.random.default_rng(11)
    path = fast.paths[0]
    first = _measurements(rng, path.start, 1.0)
    for ob in (fast, readable):
        ob.reset(0.1, first, 0)
        ob.observe(0, first)
    scale = 2.0 * path.length
    nonfinite = 0
    for k in range(1, 3000):
        m = _measurements(rng, path.start, scale)
        if rng.random() < 0.02:
            m.pose_ned[0, int(rng.integers(0, 2))] = rng.choice([math.nan, math.inf])
            nonfinite += 1
        got, want = fast.observe(k, m), readable.observe(k, m)
        action = np.clip(rng.normal(0.0, 0.8, (1, 2)), -1.0, 1.0)
        weights = WEIGHTS[k % len(WEIGHTS)]
        reward, readable_reward = fast.rewards(weights, action), readable.rewards(weights, action)
        if np.isfinite(want[0]).all():  # (the environments reward finite observations only)
            assert reward.tobytes() == readable_reward.tobytes(), k
        else:  # a NaN's sign bit may differ
            assert np.isnan(reward).all() == np.isnan(readable_reward).all(), k
        assert len(got) == len(want) == 1
        assert got[0].tobytes() == want[0].tobytes(), k
        for name in ("_s", "progress_m", "gamma", "cross_track_m", "position_ned"):
            assert np.asarray(getattr(fast, name)).tobytes() == np.asarray(getattr(readable, name)).tobytes(), (k, name)
        if not math.isfinite(float(fast._s[0])):  # a new episode's start, as an environment's reset
            for ob in (fast, readable):
                ob.reset(0.1, first, 0)
    assert nonfinite > 20
