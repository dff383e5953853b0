"""The maximum a posteriori fit: joint output error over the static holds.

Unknowns z = [theta, q_1, ..., q_H]: the static parameters theta (wall-spring and joint
stiffness logs, rest-pose offsets, marker offsets; :mod:`softobs.calibrate.parameters`)
and the configuration q_h at every hold. Residuals, each divided by its standard
deviation:

- markers: y_h - FK(q_h; marker positions(theta)), sigma = the hold mean's standard error;
- static equilibrium (MODEL.md 5 with the known loads, MODEL.md 3):
  r = -dV/dq(q_h; theta) + P_h b(q_h) + sum J_load(q_h)^T f = 0, sigma = ``sigma_static``;
- the prior: theta / prior sd.

The Jacobian is exact: the marker rows analytically (translational Jacobians and the
disc orientations), the static rows by complex step through the dtype-generic kernels
(:mod:`softobs.model.kernels`), so no finite differences over the pipeline. The solver is
``scipy.optimize.least_squares`` (trust region, dense). The posterior covariance of theta
is the theta block of (J^T J)^-1 at the optimum (Gauss-Newton; the q_h are marginalised).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from softobs.calibrate.parameters import STATIC_GROUPS, ParameterSpace
from softobs.errors import ComputationError
from softobs.model import kernels
from softobs.model.statics import solve_equilibrium

__all__ = ["FitResult", "Problem", "equilibrium", "fit", "fit_holds", "initial_q",
           "single_thread_blas"]

H_CS = 1e-30      # complex step


class Problem:
    """Residuals and exact Jacobian of the joint static fit.

    Parameters
    ----------
    space : ParameterSpace
        The parameters (only those of :data:`STATIC_GROUPS` are fitted here).
    holds : sequence of Hold
        The data.
    sigma_static : float, optional
        Standard deviation of the static residual, N m.
    weights : (H,) array, optional
        A weight per hold (0 = left out: an outlier).
    """

    def __init__(self, space: ParameterSpace, holds, sigma_static: float = 1e-4,
                 weights=None):
        self.space = space
        self.holds = list(holds)
        self.m = space.model
        self.fit_idx = space.indices(STATIC_GROUPS)        # theta entries fitted
        self.p = self.fit_idx.size
        self.n = self.m.n
        self.H = len(self.holds)
        self.nm3 = 3 * self.m.n_markers
        self.sigma_static = float(sigma_static)
        self.w = np.ones(self.H) if weights is None else np.asarray(weights, float)
        kinds = [space.where[i][0] for i in self.fit_idx]
        self.static_cols = np.array([c for c, k in enumerate(kinds) if k != "marker"], int)
        self.marker_cols = np.array([c for c, k in enumerate(kinds) if k == "marker"], int)
        self.marker_entry = np.array([space.where[self.fit_idx[c]][1]
                                      for c in self.marker_cols], int)
        self.sd = space.sd[self.fit_idx]
        self.n_res = self.H * (self.nm3 + self.n) + self.p

    # ---------------------------------------------------------------- pieces
    def theta_full(self, th):
        """Expand the fitted entries ``th`` (p,) to the full parameter vector (p_all,)."""
        full = np.zeros(self.space.size, dtype=np.result_type(th, float))
        full[self.fit_idx] = th
        return full

    def _static(self, q, P, arrays, loads):
        k, kq, rest, d0, _ = arrays
        m = self.m
        dV, b = kernels.AOT.static_terms(q, m.lengths, m.centroid, m.mass, m.gravity,
                                         m.spring_pair, m.spring_a, m.spring_b, k, d0, kq, rest,
                                         m.pressure_area)
        r = -dV + P * b
        for disc, local, force in loads:
            _, J = kernels.AOT.points(q, m.lengths, np.array([disc], np.int64),
                                      np.ascontiguousarray(local.reshape(1, 3)))
            r = r + J[0].T @ force
        return r

    def split(self, z):
        """Split z into theta (p,) and Q (H, n)."""
        return z[:self.p], z[self.p:].reshape(self.H, self.n)

    def residuals(self, z) -> np.ndarray:
        """Weighted residuals (n_res,): markers and statics per hold, then the prior."""
        th, Q = self.split(z)
        arrays = self.space.static_arrays(self.theta_full(th))
        local = np.ascontiguousarray(arrays[4])
        out = np.empty(self.n_res)
        m = self.m
        for h, hold in enumerate(self.holds):
            x, _ = kernels.AOT.points(np.ascontiguousarray(Q[h]), m.lengths, m.marker_disc, local)
            e = (x.reshape(-1) - hold.y) / hold.sigma
            e[~np.isfinite(hold.y)] = 0.0
            r = self._static(np.ascontiguousarray(Q[h]), hold.pressure, arrays, hold.loads)
            base = h * (self.nm3 + self.n)
            sw = np.sqrt(self.w[h])
            out[base:base + self.nm3] = sw * e
            out[base + self.nm3:base + self.nm3 + self.n] = sw * r / self.sigma_static
        out[self.H * (self.nm3 + self.n):] = th / self.sd
        return out

    def jacobian(self, z) -> np.ndarray:
        """Exact Jacobian (n_res, p + H n) of :meth:`residuals`."""
        th, Q = self.split(z)
        full = self.theta_full(th)
        arrays = self.space.static_arrays(full)
        local = np.ascontiguousarray(arrays[4])
        n, p, nm3 = self.n, self.p, self.nm3
        Jac = np.zeros((self.n_res, p + self.H * n))
        m = self.m
        # complex-step copies of the static arrays, one per static parameter
        carr = [tuple(np.ascontiguousarray(a) for a in self.space.static_arrays(
            full.astype(complex) + 1j * H_CS * np.eye(1, full.size, self.fit_idx[c])[0]))
            for c in self.static_cols]
        base_c = tuple(np.ascontiguousarray(a.astype(complex)) for a in arrays)
        for h, hold in enumerate(self.holds):
            sw = np.sqrt(self.w[h])
            row = h * (nm3 + n)
            col = p + h * n
            q = np.ascontiguousarray(Q[h])
            _, J = kernels.AOT.points(q, m.lengths, m.marker_disc, local)
            R, _, _, _ = kernels.AOT.chain(q, m.lengths)
            inv_s = np.where(np.isfinite(hold.y), 1.0 / hold.sigma, 0.0)
            Jac[row:row + nm3, col:col + n] = sw * J.reshape(nm3, n) * inv_s[:, None]
            for c, entry in zip(self.marker_cols, self.marker_entry, strict=True):
                mk, a = divmod(int(entry), 3)
                disc = m.marker_disc[mk]
                Jac[row + 3 * mk:row + 3 * mk + 3, c] = (sw * R[disc][:, a]
                                                         * inv_s[3 * mk:3 * mk + 3])
            srow = row + nm3
            scale = sw / self.sigma_static
            qc = q.astype(complex)
            for j in range(n):
                qj = qc.copy()
                qj[j] += 1j * H_CS
                r = self._static(qj, hold.pressure, base_c, hold.loads)
                Jac[srow:srow + n, col + j] = scale * r.imag / H_CS
            for c, arr in zip(self.static_cols, carr, strict=True):
                r = self._static(qc, hold.pressure, arr, hold.loads)
                Jac[srow:srow + n, c] = scale * r.imag / H_CS
        Jac[self.H * (nm3 + n):, :p] = np.diag(1.0 / self.sd)
        return Jac

    def hold_chi2(self, z) -> np.ndarray:
        """Unweighted chi-square (H,) of each hold's marker and static residuals."""
        w = self.w
        self.w = np.ones(self.H)
        try:
            e = self.residuals(z)
        finally:
            self.w = w
        blocks = e[:self.H * (self.nm3 + self.n)].reshape(self.H, self.nm3 + self.n)
        return np.sum(blocks ** 2, axis=1)

    def marker_rms(self, z) -> np.ndarray:
        """RMS marker residual (H,) of each hold, m."""
        th, Q = self.split(z)
        local = np.ascontiguousarray(self.space.static_arrays(self.theta_full(th))[4])
        out = np.empty(self.H)
        for h, hold in enumerate(self.holds):
            x, _ = kernels.AOT.points(np.ascontiguousarray(Q[h]), self.m.lengths,
                                      self.m.marker_disc, local)
            d = (x.reshape(-1) - hold.y)[np.isfinite(hold.y)]
            out[h] = float(np.sqrt(np.mean(d ** 2))) if d.size else np.nan
        return out


