"""Static equilibria of the disc-thread model (MODEL.md 5).

The equilibrium at pressure P solves the static residual

    r(q) = -dV/dq(q) + P b(q) = 0

by Newton's method with the exact stiffness K = -dr/dq (complex step,
:meth:`softobs.model.dynamics.Model.stiffness`) and a backtracking line search on |r|, and
reaches the operating pressures by continuation from the rest pose: small pressure
steps, each solve warm-started from the last.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softobs import limits
from softobs.errors import ComputationError
from softobs.model.dynamics import Model
from softobs.units import PSI


@dataclass(frozen=True)
class Equilibrium:
    """One solved equilibrium: q (n,), its pressure (Pa), residual max-norm (N m), iterations."""

    q: np.ndarray
    pressure: float
    residual: float
    iterations: int


def solve_equilibrium(model: Model, pressure: float, q0, *, tol: float = 1e-10,
                      max_iter: int = 50) -> Equilibrium:
    """Newton's method on r(q) = 0 from ``q0`` (n,).

    Raises
    ------
    ComputationError
        if |r|_inf does not fall below ``tol`` in ``max_iter`` iterations.
    """
    q = np.array(q0, dtype=float)
    r = model.residual(q, pressure)
    res = np.abs(r).max()
    for it in range(max_iter + 1):
        if res < tol:
            return Equilibrium(q, float(pressure), float(res), it)
        if it == max_iter:
            break
        K = model.stiffness(q, pressure)
        try:
            dq = np.linalg.solve(K, r)     # r(q + dq) ~ r - K dq = 0
        except np.linalg.LinAlgError:
            break
        step = 1.0
        while step > 1e-4:                 # backtracking: accept the first decrease
            q_new = q + step * dq
            r_new = model.residual(q_new, pressure)
            res_new = np.abs(r_new).max()
            if np.isfinite(res_new) and res_new < res:
                break
            step *= 0.5
        else:
            break
        q, r, res = q_new, r_new, res_new
    raise ComputationError(
        f"equilibrium at {pressure / PSI:.4g} psi did not converge: residual "
        f"{res:.3g} N m after {max_iter} iterations (tolerance {tol:.3g}); use a smaller "
        f"continuation step (observer.precompute.pressure_step) or more iterations "
        f"(observer.precompute.max_iterations)")


def check_grid(pressures, step: float) -> int:
    """Count the continuation steps up to ``pressures`` (Pa), refused beyond the limit.

    Checked before any solve: a tiny ``precompute.pressure_step`` would otherwise ask
    for billions of solves (and an array of that many pressures).

    Parameters
    ----------
    pressures : (K,) operating pressures, Pa, increasing
    step : the largest continuation step, Pa

    Returns
    -------
    int
        The number of steps.

    Raises
    ------
    LimitError
        More steps than ``SOFTOBS_MAX_GRID`` allows.
    """
    if not step > 0 or not np.isfinite(step):
        raise ComputationError(f"the precompute pressure_step must be a positive number, "
                               f"got {step:g} Pa")
    top = float(np.max(pressures))
    steps = float(len(pressures)) + top / step
    limits.check("grid", steps, f"precompute.pressure_step {step / PSI:.3g} psi up to "
                                f"{top / PSI:.4g} psi")
    return int(steps)


def continuation(model: Model, pressures, *, step: float = 0.05 * PSI, tol: float = 1e-10,
                 max_iter: int = 50, q_start=None, progress=None) -> list[Equilibrium]:
    """Equilibria at increasing ``pressures`` (Pa) by continuation from the rest pose.

    Starts from the gravity-loaded equilibrium at P = 0 reached from ``q_start``
    (default: the rest pose) and walks up in steps of at most ``step`` Pa, every solve
    warm-started from the previous one.

    Parameters
    ----------
    pressures : (K,) strictly increasing, >= 0, Pa
    progress : callable(int, int) or None, called after each target pressure

    Returns
    -------
    list of Equilibrium, one per pressure, in order.
    """
    pressures = np.asarray(pressures, dtype=float)
    if pressures.ndim != 1 or pressures.size == 0:
        raise ValueError("continuation: pressures must be a non-empty 1-D array")
    if np.any(pressures < 0) or np.any(np.diff(pressures) <= 0):
        raise ComputationError("operating points must be >= 0 and strictly increasing, got "
                               + ", ".join(f"{p / PSI:.4g}" for p in pressures) + " psi")
    check_grid(pressures, step)
    q = model.rest if q_start is None else np.asarray(q_start, dtype=float)
    eq = solve_equilibrium(model, 0.0, q, tol=tol, max_iter=max_iter)
    out = []
    P = 0.0
    for i, target in enumerate(pressures):
        n_steps = max(1, int(np.ceil((target - P) / step - 1e-9)))
        for P_k in np.linspace(P, target, n_steps + 1)[1:]:
            eq = solve_equilibrium(model, P_k, eq.q, tol=tol, max_iter=max_iter)
        if target == 0.0:
            eq = solve_equilibrium(model, 0.0, eq.q, tol=tol, max_iter=max_iter)
        P = target
        out.append(eq)
        if progress is not None:
            progress(i + 1, len(pressures))
    return out
