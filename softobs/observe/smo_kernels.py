"""Compiled loops of the switched sliding-mode observer (eq. 7, MODEL.md 6).

Elementwise, with [e]^a = |e|^a sign(e), and per subsystem j the gains
(k1, ..., k6, L) of row j of ``gains`` (K, 7):

    e     = z1 - q_m                                  # output error
    phi1  = k1 L^(1/3) [e]^(2/3) + k2 e
    z1'   = z2 - phi1                                 # eq. (7), line 1
    s     = z2 - z1' = phi1                           # MODEL.md 6
    phi2  = k3 L^(1/2) [s]^(1/2) + k4 s
    z2'   = -phi2 + z3                                # line 2, mass-scaled
    z3'   = -k5 L sign(s) - k6 L s                    # line 3, mass-scaled

(z1, z2, z3) = (q^, M_j^-1 p^, a) is Levant's second-order robust exact differentiator
of q_m (k1, k3, k5 = his lambda_2, lambda_1, lambda_0): the acceleration
parameterization of MODEL.md 6.2, in which tau^ = M_j a - Theta is algebraic.

Two discretizations on the log's own sample times. Within an interval (t_{k-1}, t_k]
the measurement is interpolated linearly between two measured samples (a first-order
hold; after a gap it is held at q_m[k]). A zero-order hold would make q_m a staircase,
whose exact derivative within a hold is zero: with substeps it erases the velocity.

- explicit Euler with ``substeps`` per interval;
- implicit Euler (Acary & Brogliato's chattering-free scheme for set-valued sign):
  the update is solved exactly. All of (z1+, z2+, z3+) are functions of e+ alone, which
  leaves G(e) + h^3 k5 L sigma = w with sigma in Sign(e), G odd and increasing; either
  e = 0 (|w| <= h^3 k5 L, the sliding set) or e = sign(w) G^-1(|w| - h^3 k5 L), found
  by Newton's method on u = |e|^(1/3), where G is smooth and convex.

:func:`torque_form_loop` integrates the paper's own state (q^, p^, tau^), literal or
mass-scaled, with a frozen Theta_j: explicit only.
"""

import numpy as np

from softobs.compiled import Library, njit

EXPLICIT, IMPLICIT = 0, 1
DIVERGED = 1e8   # |state| above this is divergence


@njit(cache=True)
def _sgnpow(x, a):
    return np.sign(x) * np.abs(x) ** a


@njit(cache=True)
def _solve_G(c, h, k1, k2, k3, k4, k6, L):
    """Solve for u >= 0 with G(u^3) = c > 0, G(e) = e + (h + h^3 k6 L) s + h^2 phi2(s), e = u^3."""
    l1 = L ** (1.0 / 3.0)
    sL = np.sqrt(L)
    a = h + h ** 3 * k6 * L
    # an upper bound: u where any one (positive) term of G alone reaches c
    u = c ** (1.0 / 3.0)
    if k1 > 0.0:
        u = min(u, np.sqrt(c / (a * k1 * l1)))
        if k3 > 0.0:
            u = min(u, c / (h * h * k3 * sL * np.sqrt(k1 * l1)))
    for _ in range(60):
        s = k1 * l1 * u * u + k2 * u ** 3
        ds = 2.0 * k1 * l1 * u + 3.0 * k2 * u * u
        rs = np.sqrt(k1 * l1 + k2 * u)        # sqrt(s) = u rs
        G = u ** 3 + a * s + h * h * (k3 * sL * u * rs + k4 * s)
        dG = 3.0 * u * u + a * ds + h * h * (k3 * sL * (rs + u * k2 / (2.0 * rs)) + k4 * ds)
        du = (G - c) / dG
        u_new = u - du
        if u_new <= 0.0:
            u_new = 0.5 * u
        if abs(u_new - u) <= 1e-15 * u:
            return u_new
        u = u_new
    return u


@njit(cache=True)
def differentiator_loop(t, qm, measured, sub, gains, z0, method, substeps):
    """Run the differentiator over a log.

    Parameters
    ----------
    t : (T,) sample times, s
    qm : (T, n) measured coordinates (rows where ``measured`` is False are ignored)
    measured : (T,) bool, whether the markers determined q at the sample
    sub : (T,) int, active subsystem (0-based)
    gains : (K, 7) rows (k1, k2, k3, k4, k5, k6, L)
    z0 : (3, n) initial (q^, qdot^, a^)
    method : EXPLICIT or IMPLICIT; substeps : int >= 1

    Returns
    -------
    Z : (T, 3, n) states at the sample times
    fail : index of the first sample where the state diverged, or -1
    """
    T, n = qm.shape
    Z = np.empty((T, 3, n))
    z = z0.copy()
    Z[0] = z
    for k in range(1, T):
        g = gains[sub[k]]
        k1, k2, k3, k4, k5, k6, L = g[0], g[1], g[2], g[3], g[4], g[5], g[6]
        h = (t[k] - t[k - 1]) / substeps
        hold = not measured[k - 1]
        for m in range(substeps):
            frac = (m + 1.0) / substeps
            for i in range(n):
                z1, z2, z3 = z[0, i], z[1, i], z[2, i]
                f = qm[k, i] if hold else qm[k - 1, i] + frac * (qm[k, i] - qm[k - 1, i])
                if not measured[k]:
                    # no correction until the markers return: hold the pose. The rate
                    # estimates are the noisy states (noise ~ L^(1/3) and L^(2/3)); any
                    # extrapolation with them drifts over a gap of a few tenths of a second
                    z[1, i] = 0.0
                    z[2, i] = 0.0
                    continue
                if method == EXPLICIT:
                    e = z1 - f                                          # e = x1^ - q_m
                    s = k1 * L ** (1.0 / 3.0) * _sgnpow(e, 2.0 / 3.0) + k2 * e
                    z[0, i] = z1 + h * (z2 - s)
                    z[1, i] = z2 + h * (-k3 * np.sqrt(L) * _sgnpow(s, 0.5) - k4 * s + z3)
                    z[2, i] = z3 + h * (-k5 * L * np.sign(s) - k6 * L * s)
                else:
                    w = z1 - f + h * z2 + h * h * z3
                    thr = h ** 3 * k5 * L
                    if abs(w) <= thr:
                        e, sig = 0.0, w / thr
                    else:
                        u = _solve_G(abs(w) - thr, h, k1, k2, k3, k4, k6, L)
                        e, sig = np.sign(w) * u ** 3, np.sign(w)
                    s = k1 * L ** (1.0 / 3.0) * _sgnpow(e, 2.0 / 3.0) + k2 * e
                    z3n = z3 + h * (-k5 * L * sig - k6 * L * s)
                    z2n = z2 + h * (-k3 * np.sqrt(L) * _sgnpow(s, 0.5) - k4 * s + z3n)
                    z[0, i] = f + e
                    z[1, i] = z2n
                    z[2, i] = z3n
        Z[k] = z
        for r in range(3):
            for i in range(n):
                if not (abs(z[r, i]) < DIVERGED):
                    return Z, k
    return Z, -1


