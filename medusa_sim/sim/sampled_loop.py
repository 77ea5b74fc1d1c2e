"""Exact sampled-data linear model of one vehicle's cross-track loop, as the simulator runs it.

One AUV on a straight path at its nominal surge u0 through still water, small errors: y1 the
cross-track error [m], psi the heading error [rad]. Every control period T (the law, the pose
predictor and the inner loops all run once per period, at its start, on the state sampled then)
the loop does, in this order:

1. the law (any law, a plug-in's too) reads (y1, theta) with theta the fed angle (the heading,
   or the course psi + v / u0) and returns omega; linearised numerically as a discrete-time
   state-space system of its own (:func:`law_state_space`: central differences of its ``step``
   at the real period T, so the LOS family's reference-rate feedforward and the integral laws'
   integrators are in it, identified from its impulse response by the eigensystem realisation
   algorithm);
2. the turn-rate limit (its slope at zero: 1 for "clip", the limit for "tanh");
3. optionally the pose predictor (``inner_loops.predictor``), linearised numerically about
   straight motion, fed the references of the last periods;
4. the yaw-rate loop as built (``inner_loops.loops.YawRateLoop``): the moment
   tau_k = m_r (r_c,k - r_c,k-1) / T + d_r r_c,k - m_uv u0 v_k + K_p (r_c,k-N - r_k) + I_k,
   I_k+1 = I_k + K_i T (r_c,k-N - r_k), with N the reference lag (delay plus lag in periods),
   held over the period (zero-order hold);
5. the thrusters: the held moment delayed by exactly tau_d (the plant steps MuJoCo to the
   delayed switch times), written tau_d = n T + delta: over [kT, kT + delta) the hull gets the
   command of period k - n - 1, over [kT + delta, (k+1) T) that of k - n; then the first-order
   lag on the force (MuJoCo's filter actuator, integrated by RK4 with the hull);
6. the hull (Eq. 2.19 linearised at u0, no current): m_v v_dot = -m_u u0 r - d_v v,
   m_r r_dot = tau + m_uv u0 v - d_r r, psi_dot = r, y1_dot = u0 psi + v.

Between samples the physics is continuous, so the hull, the lag and the delay's two pieces
are discretised exactly (matrix exponentials over [0, T - delta) and [T - delta, T)); the
physics step (RK4) approximates this to its own (negligible) error. The surge loop decouples
at first order. On the kinematic plant the hull is the unicycle y1_dot = u0 psi, psi_dot =
omega with the held command (exact arc) or the thesis code's explicit Euler step.

The loop is broken at the yaw-rate command r_c (after the turn-rate limit):
L(z) = -omega(z) / r_c(z); the closed loop's eigenvalues z give s = ln(z) / T.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from controllers.errors import ConfigError
from controllers.paths import Line, Path
from controllers.pf import PathFollowingLaw
from inner_loops.design import LoopGains
from inner_loops.loops import reference_lag_steps
from inner_loops.model import LoopModel

#: Impulse-response length the law's realisation is identified from [control periods].
MARKOV_STEPS = 60
#: Hankel singular values below this fraction of the largest are the central differences'
#: noise (their relative error is about eps^2, 1e-8), not states of the law.
HANKEL_TOL = 1e-6
#: Reference point of the law's linearisation, along its 1 km line [m].
LAW_S0_M = 500.0


@dataclass(frozen=True)
class DiscreteSystem:
    """x_k+1 = a x_k + b u_k, y_k = c x_k + d u_k (one output).

    Attributes:
        a: (n, n). b: (n, m). c: (1, n). d: (1, m).
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    @property
    def order(self) -> int:
        """Number of states."""
        return self.a.shape[0]


def law_markov(make_law: Callable[[Path], PathFollowingLaw], speed_mps: float, period_s: float,
               steps: int = MARKOV_STEPS, eps: float = 1e-4, warmup: int = 3) -> np.ndarray:
    """The law's impulse response: omega_j's change per unit of y1 and of theta applied at step 0
    only, by central differences, along a straight line travelled at ``speed_mps``.

    Args:
        make_law: a fresh law on a given path (reference point LAW_S0_M along it).
        speed_mps: u0 [m/s].
        period_s: the control period T the law is stepped with [s].
        steps: number of Markov parameters.
        eps: perturbation [m, rad].
        warmup: unperturbed steps first (so a law's memory of the last step is set).

    Returns:
        (steps, 2) d omega_j / d (y1_0, theta_0) [1/(m s), 1/s].
    """
    length = 2 * LAW_S0_M + speed_mps * period_s * (steps + warmup)

    def run(dy: float, dth: float) -> np.ndarray:
        law = make_law(Line((0.0, 0.0), 0.0, length))
        law.locate(LAW_S0_M, 0.0)
        out = []
        for k in range(warmup + steps):
            hit = k == warmup
            x = LAW_S0_M + speed_mps * period_s * k
            out.append(float(law.step(x, dy if hit else 0.0, dth if hit else 0.0, speed_mps, period_s)[0]))
        return np.array(out[warmup:])

    h_y = (run(eps, 0.0) - run(-eps, 0.0)) / (2 * eps)
    h_th = (run(0.0, eps) - run(0.0, -eps)) / (2 * eps)
    return np.stack([h_y, h_th], axis=1)


