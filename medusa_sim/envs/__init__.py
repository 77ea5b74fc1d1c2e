"""Learning-based controllers on the simulation loop: Gymnasium, PettingZoo and dm_env environments.

Importing this package registers with Gymnasium:

- ``medusa_sim/PathFollowing-v0``: one AUV of any scenario on its path, on either plant
  (``gymnasium.make("medusa_sim/PathFollowing-v0", scenario="pf_line", mode="dynamic")``);
- ``medusa_sim/CooperativePathFollowing-v0``: the AUVs of a cooperative scenario as one agent.

:class:`KinematicVectorEnv` is N kinematic worlds of the first in one process (one kernel call
steps every unicycle), :class:`DynamicVectorEnv` N dynamic worlds in one MuJoCo model (one
compiled call steps every hull; imported with MuJoCo when first asked for), both what
``gymnasium.make_vec("medusa_sim/PathFollowing-v0", num_envs=N, mode=...)`` gives;
:class:`CooperativeParallelEnv` is the cooperative task as a PettingZoo ``ParallelEnv`` (each
AUV an agent), :class:`DmEnvAdapter` any of them as a ``dm_env.Environment``, and
:class:`PolicyController` a policy (obs -> action) as a controller that ``simulate``,
``validate``, ``sweep`` and ``campaign`` run. The rest of medusa-sim never imports this package:
the simulator does not need Gymnasium.
"""

from __future__ import annotations

from medusa_sim.envs._deps import gymnasium  # first: the extra checked, or an ImportError naming it
from medusa_sim.envs.dm import DmEnvAdapter
from medusa_sim.envs.gym_envs import CooperativePathFollowingEnv, PathFollowingEnv
from medusa_sim.envs.parallel import CooperativeParallelEnv
from medusa_sim.envs.policy import LinearPolicy, PolicyController, policy_scenario
from medusa_sim.envs.task import OWN_FIELDS, Bounds, Limits, RewardWeights
from medusa_sim.envs.vector import KinematicVectorEnv

#: The environments' ids, and their classes.
ENV_IDS = {"medusa_sim/PathFollowing-v0": "medusa_sim.envs.gym_envs:PathFollowingEnv",
           "medusa_sim/CooperativePathFollowing-v0": "medusa_sim.envs.gym_envs:CooperativePathFollowingEnv"}
#: The ids whose worlds ``gymnasium.make_vec`` batches in one process, and the function that does.
VECTOR_ENTRY_POINTS = {"medusa_sim/PathFollowing-v0": "medusa_sim.envs.vector:make_vector"}

for _id, _entry in ENV_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_entry, vector_entry_point=VECTOR_ENTRY_POINTS.get(_id),
                           disable_env_checker=False)


def __getattr__(name: str):
    """:class:`DynamicVectorEnv`, imported on first use (it imports MuJoCo, which sets its
    variables in the process environment)."""
    if name == "DynamicVectorEnv":
        from medusa_sim.envs.dynamic_vector import DynamicVectorEnv

        return DynamicVectorEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["ENV_IDS", "OWN_FIELDS", "VECTOR_ENTRY_POINTS", "Bounds", "CooperativeParallelEnv",
           "CooperativePathFollowingEnv", "DmEnvAdapter", "DynamicVectorEnv", "KinematicVectorEnv", "Limits",
           "LinearPolicy", "PathFollowingEnv", "PolicyController", "RewardWeights", "policy_scenario"]
