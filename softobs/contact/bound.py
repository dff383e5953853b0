"""The static Cramer-Rao bound of a steady contact: how well any estimator can do.

For a steady contact the robot rests at the equilibrium r(q) + J_p(q)^T f = 0
(MODEL.md 3, 5). Near it a torque change dtau moves the pose by dq = K^-1 dtau
(K = -dr/dq, the stiffness at the operating point) and the markers by C1 dq (C1 their
Jacobian). With white marker noise of standard deviation sigma per coordinate the
information about q from one sample is C1^T C1 / sigma^2, so

- the unstructured n-coordinate torque tau = K q has the per-sample covariance
  S = sigma^2 K (C1^T C1)^-1 K^T;
- a point force f at a known point, tau = J^T f, has (J S^+ J^T)^-1 (3 unknowns
  instead of n: the other n - 3 directions are pure noise).

Averaging N independent samples divides each covariance by N. The relative errors
are the RMS error over the coordinates divided by the RMS of the true torque,
sqrt(trace(cov_tau) / n) / (|tau| / sqrt(n)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softobs.errors import ComputationError
from softobs.model.dynamics import Model
from softobs.model.statics import solve_equilibrium

__all__ = ["ContactBound", "contact_equilibrium", "static_bound"]


@dataclass(frozen=True)
class ContactBound:
    """The static Cramer-Rao bound of one steady contact.

    tau_rel_1, tau_rel_N : unstructured torque, relative error from one sample and
    from ``samples``; point_rel_1, point_rel_N : the torque of a point force at a known
    point; force_sd_1 (3,) N: per-sample sd of the force components (world frame);
    force_sd_N (3,) N: from ``samples``; samples : N; tau_rms : N m, RMS of the true
    torque over the coordinates.
    """

    tau_rel_1: float
    tau_rel_N: float
    point_rel_1: float
    point_rel_N: float
    force_sd_1: np.ndarray
    force_sd_N: np.ndarray
    samples: int
    tau_rms: float


def contact_equilibrium(model: Model, pressure: float, disc: int, local, force, q0,
                        *, tol: float = 1e-10, max_iter: int = 60) -> np.ndarray:
    """Solve r(q) + J_p(q)^T f = 0 for the pose q (n,) by Newton's method from ``q0``.

    disc : 0-based; local (3,) m in its frame; force (3,) N world frame; pressure Pa.
    """
    q = solve_equilibrium(model, pressure, q0).q
    f = np.asarray(force, dtype=float)
    for _ in range(max_iter):
        g = model.residual(q, pressure) + model.contact_torque(q, disc, local, f)
        if np.abs(g).max() < tol:
            return q
        q = q + np.linalg.solve(model.stiffness(q, pressure), g)   # dJ/dq neglected
    raise ComputationError(f"contact equilibrium at {pressure:.6g} Pa did not converge "
                           f"(residual {np.abs(g).max():.3g} N m)")


def static_bound(model: Model, q, pressure: float, disc: int, local, force,
                 marker_noise: float, samples: int) -> ContactBound:
    """Compute the static Cramer-Rao bound of a steady point force.

    Parameters
    ----------
    model : the robot; q (n,) the operating point (:func:`contact_equilibrium`)
    pressure : Pa; disc : 0-based; local (3,) m; force (3,) N world frame
    marker_noise : m, white noise sigma per marker coordinate
    samples : the number of steady samples averaged

    Returns
    -------
    ContactBound
    """
    n = model.n
    K = model.stiffness(q, pressure)
    _, C1 = model.marker_jacobian(q)
    S = marker_noise ** 2 * K @ np.linalg.solve(C1.T @ C1, K.T)      # (n, n)
    _, Jp = model.points(q, [disc], np.reshape(local, (1, 3)))
    J = Jp[0]                                                          # (3, n)
    tau = J.T @ np.asarray(force, dtype=float)
    nt = float(np.linalg.norm(tau))
    Sp = np.linalg.pinv(0.5 * (S + S.T), rcond=1e-12, hermitian=True)
    cov_f = np.linalg.inv(J @ Sp @ J.T)
    cov_tp = J.T @ cov_f @ J
    N = max(int(samples), 1)
    rel = np.sqrt(np.trace(S)) / nt
    prel = np.sqrt(max(np.trace(cov_tp), 0.0)) / nt
    sd = np.sqrt(np.diag(cov_f))
    return ContactBound(float(rel), float(rel / np.sqrt(N)), float(prel),
                        float(prel / np.sqrt(N)), sd, sd / np.sqrt(N), N,
                        nt / np.sqrt(n))
