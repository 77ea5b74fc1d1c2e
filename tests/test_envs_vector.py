"""The batched environments: N dynamic worlds in one MuJoCo model give each world the trajectory
of a single dynamic environment with its seed, bit for bit; Gymnasium's checks that apply to a
vector env; bad input refused by name; the passive callback's registration released."""

from __future__ import annotations

import gc

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import data_equivalence  # noqa: E402
from gymnasium.utils.passive_env_checker import check_obs  # noqa: E402

import medusa_sim.envs as envs  # noqa: E402
from medusa_sim import scenarios  # noqa: E402
from medusa_sim.envs.dynamic_vector import DEFAULT_WORLDS_PER_MODEL, DynamicVectorEnv  # noqa: E402
from medusa_sim.vehicle import passive  # noqa: E402
from medusa_sim.vehicle.period_planner import period_pieces  # noqa: E402
from tests.test_envs import _singles_under as singles_under  # noqa: E402

#: pf_line's AUV leaves an area grown 1 m around its line and start after some 11 s straight on
#: at full speed: the world driven so ends its episodes early, and its clock leaves the others'.
TIGHT = envs.Bounds(area_margin_m=1.0)


def _singles_under(actions, seeds, settings):
    """N single dynamic environments stepped with the actions, each restarted on the step after
    its episode ended (tests/test_envs.py's reference, on the hulls)."""
    return singles_under(actions, seeds, {"mode": "dynamic", **settings})


def _vector_under(vec, actions, seed):
    """The vector env's rows under the actions, and how many physics calls each step took."""
    obs, _ = vec.reset(seed=seed)
    n = vec.num_envs
    rows, calls = [(obs, np.zeros(n), np.zeros(n, bool), np.zeros(n, bool))], []
    for a in actions:
        obs, r, te, tr, _ = vec.step(a)
        rows.append((obs, r, te, tr))
        calls.append(vec.physics_calls)
    vec.close()
    return rows, calls


def _assert_same_bits(rows, singles):
    for i in range(len(singles)):
        for k, (obs_v, r_v, te_v, tr_v) in enumerate(rows):
            obs_s, r_s, te_s, tr_s = singles[i][k]
            assert obs_v[i].tobytes() == obs_s.tobytes(), (i, k)
            assert (r_v[i], te_v[i], tr_v[i]) == (r_s, te_s, tr_s), (i, k)


@pytest.mark.parametrize("keys, action, per_model", [
    ({}, "velocity", None), ({}, "velocity", 2), ({}, "thrust", None),
    ({"sensors.gyro_std_radps": 0.01, "current.speed_mps": 0.1}, "velocity", None)])
def test_the_dynamic_vector_env_gives_each_world_its_single_environments_trajectory(keys, action, per_model):
    """Each world's observations, rewards and ends equal, to the bit, those of a single dynamic
    environment with its seed under the same actions, through two restarts. Bit identity holds
    because nothing couples the worlds' arithmetic: each hull is its own kinematic tree (the
    mass matrix is block diagonal, factorised tree by tree), the hydrodynamic callback and the
    sensors work vehicle by vehicle, the inner-loop kernel row by row, and each world's period
    is planned from its own clock as its single plant plans it. Cases: pf_line's noiseless line
    (the observations as arrays), the same in models of two hulls, thrust actions (no inner
    loops), and a noisy gyro in a cross current (each world's sensors drawn from its seed,
    observed one by one)."""
    sc = scenarios.get("pf_line").with_keys(keys) if keys else "pf_line"
    settings = {"scenario": sc, "duration_s": 2.0, "action": action}
    n, seeds = 3, [3, 4, 5]
    actions = np.random.default_rng(1).uniform(-1.2, 1.2, (50, n, 2))  # some clipped
    rows, _ = _vector_under(DynamicVectorEnv(n, **settings, worlds_per_model=per_model), actions, 3)
    _assert_same_bits(rows, _singles_under(actions, seeds, settings))
    assert sum(row[3].sum() for row in rows) == 2 * n  # every world truncated twice


