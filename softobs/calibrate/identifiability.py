"""What the data determine, what stays at the prior, and which extra log would help.

From the fit's Gauss-Newton information about the static parameters (the hold
configurations marginalised): the posterior standard deviation of every parameter
against its prior, the singular values of the prior-whitened information (how many
parameter combinations the data pin down), and, for the parameters left near their
prior, the one extra hold with a known load that would shrink their spread most
(tried on every disc, along the six world axes, at two pressures).
"""

from __future__ import annotations

import numpy as np

from softobs.calibrate.fit import Problem, equilibrium
from softobs.calibrate.holds import Hold
from softobs.errors import ComputationError
from softobs.model.dynamics import rim_point
from softobs.units import PSI

__all__ = ["identifiability", "suggest_log"]

AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0),
        "+z": (0, 0, 1), "-z": (0, 0, -1)}


def identifiability(space, result, *, fitted=None, at_prior: float = 0.8,
                    determined: float = 0.3) -> dict:
    """Summarise the posterior spread of the fitted parameters.

    Parameters
    ----------
    space : ParameterSpace
    result : FitResult
    fitted : sequence of int, optional
        The parameters fitted (default: the static fit's); others are not listed.
    at_prior, determined : float
        Posterior/prior sd ratios above which a parameter "stays at its prior" and below
        which it is "determined".

    Returns
    -------
    dict
        ``ratio`` (p_all,) posterior/prior sd; ``at_prior``, ``determined`` (lists of
        names); ``singular_values`` of the whitened information (descending);
        ``n_determined`` (combinations known 3x better than the prior).
    """
    ratio = result.sd / space.sd
    sdp = space.sd[result.fit_idx]
    white = result.info * np.outer(sdp, sdp)
    sv = np.sort(np.clip(np.linalg.eigvalsh(0.5 * (white + white.T)), 0.0, None))[::-1]
    names = space.names
    fitted = list(result.fit_idx) if fitted is None else list(fitted)
    return {
        "ratio": ratio,
        "at_prior": [names[i] for i in fitted if ratio[i] > at_prior],
        "determined": [names[i] for i in fitted if ratio[i] < determined],
        "singular_values": np.sqrt(sv),
        "n_determined": int(np.sum(sv > 8.0)),     # posterior var <= prior / 9
    }


def _schur(J, p):
    """Information about theta (p, p) from one hold's rows J (rows, p + n), q eliminated."""
    A, B = J[:, :p], J[:, p:]
    BtB = B.T @ B
    X = np.linalg.lstsq(BtB, B.T @ A, rcond=None)[0]
    return A.T @ A - (A.T @ B) @ X


def suggest_log(space, result, holds, targets=None, *, force: float = 0.3,
                pressures_psi=(1.0, 3.0), sigma_static: float = 1e-4) -> dict | None:
    """Find the one extra known-load hold that would shrink the spread of ``targets`` most.

    Parameters
    ----------
    space : ParameterSpace
    result : FitResult
    holds : sequence of Hold
        The fit's holds (for starting configurations and the marker noise).
    targets : sequence of int, optional
        Parameter indices to pin down (default: fitted ones with sd ratio > 0.5).
    force : float
        Load magnitude, N.
    pressures_psi : sequence of float
        Pressures tried.

    Returns
    -------
    dict or None
        ``disc`` (1-based), ``direction`` (``+x`` ...), ``pressure_psi``, ``force``,
        ``before`` and ``after`` {name: sd ratio} of the targets; None if nothing helps.
    """
    fit_idx = list(result.fit_idx)
    if targets is None:
        targets = [i for i in fit_idx if result.sd[i] / space.sd[i] > 0.5]
    if not targets or not holds:
        return None
    cols = [fit_idx.index(i) for i in targets]
    p = len(fit_idx)
    prior_info = np.diag(1.0 / space.sd[result.fit_idx] ** 2)
    base = result.info + prior_info
    sigma = np.nanmedian(np.concatenate([h.sigma[np.isfinite(h.sigma)] for h in holds]))
    before = np.sqrt(np.diag(np.linalg.inv(base))[cols])
    model = space.model
    best = None
    for P_psi in pressures_psi:
        P = P_psi * PSI
        h0 = min(range(len(holds)), key=lambda h: abs(holds[h].pressure - P)
                 + (1e6 if holds[h].loads else 0.0))
        try:
            q_free = equilibrium(space, result.theta, P, (), result.Q[h0], steps=2)
        except ComputationError:
            continue
        for disc in range(1, model.n_discs):
            local = rim_point(model.radius[disc], 180.0)
            for name, axis in AXES.items():
                loads = ((disc, local, force * np.array(axis, float)),)
                try:
                    q = equilibrium(space, result.theta, P, loads, q_free)
                except ComputationError:
                    continue
                y = model.markers(q)
                hold = Hold(-1, 0.0, 1.0, 1, P, y, np.full(y.shape, sigma), loads)
                prob = Problem(space, [hold], sigma_static)
                z = np.concatenate([result.theta[result.fit_idx], q])
                J = prob.jacobian(z)[:-p]
                after = np.sqrt(np.diag(np.linalg.inv(base + _schur(J, p)))[cols])
                gain = float(np.sum(np.log(before / after)))
                if best is None or gain > best[0]:
                    best = (gain, disc + 1, name, P_psi, after)
    if best is None or best[0] < 0.05:
        return None
    gain, disc, direction, P_psi, after = best
    sd_prior = space.sd[targets]
    return {"disc": disc, "direction": direction, "pressure_psi": P_psi, "force": force,
            "before": {space.names[i]: float(b / s) for i, b, s in zip(targets, before,
                                                                        sd_prior, strict=True)},
            "after": {space.names[i]: float(a / s) for i, a, s in zip(targets, after, sd_prior,
                                                                       strict=True)}}
