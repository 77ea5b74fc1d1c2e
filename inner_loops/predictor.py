"""Latency compensation: the pose a vehicle will have when the command computed now takes effect.

A command computed at t reaches the hull through the thrusters' transport delay tau_d and lag
tau_l (DSOR's thruster model), so a law fed the pose at t acts on a pose that is some tau_d + tau_l old
by then; on the MEDUSA that costs the cross-track loop about 25 deg of phase (see
``medusa_sim.sim.margins``). The predictor integrates the vehicle's own model over that horizon
from the measured state, with the references the inner loops were sent (a reference sent at t'
starts acting at t' + tau_d; the one about to be computed is taken equal to the last):

    u_dot = (u_ref(t - tau_d) - u) / tau_l          surge through the thrusters' lag
    r_dot = (r_ref(t - tau_d) - r) / tau_l          yaw rate, the same (the loops' feedforward)
    v_dot = -(m_u u r + d_v v) / m_v                sway, Eq. 2.19
    x_dot = u cos psi - v sin psi,  y_dot = u sin psi + v cos psi,  psi_dot = r

It sees only what the controllers could: the measured state, the references, the model. It
knows no current (the motion is through the water), so a current shifts the prediction by
V_c (tau_d + tau_l), some 5 cm at 0.1 m/s.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from controllers.errors import ConfigError
from inner_loops.model import LoopModel


class PosePredictor:
    """Predicts N vehicles' poses one thruster delay plus lag ahead (module docstring).

    Attributes:
        model: the vehicles' model (one for all).
        period_s: control period [s].
        delay_s: the delay the predictor assumes [s].
        horizon_s: how far ahead it predicts, delay + lag [s].
        history: the references sent in the last periods, oldest first, each (u_ref (N,), r_ref (N,)).
    """

    #: integration steps per control period
    SUBSTEPS = 5

    def __init__(self, model: LoopModel, period_s: float, delay_s: float | None = None) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ConfigError(f"pose predictor: period_s = {period_s} must be > 0")
        self.model, self.period_s = model, period_s
        self.delay_s = model.delay_s if delay_s is None else float(delay_s)
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0):
            raise ConfigError(f"pose predictor: delay_s = {self.delay_s} must be >= 0")
        self.horizon_s = self.delay_s + model.lag_s
        lookback = int(math.ceil(self.delay_s / period_s)) + 1
        self.history: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=lookback)
        self._n_steps = max(1, int(math.ceil(self.horizon_s / period_s * self.SUBSTEPS)))
        self._h = self.horizon_s / self._n_steps
        # each substep's reference: the one sent that many periods back (0: the one sent now),
        # since what acts at t ahead was sent delay_s - t earlier
        self._periods_back = [max(0, int(math.ceil((self.delay_s - i * self._h) / period_s)))
                              for i in range(self._n_steps)]

    def record(self, u_ref: np.ndarray, r_ref: np.ndarray) -> None:
        """The references the inner loops were sent this period (held until the next)."""
        self.history.append((np.array(u_ref, dtype=float), np.array(r_ref, dtype=float)))

    def _reference(self, periods_back: int, now: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The references sent that many periods back (``now`` for 0, the oldest kept beyond)."""
        if periods_back == 0 or not self.history:
            return now
        return self.history[-min(periods_back, len(self.history))]

    def predict(self, pose: np.ndarray, nu_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The poses and body velocities horizon_s ahead.

        Args:
            pose: (N, 3) x, y [m], psi [rad] now.
            nu_r: (N, 3) u, v [m/s], r [rad/s] through the water now.

        Returns:
            ((N, 3) predicted pose, (N, 3) predicted nu_r).
        """
        m = self.model
        x, y, psi = (pose[:, i].astype(float) for i in range(3))
        u, v, r = (nu_r[:, i].astype(float) for i in range(3))
        now = self.history[-1] if self.history else (u.copy(), r.copy())
        h = self._h
        for back in self._periods_back:
            u_ref, r_ref = self._reference(back, now)
            u_dot = (u_ref - u) / m.lag_s
            r_dot = (r_ref - r) / m.lag_s
            v_dot = -(m.m_u * u * r + m.d_v_lin * v) / m.m_v
            c, s = np.cos(psi), np.sin(psi)
            x = x + h * (u * c - v * s)
            y = y + h * (u * s + v * c)
            psi = psi + h * r
            u, v, r = u + h * u_dot, v + h * v_dot, r + h * r_dot
        return np.stack([x, y, psi], axis=1), np.stack([u, v, r], axis=1)
