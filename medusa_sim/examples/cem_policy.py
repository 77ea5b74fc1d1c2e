"""A linear policy learned by the cross-entropy method, then validated like any controller.

Trained on ``medusa_sim/PathFollowing-v0`` (``pf_line`` on the kinematic plant, short episodes),
the policy holds a constant surge action and maps the cross-track error and the heading error to
its yaw-rate action, a = clip(W [y1, theta_e] + b, -1, 1) with W's surge row zero. It then
becomes the scenario's controller (:func:`medusa_sim.envs.policy_scenario`) and ``validate``
runs it on both plants in a cross current, with verdicts and loop margins (the margins from the
policy's own linearisation)::

    python -m medusa_sim.examples.cem_policy

Needs only medusa-sim with its ``envs`` extra (numpy does the learning).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The fields the policy reads, per AUV.
FIELDS = ("cross_track_m", "heading_error_rad")


@dataclass(frozen=True)
class CEMSettings:
    """The cross-entropy method's settings.

    Attributes:
        iterations: rounds of sampling and refitting.
        population: policies sampled per round.
        elites: the best of them the next round's distribution is fitted to.
        initial_std: the parameters' first standard deviation [1].
        duration_s: an episode's length [s].
        control_period_s: the control period of the training episodes [s].
        scenario: the registry scenario trained on.
    """

    iterations: int = 8
    population: int = 12
    elites: int = 3
    initial_std: float = 1.0
    duration_s: float = 40.0
    control_period_s: float = 0.1
    scenario: str = "pf_line"


#: The policy's parameters: the yaw-rate row's gains on FIELDS, then the surge and yaw-rate offsets.
N_PARAMS = len(FIELDS) + 2


def policy_of(theta: np.ndarray):
    """The linear policy of a parameter vector: surge a constant (its offset), the yaw rate
    linear in the errors, a = clip([[0, 0], [k_y, k_theta]] [y1, theta_e] + [b_u, b_r], -1, 1)."""
    from medusa_sim.envs import LinearPolicy

    k = len(FIELDS)
    return LinearPolicy([[0.0] * k, list(theta[:k])], theta[k:k + 2], FIELDS)


def episode(env, policy, seed: int) -> tuple[float, float]:
    """(return, cross-track RMS [m]) of one episode of ``policy`` from ``seed``."""
    obs, _ = env.reset(seed=seed)
    total, squares, n = 0.0, 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        if "cross_track_m" in info:
            squares += float(info["cross_track_m"][0] ** 2)
            n += 1
        if terminated or truncated:
            return total, (squares / max(n, 1)) ** 0.5


def train(settings: CEMSettings = CEMSettings(), seed: int = 0, episode_seeds: tuple[int, ...] = (0,)):
    """The cross-entropy method on ``PathFollowing-v0`` (kinematic).

    Args:
        settings: the method's settings.
        seed: the sampler's seed (the whole training is a function of it).
        episode_seeds: the seeds every candidate is scored on (the mean return).

    Returns:
        (the trained LinearPolicy, the mean of each round's elite returns).
    """
    import gymnasium

    import medusa_sim.envs  # noqa: F401 - registers the environments

    env = gymnasium.make("medusa_sim/PathFollowing-v0", scenario=settings.scenario, mode="kinematic",
                         duration_s=settings.duration_s, control_period_s=settings.control_period_s)
    rng = np.random.default_rng(seed)
    dim = N_PARAMS
    mean, std = np.zeros(dim), np.full(dim, settings.initial_std)
    history = []
    try:
        for _ in range(settings.iterations):
            samples = mean + std * rng.standard_normal((settings.population, dim))
            scores = np.array([np.mean([episode(env, policy_of(th), s)[0] for s in episode_seeds])
                               for th in samples])
            elite = samples[np.argsort(scores)[::-1][: settings.elites]]
            mean, std = elite.mean(axis=0), elite.std(axis=0) + 0.05
            history.append(float(np.sort(scores)[::-1][: settings.elites].mean()))
    finally:
        env.close()
    return policy_of(mean), history


def cross_track_rms(policy, seeds: tuple[int, ...], settings: CEMSettings = CEMSettings()) -> float:
    """The policy's cross-track RMS over the training task's episodes from ``seeds`` [m]."""
    import gymnasium

    env = gymnasium.make("medusa_sim/PathFollowing-v0", scenario=settings.scenario, mode="kinematic",
                         duration_s=settings.duration_s, control_period_s=settings.control_period_s)
    try:
        return float(np.sqrt(np.mean([episode(env, policy, s)[1] ** 2 for s in seeds])))
    finally:
        env.close()


def main() -> None:
    """Train, compare with the initial policy, then validate on the dynamic plant in a cross current."""
    from medusa_sim import scenarios, validate
    from medusa_sim.envs import policy_scenario

    settings = CEMSettings()
    policy, history = train(settings)
    initial = policy_of(np.zeros(N_PARAMS))
    print(f"elite returns per round: {', '.join(f'{h:.1f}' for h in history)}")
    print(f"cross-track RMS: initial {cross_track_rms(initial, (0, 1)):.2f} m, "
          f"trained {cross_track_rms(policy, (0, 1)):.2f} m")
    print(f"W = {policy.weights.round(3).tolist()}, b = {policy.bias.round(3).tolist()}")
    crossed = scenarios.get("pf_line", duration_s=120.0).with_keys({"current.speed_mps": 0.1,
                                                                     "current.direction_deg": 90.0})
    v = validate(policy_scenario(crossed, policy))
    print(v.explain())


if __name__ == "__main__":
    main()
