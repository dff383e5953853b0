"""The generalized-momentum observer of De Luca et al. (the ``momentum`` baseline).

A first-order residual r of the momentum balance with gain K_O, whose velocities come
from Levant's robust exact differentiator of q_m (the SMO's own, same L), so it needs
no acceleration.
"""

from __future__ import annotations

import time as _time

import numpy as np

from softobs.errors import ConfigError
from softobs.model.dynamics import Model
from softobs.model.switching import per_subsystem
from softobs.model.tables import OperatingTables
from softobs.observe.inputs import Inputs, assemble, differentiated
from softobs.observe.observer import Estimate, lpv_theta


def check_options(opts: dict) -> None:
    """Refuse a residual gain K_O that is not positive.

    Parameters
    ----------
    opts : dict
        The method's options (``K_O``, ``L``).

    Raises
    ------
    ConfigError
        When K_O <= 0.
    """
    K_O = float(opts["K_O"])
    if not K_O > 0.0:
        raise ConfigError(f"method momentum: K_O must be > 0, got {K_O}")


def run_momentum(model: Model, tables: OperatingTables, cfg, inp: Inputs, opts: dict,
                 timings: dict) -> Estimate:
    """Estimate tau with De Luca's residual r' = K_O (pdot - beta(q, qd, P) - r).

    The residual is exact for a held input. In discrete time, over (t_{k-1}, t_k] of
    length h_k:
    r_k = r_{k-1} + (1 - exp(-K_O h_k)) ((p_k - p_{k-1}) / h_k - beta_mid - r_{k-1}),
    with beta = dT/dq - dV/dq + P b - D (nonlinear), the frozen Theta_j, or its
    linearization, beta_mid the mean of its two end values. At a switch of subsystem
    the momentum difference uses the new M_j, so r stays continuous.

    Parameters
    ----------
    model : Model
        The robot.
    tables : OperatingTables
        The operating points.
    cfg : ObserverConfig
        The observer settings (``model``, the differentiator's gains).
    inp : Inputs
        The prepared log.
    opts : dict
        ``K_O`` (1/s) and ``L`` (rad/s^3, None: the settings').
    timings : dict
        Receives ``differentiator_s`` and ``residual_s``.

    Returns
    -------
    Estimate
        With tau = r, (T, n).
    """
    K_O = float(opts["K_O"])
    t, pressure, sub = inp.time, inp.pressure, inp.subsystem
    tic = _time.perf_counter()
    L = opts["L"] if opts["L"] is not None else cfg.gains[0].L
    q, qd, _ = differentiated(model, tables, cfg, inp, L=L)
    timings["differentiator_s"] = _time.perf_counter() - tic
    tic = _time.perf_counter()
    T, n = q.shape
    if cfg.model == "nonlinear":
        beta = np.empty_like(q)
        p = np.empty_like(q)
        for k in range(T):
            tr = model.terms(q[k], qd[k])
            beta[k] = tr.dTdq - tr.dVdq + pressure[k] * tr.b - tr.D     # dL/dq + Q - D
            p[k] = tr.M @ qd[k]
        dp = np.diff(p, axis=0)
    else:
        beta = lpv_theta(tables, cfg.model, sub, q, qd, pressure)
        p = per_subsystem(tables.M, sub, qd)
        dp = per_subsystem(tables.M, sub[1:], np.diff(qd, axis=0))  # new M_j at a switch
    h = np.diff(t)
    alpha = 1.0 - np.exp(-K_O * h)
    drive = dp / h[:, None] - 0.5 * (beta[1:] + beta[:-1])
    r = np.zeros((T, n))
    for k in range(1, T):
        r[k] = r[k - 1] + alpha[k - 1] * (drive[k - 1] - r[k - 1])
    timings["residual_s"] = _time.perf_counter() - tic
    scheme = (f"momentum: generalized-momentum observer (De Luca), K_O = {K_O:g} 1/s, "
              f"{cfg.model} model; qdot from Levant's differentiator, L = {L:g} rad/s^3")
    return assemble(model, inp, q, qd, p, r, scheme, timings)
