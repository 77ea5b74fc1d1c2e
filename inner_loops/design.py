"""Gain design of the surge, yaw-rate and heading loops, reproducible by one function.

Method: pole placement on the linearised models, then margins of the sampled loop with the
thruster lag, the transport delay and the zero-order hold (half a control period of delay).

Surge, linearised at u0 (Eq. 2.19 with v = r = 0):
    m_u du/dt = tau_u - d_u' du,   d_u' = -X_u - 2 X_|u|u u0,
    G_u(s) = 1 / (m_u s + d_u').
Yaw rate, linearised at r0 = 0 with the Munk moment m_uv u v cancelled by the feedforward
(the yaw loop counters the sway-yaw coupling of Eq. 2.19 with the measured u, v):
    m_r dr/dt = tau_r - d_r' r,   d_r' = -N_r,
    G_r(s) = 1 / (m_r s + d_r').
PI on a first-order plant a / (s + b): the closed loop m s^2 + (d + K_p) s + K_i is placed at
s^2 + 2 zeta w_n s + w_n^2, so K_p = 2 zeta w_n m - d, K_i = m w_n^2. The natural frequencies are
chosen well below the delay's limit: the thruster chain adds a 0.345 s delay, a 0.139 s lag and
the 10 Hz hold's 0.05 s, about 0.53 s in all, so crossovers stay under ~1 rad/s.

Heading: an outer proportional loop r_ref = K_psi wrap(psi_ref - psi) + psi_dot_ref around the
closed yaw-rate loop, K_psi a third of the yaw-rate loop's bandwidth.

:func:`design` returns the gains and the margins it measured. The defaults (u0 = 0.5 m/s,
surge w_n = 0.6 rad/s, yaw w_n = 0.7 rad/s, zeta = 1, 10 Hz) give for MEDUSA:
surge K_p = 19.2 N s/m, K_i = 13.3 N/m, phase margin 73 deg, gain margin 15.8 dB, crossover
0.52 rad/s; yaw rate K_p = 10.2 N m s, K_i = 5.0 N m, phase margin 55 deg, gain margin 10.0 dB,
crossover 1.0 rad/s; heading K_psi = 0.23 1/s. Run ``python -m inner_loops.design`` to print them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.errors import ConfigError
from inner_loops.model import LoopModel


@dataclass(frozen=True)
class Margins:
    """Stability margins of one loop.

    Attributes:
        phase_deg: phase margin [deg].
        gain_db: gain margin [dB] (inf if the phase never reaches -180 deg).
        crossover_radps: gain crossover frequency [rad/s].
    """

    phase_deg: float
    gain_db: float
    crossover_radps: float


@dataclass(frozen=True)
class LoopGains:
    """Gains of the three loops and the margins of the design.

    Attributes:
        kp_u: surge proportional gain [N s/m].
        ki_u: surge integral gain [N/m].
        kp_r: yaw-rate proportional gain [N m s].
        ki_r: yaw-rate integral gain [N m].
        k_psi: heading gain [1/s].
        surge: margins of the surge loop.
        yaw: margins of the yaw-rate loop.
        operating_speed_mps: u0 of the linearisation [m/s].
    """

    kp_u: float
    ki_u: float
    kp_r: float
    ki_r: float
    k_psi: float
    surge: Margins
    yaw: Margins
    operating_speed_mps: float


def pi_by_pole_placement(mass: float, damping: float, wn: float, zeta: float) -> tuple[float, float]:
    """PI gains placing the poles of 1 / (mass s + damping) in closed loop at (wn, zeta).

    Returns:
        (K_p, K_i).

    Raises:
        ConfigError: if the placement needs a negative K_p (the plant is already faster).
    """
    kp = 2.0 * zeta * wn * mass - damping
    if kp < 0:
        raise ConfigError(f"design: w_n = {wn} rad/s is slower than the plant's own pole; raise it")
    return kp, mass * wn * wn


def loop_margins(mass: float, damping: float, kp: float, ki: float, model: LoopModel,
                 period_s: float) -> Margins:
    """Margins of PI x lag x delay x hold x 1 / (mass s + damping), from its frequency response.

    Args:
        mass: plant inertia.
        damping: linearised damping.
        kp: proportional gain.
        ki: integral gain.
        model: for the thruster lag and delay.
        period_s: control period (the hold adds period / 2 of delay).

    Returns:
        The margins.
    """
    w = np.logspace(-3, 2, 200001)
    s = 1j * w
    delay = model.delay_s + 0.5 * period_s
    loop = (kp + ki / s) / (mass * s + damping) / (model.lag_s * s + 1) * np.exp(-s * delay)
    mag, phase = np.abs(loop), np.unwrap(np.angle(loop))
    kc = int(np.argmax(mag < 1.0))
    pm = 180.0 + math.degrees(phase[kc])
    below = np.flatnonzero(phase <= -math.pi)
    gm = math.inf if below.size == 0 else -20 * math.log10(mag[below[0]])
    return Margins(pm, gm, float(w[kc]))


def design(model: LoopModel, operating_speed_mps: float = 0.5, period_s: float = 0.1,
           surge_wn: float = 0.6, yaw_wn: float = 0.7, zeta: float = 1.0,
           heading_ratio: float = 1.0 / 3.0) -> LoopGains:
    """Design the loops for one vehicle model (see the module docstring for the method).

    Args:
        model: the vehicle's loop model.
        operating_speed_mps: u0 of the surge linearisation [m/s].
        period_s: control period [s].
        surge_wn: closed-loop natural frequency of the surge loop [rad/s].
        yaw_wn: closed-loop natural frequency of the yaw-rate loop [rad/s].
        zeta: damping ratio of both.
        heading_ratio: K_psi as a fraction of yaw_wn.

    Returns:
        Gains and margins.
    """
    d_u = model.d_u_lin + 2.0 * model.d_u_quad * operating_speed_mps
    kp_u, ki_u = pi_by_pole_placement(model.m_u, d_u, surge_wn, zeta)
    kp_r, ki_r = pi_by_pole_placement(model.m_r, model.d_r_lin, yaw_wn, zeta)
    return LoopGains(kp_u, ki_u, kp_r, ki_r, heading_ratio * yaw_wn,
                     loop_margins(model.m_u, d_u, kp_u, ki_u, model, period_s),
                     loop_margins(model.m_r, model.d_r_lin, kp_r, ki_r, model, period_s),
                     operating_speed_mps)
