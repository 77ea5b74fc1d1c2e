"""The per-step fast forms held against independent references.

The kinematic runs spend their time in a few per-step operations that are written for speed:
the batched filter prediction (one compiled call for the bank), the EKF range update (filterpy's functional
update on the linearised measurement), the ETC estimators in closed form, and the scalar
unicycle plant. Each is compared here with a plain reference: filterpy's own filter objects, a
numpy Euler propagation of the estimators as Eqs. 4.13 / 4.15 read, and Eq. 2.24 in numpy.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from controllers.cpf import CPFParams, Graph
from controllers.errors import ConfigError
from controllers.etc import Channel, EventTriggeredCPF, TimeTrigger
from controllers.filters import ComplementaryKF, FilterBank, RangeEKF
from controllers.kinematics import TurnRateLimit
from medusa_sim.sim.kinematic import KinematicPlant

DT = 0.05


def test_bank_prediction_equals_filterpy_predict():
    """300 steps of the batched prediction against filterpy's KalmanFilter.predict on copies of
    each filter: relative agreement 1e-12 (the two differ only in the order of the 4-term sums,
    so a few ULPs per step, accumulated over 300 steps)."""
    rng = np.random.default_rng(3)
    ckfs = [ComplementaryKF(rng.normal(size=4), DT) for _ in range(3)]
    for f in ckfs:  # a full, correlated covariance rather than the diagonal start
        a = rng.normal(size=(4, 4))
        f.kf.P = a @ a.T + np.eye(4)
    refs = [copy.deepcopy(f.kf) for f in ckfs]
    bank = FilterBank(ckfs)
    for _ in range(300):
        u = rng.normal(scale=0.5, size=(3, 2))
        bank.predict(u)
        for ref, ui in zip(refs, u, strict=True):
            ref.predict(u=ui.reshape(2, 1))
    for i, ref in enumerate(refs):
        np.testing.assert_allclose(bank.x[i], ref.x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(bank.P[i], ref.P, rtol=1e-12, atol=1e-12)
        assert np.shares_memory(ckfs[i].kf.x, bank.x) and np.shares_memory(ckfs[i].kf.P, bank.P)
    # the layout the formation run records and splits: rows[i] = [x_i | P_i row-major]
    np.testing.assert_allclose(bank.rows[:, :4], np.array([r.x.ravel() for r in refs]), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(bank.rows[:, 4:], np.array([r.P.ravel() for r in refs]), rtol=1e-12, atol=1e-12)
    x_rec, p_rec = FilterBank.split(bank.rows[None], 4)  # how the run unpacks its recorded rows
    np.testing.assert_array_equal(x_rec[0], bank.x[..., 0])
    np.testing.assert_array_equal(p_rec[0], bank.P)
    # a correction writes in place, so it lands in the bank that predicts next
    before = bank.x[1].copy()
    ckfs[1].update(bank.x[1, :2, 0] + 0.5, 0.1 * np.eye(2))
    assert np.abs(bank.x[1] - before).max() > 0.01
    np.testing.assert_array_equal(bank.x[1], ckfs[1].kf.x)
    ekfs = [RangeEKF(rng.normal(size=4), DT) for _ in range(2)]
    refs = [copy.deepcopy(f.kf) for f in ekfs]
    bank = FilterBank(ekfs)
    for _ in range(300):
        bank.predict()
        for ref in refs:
            ref.predict()
    for i, ref in enumerate(refs):
        np.testing.assert_allclose(bank.P[i], ref.P, rtol=1e-12)


def test_bank_prediction_refuses_inputs_it_cannot_use():
    """The compiled prediction does not check bounds, so the bank does: inputs of the wrong shape,
    a CKF bank without its DVL inputs, an EKF bank given inputs, or a NaN or infinite input
    (including +inf and -inf together, whose sum is NaN) are refused with a message naming the
    filter, the bank's rows untouched; finite inputs whose sum overflows are not refused."""
    rng = np.random.default_rng(4)
    ckf_bank = FilterBank([ComplementaryKF(rng.normal(size=4), DT) for _ in range(3)])
    ekf_bank = FilterBank([RangeEKF(rng.normal(size=4), DT) for _ in range(2)])
    before = ckf_bank.rows.copy()
    for bad, match in ((np.zeros((2, 2)), r"shape \(2, 2\), expected \(3, 2\)"),
                       (np.zeros(6), r"shape \(6,\)"),
                       (None, "need inputs"),
                       (np.array([[0, 0], [0.1, np.nan], [0, 0]]), r"DVL velocity of filter 1 .* \[0\.1, nan\]"),
                       (np.array([[np.inf, -np.inf], [0, 0], [0, 0]]), "DVL velocity of filter 0 .* not finite")):
        with pytest.raises(ConfigError, match=match):
            ckf_bank.predict(bad)
    np.testing.assert_array_equal(ckf_bank.rows, before)
    ckf_bank.predict(np.full((3, 2), 1e308))  # finite inputs whose sum overflows are accepted
    assert np.isfinite(ckf_bank.rows).all()  # x + dt u = 5e306: still finite
    with pytest.raises(ConfigError, match=r"shape \(2, 2\), expected \(2, 0\)"):
        ekf_bank.predict(np.zeros((2, 2)))


