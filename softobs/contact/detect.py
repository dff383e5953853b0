"""Contact intervals from the estimated generalized torques.

A sample is in contact while the torque score stays above a threshold, with
hysteresis (a contact ends only below ``release`` x threshold) and a minimum duration.
The score is max_i |tau_i| / sigma_i, the largest torque in units of its own
free-motion noise floor sigma_i: the RMS of tau_i over the quietest quarter of 0.5-s
windows (the true torque is zero in free motion, so this needs only a quarter of the
log to be free of contact); the default threshold is ``factor`` noise floors. An explicit
threshold (N m) compares max_i |tau_i| itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Interval:
    """One contact: start, end (s), peak |tau| (N m), 0-based coordinate of the peak."""

    start: float
    end: float
    peak_tau: float
    coord: int
    first: int   # sample indices, inclusive
    last: int


def noise_floor(time, tau, window: float = 0.5) -> np.ndarray:
    """Free-motion noise floor per coordinate, (n,) N m (floored at 1e-12).

    The 25th percentile, over consecutive windows of ``window`` s, of the RMS of tau_i.
    """
    time = np.asarray(time, dtype=float)
    idx = np.floor((time - time[0]) / window).astype(np.int64)   # window of each sample
    count = np.bincount(idx)
    sq = np.stack([np.bincount(idx, weights=tau[:, i] ** 2, minlength=count.size)
                   for i in range(tau.shape[1])], axis=1)           # O(T), not O(T x windows)
    full = count >= 2
    if not full.any():
        return np.maximum(np.sqrt(np.mean(tau ** 2, axis=0)), 1e-12)
    rms = np.sqrt(sq[full] / count[full, None])
    # 'lower': an actual window's RMS, not an interpolation towards a louder one
    return np.maximum(np.percentile(rms, 25, axis=0, method="lower"), 1e-12)


def detect(time, tau, *, threshold=None, factor=15.0, release=0.5, min_duration=0.05,
           skip=0.0):
    """Contact intervals in a torque record.

    Parameters
    ----------
    time : (T,) s; tau : (T, n) N m
    threshold : N m, or None for ``factor`` x the noise floor
    release : in (0, 1]; min_duration : s
    skip : s; no detection in the first ``skip`` seconds (the observer's convergence
        from its initial estimate is not a contact); the noise floor uses the whole log

    Returns
    -------
    intervals : list of Interval
    level : dict: 'score' (what was compared), 'threshold' and 'release' (in score units:
        noise floors, or N m with an explicit threshold), 'noise_floor' (n,) N m, 'skip'.
    """
    time = np.asarray(time, dtype=float)
    tau = np.asarray(tau, dtype=float)
    # the noise floor comes from the whole log (its quietest quarter); only detection
    # skips the observer's convergence from its initial estimate
    sigma = noise_floor(time, tau)
    keep = time >= time[0] + skip
    if not keep.any():
        return [], {"score": "none", "threshold": float("nan"), "release": float("nan"),
                    "noise_floor": sigma.tolist(), "skip": skip}
    offset = int(np.argmax(keep))
    time, tau = time[offset:], tau[offset:]
    if threshold is None:
        score, thr = np.max(np.abs(tau) / sigma, axis=1), float(factor)
    else:
        score, thr = np.max(np.abs(tau), axis=1), float(threshold)
    on = False
    out = []
    start = 0
    for k in range(score.shape[0] + 1):
        s = score[k] if k < score.shape[0] else -np.inf
        if not on and s > thr:
            on, start = True, k
        elif on and s < release * thr:
            on = False
            last = k - 1
            if time[last] - time[start] >= min_duration:
                seg = np.abs(tau[start:last + 1])
                i, c = np.unravel_index(np.argmax(seg), seg.shape)
                out.append(Interval(float(time[start]), float(time[last]), float(seg[i, c]),
                                    int(c), start + offset, last + offset))
    level = {"score": "max |tau_i| / noise_i" if threshold is None else "max |tau_i|",
             "threshold": thr, "release": release * thr,
             "noise_floor": sigma.tolist(), "skip": skip}
    return out, level
