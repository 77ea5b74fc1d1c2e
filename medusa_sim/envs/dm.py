"""Any of the environments as a ``dm_env.Environment`` (dm_env comes with dm-control, a dependency).

    env = DmEnvAdapter(gymnasium.make("medusa_sim/PathFollowing-v0", scenario="pf_line"))
    ts = env.reset()                      # TimeStep(FIRST, None, None, observation)
    ts = env.step(np.zeros(2))            # MID ... LAST (discount 0 when terminated, 1 when cut)

A step after the last one starts a new episode, as dm_env asks.
"""

from __future__ import annotations

import dm_env
import numpy as np
from dm_env import specs


class DmEnvAdapter(dm_env.Environment):
    """A Gymnasium environment of this package behind dm_env's interface.

    Attributes:
        env: the Gymnasium environment.
    """

    def __init__(self, env, seed: int | None = None) -> None:
        """Args:
            env: a Gymnasium environment with ``Box`` observation and action spaces.
            seed: the seed of the first episode (each later one draws from the environment's
                generator).
        """
        self.env, self._seed = env, seed
        self._needs_reset = True
        obs, act = env.observation_space, env.action_space
        self._obs_spec = specs.Array(obs.shape, obs.dtype, name="observation")
        self._act_spec = specs.BoundedArray(act.shape, act.dtype, act.low, act.high, name="action")

    def reset(self) -> dm_env.TimeStep:
        """A new episode's first step."""
        obs, _ = self.env.reset(seed=self._seed)
        self._seed = None
        self._needs_reset = False
        return dm_env.restart(obs)

    def step(self, action) -> dm_env.TimeStep:
        """One control period (a new episode after the last step)."""
        if self._needs_reset:
            return self.reset()
        obs, reward, terminated, truncated, _ = self.env.step(np.asarray(action))
        if terminated:
            self._needs_reset = True
            return dm_env.termination(reward, obs)
        if truncated:
            self._needs_reset = True
            return dm_env.truncation(reward, obs)
        return dm_env.transition(reward, obs)

    def observation_spec(self) -> specs.Array:
        """The observation's spec (the Gymnasium ``Box``'s shape and dtype)."""
        return self._obs_spec

    def action_spec(self) -> specs.BoundedArray:
        """The action's spec, [-1, 1]."""
        return self._act_spec

    def close(self) -> None:
        """Close the Gymnasium environment."""
        self.env.close()
