"""No silent nonsense: a marker residual the noise cannot explain stops the run.

After the estimate, the marker residual (the measured markers against the forward
kinematics of the estimate, after the first second) is compared with what the log's own
noise allows, :func:`residual_limit`:

    limit = max(LIMIT_NOISE x noise floor, LIMIT_FLOOR_M),

the noise floor being the 3-D RMS of the markers' white noise (from their second
differences). Noise alone leaves the best-fitting q about half a noise floor from the
markers (15 coordinates fitted to 21 numbers), and the observer's own residual stays
within a few noise floors (1.0 mm at 0.27 mm of noise, on a contact log with dropouts):
ten noise floors is beyond both, yet a swap of two markers on the same disc (32 mm apart,
about 6 mm of residual) still exceeds it at tracker noise of 0.15 mm. The 2 mm floor
covers noise-free logs and the model error of a calibrated robot; a contact raises the
residual only by the linear measurement's error away from the operating point (0.4 mm on
the shipped contact log). A residual above the limit can still be the estimator's, not
the data's: the observer lags a jump of the state (the paper's LPV cases re-seat q at
each switch: 6.4 mm on the shipped case 1) and the linear measurement is only exact at
the operating points. So the data are
then tested directly: :func:`fit_residual` fits q to the markers of a few samples by
Levenberg-Marquardt (the nonlinear measurement, no dynamics), and only when the best q
leaves the markers beyond the limit is the run stopped, by a DataError that names the
likely cause (:func:`diagnose`): the marker unit, the frame (no base markers), the labels
(the swap that fixes them, found by refitting with each candidate swap), the base
markers, or the robot config. When the best q does fit, the residual was the
estimator's: the run goes on, and :func:`lag_warning` says at how many of the samples
the estimate did not follow the markers (a catch-up after each jump, or an observer whose
settings do not converge: the paper's torque state with 4 explicit substeps misses
case 1 by 11 rad, and its residual is 47 mm RMS there).
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np

from softobs.errors import DataError
from softobs.io import registration
from softobs.io.results import marker_rows
from softobs.observe.measurement import measure_nonlinear

__all__ = ["LIMIT_FLOOR_M", "LIMIT_NOISE", "check_residual", "diagnose", "fit_residual",
           "lag_warning", "residual_limit"]

#: the limit in noise floors
LIMIT_NOISE = 10.0
#: and never below this (m)
LIMIT_FLOOR_M = 2e-3
#: samples (after the first second) the data test fits
FIT_SAMPLES = 30
#: samples per block of the per-sample residuals (bounded memory, the same numbers)
BLOCK_SAMPLES = 65536
#: an estimate whose median distance from the operating point (largest coordinate) exceeds
#: this (rad) is tested too: the shipped logs stay within 0.3 rad, a folded robot is at pi
Q_STRAY_RAD = 1.5
#: the worst markers whose pairs are tried as swaps
SWAP_CANDIDATES = 4


def _count_beyond(err, limit: float) -> tuple[int, int]:
    """Count the samples whose RMS over the markers seen exceeds ``limit``.

    Parameters
    ----------
    err : (T, m) array
        Per-sample, per-marker distances (m); NaN where a marker is missing.
    limit : float
        m.

    Returns
    -------
    beyond, seen : int
        The samples beyond ``limit``, among the ``seen`` samples with a marker.
    """
    beyond = seen = 0
    for lo in range(0, err.shape[0], BLOCK_SAMPLES):        # bounded temporaries
        e = err[lo:lo + BLOCK_SAMPLES]
        ok = np.isfinite(e)
        n = ok.sum(axis=1)
        sq = np.square(np.where(ok, e, 0.0)).sum(axis=1)    # per-sample sum of squares
        rows = n > 0
        seen += int(np.count_nonzero(rows))
        beyond += int(np.count_nonzero(sq[rows] > limit * limit * n[rows]))
    return beyond, seen


def lag_warning(path: str, info: dict) -> str | None:
    """Return the warning of a residual that was the estimator's, or None.

    Parameters
    ----------
    path : str
        The log, for the message.
    info : dict
        :func:`check_residual`'s result.

    Returns
    -------
    str or None
        One line when the residual exceeded the limit while q fitted the markers within
        it (``samples_beyond_limit`` in ``info``).
    """
    beyond = info.get("samples_beyond_limit")
    if beyond is None:
        return None
    seen = info["samples_with_markers"]
    return (f"{path}: the marker residual after the first second is "
            f"{_mm(info['marker_residual_rms_m'])} RMS, beyond the limit "
            f"({_mm(info['limit_m'])}) at {beyond} of {seen} samples "
            f"({100 * beyond / seen:.1f} %), although q fits the markers within "
            f"{_mm(info['fit_residual_rms_m'])}: the observer did not follow them there "
            f"(it catches up a jump of the state, or its settings do not converge: "
            f"discretization, gains), and its torques there are not the robot's")


def residual_limit(noise_3d: float) -> float:
    """Return the residual RMS (m) the noise allows: ``max(LIMIT_NOISE noise, LIMIT_FLOOR_M)``.

    Parameters
    ----------
    noise_3d : float
        The markers' noise floor as a 3-D RMS distance (m); NaN counts as 0.

    Returns
    -------
    float
    """
    n = noise_3d if np.isfinite(noise_3d) else 0.0
    return float(max(LIMIT_NOISE * n, LIMIT_FLOOR_M))


def _rms(x) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]                   # a copy of its own: squared in place
    return float(np.sqrt(np.mean(np.square(x, out=x)))) if x.size else float("nan")


def fit_residual(model, tables, markers, sub, starts) -> np.ndarray:
    """Per sample and marker, the distance left by the best q (nonlinear fit, no dynamics).

    Parameters
    ----------
    model : softobs.model.dynamics.Model
    tables : softobs.model.tables.OperatingTables
    markers : (S, n_markers, 3) array
        Root-frame markers (m), NaN where missing (or not to be fitted: base markers).
    sub : (S,) int
        The active subsystem of each sample (its q_j is one start).
    starts : (S, n) array
        A second start per sample (the estimate's q).

    Returns
    -------
    numpy.ndarray
        Shape (S, n_markers), m; NaN where missing or where the markers left do not
        determine q.
    """
    Y = np.asarray(markers, dtype=float)
    out = np.full(Y.shape[:2], np.nan)
    for k in range(Y.shape[0]):
        best = None
        for q0 in (tables.q[sub[k]], starts[k]):
            if not np.all(np.isfinite(q0)):
                continue
            m = measure_nonlinear(model, tables, Y[k:k + 1], sub[k:k + 1], q_start=q0)
            if not m.measured[0]:
                continue
            d = np.linalg.norm(Y[k] - model.markers_batch(m.q[:1])[0], axis=1)
            if best is None or np.nansum(d * d) < np.nansum(best * best):
                best = d
        if best is not None:
            out[k] = best
    return out


def _pairwise(Y):
    """Median distance between markers over the samples (m): frame-invariant size."""
    d = np.linalg.norm(Y[:, :, None] - Y[:, None, :], axis=3)
    iu = np.triu_indices(Y.shape[1], 1)
    d = d[:, iu[0], iu[1]]
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else float("nan")


def _mm(x: float) -> str:
    return f"{x * 1e3:.3g} mm"


def diagnose(model, tables, Y, sub, starts, fit, limit, *, reg=None, marker_unit="m") -> str:
    """Name the likely cause of a residual the noise cannot explain, in one sentence.

    Parameters
    ----------
    model, tables : Model, OperatingTables
    Y : (S, n_markers, 3) array
        The fitted samples' markers, base markers NaN (m).
    sub : (S,) int
        Their subsystems.
    starts : (S, n) array
        The estimate's q there.
    fit : (S, n_markers) array
        :func:`fit_residual` of ``Y``.
    limit : float
        The residual the noise allows (m).
    reg : softobs.io.registration.Registration, optional
        The log's registration; None without base markers.
    marker_unit : str, optional
        The unit the markers were read in.

    Returns
    -------
    str
    """
    names = model.marker_names
    B = _rms(fit)
    # 1. the unit: the markers' size, whatever the frame
    ref = _pairwise(model.markers_batch(tables.q[sub]).reshape(len(sub), -1, 3)
                    [:, ~np.isnan(Y).all(axis=(0, 2))])
    ratio = _pairwise(Y[:, ~np.isnan(Y).all(axis=(0, 2))]) / ref
    if np.isfinite(ratio) and abs(np.log10(ratio)) > 0.5:
        to_m = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
        raw = ratio / to_m.get(marker_unit, 1.0)
        best = min(to_m, key=lambda u: abs(np.log(raw * to_m[u])))
        return (f"the marker unit: the markers are {ratio:.3g} times as far apart as this "
                f"robot's with --marker-unit {marker_unit}; the columns look like {best}: use "
                f"--marker-unit {best}")
    # 2. the base markers' labels: a swap that fits them
    if reg is not None and reg.residual_rms_m > limit:
        if reg.swap is not None and reg.swap[2] <= limit:
            a, b = reg.swap[0], reg.swap[1]
            return (f"the marker labels: the base markers {a} and {b} look swapped (swapped "
                    f"back, their rigid fit leaves {_mm(reg.swap[2])} instead of "
                    f"{_mm(reg.residual_rms_m)}); exchange their labels (--marker-map) or "
                    f"columns")
    # 3. the frame: does a rigid motion of the robot near its operating point explain them?
    yj = model.markers_batch(tables.q[sub]).reshape(len(sub), -1, 3)
    ok = np.isfinite(Y).all(axis=2)
    rigid = np.full(ok.shape, np.nan)
    angles, shifts = [], []
    for k in range(len(sub)):
        if ok[k].sum() < 3:
            continue
        Rk, tk = registration.rigid_fit(yj[k][ok[k]], Y[k][ok[k]][None])
        rigid[k, ok[k]] = np.linalg.norm(Y[k][ok[k]] - (yj[k][ok[k]] @ Rk[0].T + tk[0]), axis=1)
        angles.append(np.degrees(np.arccos(np.clip((np.trace(Rk[0]) - 1) / 2, -1, 1))))
        shifts.append(float(np.linalg.norm(tk[0])))
    Rr = _rms(rigid)
    if angles and Rr < B / 3 and (np.median(angles) > 2.0 or np.median(shifts) > limit):
        moved = (f"a rigid motion (rotation {np.median(angles):.3g} deg, shift "
                 f"{np.median(shifts):.3g} m) brings the robot within {_mm(Rr)} of them")
        if reg is None:
            return (f"the markers are not in the root-disc frame: {moved}. Declare three "
                    f"base markers on the root disc (disc: 1 in the robot config's markers) "
                    f"so that softobs registers the log, or export the markers in the "
                    f"root-disc frame")
        return (f"the registration by the base markers {', '.join(reg.base_names)}: {moved}; "
                f"check the base markers' positions (disc 1) in the robot config")
    # 4. the labels: refit with the worst markers' pairs swapped
    with warnings.catch_warnings():                 # markers never fitted (base ones)
        warnings.simplefilter("ignore", RuntimeWarning)
        per = np.sqrt(np.nanmean(fit * fit, axis=0))
    per = np.where(np.isfinite(per), per, -1.0)
    worst = [int(i) for i in np.argsort(-per)[:SWAP_CANDIDATES] if per[i] >= 0]
    best_swap, best_B = None, np.inf
    for a, b in itertools.combinations(worst, 2):
        Ys = Y.copy()
        Ys[:, [a, b]] = Y[:, [b, a]]
        Bs = _rms(fit_residual(model, tables, Ys, sub, starts))
        if Bs < best_B:
            best_swap, best_B = (a, b), Bs
    top = ", ".join(f"{names[i]} ({_mm(per[i])})" for i in worst[:3])
    if best_swap is not None and best_B <= limit:
        a, b = sorted(best_swap)
        return (f"the marker labels: {names[a]} and {names[b]} look swapped (swapped back, "
                f"the residual drops from {_mm(B)} to {_mm(best_B)}); exchange their labels "
                f"(--marker-map) or columns")
    if reg is not None and reg.residual_rms_m > limit:
        return (f"the base markers: their rigid fit leaves {_mm(reg.residual_rms_m)}; check "
                f"their labels and their positions (disc 1) in the robot config")
    # 5. the robot config
    return (f"a wrong robot config or marker labels: no q fits the markers (the best leaves "
            f"{_mm(B)}, the largest at {top}); check those markers' labels and positions "
            f"and the thread lengths in the robot config")


def check_residual(log, est, model, tables, *, reg=None, marker_unit: str = "m",
                   settle: float = 1.0, force: bool = False) -> dict:
    """Stop a run whose marker residual the noise cannot explain (see the module).

    Parameters
    ----------
    log : softobs.io.logs.Log
        The log in the root-disc frame (registered), markers (T, n_markers, 3) m.
    est : softobs.observe.observer.Estimate
        Its estimate (``est.markers`` (T, n_markers, 3), ``est.q`` (T, n)).
    model, tables : Model, OperatingTables
    reg : softobs.io.registration.Registration, optional
        The registration; None without base markers.
    marker_unit : str, optional
        The unit the markers were read in (for the message).
    settle : float, optional
        The first seconds left out (s).
    force : bool, optional
        Return (flagged) instead of raising.

    Returns
    -------
    dict
        For ``summary.json``: the residual, the noise floor, the limit, the data fit's
        residual when it was computed, ``exceeded`` and, when exceeded, the ``cause``;
        when the residual exceeded the limit but the data fit did not (the estimator's),
        ``samples_beyond_limit`` among ``samples_with_markers`` (after ``settle``).

    Raises
    ------
    DataError
        When the residual exceeds the limit and ``force`` is False.
    """
    base = np.asarray(model.marker_disc) == 0                # base markers: no q in them
    robot = np.flatnonzero(~base)
    markers = np.asarray(log.markers, dtype=float)
    every = robot.size == markers.shape[1]          # else the robot's, a block at a time
    T = markers.shape[0]
    # the samples after settle: the log's time increases strictly, so they are the rows
    # from the first one at or past it, `settled` on (views)
    settled = int(np.searchsorted(est.time, est.time[0] + settle))
    err = np.empty((T, robot.size))
    # how far the estimate is from the operating point: a folded robot (a joint turned by
    # pi) can fit swapped markers on a symmetric disc with a small residual
    dq = np.empty(T)
    for lo in range(0, T, BLOCK_SAMPLES):             # per sample, in bounded memory
        b = slice(lo, min(lo + BLOCK_SAMPLES, T))
        Yb = markers[b] if every else markers[b][:, robot]
        err[b] = np.linalg.norm(Yb - marker_rows(model, est, b)[:, robot], axis=2)
        dq[b] = np.abs(est.q[b] - tables.q[est.subsystem[b]]).max(axis=1)
    A = _rms(err[settled:])
    noise = float(registration.noise_floor(markers, columns=None if every else robot)
                  * np.sqrt(3.0))
    limit = residual_limit(noise)
    stray = float(np.median(dq[settled:])) if settled < T else 0.0
    info = {"marker_residual_rms_m": A, "noise_floor_m": noise, "limit_m": limit,
            "q_from_operating_point_rad": stray, "exceeded": False}
    base_bad = reg is not None and reg.residual_rms_m > limit
    strays = stray > Q_STRAY_RAD
    if not (A > limit or base_bad or strays):
        return info
    idx = settled + np.flatnonzero(est.measured[settled:])
    if idx.size == 0:
        idx = np.flatnonzero(est.measured)
    if idx.size == 0:
        return info
    pick = idx[np.unique(np.linspace(0, idx.size - 1, FIT_SAMPLES).round().astype(int))]
    Y = np.array(markers[pick], dtype=float)                 # the samples fitted
    Y[:, base] = np.nan
    sub = est.subsystem[pick]
    # a straying estimate is not a start: the fit then stays near the operating point
    starts = tables.q[sub] if strays else est.q[pick]
    fit = fit_residual(model, tables, Y, sub, starts)
    B = _rms(fit)
    info["fit_residual_rms_m"] = B
    if not (B > limit or base_bad):
        if A > limit:
            # the markers are sound and the estimate does not follow them: say for how
            # much of the log (a catch-up after a jump is short, a mistuned observer not)
            beyond, seen = _count_beyond(err[settled:], limit)
            info.update(samples_beyond_limit=beyond, samples_with_markers=seen)
        return info
    cause = diagnose(model, tables, Y, sub, starts, fit, limit, reg=reg,
                     marker_unit=marker_unit)
    if base_bad:
        what = f"the base markers' rigid fit leaves {_mm(reg.residual_rms_m)} RMS"
    elif A > limit:
        what = (f"the marker residual after the first second is {_mm(A)} RMS (no q fits "
                f"better than {_mm(B)})")
    else:
        what = (f"the estimate strays {stray:.3g} rad from the operating point (a folded "
                f"robot), and near it no q fits the markers better than {_mm(B)} RMS")
    msg = (f"{log.path}: {what}, more than the noise allows ({_mm(limit)}: "
           f"{LIMIT_NOISE:g} x the noise floor {_mm(noise)}, at least "
           f"{_mm(LIMIT_FLOOR_M)}); likely cause: {cause}. Nothing written "
           f"(--force-residual writes anyway)")
    info.update(exceeded=True, cause=cause)
    if not force:
        raise DataError(msg)
    info["forced"] = True
    return info
