"""A learned policy as a controller: what ``simulate``, ``validate``, ``sweep`` and ``campaign`` run.

:class:`PolicyController` wraps any callable obs -> action: each control step it builds the
observation the environments give (:class:`medusa_sim.envs.task.Observer`, the same object, the
same network), calls the policy and turns its action into commands, so a policy drives the
simulator exactly as it drove the environment. It is a controller spec like any other
(``medusa_sim.envs:PolicyController``), so a scenario names it with its arguments
(:func:`policy_scenario`) and every command and function that takes a scenario runs it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from controllers.errors import ConfigError
from controllers.interface import Commands, Measurements, VehicleInfo
from medusa_sim.envs.task import OWN_FIELDS, Observer, auvs_only
from medusa_sim.sim import plugins
from medusa_sim.sim.plugins import ControllerSetup
from medusa_sim.sim.scenario import Scenario

#: The controller spec of :class:`PolicyController`.
POLICY_CONTROLLER = "medusa_sim.envs:PolicyController"


class LinearPolicy:
    """a = clip(W f + b, -1, 1), f the observation's entries named by ``fields`` (of every AUV,
    in order): a policy of plain numbers, so a scenario file can name it.

    Attributes:
        weights: (A, F) W.
        bias: (A,) b.
        fields: the observation fields f is made of, per AUV.
    """

    def __init__(self, weights: Sequence[Sequence[float]], bias: Sequence[float],
                 fields: Sequence[str] = ("cross_track_m", "heading_error_rad", "along_track_m")) -> None:
        """Args:
            weights: (A, F) the gains, A = 2 per AUV, F = len(fields) per AUV.
            bias: (A,) the offsets.
            fields: names of :data:`medusa_sim.envs.task.OWN_FIELDS`.

        Raises:
            ValueError: an unknown field, weights or bias of the wrong shape, or not finite.
        """
        names = [f[0] for f in OWN_FIELDS]
        bad = [f for f in fields if f not in names]
        if bad:
            raise ValueError(f"LinearPolicy: unknown field(s) {bad}; known: {names}")
        self.fields = tuple(fields)
        self._index = [names.index(f) for f in fields]
        self.weights = np.array(weights, dtype=float)
        self.bias = np.array(bias, dtype=float)
        if (self.weights.ndim != 2 or self.bias.shape != (self.weights.shape[0],)
                or self.weights.shape[1] % len(self.fields)):
            raise ValueError(f"LinearPolicy: weights {self.weights.shape} and bias {self.bias.shape}: expected "
                             f"(A, k {len(self.fields)}) and (A,)")
        if not (np.isfinite(self.weights).all() and np.isfinite(self.bias).all()):
            raise ValueError("LinearPolicy: weights and bias must be finite")

    def features(self, obs: np.ndarray) -> np.ndarray:
        """f: the named fields of each AUV's block of the observation (N AUVs: blocks of
        len(OWN_FIELDS) + 2 (N - 1) entries)."""
        obs = np.asarray(obs, dtype=float).reshape(-1)
        own = len(OWN_FIELDS)
        n = next((n for n in range(1, 65) if n * (own + 2 * (n - 1)) == len(obs)), None)
        if n is None:
            raise ValueError(f"LinearPolicy: an observation of {len(obs)} entries is no AUVs' observation")
        per_auv = own + 2 * (n - 1)
        return np.concatenate([obs[i * per_auv + np.array(self._index)] for i in range(n)])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The action of an observation.

        Raises:
            ValueError: weights that do not fit the observation's AUVs, naming both sizes.
        """
        f = self.features(obs)
        if self.weights.shape != (len(f) // len(self.fields) * 2, len(f)):
            n = len(f) // len(self.fields)
            raise ValueError(f"LinearPolicy: weights {self.weights.shape} for an observation of {n} AUV(s): "
                             f"expected ({2 * n}, {len(f)}), {len(self.fields)} fields per AUV")
        return np.clip(self.weights @ f + self.bias, -1.0, 1.0)

    def args(self) -> dict[str, Any]:
        """Its constructor's arguments as plain lists (what a scenario file holds)."""
        return {"weights": self.weights.tolist(), "bias": self.bias.tolist(), "fields": list(self.fields)}


def _load_policy(policy: Any, policy_args: Mapping[str, Any] | None) -> Callable:
    """A callable from a callable, or from a spec (``module:name``, ``file.py:name``) naming a
    class (built with ``policy_args``) or a function."""
    if not isinstance(policy, str):
        if policy_args:
            raise ConfigError("PolicyController: policy_args go with a policy named by a spec, not an object")
        if not callable(policy):
            raise ConfigError(f"PolicyController: policy = {policy!r} is not callable (obs -> action)")
        return policy
    module_name, sep, name = policy.rpartition(":")
    if not sep:
        raise ConfigError(f"PolicyController: policy = {policy!r}: expected module:name or FILE.py:name")
    module = (plugins._import_file(policy, module_name) if module_name.endswith(".py")
              else plugins._import_module(policy, module_name))
    obj = getattr(module, name, None)
    if obj is None:
        raise ConfigError(f"PolicyController: {module_name} has no {name!r}")
    if isinstance(obj, type):
        return obj(**dict(policy_args or {}))
    if policy_args:
        raise ConfigError(f"PolicyController: policy_args given, but {policy!r} is not a class")
    return obj


class PolicyController:
    """A policy (obs -> action, as the environments define them) as a controller of every AUV.

    Before its first run the simulator hands it the scenario and the plant (``bind_scenario``,
    which ``simulate`` calls on any controller that has it), from which it builds the
    environments' observer: the same observation, action scaling and network as
    ``PathFollowing-v0`` (one AUV) or ``CooperativePathFollowing-v0`` (several). Actions outside
    [-1, 1] are clipped and reported on the ``action_clipped`` channel (1 on a clipped step).

    Attributes:
        policy: the callable.
        channels: its telemetry channel, ``action_clipped``.
    """

    channels = (("action_clipped", "1"),)

    def __init__(self, policy: Any, policy_args: Mapping[str, Any] | None = None) -> None:
        """Args:
            policy: a callable obs -> action, or a spec naming one (``module:name`` or
                ``FILE.py:name``: a function, or a class built with ``policy_args``).
            policy_args: the class's constructor arguments.

        Raises:
            ConfigError: a spec that does not load, or an object that is not callable.
        """
        self.policy = _load_policy(policy, policy_args)
        self._scenario: Scenario | None = None
        self.observer: Observer | None = None

    def bind_scenario(self, scenario: Scenario, mode: Any) -> None:
        """The scenario the next run is of (its paths, limits and network)."""
        self._scenario = scenario

    def reset(self, vehicles: tuple[VehicleInfo, ...], dt_s: float, first: Measurements) -> None:
        """Build the observer from the bound scenario and the first measurements.

        Raises:
            ConfigError: no scenario bound, or a scenario with trackers.
        """
        if self._scenario is None:
            raise ConfigError("PolicyController: no scenario: run it through simulate (or validate, sweep, "
                              "campaign), or call bind_scenario(scenario, mode) first")
        if self._scenario.formation.asv:
            raise ConfigError(f"{self._scenario.name}: a PolicyController drives AUVs only; the scenario has "
                              "trackers")
        self.observer = Observer(auvs_only(self._scenario))
        self.observer.reset(dt_s, first, self._scenario.run.seed)
        self.dt = dt_s

    def step(self, t_s: float, measurements: Measurements) -> Commands:
        """The policy's commands for the period starting at t_s.

        Raises:
            ConfigError: an action of the wrong shape or not finite, naming the time.
        """
        obs = np.concatenate(self.observer.observe(int(round(t_s / self.dt)), measurements))
        action = self.policy(obs)
        try:
            a, clipped = self.observer.check_action(action, f"policy action at t = {t_s:.3f} s")
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        cmd = self.observer.commands(a)
        return cmd._replace(channels={"action_clipped": 1.0 if clipped else 0.0})

    def linearise(self, scenario: Scenario, auv: int, eps: float = 1e-4) -> tuple[float, float]:
        """(k_theta, k_y) of omega = -(k_theta theta + k_y y1) for AUV ``auv``, by central differences
        of the policy's yaw-rate command about its path (what ``validate``'s margins read; exact for
        a policy linear in the errors on a straight path).

        The observation is that of a vehicle on its path at the nominal speed, halfway along it,
        its reference point on its projection, the others where their own reference points are,
        every message fresh; y1 and theta are perturbed by +-eps.

        Args:
            scenario: the scenario.
            auv: the AUV's index.
            eps: the perturbation [m, rad].

        Returns:
            (k_theta [1/s], k_y [1/(m s)]).
        """
        obs_er = Observer(auvs_only(scenario))
        limit = obs_er.limits.yaw_rate_max_radps

        def omega(y1: float, theta: float) -> float:
            rows = []
            for i, p in enumerate(obs_er.paths):
                s = 0.5 * p.length
                px, py, th, kappa, c, sn = p.frame(s)
                dy, dth = (y1, theta) if i == auv else (0.0, 0.0)
                x, y, psi = px - sn * dy, py + c * dy, th + dth
                v = obs_er.speeds[i]
                own = [x, y, math.remainder(psi, 2 * math.pi), v * math.cos(psi), v * math.sin(psi), 0.0, px, py,
                       math.remainder(th, 2 * math.pi), dy, 0.0, dth, kappa, 0.5]
                rows.append(own + [0.5, 0.0] * (obs_er.n - 1))
            obs = np.concatenate([np.array(r, dtype=float) for r in rows])
            a = np.asarray(self.policy(obs), dtype=float).reshape(-1)
            return float(np.clip(a[2 * auv + 1], -1.0, 1.0)) * limit

        k_y = -(omega(eps, 0.0) - omega(-eps, 0.0)) / (2 * eps)
        k_theta = -(omega(0.0, eps) - omega(0.0, -eps)) / (2 * eps)
        return k_theta, k_y


def policy_scenario(scenario: Scenario, policy: str | LinearPolicy, policy_args: Mapping[str, Any] | None = None
                    ) -> Scenario:
    """The scenario with a policy as its controller (``controller.spec`` = ``medusa_sim.envs:
    PolicyController``), for ``validate``, ``sweep``, ``campaign`` and the scenario file.

    Args:
        scenario: the scenario.
        policy: a spec naming the policy (``module:name``, ``FILE.py:name``), or a
            :class:`LinearPolicy` (written as its numbers).
        policy_args: the policy class's constructor arguments (with a spec).

    Returns:
        The scenario, its controller the policy.
    """
    if isinstance(policy, LinearPolicy):
        policy, policy_args = "medusa_sim.envs:LinearPolicy", policy.args()
    args: dict[str, Any] = {"policy": policy}
    if policy_args:
        args["policy_args"] = dict(policy_args)
    return replace(scenario, controller=ControllerSetup(POLICY_CONTROLLER, args))