@pytest.mark.parametrize("n_ranges", [1, 2])
def test_ekf_update_equals_filterpy_extended_kalman_filter(n_ranges):
    """One range update against filterpy's ExtendedKalmanFilter.update with the same h and
    Jacobian (Eqs. 6.3-6.8): state and covariance to 1e-12 (the linearised form y = z - h(x)
    adds and removes H x, a rounding of the order of |H x| * 1e-16)."""
    rng = np.random.default_rng(5)
    x0 = np.array([3.0, -4.0, 0.2, 0.1])
    ekf = RangeEKF(x0, DT, p0=np.diag([4.0, 4.0, 0.1, 0.1]))
    q = rng.uniform(-30, 30, size=(n_ranges, 2))
    z = np.hypot(5.0 - q[:, 0], -2.0 - q[:, 1])
    ref = ExtendedKalmanFilter(dim_x=4, dim_z=n_ranges)
    ref.x, ref.P = ekf.kf.x.copy(), ekf.kf.P.copy()

    def h(x):
        return np.hypot(x[0, 0] - q[:, 0], x[1, 0] - q[:, 1]).reshape(-1, 1)

    def jac(x):
        d = h(x)[:, 0]
        jm = np.zeros((n_ranges, 4))
        jm[:, 0], jm[:, 1] = (x[0, 0] - q[:, 0]) / d, (x[1, 0] - q[:, 1]) / d
        return jm

    assert ekf.update(z, q, 0.01)
    ref.update(z.reshape(-1, 1), jac, h, R=0.01 * np.eye(n_ranges))
    np.testing.assert_allclose(ekf.kf.x, ref.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ekf.kf.P, ref.P, rtol=1e-12, atol=1e-15)


class _EulerETC:
    """The estimators as Eqs. 4.13 / 4.15 read (SPEC errata 3): an (N, N) array integrated by
    Euler every step, reset by broadcasts and deliveries; the law of Eq. 4.12 in numpy."""

    def __init__(self, adj, rate, vp, k, scale, g0):
        self.adj, self.rate, self.vp, self.k, self.scale = adj, rate, vp, k, scale
        self.hat = np.tile(g0, (len(g0), 1))

    def communicate(self, t, g, thr, channel):
        fired = np.abs(np.diagonal(self.hat) - g) - thr > 0
        for i in np.flatnonzero(fired):
            self.hat[i, i] = g[i]
            channel.send(t, i, g[i], np.flatnonzero(self.adj[i]))
        for t_del, t_sent, j, i, value in channel.due(t):
            self.hat[i, j] = value + (t_del - t_sent) * self.rate[j]
        return fired

    def command(self, g):
        eps = (g - (self.adj * self.hat).sum(axis=1) / self.adj.sum(axis=1)) * self.scale
        return self.vp - self.k * np.tanh(eps)