def realise(markov: np.ndarray, tol: float = HANKEL_TOL) -> DiscreteSystem:
    """A minimal state-space realisation of a one-output impulse response (eigensystem
    realisation algorithm: the Hankel matrix's SVD).

    Args:
        markov: (K, m) Markov parameters h_0 (the feedthrough), h_1, ...
        tol: singular values below tol times the largest (or below tol times |h|, for a law
            without memory) are dropped.

    Returns:
        The system.

    Raises:
        ConfigError: the realisation does not reproduce the response (a law whose memory is
            longer than the response identified, or not linear-time-invariant about the path).
    """
    h = np.asarray(markov, dtype=float)
    k, m = h.shape
    d = h[:1].copy()
    scale = max(np.abs(h).max(), 1e-300)
    blocks = (k - 2) // 2
    hank = np.hstack([h[1 + j:1 + j + blocks, :] for j in range(blocks)])  # (blocks, blocks * m)
    hank1 = np.hstack([h[2 + j:2 + j + blocks, :] for j in range(blocks)])
    u, sv, vt = np.linalg.svd(hank, full_matrices=False)
    n = int(np.sum(sv > tol * max(sv[0] if sv.size else 0.0, scale)))
    if n == 0:
        return DiscreteSystem(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((1, 0)), d)
    root = np.sqrt(sv[:n])
    a = (u[:, :n] / root).T @ hank1 @ (vt[:n].T / root)
    b = (root[:, None] * vt[:n])[:, :m]
    c = (u[:, :n] * root)[:1, :]
    sys = DiscreteSystem(a, b, c, d)
    rebuilt = impulse(sys, k)
    if np.abs(rebuilt - h).max() > 1e-4 * scale:
        raise ConfigError(f"law linearisation: a {n}-state realisation misses its impulse response by "
                          f"{np.abs(rebuilt - h).max():.3g} (of {scale:.3g}): its memory is longer than "
                          f"{k} control periods or it is not time-invariant on a straight path")
    return sys


def impulse(sys: DiscreteSystem, steps: int) -> np.ndarray:
    """Markov parameters d, c b, c a b, ... of a one-output system, (steps, m)."""
    out = [sys.d[0]]
    x = sys.b
    for _ in range(steps - 1):
        out.append((sys.c @ x)[0])
        x = sys.a @ x
    return np.array(out)


def law_state_space(make_law: Callable[[Path], PathFollowingLaw], speed_mps: float,
                    period_s: float) -> DiscreteSystem:
    """The law as a discrete system from (y1 [m], theta [rad]) to omega [rad/s] at period T
    (module docstring, step 1).

    Args:
        make_law: a fresh law on a given path.
        speed_mps: u0 [m/s].
        period_s: T [s].
    """
    return realise(law_markov(make_law, speed_mps, period_s))


def static_law(k_theta: float, k_y: float) -> DiscreteSystem:
    """A law without memory, omega = -(k_theta theta + k_y y1), as a discrete system (what a
    controller's own linearisation gives: its instantaneous gains).

    Args:
        k_theta: heading-error gain [1/s].
        k_y: cross-track gain [1/(m s)].
    """
    return DiscreteSystem(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), np.array([[-k_y, -k_theta]]))


