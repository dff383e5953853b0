"""Static holds: the stretches of a log where the robot stands still.

A hold is where the pressure and every known load are constant and the markers do
not move; its markers are averaged (the noise falls as 1/sqrt(samples)), and the model
must satisfy the static equilibrium r(q, P) + J^T f = 0 there (MODEL.md 5).

Detection works on blocks of ``block`` s: a block is still when the block means of
every marker coordinate and of the pressure change between its neighbours by less than
a threshold set from the log's own noise floor (or a floor of 0.2 mm/s), and every load
envelope is 0 or 1. Runs of still blocks with one load state become holds, after
dropping the first ``settle`` s (the last of the transient).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softobs.model.dynamics import rim_point
from softobs.observe.tune import marker_noise_floor, pressure_noise_floor
from softobs.sim.profiles import Envelope

__all__ = ["Hold", "find_holds", "load_points"]


@dataclass(frozen=True, eq=False)
class Hold:
    """One static hold of one log.

    Attributes
    ----------
    log : int
        Index of its log in the calibration file.
    t0, t1 : float
        Its time span, s.
    samples : int
        Number of samples averaged.
    pressure : float
        Mean pressure, Pa.
    y : (3 n_markers,) ndarray
        Mean marker positions, m, rows m1_x, m1_y, ...; NaN for a marker never seen.
    sigma : (3 n_markers,) ndarray
        Standard error of each mean, m (inf where missing).
    loads : tuple of (disc, local, force)
        The known point forces acting (0-based disc, (3,) local point, (3,) force N).
    """

    log: int
    t0: float
    t1: float
    samples: int
    pressure: float
    y: np.ndarray
    sigma: np.ndarray
    loads: tuple


def load_points(model, loads) -> list:
    """(0-based disc, local (3,), force (3,), Envelope) of each scenario-format load."""
    out = []
    for c in loads:
        k = c.disc - 1
        local = (rim_point(model.radius[k], c.local[1], c.local[2]) if c.local[0] == "rim"
                 else np.array(c.local, dtype=float))
        out.append((k, local, np.array(c.force, dtype=float), Envelope(c.start, c.end, c.ramp)))
    return out


def find_holds(log, model, loads=(), index: int = 0, *, block: float = 0.1,
               settle: float = 0.3, min_duration: float = 0.5, speed_floor: float = 2e-4,
               sigma_floor: float = 5e-6) -> list[Hold]:
    """Find the static holds of a log.

    Parameters
    ----------
    log : softobs.io.logs.Log
        Time (T,), pressure (T,) Pa, markers (T, n_markers, 3) m.
    model : Model
        The robot (for the load points).
    loads : sequence of softobs.sim.scenario.ContactSpec
        Its known loads.
    index : int
        The log's index, stored in each hold.
    block, settle, min_duration : float
        Block length, settling time dropped, shortest hold kept (s).
    speed_floor : float
        Smallest still-threshold on the marker speed, m/s.
    sigma_floor : float
        Added in quadrature to each hold mean's standard error, m (what the averaging
        cannot remove: the tail of the transient, slow drifts).

    Returns
    -------
    list of Hold
    """
    t = np.asarray(log.time, float)
    Y = np.asarray(log.markers_flat, float)
    P = np.asarray(log.pressure, float)
    pts = load_points(model, loads)
    env = np.array([p[3](t) for p in pts]).reshape(len(pts), t.size)
    steady = np.all((np.abs(env) < 1e-9) | (np.abs(env - 1.0) < 1e-9), axis=0)
    state = np.round(env).astype(int)
    # blocks
    edges = np.arange(t[0], t[-1] + block, block)
    bid = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, max(edges.size - 2, 0))
    nb = int(bid.max()) + 1
    counts = np.bincount(bid, minlength=nb).astype(float)
    ok = np.isfinite(Y)
    ysum = np.zeros((nb, Y.shape[1]))
    ycnt = np.zeros((nb, Y.shape[1]))
    np.add.at(ysum, bid, np.where(ok, Y, 0.0))
    np.add.at(ycnt, bid, ok)
    with np.errstate(invalid="ignore", divide="ignore"):
        ym = ysum / ycnt
    pm = np.bincount(bid, weights=P, minlength=nb) / np.maximum(counts, 1)
    tm = np.bincount(bid, weights=t, minlength=nb) / np.maximum(counts, 1)
    sig_m = max(marker_noise_floor(log.markers), 1e-7)
    sig_p = pressure_noise_floor(P)
    per_block = max(np.median(counts), 1.0)
    v_thr = max(speed_floor, 6.0 * sig_m * np.sqrt(2.0 / per_block) / (2.0 * block))
    p_thr = max(20.0, 6.0 * sig_p * np.sqrt(2.0 / per_block))     # Pa
    still = np.zeros(nb, bool)
    for b in range(1, nb - 1):
        dt = tm[b + 1] - tm[b - 1]
        dy = np.abs(ym[b + 1] - ym[b - 1])
        dy = dy[np.isfinite(dy)]
        if dy.size == 0 or not dt > 0:
            continue
        still[b] = dy.max() / dt < v_thr and abs(pm[b + 1] - pm[b - 1]) < p_thr
    sample_still = still[bid] & steady
    holds = []
    i = 0
    T = t.size
    while i < T:
        if not sample_still[i]:
            i += 1
            continue
        j = i
        while j + 1 < T and sample_still[j + 1] and np.array_equal(state[:, j + 1],
                                                                  state[:, i]):
            j += 1
        sel = np.nonzero((t >= t[i] + settle) & (t <= t[j]))[0]
        if sel.size and t[sel[-1]] - t[sel[0]] >= min_duration:
            Ys = Y[sel]
            n_ok = np.isfinite(Ys).sum(axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):
                y = np.where(n_ok > 0, np.nansum(Ys, axis=0) / n_ok, np.nan)
                sd = np.where(n_ok > 0, np.sqrt(sig_m ** 2 / np.maximum(n_ok, 1)
                                                + sigma_floor ** 2), np.inf)
            on = state[:, i]
            hl = tuple((p[0], p[1], p[2]) for p, s in zip(pts, on, strict=True) if s == 1)
            holds.append(Hold(index, float(t[sel[0]]), float(t[sel[-1]]), int(sel.size),
                              float(P[sel].mean()), y, sd, hl))
        i = j + 1
    return holds
