"""Held-out check of a robot config: the torques it gives on logs it was not fitted to.

On a log with a known contact (its ``true_tau_*`` columns and the force from its
scenario) and a free log, run the default estimator with the config and measure

- the contact torque error: RMS over the steady part (1 s after the onset to the end
  of the contact) of |tau^ - tau| (vector norm), divided by the contact's RMS |tau|
  over the same part;
- the identified contact: its disc, force error |f^ - f| / |f|, direction error;
- the false torque: RMS |tau^| on the free log (after the first ``skip`` s), divided by
  the same contact RMS.
"""

from __future__ import annotations

import math

import numpy as np

from softobs.contact.analysis import analyse
from softobs.model.dynamics import Model
from softobs.model.tables import compute_tables
from softobs.observe.observer import run_observer

__all__ = ["evaluate", "steady_mask"]


def _truth_tau(log, coords) -> np.ndarray:
    return np.column_stack([np.asarray(log.truth[f"true_tau_{c}"], float) for c in coords])


def steady_mask(time, tau_true, settle: float = 1.0) -> np.ndarray:
    """Select the samples (T,) from ``settle`` s after the contact's onset to its end."""
    on = np.linalg.norm(tau_true, axis=1) > 0.0
    if not on.any():
        return np.zeros(time.shape, bool)
    t_on, t_off = time[on][0], time[on][-1]
    return (time >= t_on + settle) & (time <= t_off) & on


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.sum(np.square(x), axis=1)))) if len(x) else math.nan


def _reported(est, ana) -> np.ndarray:
    """Return the torque ``softobs estimate`` reports as tau_*, (T, n) N m.

    The structured contact estimate when the config asks for it, else the observer's.
    """
    return est.tau if ana.structured is None else ana.structured.tau


def evaluate(rcfg, ocfg, contact_log, free_log, force, disc: int, *, skip: float = 1.0,
             tables=None) -> dict:
    """Held-out numbers of one robot config.

    Parameters
    ----------
    rcfg : RobotConfig
        The config to judge (nominal, calibrated or true).
    ocfg : ObserverConfig
        The observer settings (the default config).
    contact_log, free_log : Log
        The held-out logs; ``contact_log`` with ``true_tau_*`` columns.
    force : (3,) array
        The true contact force, N (world frame).
    disc : int
        Its disc, 1-based.
    skip : float
        Start-up time left out of the free log, s.
    tables : OperatingTables, optional
        Precomputed tables of ``rcfg``.

    Returns
    -------
    dict
        ``contact_rms`` (N m), ``tau_error`` (fraction), ``tau_bias`` (|mean error| over
        the steady part / contact RMS: the error without the noise), ``found`` (bool), ``disc``,
        ``force_error`` (fraction), ``direction_deg``, ``false_tau`` (N m),
        ``false_ratio`` (fraction), ``q_rmse`` (rad, on the contact log when it has
        ``true_q_*``; NaN otherwise).
    """
    model = Model.from_config(rcfg)
    if tables is None:
        tables = compute_tables(model, ocfg.operating_points_pa, step=ocfg.pressure_step_pa,
                                tol=ocfg.tolerance, max_iter=ocfg.max_iterations)
    coords = model.coord_names
    est = run_observer(model, tables, ocfg, contact_log.time, contact_log.pressure,
                       contact_log.markers)
    tau = _truth_tau(contact_log, coords)
    steady = steady_mask(contact_log.time, tau)
    c_rms = _rms(tau[steady])
    ana = analyse(model, est, ocfg)            # what `softobs estimate` reports
    err = _reported(est, ana)[steady] - tau[steady]
    out = {"contact_rms": c_rms, "tau_error": _rms(err) / c_rms,
           "tau_bias": float(np.linalg.norm(err.mean(axis=0))) / c_rms}
    on = np.linalg.norm(tau, axis=1) > 0
    t_on, t_off = contact_log.time[on][0], contact_log.time[on][-1]
    best, overlap = None, 0.0
    found = (ana.identified if ana.structured is None else
             [c for c in ana.structured.contacts if c.kind == "point"])
    for c in found:
        ov = min(c.end, t_off) - max(c.start, t_on)
        if ov > overlap:
            best, overlap = c, ov
    force = np.asarray(force, float)
    if best is None:
        out.update(found=False, disc=None, force_error=math.nan, direction_deg=math.nan)
    else:
        f = np.asarray(best.force, float)
        cosang = float(f @ force / max(np.linalg.norm(f) * np.linalg.norm(force), 1e-300))
        out.update(found=True, disc=int(best.disc),
                   force_error=float(np.linalg.norm(f - force) / np.linalg.norm(force)),
                   direction_deg=float(np.degrees(np.arccos(np.clip(cosang, -1, 1)))))
    out["right_disc"] = out["disc"] == disc
    est_f = run_observer(model, tables, ocfg, free_log.time, free_log.pressure,
                         free_log.markers)
    sel = est_f.time >= est_f.time[0] + skip
    out["false_tau"] = _rms(_reported(est_f, analyse(model, est_f, ocfg))[sel])
    out["false_ratio"] = out["false_tau"] / c_rms
    return out