def equilibrium(space: ParameterSpace, theta, pressure: float, loads, q0, *,
                steps: int = 4, tol: float = 1e-11, max_iter: int = 40) -> np.ndarray:
    """Solve the static equilibrium q (n,) with known loads at ``theta`` (p_all,) from ``q0``.

    The loads are ramped in ``steps`` (continuation); Newton with the complex-step
    stiffness at each step.

    Raises
    ------
    ComputationError
        if a Newton solve does not converge.
    """
    prob = Problem(space, [], 1.0)
    arr = space.static_arrays(np.asarray(theta, float))
    arr_c = tuple(np.ascontiguousarray(a.astype(complex)) for a in arr)
    q = np.array(q0, dtype=float)
    n = space.model.n
    for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
        ld = tuple((d, p, s * f) for d, p, f in loads)
        for _ in range(max_iter):
            r = prob._static(q, pressure, arr, ld)
            if np.abs(r).max() < tol:
                break
            K = np.empty((n, n))
            qc = q.astype(complex)
            for j in range(n):
                qj = qc.copy()
                qj[j] += 1j * H_CS
                K[:, j] = prob._static(qj, pressure, arr_c, ld).imag / H_CS
            q = q - np.linalg.solve(K, r)
        else:
            raise ComputationError(f"the equilibrium at {pressure:.4g} Pa with the loads "
                                   f"did not converge (residual {np.abs(r).max():.3g} N m)")
    return q


