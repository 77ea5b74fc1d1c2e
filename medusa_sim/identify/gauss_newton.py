"""The multiple-shooting least squares of :mod:`medusa_sim.identify.fit`, solved by a sparse
constrained Gauss-Newton method written for its structure (the fast solver; IPOPT on the same
problem is the reference it is tested against).

The problem's variables are w = (z, c, d): the nine scaled derivatives, the current and each
shooting node's state (its offset from the node's first measurement). Node i's residuals
depend on z, c and d_i only, and each continuity gap on two neighbouring nodes and z, c: the
residual Jacobian J is block-diagonal in the nodes plus eleven dense columns, the gap Jacobian G
banded plus the same columns. Each iteration

1. integrates every node by the fit's RK4 together with its sensitivities to its start state and
   the parameters (:mod:`medusa_sim.identify.sensitivity`: forward differentiation in numpy,
   all nodes at once);
2. solves the Gauss-Newton step's equality-constrained quadratic program, the KKT system
   [[J^T J, G^T], [G, 0]] [dw; lam] = -[J^T r; g], by a sparse LU (the same matrix the
   covariance is read from);
3. keeps the parameters in their box by an active set (a parameter whose step leaves the box
   stops on its bound and is held there until its multiplier says the objective falls inward);
4. takes the step, or a fraction of it, where the l1 merit 1/2 |r|^2 + mu |g|_1 falls
   (backtracking; mu above the largest multiplier), or where the objective falls and every gap
   is under :data:`NEGLIGIBLE_GAP` (near the solution a full step opens gaps of second order
   that the merit's large mu would refuse), though never two such steps in a row.

It stops when the step's predicted decrease of the objective falls under :data:`DECREASE_TOL`
with the gaps closed to :data:`GAP_TOL` (or one full step after it fell under
:data:`LAST_STEP_DECREASE`): the objective is half the weighted chi-square, so this is
the minimiser IPOPT finds to some 1e-3 standard errors.

Statuses use IPOPT's names for the same outcomes (``Solve_Succeeded``,
``Maximum_Iterations_Exceeded``), so that a fit's status reads the same with either solver.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg, sparse

from medusa_sim.identify.sensitivity import integrate
from medusa_sim.vehicle.params import RigidBody

#: Number of parameters in w before the node states: nine derivatives, two current components.
N_PARAMS = 11
#: Converged when a step's predicted decrease of the merit is under this. The objective is half
#: the weighted chi-square, so a parameter d standard errors from the minimum raises it by about
#: d^2 / 2: 1e-6 is a distance of some 1e-3 standard errors.
DECREASE_TOL = 1e-6
#: Also converged after a full step whose predicted decrease was under this (a step of some 0.045
#: standard errors) and which left the gaps closed to :data:`GAP_TOL`: Gauss-Newton contracts
#: by a factor of 1e-4 or less a step on the benchmark's logs (the next step's predicted
#: decrease to this one's) and 0.1 on a log the model cannot explain, so what is left is
#: 1e-4 at most (0.014 standard errors), and the linearisation that would only confirm it is
#: saved.
LAST_STEP_DECREASE = 1e-3
#: A step whose line search finds no decrease (the objective's rounding) still converged when
#: its predicted decrease is under this (some 0.01 standard errors).
ACCEPTABLE_DECREASE = 1e-4
#: A trial step whose gaps are all under this is judged by the objective alone (a full
#: Gauss-Newton step opens gaps of second order, which the l1 merit's large weight would
#: refuse, shortening the steps near the solution to a crawl) [state units].
NEGLIGIBLE_GAP = 1e-5
#: Continuity gaps closed to this [state units: m, rad, m/s, rad/s]: 1e-4 of the smallest noise
#: std (IPOPT's own constraint tolerance is 1e-4).
GAP_TOL = 1e-6
#: Backtracking: the step is halved until the merit falls by this fraction of the predicted
#: decrease, at most :data:`MAX_HALVINGS` times.
ARMIJO = 1e-4
MAX_HALVINGS = 30
#: Ridge added to J^T J in the step, relative to its largest diagonal entry (a direction no
#: residual sees, a node's position inside a GPS dropout, stays put instead of making the
#: system singular).
STEP_RIDGE = 1e-12
#: IPOPT's names of the outcomes.
SUCCEEDED = "Solve_Succeeded"
ACCEPTABLE = "Solved_To_Acceptable_Level"
MAX_ITER = "Maximum_Iterations_Exceeded"
TOO_SMALL = "Search_Direction_Becomes_Too_Small"


class GaussNewton:
    """The solver on one stacked problem (:class:`medusa_sim.identify.fit._Problem`), built once.

    Args:
        problem: the nodes as arrays.
        rigid: the rigid body (the model's mass, yaw inertia and thruster arm).
        scale: (9,) the derivatives' scale (a derivative's magnitude is z * scale).
        max_iter: iteration limit per solve.
    """

    def __init__(self, problem, rigid: RigidBody, scale: np.ndarray, max_iter: int) -> None:
        self.problem, self.rigid, self.max_iter = problem, rigid, max_iter
        self.scale = np.asarray(scale, dtype=float)
        n, k = problem.n_nodes, problem.k
        self._inputs = problem.inputs.reshape(7, n, k)
        self.n_w = N_PARAMS + 6 * n
        self._links = problem.links
        self._sens0 = np.concatenate([np.eye(6), np.zeros((6, N_PARAMS))], axis=1)  # d x0 / d (d_i, theta)

    # -- evaluation --------------------------------------------------------------------------

    def _theta(self, w: np.ndarray) -> np.ndarray:
        """The physical parameters: the derivatives' magnitudes, the current."""
        return np.concatenate([w[:9] * self.scale, w[9:N_PARAMS]])

    def _x0(self, w: np.ndarray) -> np.ndarray:
        """(6, N) each node's start state: its first measurement plus its offset."""
        return self.problem.y0 + w[N_PARAMS:].reshape(-1, 6).T  # (6, N)

    def _trajectory(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(the states at each node's samples 0..K-1 as (6, N K), each node's end (6, N))."""
        n, k = self.problem.n_nodes, self.problem.k
        x0 = self._x0(w)
        after, _ = integrate(x0, self._theta(w), self._inputs, self.rigid, sensitivities=False)
        before = np.concatenate([x0[:, :, None], after[:, :, :k - 1]], axis=2)
        return before.reshape(6, n * k), after[:, :, k - 1]

    def _with_sensitivities(self, w: np.ndarray):
        """States, ends and their sensitivities to (d_i, theta): (6, NK), (6, N), (N, K, 6, 17),
        (N, 6, 17), theta's columns in physical units."""
        n, k = self.problem.n_nodes, self.problem.k
        x0 = self._x0(w)
        after, sens_after = integrate(x0, self._theta(w), self._inputs, self.rigid, sensitivities=True)
        before = np.concatenate([x0[:, :, None], after[:, :, :k - 1]], axis=2).reshape(6, n * k)
        sens_before = np.concatenate([np.broadcast_to(self._sens0, (n, 1, 6, 17)), sens_after[:, :k - 1]], axis=1)
        return before, after[:, :, k - 1], sens_before, sens_after[:, k - 1]

    def _gaps(self, x0: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """The continuity gaps, node n's end minus node n + 1's start, as vec of (6, L)."""
        return (ends[:, self._links] - x0[:, self._links + 1]).ravel(order="F")

    def _objective(self, w: np.ndarray, weights: np.ndarray, mask: np.ndarray) -> tuple[float, np.ndarray]:
        """(1/2 |W (x - y)|^2, the gaps) at w, without sensitivities (the line search's)."""
        pred, ends = self._trajectory(w)
        res = mask * (pred - self.problem.y) * weights[:, None]
        return 0.5 * float(np.sum(res * res)), self._gaps(self._x0(w), ends)

    def _linearise(self, w: np.ndarray, weights: np.ndarray, mask: np.ndarray):
        """Residuals r (N, K, 6), their Jacobian blocks (N, K, 6, 6) on d_i and (N, K, 6, 11) on
        (z, c), the gaps g (L, 6) and their blocks (L, 6, 6) on d_n, (L, 6, 11) on (z, c)."""
        n, k = self.problem.n_nodes, self.problem.k
        pred, ends, sens, sens_end = self._with_sensitivities(w)
        wm = (mask * weights[:, None]).reshape(6, n, k).transpose(1, 2, 0)  # (N, K, 6)
        res = wm * (pred - self.problem.y).reshape(6, n, k).transpose(1, 2, 0)
        chain = np.concatenate([np.ones(6), self.scale, np.ones(2)])  # z's columns: d theta / d z
        jac = sens * chain * wm[..., None]
        gap = ends[:, self._links] - self._x0(w)[:, self._links + 1]
        gap_jac = sens_end[self._links] * chain
        return res, jac[..., :6], jac[..., 6:], gap.T, gap_jac[..., :6], gap_jac[..., 6:]

    # -- the interface the fit reads ---------------------------------------------------------

    def raw_residuals(self, w: np.ndarray) -> np.ndarray:
        """(6, N K) model minus measurement at every sample (0 where not measured)."""
        return self._trajectory(w)[0] - self.problem.y

    def parameter_inverse(self, w: np.ndarray, weights: np.ndarray, mask: np.ndarray,
                          varying: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The parameters' block of [[J^T J, G^T], [G, 0]]^-1 (the covariance before the reduced
        chi-square), from the banded elimination of :meth:`_step`: the inverse of the Schur
        complement on the parameters.

        Args:
            w: the solution.
            weights, mask: as for :meth:`solve`.
            varying: (11,) the parameters that vary (the node states always do).

        Returns:
            (the block, (n_varying, n_varying) in scaled units; the weighted residuals).
        """
        lin = self._linearise(w, weights, mask)
        schur = self._reduce(lin, np.asarray(varying, dtype=bool))[0]
        return np.linalg.inv(schur) if schur.size else schur, lin[0].ravel()

    def jacobian(self, w: np.ndarray, weights: np.ndarray, mask: np.ndarray):
        """(J of the weighted residuals, the residuals, J of the continuity gaps), J on all of w,
        in the order of ``vec`` of the (6, N K) residuals and (6, L) gaps."""
        n, k = self.problem.n_nodes, self.problem.k
        res, jd, jp, _, gd, gp = self._linearise(w, weights, mask)
        m = 6 * n * k
        node = np.repeat(np.arange(n), 6 * k)
        rows_d = np.repeat(np.arange(m), 6)
        cols_d = (N_PARAMS + 6 * node[:, None] + np.arange(6)).ravel()
        rows_p = np.repeat(np.arange(m), N_PARAMS)
        cols_p = np.tile(np.arange(N_PARAMS), m)
        jac = sparse.csc_matrix((np.concatenate([jd.ravel(), jp.ravel()]),
                                 (np.concatenate([rows_d, rows_p]), np.concatenate([cols_d, cols_p]))),
                                shape=(m, self.n_w))
        n_l = len(self._links)
        g_rows6 = np.repeat(np.arange(6 * n_l), 6)
        this = (N_PARAMS + 6 * np.repeat(self._links, 6)[:, None] + np.arange(6)).ravel()
        nxt = N_PARAMS + 6 * (np.repeat(self._links, 6) + 1) + np.tile(np.arange(6), n_l)
        g_rows_p = np.repeat(np.arange(6 * n_l), N_PARAMS)
        g_cols_p = np.tile(np.arange(N_PARAMS), 6 * n_l)
        gap_jac = sparse.csc_matrix(
            (np.concatenate([gd.ravel(), -np.ones(6 * n_l), gp.ravel()]),
             (np.concatenate([g_rows6, np.arange(6 * n_l), g_rows_p]), np.concatenate([this, nxt, g_cols_p]))),
            shape=(6 * n_l, self.n_w))
        return jac, res.ravel(), gap_jac

    def solve(self, w0: np.ndarray, lbw: np.ndarray, ubw: np.ndarray, weights: np.ndarray,
              mask: np.ndarray) -> tuple[np.ndarray, str]:
        """Minimise 1/2 |W (x - y)|^2 over w within the box, the gaps closed (module docstring).

        Args:
            w0: the start (parameters outside the box are moved onto it).
            lbw, ubw: the box (a parameter with equal bounds is fixed; the node states are free).
            weights: (6,) each channel's weight, 1 / its noise std.
            mask: (6, N K) 1 where a sample's channel is fitted.

        Returns:
            (the solution, its status).
        """
        w = w0.astype(float).copy()
        lb, ub = lbw[:N_PARAMS], ubw[:N_PARAMS]
        w[:N_PARAMS] = np.clip(w[:N_PARAMS], lb, ub)
        fixed = lb >= ub
        active = ~fixed & ((w[:N_PARAMS] <= lb) | (w[:N_PARAMS] >= ub))
        mu = 0.0
        by_objective = False  # whether the last step was let through on the objective alone
        for _ in range(self.max_iter):
            lin = self._linearise(w, weights, mask)
            f = 0.5 * float(np.sum(lin[0] ** 2))
            viol = float(np.sum(np.abs(lin[3])))
            while True:  # release a held parameter whose multiplier points inward; terminates (active shrinks)
                dw, lam, grad = self._step(lin, ~fixed & ~active)
                release = active & (((w[:N_PARAMS] <= lb) & (grad < 0.0)) | ((w[:N_PARAMS] >= ub) & (grad > 0.0)))
                if not release.any():
                    break
                active &= ~release
            mu = max(mu, 2.0 * float(np.max(np.abs(lam), initial=0.0)))
            model = 0.5 * float(np.sum((lin[0] + self._apply(lin, dw)) ** 2))
            predicted = f - model + mu * viol
            if f - model <= DECREASE_TOL and float(np.max(np.abs(lin[3]), initial=0.0)) <= GAP_TOL:
                return w, SUCCEEDED
            step = dw[:N_PARAMS]
            with np.errstate(divide="ignore", invalid="ignore"):
                to_bound = np.where(step < 0.0, (lb - w[:N_PARAMS]) / step,
                                    np.where(step > 0.0, (ub - w[:N_PARAMS]) / step, np.inf))
            to_bound[fixed | active] = np.inf
            alpha_max = float(np.min(to_bound))
            alpha = min(1.0, alpha_max)
            merit0 = f + mu * viol
            for _ in range(MAX_HALVINGS):
                trial = w + alpha * dw
                f_t, g_t = self._objective(trial, weights, mask)
                if f_t + mu * float(np.sum(np.abs(g_t))) <= merit0 - ARMIJO * alpha * predicted:
                    break
                if (not by_objective and float(np.max(np.abs(g_t), initial=0.0)) <= NEGLIGIBLE_GAP
                        and f - model > 0.0 and f_t <= f - ARMIJO * alpha * (f - model)):
                    break  # gaps the noise cannot see: the objective alone judges the step
                alpha *= 0.5
            else:  # no decrease left to find above the rounding of the objective
                return w, (ACCEPTABLE if f - model <= ACCEPTABLE_DECREASE else TOO_SMALL)
            # the next step must lower the merit: objective-only steps alone could let the gaps
            # creep up while the objective falls, and cycle (a model that cannot fit the log)
            by_objective = f_t + mu * float(np.sum(np.abs(g_t))) > merit0 - ARMIJO * alpha * predicted
            w = trial
            if alpha == 1.0 and f - model <= LAST_STEP_DECREASE and np.max(np.abs(g_t), initial=0.0) <= GAP_TOL:
                return w, SUCCEEDED
            if alpha == alpha_max < 1.0:
                hit = int(np.argmin(to_bound))
                w[hit] = lb[hit] if dw[hit] < 0.0 else ub[hit]
                active[hit] = True
        return w, MAX_ITER

    def _apply(self, lin, dw: np.ndarray) -> np.ndarray:
        """J dw, as the residuals' (N, K, 6)."""
        _, jd, jp, *_ = lin
        d = dw[N_PARAMS:].reshape(-1, 6)
        return np.matmul(jd, d[:, None, :, None])[..., 0] + jp @ dw[:N_PARAMS]

    def _step(self, lin, free: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The Gauss-Newton step over the node states and the free parameters, its gap
        multipliers, and the Lagrangian's gradient on every parameter after the step.

        The KKT system [[J^T J + ridge, G^T], [G, 0]] [dw; lam] = -[J^T r; g] is ordered node by
        node (d_n, then the multipliers of its gap to node n + 1), which makes its node part K
        banded (half-bandwidth 12: a gap couples two neighbours), bordered by the free
        parameters' columns C. The border is eliminated by the Schur complement: K [X, x] =
        [C, b] by one banded LU (partial pivoting: K is indefinite), then the parameters'
        (H_pp - C^T X) dp = b_p - C^T x, and the nodes' x - X dp. A general sparse LU of the
        whole system filled in to 25 times its size.
        """
        res, jd, jp, _, _, gp = lin
        n = jd.shape[0]
        schur, border, solved, grad_p, pos_d, pos_lam = self._reduce(lin, free)
        nf = schur.shape[0]
        dp = np.linalg.solve(schur, -grad_p[free] - border.T @ solved[:, nf]) if nf else np.zeros(0)
        sol = solved[:, nf] - solved[:, :nf] @ dp
        dw = np.zeros(N_PARAMS + 6 * n)
        dw[N_PARAMS:] = sol[pos_d.ravel()]
        dw[:N_PARAMS][free] = dp
        lam = sol[pos_lam.ravel()]
        # the Lagrangian's gradient on the parameters: J_p^T (r + J dw) + G_p^T lam
        after = (res + self._apply(lin, dw)).ravel()
        grad = jp.reshape(-1, N_PARAMS).T @ after + gp.reshape(-1, N_PARAMS).T @ lam
        return dw, lam, grad

    def _reduce(self, lin, free: np.ndarray):
        """The KKT system of :meth:`_step` with the node part eliminated.

        Returns:
            (schur, border, solved, grad_p, pos_d, pos_lam): the Schur complement H_pp + ridge -
            C^T K^-1 C on the free parameters, the border C, K^-1 [C, b], the objective's gradient
            on all parameters, and the node states' and multipliers' positions in K.
        """
        res, jd, jp, gap, gd, gp = lin
        n, k = jd.shape[0], jd.shape[1]
        links = self._links
        n_l = len(links)
        nf = int(free.sum())
        jd_rows = jd.reshape(n, 6 * k, 6)  # each node's rows
        jpf_rows = jp[..., free].reshape(n, 6 * k, nf)
        jd_t = jd_rows.transpose(0, 2, 1)
        h_dd = jd_t @ jd_rows
        h_dp = jd_t @ jpf_rows
        jpf_all = jpf_rows.reshape(n * 6 * k, nf)
        h_pp = jpf_all.T @ jpf_all
        ridge = STEP_RIDGE * max(float(np.max(np.diagonal(h_dd, axis1=1, axis2=2), initial=0.0)),
                                 float(np.max(np.diag(h_pp), initial=0.0)), 1e-300)
        # positions in the node-ordered system: d_n, then lam of node n's gap when it has one
        has_gap = np.zeros(n, dtype=bool)
        has_gap[links] = True
        start = np.concatenate([[0], np.cumsum(6 + 6 * has_gap)])
        size = int(start[-1])
        a6 = np.arange(6)
        pos_d = start[:n, None] + a6  # (N, 6)
        pos_lam = start[links, None] + 6 + a6  # (L, 6)
        rows = [np.repeat(pos_d, 6, axis=1).ravel()]  # (N, 6 rows, 6 cols) blocks
        cols = [np.tile(pos_d, (1, 6)).ravel()]
        vals = [(h_dd + ridge * np.eye(6)).ravel()]
        g_r = np.repeat(pos_lam, 6, axis=1).ravel()
        g_c = np.tile(pos_d[links], (1, 6)).ravel()
        nxt = pos_d[links + 1].ravel()
        for r_, c_, v_ in ((g_r, g_c, gd.ravel()), (pos_lam.ravel(), nxt, -np.ones(6 * n_l))):
            rows += [r_, c_]
            cols += [c_, r_]
            vals += [v_, v_]
        rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
        lower, upper = int(np.max(rows - cols)), int(np.max(cols - rows))
        band = np.zeros((lower + upper + 1, size))
        np.add.at(band, (upper + rows - cols, cols), vals)
        border = np.zeros((size, nf))
        border[pos_d.ravel()] = h_dp.reshape(6 * n, nf)
        border[pos_lam.ravel()] = gp[..., free].reshape(6 * n_l, nf)
        grad_d = (jd_t @ res.reshape(n, 6 * k, 1)).reshape(n, 6)
        grad_p = jp.reshape(-1, N_PARAMS).T @ res.ravel()
        rhs = np.zeros(size)
        rhs[pos_d.ravel()] = -grad_d.ravel()
        rhs[pos_lam.ravel()] = -gap.ravel()
        solved = linalg.solve_banded((lower, upper), band, np.column_stack([border, rhs]), check_finite=False)
        schur = h_pp + ridge * np.eye(nf) - border.T @ solved[:, :nf]
        return schur, border, solved, grad_p, pos_d, pos_lam