@pytest.mark.parametrize("per_model", [None, 2])
def test_worlds_whose_episodes_started_apart_keep_their_single_trajectories(per_model):
    """World 1 runs straight on at full speed out of a tight area, ending its episodes early,
    so that its periods start at other times than the others': a delayed command's switch then
    falls at a cut whose length differs in its last bits between the worlds (each plans it from
    its own clock, as its single plant does), and the batch is stepped in one call per distinct
    plan. The trajectories stay the singles', to the bit."""
    settings = {"scenario": "pf_line", "duration_s": 15.0, "bounds": TIGHT}
    n, seeds = 3, [3, 4, 5]
    actions = np.random.default_rng(1).uniform(-1.2, 1.2, (240, n, 2))
    actions[:, 1] = [1.0, 0.0]
    rows, calls = _vector_under(DynamicVectorEnv(n, **settings, worlds_per_model=per_model), actions, 3)
    assert sum(row[2][1] for row in rows) >= 2  # world 1 left the area twice
    assert max(calls) > len(range(0, n, per_model or n))  # the worlds' plans parted within a model
    _assert_same_bits(rows, _singles_under(actions, seeds, settings))


def test_period_pieces_cut_the_step_a_switch_falls_in():
    """The plan of a 10-step period with a switch at 4.5 steps: four whole steps, the two halves
    of the fifth, five whole steps; a switch within SNAP_STEPS of a boundary is taken there."""
    assert period_pieces([4.5], 10) == [(0.0, 4.0), (4.0, 0.5), (4.5, 0.5), (5.0, 5.0)]
    assert period_pieces([4.0 + 1e-9], 10) == [(0.0, 4.0), (4.0, 6.0)]
    assert period_pieces([], 10) == [(0.0, 10.0)]


@pytest.mark.parametrize("make", [lambda: envs.KinematicVectorEnv(3, duration_s=2.0, control_period_s=0.1),
                                  lambda: DynamicVectorEnv(3, duration_s=2.0)], ids=["kinematic", "dynamic"])
def test_the_vector_envs_pass_gymnasiums_checks_that_apply_to_them(make):
    """Gymnasium's env checker takes single environments; what of it applies to a vector env,
    checked here with its own helpers: the batch spaces, observations in the observation space
    (check_obs), the step's types and shapes, reset(seed) giving the same episode to the bit
    (data_equivalence exact), data returned not overwritten by later steps, next-step autoreset
    declared, and ResetNeeded before reset."""
    vec = make()
    try:
        assert vec.metadata["autoreset_mode"] is gymnasium.vector.AutoresetMode.NEXT_STEP
        assert vec.observation_space == gymnasium.vector.utils.batch_space(vec.single_observation_space, 3)
        assert vec.action_space == gymnasium.vector.utils.batch_space(vec.single_action_space, 3)
        with pytest.raises(gymnasium.error.ResetNeeded):
            vec.step(np.zeros((3, 2)))
        vec.action_space.seed(0)
        actions = [vec.action_space.sample() for _ in range(25)]
        episodes = []
        for _ in range(2):
            obs, info = vec.reset(seed=7)
            check_obs(obs, vec.observation_space, "reset")
            assert list(info["seed"]) == [7, 8, 9]
            out = [obs]
            for a in actions:
                obs, r, te, tr, info = vec.step(a)
                check_obs(obs, vec.observation_space, "step")
                assert r.shape == (3,) and r.dtype == np.float64
                assert te.shape == tr.shape == (3,) and te.dtype == tr.dtype == np.bool_
                assert isinstance(info, dict)
                out.append((obs, r, te, tr))
            episodes.append(out)
        assert data_equivalence(episodes[0], episodes[1], exact=True)
        first = vec.reset(seed=1)[0]
        kept = first.copy()
        vec.step(actions[0])
        assert np.array_equal(first, kept)  # not reused as the next step's buffer
    finally:
        vec.close()