def _ik(model, y, q0, local, iters: int = 30):
    """Gauss-Newton on the markers: q (n,) with FK(q) ~ y (3 n_markers,) (NaN skipped)."""
    q = np.array(q0, dtype=float)
    use = np.isfinite(y)
    for _ in range(iters):
        x, J = kernels.AOT.points(q, model.lengths, model.marker_disc, local)
        e = (y - x.reshape(-1))[use]
        A = J.reshape(-1, model.n)[use]
        dq = np.linalg.lstsq(A, e, rcond=None)[0]
        q += dq
        if np.abs(dq).max() < 1e-12:
            break
    return q


def initial_q(model, holds) -> np.ndarray:
    """Start every hold's configuration (H, n) by inverse kinematics of its markers.

    Each starts from the nominal equilibrium at the hold's pressure.
    """
    Q = np.empty((len(holds), model.n))
    cache = {}
    local = np.ascontiguousarray(model.marker_local)
    q_prev = model.rest
    for h, hold in enumerate(holds):
        key = round(hold.pressure, 0)
        if key not in cache:
            try:
                P_grid = np.linspace(0.0, hold.pressure, max(2, int(hold.pressure / 300) + 2))
                q = model.rest
                for Pk in P_grid:
                    q = solve_equilibrium(model, Pk, q).q
                cache[key] = q
            except ComputationError:
                cache[key] = q_prev
        Q[h] = _ik(model, hold.y, cache[key], local)
        q_prev = Q[h]
    return Q


@dataclass(frozen=True, eq=False)
class FitResult:
    """The fit: parameters, their posterior spread, and the residuals.

    Attributes
    ----------
    theta : (p_all,) ndarray
        Every parameter (damping ones at 0: their prior).
    sd : (p_all,) ndarray
        Posterior standard deviation (prior sd for parameters the fit does not touch).
    cov : (p, p) ndarray
        Posterior covariance of the fitted (static) parameters.
    fit_idx : (p,) ndarray
        Their indices in theta.
    Q : (H, n) ndarray
        The configuration at each hold.
    info : (p, p) ndarray
        The data's information about the fitted parameters, q marginalised (prior
        excluded), in theta units.
    chi2_before, chi2_after : (H,) ndarray
        Each hold's chi-square at the nominal parameters (q fitted) and after.
    marker_rms_before, marker_rms_after : (H,) ndarray
        Each hold's marker RMS residual, m.
    weights : (H,) ndarray
        1, or 0 for a hold left out as an outlier.
    cost, nfev : float, int
        Final cost and function evaluations.
    """

    theta: np.ndarray
    sd: np.ndarray
    cov: np.ndarray
    fit_idx: np.ndarray
    Q: np.ndarray
    info: np.ndarray
    chi2_before: np.ndarray
    chi2_after: np.ndarray
    marker_rms_before: np.ndarray
    marker_rms_after: np.ndarray
    weights: np.ndarray
    cost: float
    nfev: int