@njit(cache=True)
def torque_form_loop(t, qm, measured, sub, gains, M, Minv, Theta, x0, scaled, substeps):
    """Run the paper's state (q^, p^, tau^) with a frozen Theta_j, explicit Euler.

    Parameters
    ----------
    M, Minv : (K, n, n) mass matrices and inverses; Theta : (K, n) frozen terms
    x0 : (3, n) initial (q^, p^, tau^); scaled : multiply the corrections of lines 2-3
         of eq. (7) by M_j (MODEL.md 6.1) or not (the paper's literal form)

    Returns
    -------
    X : (T, 3, n); fail : first diverged sample or -1
    """
    T, n = qm.shape
    X = np.empty((T, 3, n))
    x = x0.copy()
    X[0] = x
    j = sub[0]
    for k in range(1, T):
        if sub[k] != j:
            # keep the velocity continuous: p+ = M+ M-^-1 p-
            v = Minv[j] @ x[1]
            j = sub[k]
            x[1] = M[j] @ v
        g = gains[j]
        k1, k2, k3, k4, k5, k6, L = g[0], g[1], g[2], g[3], g[4], g[5], g[6]
        h = (t[k] - t[k - 1]) / substeps
        hold = not measured[k - 1]
        for m in range(substeps):
            frac = (m + 1.0) / substeps
            f = qm[k] if hold else qm[k - 1] + frac * (qm[k] - qm[k - 1])
            v = Minv[j] @ x[1]                                          # M^-1 x2^
            if measured[k]:
                e = x[0] - f
                s = k1 * L ** (1.0 / 3.0) * np.sign(e) * np.abs(e) ** (2.0 / 3.0) + k2 * e
                c2 = -k3 * np.sqrt(L) * np.sign(s) * np.abs(s) ** 0.5 - k4 * s
                c3 = -k5 * L * np.sign(s) - k6 * L * s
            else:
                s = np.zeros(n)
                c2 = np.zeros(n)
                c3 = np.zeros(n)
            if scaled:
                c2 = M[j] @ c2
                c3 = M[j] @ c3
            x[0] = x[0] + h * (v - s)                                   # x1^' = M^-1 x2^ - ...
            x[1] = x[1] + h * (c2 + Theta[j] + x[2])                    # x2^' = ... + Theta + tau^
            x[2] = x[2] + h * c3                                        # tau^'
        X[k] = x
        for r in range(3):
            for i in range(n):
                if not (abs(x[r, i]) < DIVERGED):
                    return X, k
    return X, -1


@njit(cache=True)
def first_order_filter_into(x, alpha, out):
    """Write y_k = y_{k-1} + alpha_{k-1} (x_k - y_{k-1}), y_0 = x_0 into ``out``.

    x and ``out`` (T, n), ``out`` may be x; alpha (T-1,).
    """
    for i in range(x.shape[1]):
        out[0, i] = x[0, i]
    for k in range(1, x.shape[0]):
        for i in range(x.shape[1]):
            out[k, i] = out[k - 1, i] + alpha[k - 1] * (x[k, i] - out[k - 1, i])


@njit(cache=True)
def first_order_filter_backward(y, alpha):
    """Filter y (T, n) in place from its end: y_k <- y_{k+1} + alpha_k (y_k - y_{k+1}).

    The same numbers as :func:`first_order_filter_into` of the reversed record, reversed.
    """
    for k in range(y.shape[0] - 2, -1, -1):
        for i in range(y.shape[1]):
            y[k, i] = y[k + 1, i] + alpha[k] * (y[k, i] - y[k + 1, i])


#: the kernels :mod:`softobs.observe.observer` calls, compiled ahead of time
#: (:mod:`softobs.compiled`), with the argument types it passes
AOT = Library(__name__, {
    "differentiator_loop": ("f8[::1]", "f8[:, ::1]", "b1[::1]", "i8[::1]", "f8[:, ::1]",
                            "f8[:, ::1]", "i8", "i8"),
    "first_order_filter_into": ("f8[:, ::1]", "f8[::1]", "f8[:, :]!"),
    "first_order_filter_backward": ("f8[:, :]!", "f8[::1]"),
    "torque_form_loop": ("f8[::1]", "f8[:, ::1]", "b1[::1]", "i8[::1]", "f8[:, ::1]",
                         "f8[:, :, ::1]", "f8[:, :, ::1]", "f8[:, ::1]", "f8[:, ::1]", "b1", "i8"),
})
