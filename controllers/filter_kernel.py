"""The filter bank's per-step prediction compiled with numba (every control step, every filter).

x_k <- F x_k + B u_k, P_k <- F P_k F^T + Q for each filter k of a bank sharing F and Q: the same
products as the readable numpy form in :meth:`controllers.filters.FilterBank.predict_numpy`
(the tests hold the two together), in one call instead of five numpy calls on 4x4 matrices.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, fastmath=False)
def bank_predict_kernel(x, p, f, q, b, u):  # pragma: no cover
    """Predict every filter of a bank in place: x_k <- F x_k + B u_k, P_k <- F P_k F^T + Q.

    Args:
        x: (n, d) estimates. p: (n, d, d) covariances. f: (d, d) transition F. q: (d, d) process
            noise Q. b: (d, m) input matrix B. u: (n, m) inputs (zeros and any B without inputs).
    """
    n, d = x.shape
    m_in = u.shape[1]
    fx = x[0].copy()
    fp = p[0].copy()
    for k in range(n):
        for i in range(d):
            acc = 0.0
            for j in range(d):
                acc += f[i, j] * x[k, j]
            bu = 0.0
            for j in range(m_in):
                bu += b[i, j] * u[k, j]
            fx[i] = acc + bu
        for i in range(d):
            x[k, i] = fx[i]
            for j in range(d):
                acc = 0.0
                for m in range(d):
                    acc += f[i, m] * p[k, m, j]
                fp[i, j] = acc
        for i in range(d):
            for j in range(d):
                acc = 0.0
                for m in range(d):
                    acc += fp[i, m] * f[j, m]
                p[k, i, j] = acc + q[i, j]
