"""Cooperative path following as a PettingZoo ``ParallelEnv``: each AUV an agent.

Every AUV observes its own block of the cooperative observation (its own fields and what the
scenario's network delivered of the others: the event trigger, loss and delay of the scenario's
``auv_network`` and ``comms``), acts on its own surge and yaw rate, and earns its own reward
(:class:`medusa_sim.envs.task.RewardWeights`, its coordination error included). The AUVs share
one plant, so an episode ends for all of them together: when one leaves the area, or at the
scenario's duration.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from medusa_sim.envs.gym_envs import CooperativePathFollowingEnv
from medusa_sim.envs.task import Bounds, RewardWeights
from medusa_sim.sim.scenario import Scenario


class CooperativeParallelEnv(ParallelEnv):
    """The AUVs of a cooperative scenario, each an agent (named as the scenario names them).

    Attributes:
        env: the one-agent cooperative environment underneath (its plant, observer and reward).
        possible_agents: the AUVs' names.
        agents: those still in the episode (all of them, or none once it ended).
    """

    metadata: ClassVar[dict] = {"name": "medusa_sim_cooperative_path_following_v0", "render_modes": ["rgb_array"],
                "is_parallelizable": True}

    def __init__(self, scenario: Scenario | str = "cpf_etc", mode: str = "kinematic",
                 reward_weights: RewardWeights | Mapping[str, float] | None = None, bounds: Bounds | None = None,
                 duration_s: float | None = None, control_period_s: float | None = None,
                 render_mode: str | None = None) -> None:
        """Args: as :class:`medusa_sim.envs.CooperativePathFollowingEnv`'s (velocity actions).

        Raises:
            ValueError: as :class:`medusa_sim.envs.CooperativePathFollowingEnv`.
        """
        self.env = CooperativePathFollowingEnv(scenario, mode, "velocity", reward_weights, bounds, duration_s,
                                               control_period_s, render_mode)
        self.render_mode = render_mode
        observer = self.env.observer
        self.possible_agents = list(observer.names)
        self.agents: list[str] = []
        self._sizes = [len(f) for f in observer.fields]
        self._obs_spaces = {a: spaces.Box(-np.inf, np.inf, (n,), np.float64)
                            for a, n in zip(self.possible_agents, self._sizes, strict=True)}
        self._act_spaces = {a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in self.possible_agents}

    def observation_space(self, agent: str) -> spaces.Box:
        """An agent's observation space (its own fields and what it received of each other AUV; one
        object per agent, as PettingZoo asks)."""
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        """An agent's action space: surge and yaw rate in [-1, 1] of the vehicle's limits."""
        return self._act_spaces[agent]

    def _split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        out, start = {}, 0
        for agent, n in zip(self.possible_agents, self._sizes, strict=True):
            out[agent] = obs[start:start + n].copy()
            start += n
        return out

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode (``seed`` as :meth:`medusa_sim.envs.PathFollowingEnv.reset`'s).

        Returns:
            ({agent: observation}, {agent: info}).
        """
        obs, info = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return self._split(obs), {a: dict(info) for a in self.agents}

    def step(self, actions: Mapping[str, Any]):
        """One control period with every agent's action.

        Args:
            actions: {agent: its 2 actions in [-1, 1]}, one for every agent in the episode.

        Returns:
            ({agent: observation}, {agent: reward}, {agent: terminated}, {agent: truncated},
            {agent: info}); the episode's agents are none once it ended.

        Raises:
            ValueError: an agent missing or unknown, or an action of the wrong shape or not finite.
        """
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if missing or unknown:
            raise ValueError(f"actions: expected one per agent {self.agents}; missing {missing}, unknown {unknown}")
        joint = []
        for a in self.agents:
            act = np.asarray(actions[a], dtype=np.float64)
            if act.shape != (2,):
                raise ValueError(f"action of {a} has shape {act.shape}, expected (2,): surge, yaw_rate")
            joint.append(act)
        obs, _, terminated, truncated, info = self.env.step(np.concatenate(joint))
        agents = self.agents
        rewards = info.get("rewards", np.zeros(len(agents)))
        out_info = {a: {k: v for k, v in info.items() if k not in ("rewards", "cross_track_m",
                                                                   "coordination_error_m")} for a in agents}
        for j, a in enumerate(agents):
            if "cross_track_m" in info:
                out_info[a]["cross_track_m"] = float(info["cross_track_m"][j])
                out_info[a]["coordination_error_m"] = float(info["coordination_error_m"][j])
        result = (self._split(obs), {a: float(rewards[j]) for j, a in enumerate(agents)},
                  {a: bool(terminated) for a in agents}, {a: bool(truncated) for a in agents}, out_info)
        if terminated or truncated:
            self.agents = []
        return result

    def render(self):
        """The episode so far, top-down (``render_mode="rgb_array"``), or None."""
        return self.env.render()

    def close(self) -> None:
        """Release the plant and the renderer."""
        self.env.close()
