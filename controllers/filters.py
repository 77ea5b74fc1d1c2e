"""Localisation filters of Chapter 6, on filterpy.

- :class:`RangeEKF` (Eqs. 6.1-6.9): on an ASV, a constant-velocity model of one AUV,
  x = (x, y, v_x, v_y), F = [[I, Ts I], [0, I]], updated with ranges from one or more trackers,
  h_j(x) = || p - q_j ||.
- :class:`ComplementaryKF` (Eqs. 6.10-6.17, SPEC errata 4): on an AUV, x = (x, y, v_c,x, v_c,y),
  the DVL velocity through the water as input, F = I + Ts A, E = Ts B, and the EKF's position fix
  with the EKF's covariance as the measurement noise.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter
from filterpy.kalman import update as kalman_update

from controllers.errors import ConfigError

#: State size of both filters: (x, y, v_x, v_y) for the EKF, (x, y, v_c,x, v_c,y) for the CKF.
STATE_DIM = 4
#: SPEC 5 / Eq. 6.9: EKF process noise per step and range variance.
EKF_Q = 1e-6 * np.diag([10.0, 10.0, 1.0, 1.0])
EKF_R_M2 = 0.01
#: Eq. 6.17: CKF process noise and DVL noise covariance.
CKF_W = 1e-6 * np.diag([10.0, 10.0, 1.0, 1.0])
CKF_N = 0.1 * np.eye(2)


def check_covariance(name: str, cov: np.ndarray, size: int) -> np.ndarray:
    """A covariance must be size x size, finite, symmetric and positive definite.

    Raises:
        ConfigError: naming the matrix and what is wrong.
    """
    c = np.asarray(cov, dtype=float)
    if c.shape != (size, size) or not np.isfinite(c).all():
        raise ConfigError(f"{name}: expected a finite {size}x{size} matrix, got shape {c.shape}")
    if not np.allclose(c, c.T, rtol=1e-9, atol=1e-12):
        raise ConfigError(f"{name} is not symmetric")
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        raise ConfigError(f"{name} is singular or not positive definite") from None
    return c


class _FilterState:
    """The estimate and covariance of a filterpy filter held in ``self.kf``.

    Predictions are the :class:`FilterBank`'s (batched over the filters); corrections write x and
    P in place, so a bank's views of them stay valid.
    """

    kf: KalmanFilter

    def _correct(self, z: np.ndarray, r: np.ndarray, h: np.ndarray) -> None:
        """Linear Kalman update with measurement z (M, 1), noise R and matrix H (filterpy's
        functional update: K = P H^T S^-1, Joseph-form P), in place."""
        x, p = kalman_update(self.kf.x, self.kf.P, z, r, h)
        self.kf.x[...] = x
        self.kf.P[...] = p

    @property
    def x(self) -> np.ndarray:
        """(4,) estimate."""
        return self.kf.x.ravel()

    @property
    def P(self) -> np.ndarray:  # noqa: N802
        """(4, 4) covariance."""
        return self.kf.P


class RangeEKF(_FilterState):
    """Range-only EKF of one target's planar position and velocity (Eqs. 6.3-6.8).

    Divergence guard: each range set is gated on its normalised innovation squared
    (NIS = y^T S^-1 y, chi-square with one degree of freedom per range); a set beyond the 99.99 %
    gate is rejected, and after ``max_rejections`` consecutive rejections the filter is judged
    lost and its position covariance re-inflated to ``reset_variance_m2`` (the estimate kept),
    so that the next ranges can pull it back instead of being gated out for ever.

    Attributes:
        kf: the filterpy filter (x, P, F, Q); ``x`` is (x, y, v_x, v_y).
        nis: NIS of the last accepted update (NaN before any).
        rejected: consecutive rejected updates.
        resets: times the guard re-inflated the covariance.
    """

    GATE_PER_DOF = 15.1  # chi2 99.99 % for 1 dof; scaled by the number of ranges below

    def __init__(self, x0: np.ndarray, dt: float, q: np.ndarray = EKF_Q,
                 p0: np.ndarray | None = None, max_rejections: int = 5,
                 reset_variance_m2: float = 100.0) -> None:
        """Start the filter.

        Args:
            x0: (4,) initial estimate.
            dt: prediction step T_s [s].
            q: (4, 4) process noise per step (Eq. 6.9).
            p0: (4, 4) initial covariance; default Q (as the thesis).
            max_rejections: consecutive gated updates before the guard resets P.
            reset_variance_m2: position variance the guard resets to [m^2].
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"ekf: dt = {dt} must be > 0")
        self.kf = ExtendedKalmanFilter(dim_x=STATE_DIM, dim_z=1)
        self.kf.x = np.asarray(x0, dtype=float).reshape(4, 1).copy()
        self.kf.F = np.block([[np.eye(2), dt * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
        self.kf.Q = check_covariance("ekf.Q", q, 4)
        self.kf.P = check_covariance("ekf.P0", q if p0 is None else p0, 4).copy()
        self.max_rejections, self.reset_variance_m2 = max_rejections, reset_variance_m2
        self.nis, self.rejected, self.resets = math.nan, 0, 0

    def hold_still(self) -> None:
        """The target is known not to move (pre-estimation, Section 6.1.1): zero its velocity
        estimate and that estimate's uncertainty and correlations (back to Q's velocity part)."""
        self.kf.x[2:] = 0.0
        self.kf.P[2:, :] = 0.0
        self.kf.P[:, 2:] = 0.0
        self.kf.P[2:, 2:] = self.kf.Q[2:, 2:]

    def update(self, ranges_m: np.ndarray, trackers_xy: np.ndarray,
               variance_m2: float | np.ndarray = EKF_R_M2) -> bool:
        """Eq. 6.8 with one or more ranges.

        Args:
            ranges_m: (M,) measured ranges [m].
            trackers_xy: (M, 2) positions of the trackers that measured them [m].
            variance_m2: range variance (scalar or (M,)) [m^2].

        Returns:
            True if the update was accepted, False if the guard rejected it.
        """
        z = np.asarray(ranges_m, dtype=float).reshape(-1, 1)
        q = np.asarray(trackers_xy, dtype=float).reshape(-1, 2)
        if not (np.isfinite(z).all() and np.isfinite(q).all()):
            raise ConfigError("ekf: range or tracker position is not finite")
        r = np.diag(np.broadcast_to(np.asarray(variance_m2, dtype=float), (len(z),)))
        kf = self.kf
        dx, dy = kf.x[0, 0] - q[:, 0], kf.x[1, 0] - q[:, 1]
        h = np.hypot(dx, dy).reshape(-1, 1)  # h_j(x) = ||p - q_j||
        d = np.maximum(h[:, 0], 1e-6)
        hm = np.zeros((len(q), 4))  # its Jacobian (Eq. 6.5)
        hm[:, 0], hm[:, 1] = dx / d, dy / d
        innov = z - h
        s = hm @ kf.P @ hm.T + r
        nis = (innov.T @ np.linalg.solve(s, innov)).item()
        if nis > self.GATE_PER_DOF * len(z):
            self.rejected += 1
            if self.rejected >= self.max_rejections:
                kf.P[:2, :2] += self.reset_variance_m2 * np.eye(2)
                self.rejected, self.resets = 0, self.resets + 1
            return False
        self.rejected = 0
        # the EKF update is the linear one on the linearised measurement z - h(x) + H x
        self._correct(innov + hm @ kf.x, r, hm)
        self.nis = nis
        return True


class ComplementaryKF(_FilterState):
    """Complementary Kalman filter of an AUV's position and the current (Eqs. 6.10-6.17).

    Prediction x <- F x + E v_dvl with F = I + Ts A (errata 4), E = Ts B, P <- F P F^T + W_nu;
    update with an EKF fix p_EKF and its covariance P_EKF as the measurement noise (Eq. 6.16).

    W_nu adds the DVL noise N to the process noise W (Eq. 6.13). The velocity noise enters the
    state through E, so by default W_nu = W + E N E^T = W + Ts^2 blkdiag(N, 0), which keeps the
    units (m^2) right; ``dvl_noise="printed"`` uses Eq. 6.13 literally, W + blkdiag(N, 0), which
    treats N [m^2/s^2] as a position variance per step and makes the filter distrust its own
    dead reckoning by a factor 1 / Ts^2 (400 at 20 Hz), so the current is learnt very slowly.

    Attributes:
        kf: the filterpy filter; ``x`` is (x, y, v_c,x, v_c,y).
    """

    def __init__(self, x0: np.ndarray, dt: float, w: np.ndarray = CKF_W,
                 n: np.ndarray = CKF_N, p0: np.ndarray | None = None,
                 dvl_noise: str = "input") -> None:
        """Start the filter.

        Args:
            x0: (4,) initial estimate x, y, v_c,x, v_c,y.
            dt: prediction step T_s [s].
            w: (4, 4) process noise W.
            n: (2, 2) DVL velocity noise covariance N.
            p0: initial covariance; default W_nu (as the thesis).
            dvl_noise: "input" (E N E^T, default) or "printed" (Eq. 6.13 literally).
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"ckf: dt = {dt} must be > 0")
        a = np.block([[np.zeros((2, 2)), np.eye(2)], [np.zeros((2, 2)), np.zeros((2, 2))]])
        b = np.vstack([np.eye(2), np.zeros((2, 2))])
        self.kf = KalmanFilter(dim_x=STATE_DIM, dim_z=2, dim_u=2)
        self.kf.x = np.asarray(x0, dtype=float).reshape(4, 1).copy()
        self.kf.F = np.eye(4) + dt * a
        self.kf.B = dt * b
        if dvl_noise not in ("input", "printed"):
            raise ConfigError(f"ckf.dvl_noise = {dvl_noise!r}: expected 'input' or 'printed'")
        n_pos = check_covariance("ckf.N", n, 2) * (dt * dt if dvl_noise == "input" else 1.0)
        w_nu = check_covariance("ckf.W", w, 4) + np.block(
            [[n_pos, np.zeros((2, 2))], [np.zeros((2, 2)), np.zeros((2, 2))]])
        self.kf.Q = w_nu
        self.kf.P = check_covariance("ckf.P0", w_nu if p0 is None else p0, 4).copy()
        self.kf.H = np.hstack([np.eye(2), np.zeros((2, 2))])

    def update(self, fix_xy: np.ndarray, fix_cov: np.ndarray) -> None:
        """Eq. 6.16 with an EKF position fix and its 2x2 covariance."""
        r = check_covariance("ckf fix covariance (P_EKF)", fix_cov, 2)
        self._correct(np.asarray(fix_xy, dtype=float).reshape(2, 1), r, self.kf.H)


class FilterBank:
    """Filters of one kind sharing F, Q (and B), predicted together in one batched step.

    The bank stores every filter's estimate and covariance side by side, one row per filter,
    ``rows[i] = [x_i | vec(P_i)]`` (vec row-major), and each filter's ``kf.x`` and ``kf.P`` are
    views into its row. Since vec(F P F^T) = (F kron F) vec(P), the prediction of the whole bank
    is one product with the block-diagonal matrix diag(F^T, (F kron F)^T) plus [0 | vec Q] (and
    the inputs through [B^T | 0]); the filters' own corrections, which write in place, land in the
    bank.

    Attributes:
        filters: the filters (RangeEKF or ComplementaryKF).
        rows: (n, d + d^2) the bank's storage, [x | vec P] per filter.
        x: (n, d, 1) the estimates (a view of ``rows``). P: (n, d, d) the covariances (a view).
    """

    def __init__(self, filters: list) -> None:
        if not filters:
            raise ConfigError("filter bank: no filters")
        self.filters = list(filters)
        kf0 = self.filters[0].kf
        self.F, self.Q = kf0.F, kf0.Q
        self.B = kf0.B if isinstance(kf0, KalmanFilter) else None
        for f in self.filters:
            if not (np.array_equal(f.kf.F, self.F) and np.array_equal(f.kf.Q, self.Q)):
                raise ConfigError("filter bank: the filters must share F and Q")
        n, d = len(self.filters), self.F.shape[0]
        self.rows = np.empty((n, self.row_width(d)))
        self.x, self.P = self.rows[:, :d].reshape(n, d, 1), self.rows[:, d:].reshape(n, d, d)
        assert np.shares_memory(self.x, self.rows) and np.shares_memory(self.P, self.rows)  # views
        m = np.zeros((d + d * d, d + d * d))
        m[:d, :d], m[d:, d:] = self.F.T, np.kron(self.F, self.F).T
        self._m = m
        self._q_row = np.concatenate([np.zeros(d), self.Q.ravel()])
        self._b_rows = None
        if self.B is not None:  # (dim_u, d + d^2): u -> [B u | 0]
            self._b_rows = np.hstack([self.B.T, np.zeros((self.B.shape[1], d * d))])
        self._tmp = np.empty_like(self.rows)
        for f, x, p in zip(self.filters, self.x, self.P, strict=True):
            x[...], p[...] = f.kf.x, f.kf.P
            f.kf.x, f.kf.P = x, p

    @staticmethod
    def row_width(dim: int) -> int:
        """Length of a bank row, [x | vec P], for a state of size dim."""
        return dim + dim * dim

    @staticmethod
    def split(rows: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
        """Recorded bank rows (..., dim + dim^2) -> estimates (..., dim) and covariances
        (..., dim, dim), both copies."""
        return rows[..., :dim].copy(), rows[..., dim:].reshape(*rows.shape[:-1], dim, dim).copy()

    def predict(self, inputs: np.ndarray | None = None) -> None:
        """x <- F x (+ B u), P <- F P F^T + Q for every filter (Eq. 6.7 / 6.14).

        Args:
            inputs: (n, dim_u) inputs u (the DVL velocities of a CKF bank), or None.
        """
        # np.dot: on these small 2-D operands it skips matmul's gufunc set-up
        np.dot(self.rows, self._m, out=self._tmp)
        if inputs is None:
            np.add(self._tmp, self._q_row, out=self.rows)
            return
        u = np.asarray(inputs, dtype=float)
        if not math.isfinite(u.sum()):  # NaN or inf anywhere makes the sum non-finite
            raise ConfigError("ckf: DVL velocity is not finite")
        np.add(self._tmp, self._q_row, out=self._tmp)
        np.add(self._tmp, np.dot(u, self._b_rows), out=self.rows)
