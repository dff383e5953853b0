"""``softobs tune``: L and the torque filter of the observer for a log, by a stated rule.

:func:`tune` measures the log and applies the rule below; its report (a dict) gives
every number the rule used, so that the choice can be checked by hand
(docs/benchmark.md, "Gain guidance").

1. **Noise floors.** White noise adds to a smooth signal sampled at h a third
   difference of variance 20 sigma^2, while the signal's own third difference is of
   order q''' h^3 (1e-7 rad for 1 rad/s^3 at 240 Hz): so sigma = 1.4826 MAD(third
   differences) / sqrt(20) measures the noise of the markers (sigma_m, m), of the
   pressure (sigma_p, Pa) and of every coordinate of q_m (sigma_q, rad), robustly
   (a few jumps or contacts do not move the median).
2. **Torque noise floor** (per sample). The torque is a static function of the
   estimated pose through the stiffness, so the measurement noise reaches it as
   cov(tau) = K_j cov(q_m) K_j^T + sigma_p^2 b_j b_j^T with cov(q_m) =
   sigma_m^2 (C1_j^T C1_j)^-1 (C1_j the marker Jacobian): sigma_tau is the RMS over
   coordinates of its diagonal, at the operating point the log spends most time in.
3. **Bound on q'''.** The largest of
   - *data*: the 99.9th percentile of |q'''| of q_m, from a Savitzky-Golay cubic over
     ``jerk_window`` s, per coordinate, counted only where it stands out of the
     noise that the same filter lets through (3 sigma); if no coordinate does, the
     noise level itself is the bound (a larger jerk would be seen);
   - *pressure* (physics, quasi-static): q''' = (dq/dP) P''' with dq/dP = K_j^-1 b_j,
     the 99.9th percentile along the log, P''' of the smoothed pressure;
   - *contact* (physics): a contact torque ``contact_torque`` (N m) rising over
     ``contact_rise`` (s) moves the robot quasi-statically by dq = K_j^-1 tau; a
     smooth (cosine) rise of that size has |q'''| up to (pi / t_r)^3 |dq| / 2. The
     torque is taken along the weakest stiffness direction, |dq| = tau / sigma_min(K_j).

   **L = safety x bound** (clipped to [``L_min``, ``L_max``]): Levant's differentiator
   is exact when L bounds |q'''|, and with noise its errors grow as L^(1/3) (velocity)
   and L^(2/3) (acceleration), so L is the smallest value that keeps exactness, times
   a margin.
4. **Torque filter.** The torque is modelled as a random walk of intensity
   ``q_tau`` ((N m)^2/s: how fast contact torques change) seen through white noise of
   sigma_tau per sample. The optimal (Kalman) estimator of such a signal is, in steady
   state, a first-order low-pass of time constant T = sigma_tau sqrt(h / q_tau):
   **torque_filter = T** (clipped to [0, ``max_filter``]). The same prior q_tau is the
   EKF's random-walk intensity (:mod:`softobs.observe.baselines`), so both are tuned alike.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.signal import savgol_coeffs, savgol_filter

from softobs.model import switching
from softobs.observe.measurement import fill_gaps, measure

#: white noise: var(third difference) = 20 sigma^2; MAD -> sigma for a Gaussian
_D3 = np.sqrt(20.0)
_MAD = 1.4826

#: the rule's parameters and their defaults (docs/benchmark.md)
RULE = {
    "q_tau": 1e-4,          # (N m)^2/s: random-walk intensity of the contact torque
    "safety": 2.0,          # L = safety x the bound on |q'''|
    "L_min": 1.0,           # rad/s^3
    "L_max": 1e5,           # rad/s^3
    "jerk_window": 0.5,     # s, Savitzky-Golay window for q''' of the data
    "contact_torque": 0.01,  # N m, the contact the observer should follow ...
    "contact_rise": 0.1,    # s, ... rising over this time
    "max_filter": 1.0,      # s
    "sigma_m_floor": 1e-6,  # m: a noise-free log is treated as 1 um noise
}


def _d3_sigma(x, valid=None):
    """Robust sigma of the white part of x (T,) or (T, c) from its third differences."""
    x = np.asarray(x, dtype=float)
    d3 = x[3:] - 3.0 * x[2:-1] + 3.0 * x[1:-2] - x[:-3]
    ok = np.all(np.isfinite(d3), axis=tuple(range(1, d3.ndim))) if d3.ndim > 1 else \
        np.isfinite(d3)
    if valid is not None:
        v = np.asarray(valid, bool)
        ok &= v[3:] & v[2:-1] & v[1:-2] & v[:-3]
    d3 = d3[ok]
    if d3.shape[0] == 0:
        return np.full(x.shape[1:], np.nan) if x.ndim > 1 else np.nan
    return _MAD * np.median(np.abs(d3), axis=0) / _D3


def marker_noise_floor(markers) -> float:
    """Measure the marker noise sigma (m, per axis): median over every marker coordinate."""
    Y = np.asarray(markers, dtype=float)
    flat = Y.reshape(Y.shape[0], -1)
    s = np.array([_d3_sigma(flat[:, c]) for c in range(flat.shape[1])])
    s = s[np.isfinite(s)]
    return float(np.median(s)) if s.size else 0.0


def pressure_noise_floor(pressure) -> float:
    """Measure the pressure noise sigma (Pa)."""
    s = _d3_sigma(np.asarray(pressure, dtype=float))
    return float(s) if np.isfinite(s) else 0.0


def q_noise_floor(q_meas, measured) -> np.ndarray:
    """Per-coordinate noise sigma of q_m (rad), (n,)."""
    return np.asarray(_d3_sigma(np.asarray(q_meas, float), np.asarray(measured, bool)))


def torque_noise_floor(tables, j: int, sigma_m: float, sigma_p: float) -> float:
    """sigma_tau (N m per sample, RMS over coordinates) at operating point j (rule 2)."""
    C, K, b = tables.C1[j], tables.K[j], tables.b[j]
    cov_q = sigma_m ** 2 * np.linalg.inv(C.T @ C)
    cov_t = K @ cov_q @ K.T + sigma_p ** 2 * np.outer(b, b)
    return float(np.sqrt(np.mean(np.diag(cov_t))))


def jerk_bounds(tables, t, q_meas, measured, pressure, sub, sigma_q, rule) -> dict:
    """Return the three bounds on |q'''| of rule 3, rad/s^3, and how each was found."""
    T = t.shape[0]
    h = float((t[-1] - t[0]) / (T - 1))
    w = int(round(rule["jerk_window"] / h)) | 1
    w = min(max(w, 7), T if T % 2 else T - 1)
    out = {"jerk_window_samples": int(w)}
    j_main = int(np.bincount(sub).argmax())
    Kj = tables.K[j_main]
    if w >= 5 and measured.sum() >= w:
        qf = fill_gaps(t, q_meas, measured)
        q3 = savgol_filter(qf, w, 3, deriv=3, delta=h, axis=0, mode="interp")
        gain = float(np.linalg.norm(savgol_coeffs(w, 3, deriv=3, delta=h, use="dot")))
        noise = np.asarray(sigma_q, float) * gain           # its std from noise alone
        p999 = np.quantile(np.abs(q3[measured]), 0.999, axis=0)
        resolved = p999 > 3.0 * noise
        out["data_resolved"] = int(resolved.sum())
        out["data"] = float(p999[resolved].max()) if resolved.any() else float(
            3.0 * np.nanmax(noise))
        P3 = savgol_filter(np.asarray(pressure, float), w, 3, deriv=3, delta=h,
                           mode="interp")
        dqdP = np.linalg.solve(tables.K[sub], tables.b[sub][..., None])[..., 0]   # (T, n)
        out["pressure"] = float(np.quantile(np.abs(dqdP * P3[:, None]).max(axis=1), 0.999))
    else:
        out["data_resolved"] = 0
        out["data"] = out["pressure"] = 0.0
    smin = float(np.linalg.svd(Kj, compute_uv=False)[-1])
    dq = rule["contact_torque"] / smin
    out["contact"] = float((np.pi / rule["contact_rise"]) ** 3 * dq / 2.0)
    out["contact_dq"] = float(dq)
    return out


def tune(model, tables, cfg, log, **rule_overrides):
    """Pick L and the torque filter for a log (module docstring, rules 1-4).

    Parameters
    ----------
    model, tables, cfg : the robot, its operating points, the observer settings
    log : :class:`softobs.io.logs.Log` (time, pressure Pa, markers)
    rule_overrides : any of :data:`RULE`

    Returns
    -------
    new_cfg : ``cfg`` with every subsystem's L and the torque filter replaced
    report : dict with the measured noise floors, the bounds, the choice and why
    """
    rule = dict(RULE)
    for k, v in rule_overrides.items():
        if k not in rule:
            raise ValueError(f"tune: unknown rule parameter '{k}'; expected one of "
                             f"{', '.join(sorted(rule))}")
        rule[k] = float(v)
    t = np.asarray(log.time, float)
    P = np.asarray(log.pressure, float)
    Y = np.asarray(log.markers, float)
    sub = switching.sequence(tables.pressures, P, cfg.hysteresis_pa)
    meas = measure(cfg.measurement, model, tables, Y, sub)
    h = float((t[-1] - t[0]) / (t.shape[0] - 1))
    sigma_m_meas = marker_noise_floor(Y)
    sigma_m = max(sigma_m_meas, rule["sigma_m_floor"])
    sigma_p = pressure_noise_floor(P)
    sigma_q = q_noise_floor(meas.q, meas.measured)
    j_main = int(np.bincount(sub).argmax())
    sigma_tau = torque_noise_floor(tables, j_main, sigma_m, sigma_p)
    bounds = jerk_bounds(tables, t, meas.q, meas.measured, P, sub, sigma_q, rule)
    which = max(("data", "pressure", "contact"), key=lambda k: bounds[k])
    J = bounds[which]
    L = float(np.clip(rule["safety"] * J, rule["L_min"], rule["L_max"]))
    T_f = float(np.clip(sigma_tau * np.sqrt(h / rule["q_tau"]), 0.0, rule["max_filter"]))
    new_cfg = dataclasses.replace(
        cfg, gains=tuple(dataclasses.replace(g, L=L) for g in cfg.gains), torque_filter=T_f)
    report = {
        "samples": int(t.shape[0]), "sample_time_s": h,
        "sigma_markers_m": sigma_m_meas, "sigma_markers_used_m": sigma_m,
        "sigma_pressure_pa": sigma_p,
        "sigma_q_rad": {c: float(s) for c, s in zip(model.coord_names, sigma_q, strict=True)},
        "sigma_q_rms_rad": float(np.sqrt(np.nanmean(np.square(sigma_q)))),
        "operating_point": j_main + 1,
        "sigma_tau_nm": sigma_tau,
        "jerk_bound_data": bounds["data"], "jerk_bound_pressure": bounds["pressure"],
        "jerk_bound_contact": bounds["contact"], "jerk_bound": J, "jerk_bound_from": which,
        "jerk_window_samples": bounds["jerk_window_samples"],
        "data_coordinates_resolved": bounds["data_resolved"],
        "L": L, "torque_filter_s": T_f, "rule": rule,
        "why": (f"L = {rule['safety']:g} x {J:.3g} rad/s^3 (the {which} bound on |q'''|) "
                f"= {L:.3g}; torque_filter = sigma_tau sqrt(h / q_tau) = {sigma_tau:.3g} N m "
                f"x sqrt({h:.3g} s / {rule['q_tau']:g} (N m)^2/s) = {T_f:.3g} s"),
    }
    return new_cfg, report