@pytest.mark.parametrize("delay_s", [0.0, 1.3])
def test_closed_form_etc_estimators_equal_euler_reference(delay_s):
    """Three vehicles on a line graph, trigger floor 0.002, gammas driven by their own commands
    plus a seeded disturbance, over 4000 steps: the same broadcasts at the same steps, speed
    commands and estimates equal to 1e-12 (closed form vs accumulated Euler sums)."""
    adj = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=float)
    lengths, vp, k = np.array([80.0, 120.0, 100.0]), np.array([0.4, 0.5, 0.45]), np.full(3, 0.1)
    g0 = np.array([0.0, 0.05, -0.03])
    trig = TimeTrigger(c0=0.002, c1=0.1, c2=0.5)
    fast = EventTriggeredCPF(Graph(adj), CPFParams(tuple(vp), tuple(k), tuple(lengths)), trig,
                             Channel(3, delay_s, 0.0, seed=1), g0)
    ref = _EulerETC(adj, vp / lengths, vp, k, lengths, g0.copy())
    ref_channel = Channel(3, delay_s, 0.0, seed=1)
    rng = np.random.default_rng(2)
    g = g0.copy()
    fired_per_vehicle = np.zeros(3, dtype=int)
    for step in range(4000):
        t = step * DT
        thr = trig.c0 + trig.c1 * math.exp(-trig.c2 * t)
        fired = fast.communicate(t, g)
        fired_ref = ref.communicate(t, g, thr, ref_channel)
        assert np.array_equal(fired, fired_ref), f"broadcasts differ at t = {t}"
        fired_per_vehicle += fired
        v = np.array(fast.command(g)[0])
        np.testing.assert_allclose(v, ref.command(g), rtol=0, atol=1e-12)
        g = g + (v / lengths + rng.normal(scale=2e-4, size=3)) * DT
        fast.propagate(DT)
        ref.hat += (vp / lengths)[None, :] * DT
    np.testing.assert_allclose(fast.gamma_hat, ref.hat, rtol=0, atol=1e-12)
    total = int(fired_per_vehicle.sum())
    # every vehicle broadcast often enough that each link's deliveries were compared (measured
    # 107-109 in all), and the triggers kept it event-driven: under 5 % of the vehicle-steps
    assert fired_per_vehicle.min() >= 10 and total < 0.05 * 4000 * 3, fired_per_vehicle


def test_scalar_unicycle_equals_eq_2_24_in_numpy():
    """Five vehicles with mixed turn limits, 200 Euler steps and 200 exact-arc steps, against
    Eq. 2.24 written in numpy (clip / tanh saturation; exact arc: chord v dt sinc): 1e-12 m."""
    rng = np.random.default_rng(7)
    limits = [TurnRateLimit("tanh", math.pi / 4)] * 3 + [TurnRateLimit("clip", 0.3), TurnRateLimit()]
    current = np.array([0.05, -0.02])
    for method in ("euler", "exact"):
        pose0 = rng.normal(size=(5, 3))
        plant = KinematicPlant(pose0, limits, tuple(current), method)
        ref = pose0.copy()
        for _ in range(200):
            v, w = rng.uniform(0, 1, 5), rng.normal(scale=1.0, size=5)
            plant.step(v, w, DT)
            ws = np.r_[math.pi / 4 * np.tanh(w[:3]), np.clip(w[3], -0.3, 0.3), w[4]]
            th = ref[:, 2].copy()
            if method == "euler":
                ref[:, 0] += (v * np.cos(th) + current[0]) * DT
                ref[:, 1] += (v * np.sin(th) + current[1]) * DT
            else:
                half = 0.5 * ws * DT
                chord = v * DT * np.sinc(half / math.pi)
                ref[:, 0] += chord * np.cos(th + half) + current[0] * DT
                ref[:, 1] += chord * np.sin(th + half) + current[1] * DT
            ref[:, 2] = th + ws * DT
            np.testing.assert_allclose(plant.water_velocity_ned, np.c_[v * np.cos(th), v * np.sin(th)],
                                       atol=1e-12)
        np.testing.assert_allclose(plant.pose, ref, rtol=0, atol=1e-12)


def test_compiled_unicycle_equals_its_python_reference_bit_for_bit():
    """The plant's numba kernel against unicycle_step_reference, the same operations in plain
    Python: identical to the last bit (both call the C library's cos, sin and tanh, in the same
    order), over 300 steps of each method with every saturation kind; a NaN command is refused
    and leaves the state untouched."""
    from medusa_sim.errors import ConfigError
    from medusa_sim.sim.kinematic import unicycle_step_reference

    rng = np.random.default_rng(11)
    limits = [TurnRateLimit("tanh", math.pi / 4), TurnRateLimit("clip", 0.3), TurnRateLimit()] * 2
    current = (0.07, -0.03)
    for method in ("euler", "exact"):
        pose0 = rng.normal(size=(6, 3))
        plant = KinematicPlant(pose0, limits, current, method)
        ref = pose0.copy()
        for _ in range(300):
            v, w = rng.uniform(0, 1, 6), rng.normal(scale=1.0, size=6)
            applied = plant.step(v, w, DT)
            ref, water, ref_applied = unicycle_step_reference(ref, v.tolist(), w.tolist(), limits, current, DT,
                                                              method == "euler")
            assert np.array_equal(plant.pose, ref) and np.array_equal(plant.water_velocity_ned, water)
            assert np.array_equal(applied, ref_applied)
        before = plant.pose.copy()
        with pytest.raises(ConfigError, match="not finite"):
            plant.step(np.r_[v[:5], math.nan], w, DT)
        assert np.array_equal(plant.pose, before)