def _solve(prob: Problem, z0, max_nfev: int):
    sol = least_squares(prob.residuals, z0, jac=prob.jacobian, method="trf",
                        x_scale="jac", max_nfev=max_nfev, xtol=1e-10, ftol=1e-10,
                        gtol=1e-10)
    if not np.all(np.isfinite(sol.x)):
        raise ComputationError("the calibration fit diverged (non-finite parameters)")
    return sol


def _nominal_q(space, holds, Q0, sigma_static, weights):
    """Q fitted with theta held at its nominal value (the 'before' residuals)."""
    prob = Problem(space, holds, sigma_static, weights)
    z = np.concatenate([np.zeros(prob.p), Q0.reshape(-1)])

    def res(qv):
        return prob.residuals(np.concatenate([z[:prob.p], qv]))

    def jac(qv):
        return prob.jacobian(np.concatenate([z[:prob.p], qv]))[:, prob.p:]

    sol = least_squares(res, z[prob.p:], jac=jac, method="trf", x_scale="jac", max_nfev=30)
    return np.concatenate([z[:prob.p], sol.x])


def single_thread_blas():
    """Return a context with BLAS on one thread (the fit's dense SVDs are small)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:                       # optional: slower, same numbers
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def fit(space: ParameterSpace, holds, **kw) -> FitResult:
    """Fit the static parameters (see :func:`fit_holds`) with BLAS on one thread."""
    with single_thread_blas():
        return fit_holds(space, holds, **kw)


def fit_holds(space: ParameterSpace, holds, *, sigma_static: float = 1e-4,
              outlier_factor=10.0, outlier_floor: float = 25.0, max_nfev: int = 60,
              say=None) -> FitResult:
    """Fit the static parameters (MAP), leaving out outlying holds.

    Parameters
    ----------
    space : ParameterSpace
        The parameters and their prior.
    holds : sequence of Hold
        The static holds of every log.
    sigma_static : float, optional
        Standard deviation of the static equilibrium residual, N m.
    outlier_factor, outlier_floor : float, optional
        A hold whose chi-square per residual exceeds both ``outlier_floor`` and
        ``outlier_factor`` times the median is left out, and the fit repeated.
    max_nfev : int, optional
        Iterations of the solver.
    say : callable, optional
        Progress messages.

    Returns
    -------
    FitResult
    """
    tell = say or (lambda _m: None)
    holds = list(holds)
    Q0 = initial_q(space.model, holds)
    weights = np.ones(len(holds))
    prob = Problem(space, holds, sigma_static, weights)
    z_nom = _nominal_q(space, holds, Q0, sigma_static, weights)
    chi2_before = prob.hold_chi2(z_nom)
    rms_before = prob.marker_rms(z_nom)
    tell(f"fitting {prob.p} parameters and {len(holds)} x {prob.n} hold configurations "
         f"({prob.n_res} residuals)")
    sol = _solve(prob, z_nom, max_nfev)
    dof = prob.nm3 + prob.n
    for _ in range(2):
        chi = prob.hold_chi2(sol.x) / dof
        med = float(np.median(chi[weights > 0]))
        bad = (chi > outlier_floor) & (chi > outlier_factor * med) & (weights > 0)
        if not bad.any():
            break
        weights = np.where(bad, 0.0, weights)
        prob = Problem(space, holds, sigma_static, weights)
        tell(f"refitting without {int((weights == 0).sum())} outlying hold(s)")
        sol = _solve(prob, sol.x, max_nfev)
    J = prob.jacobian(sol.x)
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    s_inv = np.where(s > s[0] * 1e-12, 1.0 / s, 0.0)
    cov_z = (Vt.T * s_inv ** 2) @ Vt
    cov = cov_z[:prob.p, :prob.p]
    info = np.linalg.inv(cov) - np.diag(1.0 / prob.sd ** 2)
    theta = prob.theta_full(sol.x[:prob.p])
    sd = space.sd.copy()
    sd[prob.fit_idx] = np.sqrt(np.diag(cov))
    return FitResult(theta=theta, sd=sd, cov=cov, fit_idx=prob.fit_idx,
                     Q=sol.x[prob.p:].reshape(prob.H, prob.n), info=info,
                     chi2_before=chi2_before, chi2_after=prob.hold_chi2(sol.x),
                     marker_rms_before=rms_before, marker_rms_after=prob.marker_rms(sol.x),
                     weights=weights, cost=float(sol.cost), nfev=int(sol.nfev))
