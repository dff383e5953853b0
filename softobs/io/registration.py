"""Registration of a marker log to the root-disc frame by its base markers.

The model works in the frame of the root disc (disc 1, fixed: the world frame, MODEL.md
1-2), and a tracker exports positions in its own frame (the capture volume's). *Base
markers* are markers the robot config puts on the root disc (``disc: 1``): their
positions in the root-disc frame are the config's whatever the robot does, so they carry
no information about q (their rows of C1 are zero) but they fix the frame. With three or
more that are not collinear, the least-squares rigid transform (Kabsch) from their config
positions ``c_i`` to their measured positions ``y_i``,

    y_i = R c_i + t,        (R, t) = argmin sum_i |R c_i + t - y_i|^2,

is the pose of the root disc in the tracker's frame, and ``x = R^T (y - t)`` brings every
marker into the root-disc frame.

- **Still or moving.** A still base has one transform per log, fitted to every base
  marker sample at once (the noise averages out over the log). A base on a moving mount
  has one per sample, fitted to the base markers averaged over a short centred window
  (:data:`WINDOW_S`) to keep their noise out of the rotation. Which one is decided from
  the data: the base markers' deviation from the log's single transform, averaged over
  that window, against what their noise alone gives (:data:`MOVE_SIGMAS` standard
  deviations of the window mean, plus :data:`MOVE_FLOOR_M`).
- **Missing base markers.** A still base uses the log's transform at every sample. On a
  moving base a sample whose present base markers are fewer than three or collinear
  has no transform: it is skipped (its markers become NaN, so the observer runs
  without correction there) and counted.

Everything here is a pure function of arrays, except :func:`register_log`, the step
the pipeline calls on a :class:`~softobs.io.logs.Log`.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np

from softobs.errors import DataError

__all__ = [
    "MOVE_FLOOR_M", "MOVE_SIGMAS", "WINDOW_S", "Registration", "apply", "base_indices",
    "collinear", "describe", "noise_floor", "window_line", "register", "register_log", "rigid_fit",
    "summary", "to_tracker", "window_mean",
]

#: the centred window (s) over which a moving base's markers are averaged, and over which
#: the deviation from a still base is measured
WINDOW_S = 0.5
#: a base moves when its window-averaged deviation from the log's transform exceeds this
#: many standard deviations of the window mean (a 3-D norm beyond 8 sigma: never by noise)
MOVE_SIGMAS = 8.0
#: ... plus this (m): motion below 20 micrometres is below any tracker's accuracy
MOVE_FLOOR_M = 2e-5
#: base markers closer than this (m, RMS) to a common line do not fix the rotation about it
COLLINEAR_M = 1e-4


@dataclass(frozen=True, eq=False)
class Registration:
    """The transform from the root-disc frame to the tracker's, per sample.

    Attributes
    ----------
    rotation : numpy.ndarray
        Shape (T, 3, 3): ``R`` with ``y = R x + t`` (x root frame, y tracker frame); the
        same matrix at every sample for a still base.
    translation : numpy.ndarray
        Shape (T, 3), m: ``t``.
    valid : numpy.ndarray
        Shape (T,), bool: the sample has a transform (False: skipped, moving base only).
    moving : bool
        One transform per sample (True) or per log.
    base : tuple of int
        The base markers' indices in the log's marker order.
    base_names : tuple of str
        Their names.
    residual_rms_m : float
        RMS distance between the measured base markers and ``R c + t`` (m).
    residual_per_marker_m : numpy.ndarray
        Shape (n_base,), the same per base marker (m).
    noise_m : float
        The base markers' noise floor, one coordinate's standard deviation (m).
    drift_m : float
        The largest window-averaged deviation of a base marker from the log's single
        transform (m): how far the base moved.
    drift_threshold_m : float
        The deviation above which the base counts as moving (m).
    scale : float
        The measured base markers' size over the config's (1 when the unit is right).
    skipped : int
        Samples without a transform.
    window_s : float
        The averaging window (s).
    swap : tuple or None
        ``(name_a, name_b, residual_m)``: the swap of two base markers' labels that fits
        best, when it fits better than as labelled (None otherwise).
    """

    rotation: np.ndarray
    translation: np.ndarray
    valid: np.ndarray
    moving: bool
    base: tuple
    base_names: tuple
    residual_rms_m: float
    residual_per_marker_m: np.ndarray
    noise_m: float
    drift_m: float
    drift_threshold_m: float
    scale: float
    skipped: int
    window_s: float
    swap: tuple | None = None


def base_indices(marker_disc) -> np.ndarray:
    """Return the indices of the base markers (on the root disc).

    Parameters
    ----------
    marker_disc : (n_markers,) int
        0-based disc index of each marker (``Model.marker_disc``; 0 is the root).

    Returns
    -------
    numpy.ndarray
        Shape (n_base,), int, in marker order.
    """
    return np.flatnonzero(np.asarray(marker_disc) == 0)


def collinear(points, tol: float = COLLINEAR_M) -> bool:
    """Whether points are fewer than three or within ``tol`` (m, RMS) of a line.

    Parameters
    ----------
    points : (k, 3) array
        Positions, m.
    tol : float, optional
        RMS distance from the best line below which they are collinear.

    Returns
    -------
    bool
    """
    p = np.asarray(points, dtype=float)
    if p.shape[0] < 3:
        return True
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return bool(np.sqrt(np.sum(s[1:] ** 2) / p.shape[0]) < tol)


def rigid_fit(config, measured, weight=None):
    """Fit the weighted least-squares rigid transforms ``measured ~ R config + t`` (Kabsch).

    Parameters
    ----------
    config : (k, 3) array
        The points in the root-disc frame (m).
    measured : (T, k, 3) array
        The same points measured, per sample (m); NaN where ``weight`` is 0.
    weight : (T, k) array, optional
        Non-negative weights (default: 1 where ``measured`` is finite).

    Returns
    -------
    R : (T, 3, 3) array
        Proper rotations (det +1).
    t : (T, 3) array
        Translations, m.
    """
    a = np.asarray(config, dtype=float)
    b = np.asarray(measured, dtype=float)
    if weight is None:
        weight = np.isfinite(b).all(axis=2).astype(float)
    w = np.asarray(weight, dtype=float)
    w = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-300)
    b = np.where(w[..., None] > 0, b, 0.0)
    ca = w @ a                                              # (T, 3) weighted centroids
    cb = np.einsum("tk,tki->ti", w, b)
    A = a[None] - ca[:, None]
    B = b - cb[:, None]
    H = np.einsum("tk,tki,tkj->tij", w, A, B)               # sum w (a - ca)(b - cb)^T
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, 1, 2) @ np.swapaxes(U, 1, 2)))
    d[d == 0] = 1.0
    D = np.zeros_like(H)
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.swapaxes(Vt, 1, 2) @ D @ np.swapaxes(U, 1, 2)    # V diag(1, 1, d) U^T
    t = cb - np.einsum("tij,tj->ti", R, ca)
    return R, t


def window_mean(x, n: int):
    """Average each series over a centred window of ``n`` samples, NaN ignored.

    Parameters
    ----------
    x : (T, ...) array
        Series along the first axis, NaN where missing.
    n : int
        Window length in samples (odd; an even one is made odd).

    Returns
    -------
    mean : (T, ...) array
        NaN where the window holds no finite value.
    count : (T, ...) array
        The finite values in each window.
    """
    x = np.asarray(x, dtype=float)
    h = max(int(n) // 2, 0)
    ok = np.isfinite(x)
    c = np.concatenate([np.zeros((1, *x.shape[1:])), np.cumsum(np.where(ok, x, 0.0), axis=0)])
    k = np.concatenate([np.zeros((1, *x.shape[1:])), np.cumsum(ok, axis=0)])
    T = x.shape[0]
    lo = np.clip(np.arange(T) - h, 0, T)
    hi = np.clip(np.arange(T) + h + 1, 0, T)
    count = k[hi] - k[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (c[hi] - c[lo]) / count
    mean[count == 0] = np.nan
    return mean, count


def window_line(x, time, n: int):
    """Fit each series by a centred moving least-squares line over ``n`` samples.

    The line is evaluated at each sample (NaN ignored): unbiased for a linear drift, also
    where the window is cut by the log's ends.

    Parameters
    ----------
    x : (T, ...) array
        Series along the first axis, NaN where missing.
    time : (T,) array
        Sample times (s).
    n : int
        Window length in samples (odd; an even one is made odd).

    Returns
    -------
    numpy.ndarray
        Shape (T, ...); NaN where the window holds no finite value. Where it holds a
        single time, the mean.
    """
    x = np.asarray(x, dtype=float)
    T = x.shape[0]
    tt = np.asarray(time, dtype=float)
    tt = (tt - tt.mean()).reshape((T,) + (1,) * (x.ndim - 1))
    ok = np.isfinite(x)
    xz = np.where(ok, x, 0.0)
    tz = np.where(ok, tt, 0.0)
    h = max(int(n) // 2, 0)
    lo = np.clip(np.arange(T) - h, 0, T)
    hi = np.clip(np.arange(T) + h + 1, 0, T)

    def wsum(v):
        c = np.concatenate([np.zeros((1, *x.shape[1:])), np.cumsum(v, axis=0)])
        return c[hi] - c[lo]

    s0, s1, s2 = wsum(ok.astype(float)), wsum(tz), wsum(tz * tz)
    sy, sty = wsum(xz), wsum(tz * xz)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_t, mean_y = s1 / s0, sy / s0
        var = s2 / s0 - mean_t ** 2
        slope = np.where(var > 1e-12 * np.maximum(s2 / s0, 1e-300),
                         (sty / s0 - mean_t * mean_y) / var, 0.0)
        out = mean_y + slope * (tt - mean_t)
    out[s0 == 0] = np.nan
    return out


def noise_floor(x, *, block: int = 65536, columns=None) -> float:
    """One coordinate's noise standard deviation from second differences, robustly (m).

    For white noise of standard deviation sigma on a smooth motion,
    ``x[k+1] - 2 x[k] + x[k-1]`` has standard deviation ``sqrt(6) sigma``; the median
    absolute deviation keeps dropouts' edges and outliers out.

    Parameters
    ----------
    x : (T, ...) array
        Series along the first axis (marker coordinates), NaN where missing.
    block : int, optional
        Samples per block of the second differences (memory: one array of them; the
        result does not depend on it).
    columns : array of int, optional
        Only these entries of the second axis (e.g. the robot's markers), taken a block
        at a time (no copy of ``x``).

    Returns
    -------
    float
        NaN when there are fewer than three consecutive finite samples.
    """
    x = np.asarray(x, dtype=float)
    T = x.shape[0]
    step = max(int(block), 1)

    def second_differences():
        for lo in range(0, T - 2, step):
            hi = min(lo + step, T - 2)
            w = x[lo:hi + 2] if columns is None else x[lo:hi + 2][:, columns]
            d = (w[2:] - 2.0 * w[1:-1] + w[:-2]).ravel()
            yield d[np.isfinite(d)]

    med = median_of_blocks(second_differences)
    if not np.isfinite(med):
        return float("nan")
    mad = median_of_blocks(lambda: (np.abs(d - med) for d in second_differences()))
    return float(1.4826 * mad / np.sqrt(6.0))


def _bins(v: np.ndarray) -> np.ndarray:
    """Return the top 16 bits of the order-preserving integer keys of floats v, 0..65535."""
    i = v.view(np.int64)
    key = np.where(i < 0, i ^ np.int64(0x7FFFFFFFFFFFFFFF), i)
    return (key >> 48) + 32768


def median_of_blocks(blocks) -> float:
    """Return ``np.median`` of the values that ``blocks()`` yields, without holding them.

    Exact: two passes over the blocks (``blocks`` is called twice). The first counts the
    values in 65,536 ranges of their bit patterns (ordered as the floats), the second
    keeps those of the range or two that hold the middle, whose order statistics are
    then numpy's: the middle value, or the mean of the two middle ones.

    Parameters
    ----------
    blocks : callable
        ``blocks()`` yields 1-D float arrays (finite values), the same each call.

    Returns
    -------
    float
        NaN when there are no values.
    """
    counts = np.zeros(65536, np.int64)
    for v in blocks():
        counts += np.bincount(_bins(v), minlength=65536)
    n = int(counts.sum())
    if n == 0:
        return float("nan")
    k1, k2 = (n - 1) // 2, n // 2                          # numpy's middle indices
    cum = np.cumsum(counts)
    b1, b2 = (int(np.searchsorted(cum, k, side="right")) for k in (k1, k2))
    below = int(cum[b1] - counts[b1])                      # values in lower ranges
    kept = np.concatenate([v[(b >= b1) & (b <= b2)] for v in blocks()
                           for b in (_bins(v),)])
    part = np.partition(kept, (k1 - below, k2 - below))
    return float(np.mean(part[k1 - below:k2 - below + 1]))


def _usable(config, present):
    """Per sample: the present base markers fix a transform (>= 3, not collinear)."""
    pats, inverse = np.unique(present, axis=0, return_inverse=True)
    ok = np.array([not collinear(config[p]) for p in pats], dtype=bool)
    return ok[inverse.ravel()]


def register(config, measured, time, *, window_s: float = WINDOW_S, moving=None,
             base=(), base_names=()) -> Registration:
    """Fit the transform of a log from its base markers.

    Parameters
    ----------
    config : (k, 3) array
        The base markers' positions in the root-disc frame (m), k >= 3, not collinear.
    measured : (T, k, 3) array
        Their measured positions in the tracker's frame (m), NaN where missing.
    time : (T,) array
        Sample times (s).
    window_s : float, optional
        The averaging window (s).
    moving : bool, optional
        Force a still (False) or moving (True) base; default: decided from the data.
    base, base_names : sequence, optional
        The base markers' indices and names in the log (stored in the result).

    Returns
    -------
    Registration

    Raises
    ------
    DataError
        When the base markers are collinear or no sample has three of them.
    """
    c = np.asarray(config, dtype=float)
    y = np.asarray(measured, dtype=float)
    T, k = y.shape[:2]
    names = tuple(base_names) or tuple(str(i) for i in range(k))
    if collinear(c):
        raise DataError(f"the base markers {', '.join(names)} (disc 1) are collinear in the "
                        f"robot config: a rigid transform needs three that are not")
    present = np.isfinite(y).all(axis=2)
    usable = _usable(c, present)
    if not usable.any():
        raise DataError(f"no sample has three of the base markers {', '.join(names)} "
                        f"(disc 1) that are not collinear: the log cannot be registered to "
                        f"the root-disc frame")
    dt = np.diff(np.asarray(time, dtype=float))
    n_win = int(max(1, round(window_s / float(np.median(dt))))) if dt.size else 1
    n_win += 1 - n_win % 2
    # the still fit: every sample at once = the fit to the mean positions, by count
    counts = present.sum(axis=0).astype(float)
    with warnings.catch_warnings():                             # a marker never seen
        warnings.simplefilter("ignore", RuntimeWarning)
        mean_pos = np.nanmean(y, axis=0)                        # (k, 3)
    R0, t0 = rigid_fit(c, mean_pos[None], counts[None])
    fit0 = np.einsum("ij,kj->ki", R0[0], c) + t0[0]            # (k, 3)
    # motion: the deviation from the still fit, less each marker's constant part (a
    # marker's offset on its mount is no motion), averaged over the window
    dev = y - fit0[None]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        dev = dev - np.nanmean(dev, axis=0)[None]
    dev, nwin = window_mean(dev, n_win)                         # (T, k, 3)
    noise = noise_floor(y)
    sigma = noise if np.isfinite(noise) else 0.0
    dnorm = np.linalg.norm(dev, axis=2)
    full = nwin[..., 0] >= max(1, n_win // 2)
    drift = float(np.nanmax(np.where(full, dnorm, np.nan))) if full.any() else 0.0
    thr = MOVE_SIGMAS * sigma / np.sqrt(n_win) + MOVE_FLOOR_M
    is_moving = bool(drift > thr) if moving is None else bool(moving)
    if is_moving:
        smooth = window_line(y, time, n_win)
        w = (present & usable[:, None]).astype(float)
        w[~usable] = 1.0                    # placeholder weights; these samples are invalid
        sm = np.where(np.isfinite(smooth), smooth, 0.0)
        R, t = rigid_fit(c, sm, w)
        valid = usable.copy()
        R[~valid] = np.nan
        t[~valid] = np.nan
    else:
        R = np.broadcast_to(R0[0], (T, 3, 3)).copy()
        t = np.broadcast_to(t0[0], (T, 3)).copy()
        valid = np.ones(T, dtype=bool)
    fit = np.einsum("tij,kj->tki", R, c) + t[:, None]
    r = np.linalg.norm(y - fit, axis=2)
    r[~(present & valid[:, None])] = np.nan
    with np.errstate(invalid="ignore"):
        per = np.sqrt(np.nanmean(r * r, axis=0))
    rms = float(np.sqrt(np.nanmean(r * r))) if np.isfinite(r).any() else float("nan")
    # size ratio, frame-invariant: the RMS spread about the centroid, per usable sample
    use = present & usable[:, None]
    cw = use / use.sum(axis=1, keepdims=True).clip(1)
    yc = np.einsum("tk,tki->ti", cw, np.where(use[..., None], y, 0.0))
    cc = cw @ c
    sy = np.einsum("tk,tk->t", cw, np.sum((np.where(use[..., None], y, 0.0)
                                           - yc[:, None]) ** 2, axis=2))
    sc = np.einsum("tk,tk->t", cw, np.sum((c[None] - cc[:, None]) ** 2, axis=2))
    scale = float(np.median(np.sqrt(sy[usable] / sc[usable])))
    swap = _best_swap(c, y, usable, rms, names)
    return Registration(rotation=R, translation=t, valid=valid, moving=is_moving,
                        base=tuple(int(i) for i in base), base_names=names,
                        residual_rms_m=rms, residual_per_marker_m=per, noise_m=noise,
                        drift_m=drift, drift_threshold_m=float(thr), scale=scale,
                        skipped=int((~valid).sum()), window_s=float(window_s), swap=swap)


def _best_swap(c, y, usable, rms, names, n_samples: int = 10):
    """Find the pair of base markers whose swapped labels fit best, if better than as is."""
    idx = np.flatnonzero(usable & np.isfinite(y).all(axis=(1, 2)))
    if idx.size == 0 or c.shape[0] < 3:
        return None
    idx = idx[np.unique(np.linspace(0, idx.size - 1, n_samples).round().astype(int))]
    best = None
    for a in range(c.shape[0]):
        for b in range(a + 1, c.shape[0]):
            ys = y[idx].copy()
            ys[:, [a, b]] = y[idx][:, [b, a]]
            R, t = rigid_fit(c, ys)
            r = np.linalg.norm(ys - (np.einsum("tij,kj->tki", R, c) + t[:, None]), axis=2)
            res = float(np.sqrt(np.mean(r * r)))
            if res < rms and (best is None or res < best[2]):
                best = (names[a], names[b], res)
    return best


def apply(reg: Registration, markers) -> np.ndarray:
    """Markers from the tracker's frame into the root-disc frame, ``x = R^T (y - t)``.

    Parameters
    ----------
    reg : Registration
    markers : (T, m, 3) array
        Tracker-frame positions (m).

    Returns
    -------
    numpy.ndarray
        Shape (T, m, 3), root-frame positions; NaN at samples without a transform.
    """
    y = np.asarray(markers, dtype=float)
    x = np.einsum("tji,tmj->tmi", np.nan_to_num(reg.rotation),
                  y - np.nan_to_num(reg.translation)[:, None])
    x[~reg.valid] = np.nan
    return x


def _nearest_valid(reg: Registration):
    """(R, t) with every sample lacking a transform given its nearest sample's."""
    idx = np.flatnonzero(reg.valid)
    pos = np.searchsorted(idx, np.arange(reg.valid.shape[0])).clip(0, idx.size - 1)
    left = idx[np.maximum(pos - 1, 0)]
    right = idx[pos]
    here = np.arange(reg.valid.shape[0])
    near = np.where(np.abs(here - left) <= np.abs(right - here), left, right)
    return reg.rotation[near], reg.translation[near]


def to_tracker(reg: Registration, markers) -> np.ndarray:
    """Root-frame markers into the tracker's frame, ``y = R x + t`` (the inverse of apply).

    Samples without a transform use their nearest sample's (the measured markers are
    NaN there anyway).

    Parameters
    ----------
    reg : Registration
    markers : (T, m, 3) array
        Root-frame positions (m).

    Returns
    -------
    numpy.ndarray
        Shape (T, m, 3), tracker-frame positions.
    """
    R, t = _nearest_valid(reg)
    return np.einsum("tij,tmj->tmi", R, np.asarray(markers, dtype=float)) + t[:, None]


def _pose(R, t) -> dict:
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_matrix(R)
    v = rot.as_rotvec()
    ang = float(np.linalg.norm(v))
    axis = (v / ang).tolist() if ang > 0 else [0.0, 0.0, 1.0]
    return {"quaternion_xyzw": [float(x) for x in rot.as_quat()],
            "axis": [float(x) for x in axis], "angle_deg": float(np.degrees(ang)),
            "translation_m": [float(x) for x in t]}


def summary(reg: Registration) -> dict:
    """Describe the registration for ``summary.json``.

    The transform maps root-disc coordinates to the tracker's (``y = R x + t``: the root
    disc's pose in the tracker frame), as a quaternion (x, y, z, w), an axis and angle and a
    translation; on a moving base, at the first and last samples with a transform, and
    the largest change of angle and translation from the first.

    Parameters
    ----------
    reg : Registration

    Returns
    -------
    dict
    """
    from scipy.spatial.transform import Rotation

    idx = np.flatnonzero(reg.valid)
    first, last = int(idx[0]), int(idx[-1])
    out = {"base_markers": list(reg.base_names), "moving": reg.moving,
           "transform": _pose(reg.rotation[first], reg.translation[first]),
           "fit_residual_rms_m": reg.residual_rms_m,
           "fit_residual_per_marker_m": {n: float(v) for n, v in
                                         zip(reg.base_names, reg.residual_per_marker_m,
                                             strict=True)},
           "noise_floor_m": reg.noise_m, "drift_m": reg.drift_m,
           "drift_threshold_m": reg.drift_threshold_m, "window_s": reg.window_s,
           "skipped_samples": reg.skipped}
    if reg.moving:
        rel = Rotation.from_matrix(np.swapaxes(reg.rotation[idx], 1, 2)
                                   @ reg.rotation[first])
        out["transform_end"] = _pose(reg.rotation[last], reg.translation[last])
        out["max_rotation_change_deg"] = float(np.degrees(rel.magnitude().max()))
        out["max_translation_change_m"] = float(np.linalg.norm(
            reg.translation[idx] - reg.translation[first], axis=1).max())
    return out


def describe(info: dict) -> str:
    """One line of a :func:`summary` for the command line.

    Parameters
    ----------
    info : dict
        What :func:`summary` returned.

    Returns
    -------
    str
    """
    tr = info["transform"]
    ax = ", ".join(f"{a:.3f}" for a in tr["axis"])
    tx = ", ".join(f"{a:.4f}" for a in tr["translation_m"])
    line = (f"registered by {len(info['base_markers'])} base markers "
            f"({'moving' if info['moving'] else 'still'} base): rotation "
            f"{tr['angle_deg']:.2f} deg about ({ax}), shift ({tx}) m, base fit residual "
            f"{info['fit_residual_rms_m'] * 1e3:.3f} mm")
    if info["moving"]:
        line += (f", moving by up to {info['max_rotation_change_deg']:.2f} deg and "
                 f"{info['max_translation_change_m'] * 1e3:.1f} mm, "
                 f"{info['skipped_samples']} sample(s) skipped")
    return line


def register_log(log, marker_disc, marker_local, marker_unit: str = "m", *,
                 window_s: float = WINDOW_S):
    """Register the log to the root-disc frame by its base markers (pipeline step).

    Parameters
    ----------
    log : softobs.io.logs.Log
        As read; markers (T, n_markers, 3) in the tracker's frame (or the root's).
    marker_disc : (n_markers,) int
        0-based disc of each marker (``Model.marker_disc``), in the log's marker order.
    marker_local : (n_markers, 3) array
        Each marker's position in its disc's frame (``Model.marker_local``), m.
    marker_unit : str, optional
        The unit the markers were read in, for the message of a unit error.
    window_s : float, optional
        The averaging window of a moving base (s).

    Returns
    -------
    log : softobs.io.logs.Log
        With markers (T, n_markers, 3) in the root-disc frame (NaN at skipped samples);
        the same log when there are fewer than three base markers.
    reg : Registration or None
        None without base markers (the log is taken to be in the root-disc frame).

    Raises
    ------
    DataError
        Collinear base markers, none usable, or base markers whose size says the marker
        unit is wrong.
    """
    base = base_indices(marker_disc)
    if base.size == 0:
        return log, None
    names = tuple(log.marker_names[i] for i in base)
    if base.size < 3:
        raise DataError(f"{log.path}: {base.size} base marker(s) on disc 1 in the robot "
                        f"config ({', '.join(names)}): registering the log to the root-disc "
                        f"frame needs three that are not collinear (or none, for a log "
                        f"already in the root-disc frame)")
    local = np.asarray(marker_local, dtype=float)[base]
    try:
        reg = register(local, log.markers[:, base], log.time, window_s=window_s,
                       base=base, base_names=names)
    except DataError as exc:
        raise DataError(f"{log.path}: {exc}") from None
    if not 0.5 < reg.scale < 2.0:
        to_m = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
        raw = reg.scale / to_m.get(marker_unit, 1.0)
        best = min(to_m, key=lambda u: abs(np.log(raw * to_m[u])))
        hint = (f"the columns look like {best}: use --marker-unit {best}" if best != marker_unit
                else "check the base markers' positions in the robot config")
        raise DataError(f"{log.path}: the base markers {', '.join(names)} are {reg.scale:.3g} "
                        f"times as far apart as in the robot config with --marker-unit "
                        f"{marker_unit} (a marker unit error); {hint}")
    x = apply(reg, log.markers)
    return dataclasses.replace(log, markers=_readonly(x)), reg


def _readonly(a):
    a = np.ascontiguousarray(a, dtype=float)
    a.flags.writeable = False
    return a
