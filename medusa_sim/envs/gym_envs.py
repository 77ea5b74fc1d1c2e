"""Gymnasium environments on the simulation loop (:mod:`medusa_sim.envs.task`).

``medusa_sim/PathFollowing-v0`` is one AUV of a scenario on its path; ``medusa_sim/
CooperativePathFollowing-v0`` is the AUVs of a cooperative scenario as one agent (the
observations of every AUV side by side, the actions of every AUV side by side), each AUV seeing
of the others only what the scenario's network delivered.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from controllers._lists import all_finite
from controllers.errors import ConfigError, DivergenceError
from medusa_sim.envs.task import (
    ACTION_FIELDS,
    Bounds,
    Observer,
    RewardWeights,
    auvs_only,
    check_mode,
    resolve_scenario,
)
from medusa_sim.sim.scenario import Scenario, build_plant, control_grid


def reward_weights(weights: RewardWeights | Mapping[str, float] | None) -> RewardWeights:
    """The reward's weights: as given, from a mapping of their names, or the defaults.

    Raises:
        ValueError: an unknown name or a weight that is not finite, naming it.
    """
    if weights is None:
        return RewardWeights()
    if isinstance(weights, RewardWeights):
        return weights
    if not isinstance(weights, Mapping):
        raise ValueError(f"reward_weights = {weights!r}: expected a RewardWeights or a mapping of its fields")
    known = set(RewardWeights.__dataclass_fields__)
    bad = sorted(set(weights) - known)
    if bad:
        raise ValueError(f"reward_weights: unknown weight(s) {bad}; known: {sorted(known)}")
    return RewardWeights(**weights)


class _LoopEnv(gymnasium.Env):
    """The loop with the agent in the controller's place (the two environments' common part).

    Attributes:
        scenario: the scenario the episodes run (its AUVs only, cut to ``duration_s``).
        mode: the plant.
        observer: observations, actions and rewards (:class:`medusa_sim.envs.task.Observer`).
        weights: the reward's weights.
        dt_s: the control period [s].
        n_steps: control steps of an episode (it is truncated after them).
        observation_fields: the observation's entries, (name, unit, meaning) each, in order.
        action_fields: the action's entries, (AUV, name, unit, meaning) each, in order.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: Scenario | str, mode: str, action: str, reward_weights_: Any, bounds: Bounds | None,
                 duration_s: float | None, control_period_s: float | None, render_mode: str | None,
                 vehicle: int | None, render_size: tuple[int, int]) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}: expected one of {self.metadata['render_modes']} or None")
        self.mode = check_mode(mode, action)
        base = resolve_scenario(scenario)
        if duration_s is not None:
            if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)) or not (
                    math.isfinite(duration_s) and duration_s > 0):
                raise ValueError(f"duration_s = {duration_s!r}: expected a finite number of seconds > 0")
            base = base.shortened(float(duration_s))
        self.scenario = auvs_only(base, vehicle)
        self.scenario.check_mode(self.mode)
        self.weights = reward_weights(reward_weights_)
        self.observer = Observer(self.scenario, action, bounds)
        self.dt_s, self.n_steps = control_grid(self.scenario, self.mode, control_period_s)
        self.n_steps -= 1  # the grid's instants; an episode's steps join them
        self.render_mode, self.render_size = render_mode, render_size
        n = self.observer.n
        self.observation_fields = tuple(f for i in range(n) for f in self.observer.fields[i])
        self.action_fields = tuple((name, *f) for name in self.observer.names for f in ACTION_FIELDS[action])
        self.observation_space = spaces.Box(-np.inf, np.inf, (len(self.observation_fields),), np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (2 * n,), np.float32)
        self._plant = None
        self._k: int | None = None
        self._done = True
        self._drawer = None

    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode.

        Args:
            seed: the run's seed (sensor noise, a Gauss-Markov current, the network's losses):
                the same seed gives the same episode, bit for bit. None: drawn from the
                environment's generator (seeded by the last seed given).
            options: unused.

        Returns:
            (observation, info).
        """
        super().reset(seed=seed)
        run_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.close_plant()
        self.episode = self.scenario.with_overrides(seed=run_seed)
        self._plant = build_plant(self.episode, self.mode, self.dt_s)
        self._k = 0
        first = self._plant.measure(0)
        self.observer.reset(self.dt_s, first, run_seed)
        obs = self.observer.observe(0, first)
        self._last = np.concatenate(obs)
        self._history = [np.array(first.pose_ned, dtype=float)]
        self._done = False
        return self._last.copy(), {"t_s": 0.0, "seed": run_seed}

    def step(self, action):
        """One control period.

        Args:
            action: the actions of every AUV in [-1, 1] (:attr:`action_fields`); entries outside
                are clipped, and ``info["action_clipped"]`` says so.

        Returns:
            (observation, reward, terminated, truncated, info): ``terminated`` when a vehicle left
            the area or the state became non-finite (``info["diverged"]``), ``truncated`` at the
            scenario's duration; ``info["rewards"]`` each AUV's reward, ``info["cross_track_m"]``
            each AUV's cross-track error.

        Raises:
            gymnasium.error.ResetNeeded: before reset, or after the episode ended.
            ValueError: an action of the wrong shape or with an entry that is not finite.
        """
        if self._done or self._plant is None:
            raise gymnasium.error.ResetNeeded("step() before reset(), or after the episode ended: call reset()")
        a, clipped = self.observer.check_action(action)
        info: dict[str, Any] = {"action_clipped": clipped}
        diverged = None
        try:
            if self.observer.action == "thrust":
                self._plant.advance_thrust(self.observer.thrust_n(a))
            else:
                self._plant.advance(self.observer.commands(a))
            self._k += 1
            m = self._plant.measure(self._k)
        except (DivergenceError, ConfigError) as exc:
            diverged = str(exc)
        if diverged is None:
            obs = np.concatenate(self.observer.observe(self._k, m))
            self._history.append(np.array(m.pose_ned, dtype=float))
            if not all_finite(obs):
                diverged = "the observation is not finite"
        if diverged is not None:
            info["diverged"] = diverged
            self._done = True
            self.close_plant()
            return self._last.copy(), 0.0, True, False, {**info, "t_s": self._k * self.dt_s}
        rewards = self.observer.rewards(self.weights, a)
        self._last = obs
        terminated = self.observer.outside()
        truncated = not terminated and self._k >= self.n_steps
        self._done = terminated or truncated
        info.update(t_s=self._k * self.dt_s, rewards=rewards, cross_track_m=self.observer.cross_track_m.copy(),
                    coordination_error_m=self.observer.coordination_error_m())
        if terminated:
            info["left_area"] = True
        return obs.copy(), float(rewards.sum()), terminated, truncated, info

    # ------------------------------------------------------------------------------------------
    def render(self):
        """The episode so far, top-down, as the videos draw it (``render_mode="rgb_array"``).

        Returns:
            (H, W, 3) uint8 frame of the last step, or None without a render mode.
        """
        if self.render_mode is None:
            return None
        if self._k is None:
            raise gymnasium.error.ResetNeeded("render() before reset()")
        from medusa_sim.output.video import VideoData, _FrameDrawer

        poses = np.stack(self._history if len(self._history) > 1 else self._history * 2)
        t = np.arange(len(poses)) * self.dt_s
        current = self.episode.current_field()
        data = VideoData(t, poses, list(self.observer.names), ["auv"] * self.observer.n,
                         {n: p.sample(200) for n, p in zip(self.observer.names, self.observer.paths, strict=True)},
                         None, 0.0, np.array([current.sample(float(tk))[0][:2] for tk in t]), {})
        if self._drawer is None:
            width, height = self.render_size
            self._drawer = _FrameDrawer(data, width, height, trail_s=60.0)
        self._drawer.data = data
        return self._drawer.frame(len(poses) - 1)

    def close_plant(self) -> None:
        """Release the episode's plant (the MuJoCo plant's physics thread)."""
        if self._plant is not None:
            plant, self._plant = self._plant, None
            plant.close()

    def close(self) -> None:
        """Release the plant and the renderer."""
        self.close_plant()
        if self._drawer is not None:
            drawer, self._drawer = self._drawer, None
            drawer.close()
        super().close()


class PathFollowingEnv(_LoopEnv):
    """One AUV on its path: ``gymnasium.make("medusa_sim/PathFollowing-v0", scenario="pf_line",
    mode="dynamic")``.

    Observation: a ``Box`` of :data:`medusa_sim.envs.task.OWN_FIELDS` (float64, units in
    :attr:`observation_fields`). Action: ``Box(-1, 1, (2,))``, surge and yaw rate scaled to the
    vehicle's limits (:class:`medusa_sim.envs.task.Limits`), or with ``action="thrust"`` (dynamic
    only) port and starboard thrust scaled to the thrusters'. Reward:
    :class:`medusa_sim.envs.task.RewardWeights`.
    """

    def __init__(self, scenario: Scenario | str = "pf_line", mode: str = "kinematic", action: str = "velocity",
                 reward_weights: RewardWeights | Mapping[str, float] | None = None, bounds: Bounds | None = None,
                 duration_s: float | None = None, control_period_s: float | None = None,
                 render_mode: str | None = None, vehicle: int = 0, render_size: tuple[int, int] = (480, 360)) -> None:
        """Args:
            scenario: a registry name, a scenario file (``.toml``) or a Scenario; of several AUVs
                the one ``vehicle`` names drives alone (trackers, filters and networks dropped).
            mode: "kinematic" or "dynamic".
            action: "velocity" (surge and yaw rate) or "thrust" (port and starboard, dynamic).
            reward_weights: the reward's weights (a RewardWeights or a mapping of its fields).
            bounds: where an episode ends early (default :class:`medusa_sim.envs.task.Bounds`).
            duration_s: an episode's length instead of the scenario's [s].
            control_period_s: the control period instead of the mode's default [s].
            render_mode: None or "rgb_array".
            vehicle: which AUV of the scenario.
            render_size: (width, height) of a rendered frame [px].

        Raises:
            ValueError: an unknown scenario, mode, action kind or render mode, or a bad weight,
                duration or vehicle, naming it.
        """
        super().__init__(scenario, mode, action, reward_weights, bounds, duration_s, control_period_s, render_mode,
                         vehicle, render_size)


class CooperativePathFollowingEnv(_LoopEnv):
    """The AUVs of a cooperative scenario as one agent (``cpf_etc`` by default): the observation is
    every AUV's (:data:`medusa_sim.envs.task.OWN_FIELDS` and what it last received of each other
    AUV), the action every AUV's, the reward the sum of theirs (each with its coordination
    error)."""

    def __init__(self, scenario: Scenario | str = "cpf_etc", mode: str = "kinematic", action: str = "velocity",
                 reward_weights: RewardWeights | Mapping[str, float] | None = None, bounds: Bounds | None = None,
                 duration_s: float | None = None, control_period_s: float | None = None,
                 render_mode: str | None = None, render_size: tuple[int, int] = (480, 360)) -> None:
        """Args: as :class:`PathFollowingEnv`'s, but every AUV of the scenario drives.

        Raises:
            ValueError: as :class:`PathFollowingEnv`, or a scenario whose AUVs do not
                coordinate (fewer than two, or ``auv_network.comm = "none"``).
        """
        sc = resolve_scenario(scenario)
        setup = sc.formation
        if len(setup.auv) < 2 or setup.auv_network.comm.value == "none":
            raise ValueError(f"scenario {sc.name!r}: cooperative path following needs at least two AUVs that "
                             f"coordinate (it has {len(setup.auv)}, auv_network.comm = "
                             f"{setup.auv_network.comm.value!r})")
        super().__init__(sc, mode, action, reward_weights, bounds, duration_s, control_period_s, render_mode,
                         None, render_size)