def test_bad_actions_raise_one_value_error_naming_them():
    vec = DynamicVectorEnv(2, duration_s=2.0)
    try:
        vec.reset(seed=0)
        with pytest.raises(ValueError, match=r"actions have shape \(3, 2\), expected \(2, 2\): surge, yaw_rate"):
            vec.step(np.zeros((3, 2)))
        with pytest.raises(ValueError, match="action of world 1: yaw_rate of auv0 is nan, expected a finite"):
            vec.step(np.array([[0.0, 0.0], [0.5, np.nan]]))
        with pytest.raises(ValueError, match="expected \\(2, 2\\) numbers"):
            vec.step([["a", "b"], ["c", "d"]])
        _, _, _, _, info = vec.step(np.array([[2.0, 0.0], [0.0, 0.0]]))
        assert list(info["action_clipped"]) == [True, False]
    finally:
        vec.close()


@pytest.mark.parametrize("make, match", [
    (lambda: DynamicVectorEnv(0), "num_envs = 0: expected an integer >= 1"),
    (lambda: DynamicVectorEnv(2, scenarios.get("pf_line").with_keys({"current.model": "gauss_markov",
                                                                      "current.speed_mps": 0.1})),
     "current.model = 'gauss_markov' varies in time"),
    (lambda: DynamicVectorEnv(2, scenarios.get("pf_line").with_keys({"dynamics.latency_compensation": True})),
     "dynamics.latency_compensation is not batched"),
    (lambda: DynamicVectorEnv(2, action="push"), "action = 'push'"),
    (lambda: DynamicVectorEnv(2, worlds_per_model=0), "worlds_per_model = 0: expected an integer >= 1"),
    (lambda: gymnasium.make_vec("medusa_sim/PathFollowing-v0", 2, mode="dynamic", render_mode="rgb_array"),
     "render_mode = 'rgb_array': the vector envs do not render"),
    (lambda: gymnasium.make_vec("medusa_sim/PathFollowing-v0", 2, mode="hover"), "mode"),
    (lambda: gymnasium.make_vec("medusa_sim/PathFollowing-v0", 2, mode="dynamic", scenario=scenarios.get(
        "pf_line").with_keys({"dynamics.latency_compensation": True})),
     r"latency_compensation is not batched \(vectorization_mode='sync' steps single environments"),
])
def test_bad_vector_settings_raise_one_value_error_naming_them(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_make_vec_gives_the_batched_env_of_each_plant():
    for mode, cls in (("kinematic", envs.KinematicVectorEnv), ("dynamic", envs.DynamicVectorEnv)):
        vec = gymnasium.make_vec("medusa_sim/PathFollowing-v0", num_envs=2, mode=mode, duration_s=1.0)
        try:
            assert type(vec) is cls and vec.num_envs == 2
        finally:
            vec.close()
    sync = gymnasium.make_vec("medusa_sim/PathFollowing-v0", 2, vectorization_mode="sync", mode="dynamic")
    assert type(sync) is gymnasium.vector.SyncVectorEnv
    sync.close()


def test_the_dynamic_vector_env_frees_its_callback_row_on_close_and_on_collection():
    """The passive callback's table row (process-wide) is freed by close() and, for an env never
    closed, when it is collected; the callback itself is installed only while the env steps
    (the conftest guard checks it is back as it was after each test)."""
    vec = DynamicVectorEnv(2, duration_s=1.0)
    vec.reset(seed=0)
    vec.step(np.zeros((2, 2)))
    slots = [h.registration.slot for h in vec._hulls]
    assert [passive._TABLE[s, passive.DATA] for s in slots] == [h.data._address for h in vec._hulls]
    vec.close()
    assert not passive._TABLE[slots, passive.DATA].any()
    vec = DynamicVectorEnv(3, duration_s=1.0, worlds_per_model=2)
    slots = [h.registration.slot for h in vec._hulls]
    assert len(slots) == 2
    del vec
    gc.collect()
    assert not passive._TABLE[slots, passive.DATA].any()


def test_the_compiled_delay_lines_plan_every_period_as_the_readable_form_does():
    """DelayLines (N lines as arrays, one compiled call) against plan_period on DelayLine objects
    (the plant's own line and arithmetic), world by world: the same plans and commands to the
    bit, over 300 periods of commands that sometimes repeat (no switch then), with worlds whose
    clocks restart at different periods (their cut lengths then differ in the last bits), and
    delays shorter and longer than the period."""
    from medusa_sim.envs.delay_lines import DelayLines, plan_period
    from medusa_sim.vehicle.thrusters import DelayLine

    dt, sub, n = 0.01, 10, 5
    rng = np.random.default_rng(3)
    cuts = 0
    for delay in (0.345, 0.055, 0.3, 1.2345):  # 0.3: whole steps, switches on step boundaries
        fast, lines = DelayLines(delay, n, sub, dt), [DelayLine(delay, 2) for _ in range(n)]
        t = np.zeros(n)
        for k in range(300):
            restart = rng.random(n) < 0.03
            fast.reset(np.flatnonzero(restart))
            for i in np.flatnonzero(restart):
                lines[i].reset()
            t[restart] = 0.0
            thrust = np.round(rng.uniform(-20, 20, (n, 2)), 0)  # repeats now and then
            thrust[rng.random(n) < 0.2] = 0.0
            fast.push(t, thrust)
            for i in range(n):
                lines[i].push(float(t[i]), thrust[i])
            fast.plan(t)
            for i in range(n):
                plan, ctrl = plan_period(lines[i], float(t[i]), sub, dt)
                got = fast.plans[i, :fast.n_pieces[i]]
                assert got.tobytes() == plan.tobytes(), (delay, k, i)
                assert fast.ctrl[i, :fast.n_pieces[i]].tobytes() == ctrl.tobytes(), (delay, k, i)
                cuts += int((plan[:, 2] == 0).sum())
                t[i] = plan[-1, 1]
    assert cuts > 2000  # the switches cut steps


@pytest.mark.parametrize("per_model", [None, 2])
def test_a_world_whose_state_turns_non_finite_ends_alone(per_model):
    """A hull whose velocity turns NaN (set here, as an overflow in the damping would) stops
    the compiled call for every hull of its model; that world ends as the single environment's
    episode does on a divergence (its last observation, a reward of 0, terminated,
    info["diverged"]) and restarts on the next step, while the period is stepped again for the
    others from its start: their trajectories are, to the bit, those of a batch where nothing
    diverged."""
    n = 3
    actions = np.random.default_rng(2).uniform(-1, 1, (12, n, 2))
    runs = []
    for poison in (False, True):
        vec = DynamicVectorEnv(n, duration_s=5.0, worlds_per_model=per_model)
        obs, _ = vec.reset(seed=0)
        rows = [obs]
        for k, a in enumerate(actions):
            if poison and k == 5:
                vec._hulls[0].qvel[1, 0] = np.nan
                last = rows[-1][1].copy()
            obs, r, te, tr, info = vec.step(a)
            if poison and k == 5:
                assert info["diverged"].tolist() == [False, True, False] and te[1] and not tr[1] and r[1] == 0.0
                assert obs[1].tobytes() == last.tobytes()
                assert not info["left_area"][1]
            if poison and k == 6:  # the next-step restart
                assert info["t_s"][1] == 0.0 and r[1] == 0.0 and np.isfinite(obs).all()
            rows.append(obs)
        vec.close()
        runs.append(np.array(rows))
    clean, poisoned = runs
    assert clean[:, [0, 2]].tobytes() == poisoned[:, [0, 2]].tobytes()


@pytest.mark.parametrize("per_model", [None, DEFAULT_WORLDS_PER_MODEL])
def test_in_a_model_of_64_hulls_each_world_keeps_its_single_trajectory(per_model):
    """The benchmark's size: in one model of 64 hulls (192 degrees of freedom, where MuJoCo's
    vector arithmetic runs in its wide lanes where a one-hull model's runs element by element),
    and in the default models of 16, the first, a middle and the last world equal their single
    environments to the bit over three seconds of random actions."""
    n, watched = 64, [0, 31, 63]
    settings = {"scenario": "pf_line", "duration_s": 10.0}
    actions = np.random.default_rng(4).uniform(-1, 1, (30, n, 2))
    rows, calls = _vector_under(DynamicVectorEnv(n, **settings, worlds_per_model=per_model), actions, 100)
    assert set(calls) == {len(range(0, n, per_model or n))}  # every world in step: one call a model and period
    singles = _singles_under(actions[:, watched], [100 + i for i in watched], settings)
    _assert_same_bits([tuple(part[watched] for part in row) for row in rows], singles)