def _zoh_pieces(a: np.ndarray, b: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """(exp(A tau), int_0^tau exp(A s) ds B)."""
    n, m = b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = a * tau, b * tau
    e = expm(big)
    return e[:n, :n], e[:n, n:]


def delayed_zoh(a: np.ndarray, b: np.ndarray, period_s: float, delay_s: float
                ) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Exact discretisation of x_dot = A x + B u(t - tau_d) with u held over each period.

    Args:
        a, b: the continuous system.
        period_s: T [s].
        delay_s: tau_d >= 0 [s].

    Returns:
        (Phi, {j: Gamma_j}) with x_k+1 = Phi x_k + sum_j Gamma_j u_k-j.
    """
    n_whole = int(math.floor(delay_s / period_s + 1e-9))
    frac = max(delay_s - n_whole * period_s, 0.0)
    if frac < 1e-12 * period_s:
        phi, gam = _zoh_pieces(a, b, period_s)
        return phi, {n_whole: gam}
    phi_late, gam_late = _zoh_pieces(a, b, period_s - frac)  # the new command, over the last T - delta
    phi_early, gam_early = _zoh_pieces(a, b, frac)  # the previous one, over the first delta
    return phi_late @ phi_early, {n_whole: gam_late, n_whole + 1: phi_late @ gam_early}


@dataclass(frozen=True)
class FedAngle:
    """How the fed angle theta is made from the sampled state: theta = psi + course * v / u0.

    Attributes:
        course: 1.0 for the course (through the water or over ground: the same in still
            water), 0.0 for the heading.
    """

    course: float = 0.0


@dataclass(frozen=True)
class Loop:
    """The assembled open loop, broken at the yaw-rate command.

    Attributes:
        a, b: the state update x_k+1 = a x_k + b r_c,k.
        c: omega_k = c x_k (the law's command after the turn-rate limit; no feedthrough from
            r_c,k, which the law has not seen yet).
        period_s: T [s].
        names: the states, in order.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    period_s: float
    names: tuple[str, ...]

    def response(self, omega_radps: np.ndarray) -> np.ndarray:
        """L(e^{j omega T}) = -c (zI - a)^-1 b."""
        z = np.exp(1j * np.asarray(omega_radps, dtype=float) * self.period_s)
        n = self.a.shape[0]
        lhs = z[:, None, None] * np.eye(n)[None] - self.a[None]  # the delay chains make a defective
        x = np.linalg.solve(lhs, np.broadcast_to(self.b.astype(complex), (len(z), n, 1)))
        return -(self.c @ x)[:, 0, 0]

    def closed_loop_poles(self) -> np.ndarray:
        """Eigenvalues of the closed loop (r_c = omega) in the z plane."""
        return np.linalg.eigvals(self.a + self.b @ self.c)


class _Builder:
    """Blocks of a sparse-by-hand discrete state-space, states appended by name."""

    def __init__(self) -> None:
        self.names: list[str] = []

    def add(self, *names: str) -> list[int]:
        start = len(self.names)
        self.names.extend(names)
        return list(range(start, start + len(names)))


def assemble(law: DiscreteSystem, speed_mps: float, period_s: float, model: LoopModel | None,
             gains: LoopGains | None = None, fed: FedAngle = FedAngle(), turn_slope: float = 1.0,
             predictor=None, euler: bool = False) -> Loop:
    """The open loop of one vehicle (module docstring).

    Args:
        law: the law's discrete system (y1, theta) -> omega (:func:`law_state_space`).
        speed_mps: u0 [m/s].
        period_s: T [s].
        model: the hull and thrusters (None: the kinematic plant).
        gains: the inner loops' gains (dynamic only).
        fed: the fed angle.
        turn_slope: d(limited omega)/d omega at zero.
        predictor: a linear pose predictor (:func:`predictor_jacobian`'s output) or None.
        euler: the kinematic plant's explicit Euler step (else the exact arc).

    Returns:
        The loop.
    """
    t = period_s
    u0 = speed_mps
    bld = _Builder()
    if model is None:
        ix = bld.add("y1", "psi")
        if euler:
            phi, gam = np.array([[1.0, u0 * t], [0.0, 1.0]]), {0: np.array([[0.0], [t]])}
        else:
            phi, gam = delayed_zoh(np.array([[0.0, u0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), t, 0.0)
        n_hist = 0
    else:
        m = model
        ix = bld.add("y1", "psi", "v", "r", "tau")
        ac = np.zeros((5, 5))
        ac[0, 1], ac[0, 2] = u0, 1.0
        ac[1, 3] = 1.0
        ac[2, 2], ac[2, 3] = -m.d_v_lin / m.m_v, -m.m_u * u0 / m.m_v
        ac[3, 2], ac[3, 3], ac[3, 4] = m.m_uv * u0 / m.m_r, -m.d_r_lin / m.m_r, 1.0 / m.m_r
        ac[4, 4] = -1.0 / m.lag_s
        bc = np.zeros((5, 1))
        bc[4, 0] = 1.0 / m.lag_s
        phi, gam = delayed_zoh(ac, bc, t, m.delay_s)
        n_lag = reference_lag_steps(m, t)
        n_hist = max(n_lag, 1, 0 if predictor is None else predictor.lookback)
    n_buf = max(gam) if gam else 0  # past commands kept: u_k-1 .. u_k-n_buf
    buf = bld.add(*(f"cmd[k-{j}]" for j in range(1, n_buf + 1)))
    integ = bld.add("integral") if model is not None else []
    hist = bld.add(*(f"r_c[k-{j}]" for j in range(1, n_hist + 1)))
    law_ix = bld.add(*(f"law{j}" for j in range(law.order)))
    n = len(bld.names)
    a = np.zeros((n, n))
    b = np.zeros((n, 1))

    # the command u_k as a row over (x_k, r_c,k): the yaw moment (dynamic) or r_c itself
    cmd_x, cmd_r = np.zeros(n), 0.0
    if model is None:
        cmd_r = 1.0
    else:
        g = gains
        r_exp_x = np.zeros(n)
        r_exp_r = 0.0
        if n_lag == 0:
            r_exp_r = 1.0
        else:
            r_exp_x[hist[n_lag - 1]] = 1.0
        err_x = r_exp_x.copy()
        err_x[ix[3]] -= 1.0
        cmd_r = m.m_r / t + m.d_r_lin + g.kp_r * r_exp_r
        cmd_x = g.kp_r * err_x
        cmd_x[hist[0]] -= m.m_r / t
        cmd_x[ix[2]] -= m.m_uv * u0
        cmd_x[integ[0]] += 1.0
        # the integrator
        a[integ[0]] += g.ki_r * t * err_x
        a[integ[0], integ[0]] += 1.0
        b[integ[0], 0] += g.ki_r * t * r_exp_r
    # the plant, from the commands of this and past periods
    a[np.ix_(ix, ix)] = phi
    for j, gj in gam.items():
        col = gj[:, 0]
        if j == 0:
            a[ix] += np.outer(col, cmd_x)
            b[ix, 0] += col * cmd_r
        else:
            a[ix, buf[j - 1]] += col
    # the command buffer shifts
    if n_buf:
        a[buf[0]] += cmd_x
        b[buf[0], 0] += cmd_r
        for j in range(1, n_buf):
            a[buf[j], buf[j - 1]] = 1.0
    # the reference history shifts
    if n_hist:
        b[hist[0], 0] = 1.0
        for j in range(1, n_hist):
            a[hist[j], hist[j - 1]] = 1.0
    # what the law is fed: (y1, theta) as rows over x_k
    feed = np.zeros((2, n))
    if predictor is None:
        feed[0, ix[0]] = 1.0
        feed[1, ix[1]] = 1.0
        if model is not None:
            feed[1, ix[2]] = fed.course / u0
    else:
        # predicted (y1, psi, v) from (y1, psi, v, r, r_c[k-1..k-P])
        src = [ix[0], ix[1], ix[2], ix[3], *hist[:predictor.lookback]]
        jac = predictor.jacobian
        feed[0, src] = jac[0]
        feed[1, src] = jac[1] + fed.course / u0 * jac[2]
    # the law's own state and output
    if law.order:
        a[np.ix_(law_ix, law_ix)] = law.a
        a[law_ix] += law.b @ feed
    c = law.d @ feed
    c[0, law_ix] += law.c[0]
    return Loop(a, b, turn_slope * c, t, tuple(bld.names))


@dataclass(frozen=True)
class LinearPredictor:
    """The pose predictor, linearised: predicted (y1, psi, v) = jacobian @ (y1, psi, v, r,
    r_c,k-1 .. r_c,k-lookback).

    Attributes:
        jacobian: (3, 4 + lookback).
        lookback: references it reads.
    """

    jacobian: np.ndarray
    lookback: int


def predictor_jacobian(model: LoopModel, period_s: float, speed_mps: float,
                       delay_s: float | None = None, eps: float = 1e-6) -> LinearPredictor:
    """Central differences of ``inner_loops.predictor.PosePredictor.predict`` about straight
    motion North at u0, its history full of the steady references.

    Args:
        model: the vehicle's loop model.
        period_s: T [s].
        speed_mps: u0 [m/s].
        delay_s: the delay the predictor assumes (None: the model's).
        eps: perturbation.
    """
    from inner_loops.predictor import PosePredictor

    lookback = PosePredictor(model, period_s, delay_s).history.maxlen

    def predict(x: np.ndarray) -> np.ndarray:
        p = PosePredictor(model, period_s, delay_s)
        for j in range(lookback, 0, -1):  # oldest first: r_c[k-lookback] .. r_c[k-1]
            p.record(np.array([speed_mps]), np.array([x[3 + j]]))
        pose, nu = p.predict(np.array([[0.0, x[0], x[1]]]), np.array([[speed_mps, x[2], x[3]]]))
        return np.array([pose[0, 1], pose[0, 2], nu[0, 1]])

    n_in = 4 + lookback
    jac = np.zeros((3, n_in))
    for i in range(n_in):
        e = np.zeros(n_in)
        e[i] = eps
        jac[:, i] = (predict(e) - predict(-e)) / (2 * eps)
    return LinearPredictor(jac, lookback)
