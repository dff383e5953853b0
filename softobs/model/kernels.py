"""Compiled kernels of the disc-thread model (MODEL.md 1-4).

Plain loops compiled by numba (``cache=True``), over preallocated arrays, in the
style of PyElastica: the :class:`softobs.model.dynamics.Model` class is a thin wrapper that
holds the robot's arrays and calls these, through their library compiled ahead of time
(:data:`AOT`, :mod:`softobs.compiled`) for the real arrays it passes. Every kernel is
written generic in the dtype of ``q`` so that it also runs on complex input;
:func:`static_jacobians` (``Model.stiffness``) uses that for complex-step derivatives
(exact to round-off, no step-size trade-off).

Conventions (MODEL.md 1): N discs, disc 0 is the root (disc 1 in files), ``nt = N-1``
threads, ``n = 5 nt`` coordinates ordered (alpha, beta, gamma, psi, phi) per thread.
Thread t joins disc t to disc t+1 with (eq. 1 of the paper, made explicit)

    T_t->t+1 = Rz(alpha) Rx(beta) Tz(l_t) Rz(gamma) Rx(psi) Ry(phi)

so every coordinate is a revolute joint: joint j has a unit axis ``axes[j]`` (world
frame) through the point ``origins[j]``. alpha and beta turn about O_t, gamma, psi
and phi about O_t+1. A coordinate of thread t moves discs t+1 ... N-1, so a point
on disc k depends on the first ``5 k`` coordinates only.

Array shapes: R (N, 3, 3) disc orientations (columns = disc axes in world),
o (N, 3) disc origins, axes/origins (n, 3).
"""

import numpy as np

from softobs.compiled import Library, njit


@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1],
                     a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def _mv(A, x):
    return np.array([A[0, 0] * x[0] + A[0, 1] * x[1] + A[0, 2] * x[2],
                     A[1, 0] * x[0] + A[1, 1] * x[1] + A[1, 2] * x[2],
                     A[2, 0] * x[0] + A[2, 1] * x[1] + A[2, 2] * x[2]])


@njit(cache=True)
def chain(q, lengths):
    """Forward kinematics of the whole chain.

    Parameters
    ----------
    q : (n,) array, float or complex
    lengths : (nt,) array, thread lengths (m)

    Returns
    -------
    R : (N, 3, 3) disc orientations in the world (= root) frame
    o : (N, 3) disc origins O_i (the thread attachment points)
    axes : (n, 3) joint axes in the world frame
    origins : (n, 3) a point on each joint axis
    """
    nt = lengths.shape[0]
    n = 5 * nt
    dt = q.dtype
    R = np.zeros((nt + 1, 3, 3), dt)
    o = np.zeros((nt + 1, 3), dt)
    axes = np.zeros((n, 3), dt)
    origins = np.zeros((n, 3), dt)
    for i in range(3):
        R[0, i, i] = 1.0
    A = np.empty((3, 3), dt)
    p = np.empty(3, dt)
    for t in range(nt):
        j = 5 * t
        A[:, :] = R[t]
        p[:] = o[t]
        # Rz(alpha): about z_t through O_t
        axes[j] = A[:, 2]
        origins[j] = p
        c, s = np.cos(q[j]), np.sin(q[j])
        x0 = A[:, 0].copy()
        A[:, 0] = x0 * c + A[:, 1] * s
        A[:, 1] = -x0 * s + A[:, 1] * c
        # Rx(beta): about the axis n (the new x) through O_t
        axes[j + 1] = A[:, 0]
        origins[j + 1] = p
        c, s = np.cos(q[j + 1]), np.sin(q[j + 1])
        y0 = A[:, 1].copy()
        A[:, 1] = y0 * c + A[:, 2] * s
        A[:, 2] = -y0 * s + A[:, 2] * c
        # Tz(l): along the inextensible thread to O_t+1
        p += lengths[t] * A[:, 2]
        # Rz(gamma): twist about the thread
        axes[j + 2] = A[:, 2]
        origins[j + 2] = p
        c, s = np.cos(q[j + 2]), np.sin(q[j + 2])
        x0 = A[:, 0].copy()
        A[:, 0] = x0 * c + A[:, 1] * s
        A[:, 1] = -x0 * s + A[:, 1] * c
        # Rx(psi)
        axes[j + 3] = A[:, 0]
        origins[j + 3] = p
        c, s = np.cos(q[j + 3]), np.sin(q[j + 3])
        y0 = A[:, 1].copy()
        A[:, 1] = y0 * c + A[:, 2] * s
        A[:, 2] = -y0 * s + A[:, 2] * c
        # Ry(phi)
        axes[j + 4] = A[:, 1]
        origins[j + 4] = p
        c, s = np.cos(q[j + 4]), np.sin(q[j + 4])
        x0 = A[:, 0].copy()
        A[:, 0] = x0 * c - A[:, 2] * s
        A[:, 2] = x0 * s + A[:, 2] * c
        R[t + 1] = A
        o[t + 1] = p
    return R, o, axes, origins


@njit(cache=True)
def points(q, lengths, discs, local):
    """World positions and Jacobians of points fixed on discs.

    Parameters
    ----------
    q : (n,)
    lengths : (nt,)
    discs : (P,) int, 0-based disc index of each point
    local : (P, 3) point coordinates in its disc frame (m)

    Returns
    -------
    x : (P, 3) world positions
    J : (P, 3, n) translational Jacobians, dx/dq
    """
    R, o, axes, origins = chain(q, lengths)
    P = discs.shape[0]
    n = axes.shape[0]
    x = np.zeros((P, 3), q.dtype)
    J = np.zeros((P, 3, n), q.dtype)
    for a in range(P):
        k = discs[a]
        for r in range(3):
            x[a, r] = o[k, r] + R[k, r, 0] * local[a, 0] + R[k, r, 1] * local[a, 1] \
                + R[k, r, 2] * local[a, 2]
        for j in range(5 * k):
            col = _cross(axes[j], x[a] - origins[j])
            J[a, :, j] = col
    return x, J


@njit(cache=True)
def _turn(A, u, v, c, s):
    """Columns u, v of A become (A_u c + A_v s, -A_u s + A_v c), in place."""
    for i in range(3):
        a = A[i, u]
        b = A[i, v]
        A[i, u] = a * c + b * s
        A[i, v] = -a * s + b * c


@njit(cache=True)
def chain_into(q, lengths, R, o, axes, origins):
    """:func:`chain` into preallocated arrays, with the same arithmetic (bit for bit).

    Parameters
    ----------
    q : (n,) float
    lengths : (nt,)
    R : (N, 3, 3), o : (N, 3), axes : (n, 3), origins : (n, 3)
        Outputs, overwritten (R[0] and o[0] too).
    """
    nt = lengths.shape[0]
    for r in range(3):
        o[0, r] = 0.0
        for c in range(3):
            R[0, r, c] = 1.0 if r == c else 0.0
    for t in range(nt):
        j = 5 * t
        A = R[t + 1]
        for r in range(3):
            for c in range(3):
                A[r, c] = R[t, r, c]
        p0, p1, p2 = o[t, 0], o[t, 1], o[t, 2]
        # Rz(alpha): about z_t through O_t
        for r in range(3):
            axes[j, r] = A[r, 2]
        origins[j, 0], origins[j, 1], origins[j, 2] = p0, p1, p2
        _turn(A, 0, 1, np.cos(q[j]), np.sin(q[j]))
        # Rx(beta): about the new x through O_t
        for r in range(3):
            axes[j + 1, r] = A[r, 0]
        origins[j + 1, 0], origins[j + 1, 1], origins[j + 1, 2] = p0, p1, p2
        _turn(A, 1, 2, np.cos(q[j + 1]), np.sin(q[j + 1]))
        # Tz(l): along the thread to O_t+1
        p0 += lengths[t] * A[0, 2]
        p1 += lengths[t] * A[1, 2]
        p2 += lengths[t] * A[2, 2]
        # Rz(gamma)
        for r in range(3):
            axes[j + 2, r] = A[r, 2]
        origins[j + 2, 0], origins[j + 2, 1], origins[j + 2, 2] = p0, p1, p2
        _turn(A, 0, 1, np.cos(q[j + 2]), np.sin(q[j + 2]))
        # Rx(psi)
        for r in range(3):
            axes[j + 3, r] = A[r, 0]
        origins[j + 3, 0], origins[j + 3, 1], origins[j + 3, 2] = p0, p1, p2
        _turn(A, 1, 2, np.cos(q[j + 3]), np.sin(q[j + 3]))
        # Ry(phi): x' = x c - z s, z' = x s + z c, i.e. a turn of (z, x)
        for r in range(3):
            axes[j + 4, r] = A[r, 1]
        origins[j + 4, 0], origins[j + 4, 1], origins[j + 4, 2] = p0, p1, p2
        _turn(A, 2, 0, np.cos(q[j + 4]), np.sin(q[j + 4]))
        o[t + 1, 0], o[t + 1, 1], o[t + 1, 2] = p0, p1, p2


@njit(cache=True)
def points_into(R, o, axes, origins, discs, local, x, J, jacobian):
    """:func:`points` from a :func:`chain_into` result, into preallocated arrays.

    Parameters
    ----------
    R, o, axes, origins : the chain (see :func:`chain_into`)
    discs : (P,) int; local : (P, 3)
    x : (3 P,) output, the flattened positions (x[3 a + r])
    J : (3 P, n) output, the flattened Jacobian, written only if ``jacobian``
    jacobian : bool
    """
    n = axes.shape[0]
    for a in range(discs.shape[0]):
        k = discs[a]
        for r in range(3):
            x[3 * a + r] = o[k, r] + R[k, r, 0] * local[a, 0] + R[k, r, 1] * local[a, 1] \
                + R[k, r, 2] * local[a, 2]
        if not jacobian:
            continue
        for j in range(n):
            if j >= 5 * k:
                J[3 * a, j] = 0.0
                J[3 * a + 1, j] = 0.0
                J[3 * a + 2, j] = 0.0
                continue
            d0 = x[3 * a] - origins[j, 0]
            d1 = x[3 * a + 1] - origins[j, 1]
            d2 = x[3 * a + 2] - origins[j, 2]
            w0, w1, w2 = axes[j, 0], axes[j, 1], axes[j, 2]
            J[3 * a, j] = w1 * d2 - w2 * d1
            J[3 * a + 1, j] = w2 * d0 - w0 * d2
            J[3 * a + 2, j] = w0 * d1 - w1 * d0


@njit(cache=True)
def potential(q, lengths, cent, mass, gravity, sp_pair, sp_a, sp_b, sp_k, sp_d0, kq, qrest):
    """Potential energy V = V_gravity + V_springs + V_joint (MODEL.md 3), J."""
    R, o, axes, origins = chain(q, lengths)
    V = 0.0 * q[0]
    for k in range(1, lengths.shape[0] + 1):
        c = o[k] + _mv(R[k], cent[k])
        V -= mass[k] * _dot(gravity, c)
    for s in range(sp_pair.shape[0]):
        t = sp_pair[s]
        d = (o[t + 1] + _mv(R[t + 1], sp_b[s])) - (o[t] + _mv(R[t], sp_a[s]))
        L = np.sqrt(_dot(d, d))
        V += 0.5 * sp_k[s] * (L - sp_d0[s]) ** 2
    for j in range(q.shape[0]):
        V += 0.5 * kq[j] * (q[j] - qrest[j]) ** 2
    return V


@njit(cache=True)
def static_terms(q, lengths, cent, mass, gravity, sp_pair, sp_a, sp_b, sp_k, sp_d0, kq, qrest,
                 area):
    """Gradient of the potential and the pressure vector.

    Returns
    -------
    dVdq : (n,) dV/dq (N m)
    b : (n,) pressure generalized force per pascal, b = A J_cN^T z_N (N m / Pa);
        Q(q, P) = P b(q) (MODEL.md 3, a follower force)
    """
    R, o, axes, origins = chain(q, lengths)
    nt = lengths.shape[0]
    n = 5 * nt
    dVdq = np.zeros(n, q.dtype)
    b = np.zeros(n, q.dtype)
    # gravity: V = -sum m g.c  ->  dV/dq = -sum m J_c^T g
    for k in range(1, nt + 1):
        c = o[k] + _mv(R[k], cent[k])
        for j in range(5 * k):
            dVdq[j] -= mass[k] * _dot(_cross(axes[j], c - origins[j]), gravity)
    # pressure: force P A z_N at c_N
    cN = o[nt] + _mv(R[nt], cent[nt])
    zN = R[nt, :, 2].copy()
    for j in range(n):
        b[j] = area * _dot(_cross(axes[j], cN - origins[j]), zN)
    # wall springs: dV/dq_j = k (d - d0) u . (w_j x (p_b - o_j)); only the springs' own
    # thread moves the two ends relative to each other (a proximal joint turns both
    # ends rigidly, u . (w x d) = 0)
    for s in range(sp_pair.shape[0]):
        t = sp_pair[s]
        pa = o[t] + _mv(R[t], sp_a[s])
        pb = o[t + 1] + _mv(R[t + 1], sp_b[s])
        d = pb - pa
        L = np.sqrt(_dot(d, d))
        f = sp_k[s] * (L - sp_d0[s]) / L
        for j in range(5 * t, 5 * t + 5):
            dVdq[j] += f * _dot(d, _cross(axes[j], pb - origins[j]))
    for j in range(n):
        dVdq[j] += kq[j] * (q[j] - qrest[j])
    return dVdq, b


@njit(cache=True)
def static_jacobians(q, lengths, cent, mass, gravity, sp_pair, sp_a, sp_b, sp_k, sp_d0, kq,
                     qrest, area):
    """Exact d(dV/dq)/dq and db/dq, (n, n) each, by complex step (MODEL.md 5).

    :func:`static_terms` is generic in dtype, so dV/dq(q + i h e_j) gives column j to
    round-off with h = 1e-30 (no subtractive cancellation).

    Parameters
    ----------
    q : (n,) float

    Returns
    -------
    H, B : (n, n)
    """
    n = q.shape[0]
    h = 1e-30
    H = np.empty((n, n))
    B = np.empty((n, n))
    qc = np.empty(n, np.complex128)
    for j in range(n):
        for i in range(n):
            qc[i] = q[i]
        qc[j] += 1j * h
        dV, b = static_terms(qc, lengths, cent, mass, gravity, sp_pair, sp_a, sp_b, sp_k,
                             sp_d0, kq, qrest, area)
        for i in range(n):
            H[i, j] = dV[i].imag / h
            B[i, j] = b[i].imag / h
    return H, B


@njit(cache=True)
def dynamic_terms(q, qd, lengths, cent, mass, inertia, sp_pair, sp_a, sp_b, sp_c, jd, cm):
    """Velocity-dependent terms of the equations of motion (MODEL.md 3-4).

    Parameters
    ----------
    q, qd : (n,) coordinates (rad) and their rates (rad/s)
    inertia : (N, 3) principal inertias about the centroid, disc frame (kg m^2)
    sp_c : (S,) spring dampers (N s/m); jd : (n,) joint dampers; cm : float (1/s)

    Returns
    -------
    M : (n, n) mass matrix, M = sum J_v^T m J_v + J_w^T R I R^T J_w
    dTdq : (n,) dT/dq at fixed qd, = 1/2 qd^T (dM/dq) qd
    h : (n,) bias of the velocity form, M qdd + h = -dV/dq + Q + tau - D;
        h = Mdot qd - dT/dq (Newton-Euler projection with qdd = 0)
    D : (n,) generalized damping force, entering as -D (MODEL.md 3)
    """
    R, o, axes, origins = chain(q, lengths)
    nt = lengths.shape[0]
    n = 5 * nt
    dt = q.dtype
    M = np.zeros((n, n), dt)
    dTdq = np.zeros(n, dt)
    h = np.zeros(n, dt)
    D = np.zeros(n, dt)
    # Om[i] = sum_{j <= i} w_j qd_j: angular velocity of the frame just after joint i
    Om = np.zeros((n, 3), dt)
    acc = np.zeros(3, dt)
    for i in range(n):
        acc += axes[i] * qd[i]
        Om[i] = acc
    Jc = np.zeros((3, n), dt)
    Iw = np.zeros((3, 3), dt)
    for k in range(1, nt + 1):
        nk = 5 * k
        c = o[k] + _mv(R[k], cent[k])
        for j in range(nk):
            Jc[:, j] = _cross(axes[j], c - origins[j])
        # I_w = R I R^T, world-frame inertia about the centroid
        for r in range(3):
            for s in range(3):
                Iw[r, s] = R[k, r, 0] * inertia[k, 0] * R[k, s, 0] \
                    + R[k, r, 1] * inertia[k, 1] * R[k, s, 1] \
                    + R[k, r, 2] * inertia[k, 2] * R[k, s, 2]
        m = mass[k]
        for a in range(nk):
            Iwa = _mv(Iw, axes[a])
            for bb in range(a, nk):
                val = m * _dot(Jc[:, a], Jc[:, bb]) + _dot(axes[bb], Iwa)
                M[a, bb] += val
                if bb != a:
                    M[bb, a] += val
        v = np.zeros(3, dt)
        for j in range(nk):
            v += Jc[:, j] * qd[j]
        w = Om[nk - 1].copy()
        Iww = _mv(Iw, w)
        Vcum = np.zeros(3, dt)
        a_c = np.zeros(3, dt)     # centroid acceleration at qdd = 0, Jdot qd
        alpha = np.zeros(3, dt)   # angular acceleration at qdd = 0, Jwdot qd
        for i in range(nk):
            Vcum += Jc[:, i] * qd[i]
            # dv_c/dq_i = w_i x (v - V_<=i) + Om_i x (w_i x (c - o_i))
            dv = _cross(axes[i], v - Vcum) + _cross(Om[i], Jc[:, i])
            # dw/dq_i = w_i x (w - Om_i)
            dw = _cross(axes[i], w - Om[i])
            # dT/dq_i = m v.dv + (I w).dw + 1/2 w^T (dI_w/dq_i) w
            dTdq[i] += m * _dot(v, dv) + _dot(Iww, dw) - _dot(axes[i], _cross(w, Iww))
            a_c += dv * qd[i]
            alpha += dw * qd[i]
        # h += J_c^T m a_c + J_w^T (I_w alpha + w x I_w w)
        tw = _mv(Iw, alpha) + _cross(w, Iww)
        for j in range(nk):
            h[j] += m * _dot(Jc[:, j], a_c) + _dot(axes[j], tw)
    # spring dampers: force -c ddot along the spring; ddot only from the spring's own thread
    for s in range(sp_pair.shape[0]):
        if sp_c[s] == 0.0:
            continue
        t = sp_pair[s]
        pa = o[t] + _mv(R[t], sp_a[s])
        pb = o[t + 1] + _mv(R[t + 1], sp_b[s])
        d = pb - pa
        u = d / np.sqrt(_dot(d, d))
        g = np.zeros(5, dt)
        ddot = 0.0 * qd[0]
        for jj in range(5):
            j = 5 * t + jj
            g[jj] = _dot(u, _cross(axes[j], pb - origins[j]))
            ddot += g[jj] * qd[j]
        for jj in range(5):
            D[5 * t + jj] += sp_c[s] * ddot * g[jj]
    for j in range(n):
        Mqd = 0.0 * qd[0]
        for i in range(n):
            Mqd += M[j, i] * qd[i]
        D[j] += jd[j] * qd[j] + cm * Mqd
    return M, dTdq, h, D


@njit(cache=True)
def _cross_into(a0, a1, a2, b0, b1, b2, out):
    out[0] = a1 * b2 - a2 * b1
    out[1] = a2 * b0 - a0 * b2
    out[2] = a0 * b1 - a1 * b0


@njit(cache=True)
def _body_point(R, o, k, p, out):
    """Compute out = o[k] + R[k] p, with the arithmetic of ``o[k] + _mv(R[k], p)``."""
    for r in range(3):
        out[r] = o[k, r] + (R[k, r, 0] * p[0] + R[k, r, 1] * p[1] + R[k, r, 2] * p[2])


@njit(cache=True)
def _static_into(q, R, o, axes, origins, lengths, cent, mass, gravity, sp_pair, sp_a, sp_b,
                 sp_k, sp_d0, kq, qrest, area, sw, dVdq, b):
    """:func:`static_terms` (dV/dq, b) from a chain, into preallocated arrays.

    The same arithmetic, bit for bit (MODEL.md 3, 5): ``sw`` (5, 3) scratch; ``dVdq``
    and ``b`` (n,) outputs, overwritten.
    """
    nt = lengths.shape[0]
    n = 5 * nt
    c = sw[0]
    t1 = sw[1]
    t2 = sw[2]
    pa = sw[3]
    pb = sw[4]
    for i in range(n):
        dVdq[i] = 0.0
        b[i] = 0.0
    for k in range(1, nt + 1):
        _body_point(R, o, k, cent[k], c)
        for j in range(5 * k):
            _cross_into(axes[j, 0], axes[j, 1], axes[j, 2], c[0] - origins[j, 0],
                        c[1] - origins[j, 1], c[2] - origins[j, 2], t1)
            dVdq[j] -= mass[k] * (t1[0] * gravity[0] + t1[1] * gravity[1]
                                  + t1[2] * gravity[2])
    _body_point(R, o, nt, cent[nt], c)
    for j in range(n):
        _cross_into(axes[j, 0], axes[j, 1], axes[j, 2], c[0] - origins[j, 0],
                    c[1] - origins[j, 1], c[2] - origins[j, 2], t1)
        b[j] = area * (t1[0] * R[nt, 0, 2] + t1[1] * R[nt, 1, 2] + t1[2] * R[nt, 2, 2])
    for s in range(sp_pair.shape[0]):
        t = sp_pair[s]
        _body_point(R, o, t, sp_a[s], pa)
        _body_point(R, o, t + 1, sp_b[s], pb)
        for r in range(3):
            t2[r] = pb[r] - pa[r]
        L = np.sqrt(t2[0] * t2[0] + t2[1] * t2[1] + t2[2] * t2[2])
        f = sp_k[s] * (L - sp_d0[s]) / L
        for j in range(5 * t, 5 * t + 5):
            _cross_into(axes[j, 0], axes[j, 1], axes[j, 2], pb[0] - origins[j, 0],
                        pb[1] - origins[j, 1], pb[2] - origins[j, 2], t1)
            dVdq[j] += f * (t2[0] * t1[0] + t2[1] * t1[1] + t2[2] * t1[2])
    for j in range(n):
        dVdq[j] += kq[j] * (q[j] - qrest[j])


@njit(cache=True)
def _terms_into(q, qd, R, o, axes, origins, lengths, cent, mass, inertia, gravity, sp_pair,
                sp_a, sp_b, sp_k, sp_c, sp_d0, kq, qrest, jd, cm, area, work, Jc, Iw, g, M, h,
                D, dVdq, b):
    """:func:`dynamic_terms` (M, h, D) and :func:`static_terms` (dV/dq, b) from a chain.

    The same arithmetic, bit for bit, into preallocated arrays: ``work`` (n + 16, 3),
    ``Jc`` (3, n), ``Iw`` (3, 3) and ``g`` (5,) scratch; ``M`` (n, n) and ``h``, ``D``,
    ``dVdq``, ``b`` (n,) outputs.
    """
    nt = lengths.shape[0]
    n = 5 * nt
    Om = work[:n]
    c = work[n]
    t1 = work[n + 1]
    t2 = work[n + 2]
    v = work[n + 3]
    w = work[n + 4]
    Iww = work[n + 5]
    Vcum = work[n + 6]
    a_c = work[n + 7]
    alpha = work[n + 8]
    dv = work[n + 9]
    dw = work[n + 10]
    tw = work[n + 11]
    Iwa = work[n + 12]
    pa = work[n + 13]
    pb = work[n + 14]
    u = work[n + 15]
    for i in range(n):
        h[i] = 0.0
        D[i] = 0.0
        for j in range(n):
            M[i, j] = 0.0
    acc0 = 0.0
    acc1 = 0.0
    acc2 = 0.0
    for i in range(n):
        acc0 += axes[i, 0] * qd[i]
        acc1 += axes[i, 1] * qd[i]
        acc2 += axes[i, 2] * qd[i]
        Om[i, 0] = acc0
        Om[i, 1] = acc1
        Om[i, 2] = acc2
    for k in range(1, nt + 1):
        nk = 5 * k
        _body_point(R, o, k, cent[k], c)
        for j in range(nk):
            _cross_into(axes[j, 0], axes[j, 1], axes[j, 2], c[0] - origins[j, 0],
                        c[1] - origins[j, 1], c[2] - origins[j, 2], t1)
            Jc[0, j] = t1[0]
            Jc[1, j] = t1[1]
            Jc[2, j] = t1[2]
        for r in range(3):
            for s in range(3):
                Iw[r, s] = R[k, r, 0] * inertia[k, 0] * R[k, s, 0] \
                    + R[k, r, 1] * inertia[k, 1] * R[k, s, 1] \
                    + R[k, r, 2] * inertia[k, 2] * R[k, s, 2]
        m = mass[k]
        for a in range(nk):
            for r in range(3):
                Iwa[r] = Iw[r, 0] * axes[a, 0] + Iw[r, 1] * axes[a, 1] + Iw[r, 2] * axes[a, 2]
            for bb in range(a, nk):
                val = m * (Jc[0, a] * Jc[0, bb] + Jc[1, a] * Jc[1, bb] + Jc[2, a] * Jc[2, bb]) \
                    + (axes[bb, 0] * Iwa[0] + axes[bb, 1] * Iwa[1] + axes[bb, 2] * Iwa[2])
                M[a, bb] += val
                if bb != a:
                    M[bb, a] += val
        for r in range(3):
            v[r] = 0.0
            Vcum[r] = 0.0
            a_c[r] = 0.0
            alpha[r] = 0.0
        for j in range(nk):
            for r in range(3):
                v[r] += Jc[r, j] * qd[j]
        for r in range(3):
            w[r] = Om[nk - 1, r]
        for r in range(3):
            Iww[r] = Iw[r, 0] * w[0] + Iw[r, 1] * w[1] + Iw[r, 2] * w[2]
        for i in range(nk):
            for r in range(3):
                Vcum[r] += Jc[r, i] * qd[i]
            _cross_into(axes[i, 0], axes[i, 1], axes[i, 2], v[0] - Vcum[0], v[1] - Vcum[1],
                        v[2] - Vcum[2], t1)
            _cross_into(Om[i, 0], Om[i, 1], Om[i, 2], Jc[0, i], Jc[1, i], Jc[2, i], t2)
            for r in range(3):
                dv[r] = t1[r] + t2[r]
            _cross_into(axes[i, 0], axes[i, 1], axes[i, 2], w[0] - Om[i, 0], w[1] - Om[i, 1],
                        w[2] - Om[i, 2], dw)
            for r in range(3):
                a_c[r] += dv[r] * qd[i]
                alpha[r] += dw[r] * qd[i]
        _cross_into(w[0], w[1], w[2], Iww[0], Iww[1], Iww[2], t1)
        for r in range(3):
            tw[r] = (Iw[r, 0] * alpha[0] + Iw[r, 1] * alpha[1] + Iw[r, 2] * alpha[2]) + t1[r]
        for j in range(nk):
            h[j] += m * (Jc[0, j] * a_c[0] + Jc[1, j] * a_c[1] + Jc[2, j] * a_c[2]) \
                + (axes[j, 0] * tw[0] + axes[j, 1] * tw[1] + axes[j, 2] * tw[2])
    for s in range(sp_pair.shape[0]):
        if sp_c[s] == 0.0:
            continue
        t = sp_pair[s]
        _body_point(R, o, t, sp_a[s], pa)
        _body_point(R, o, t + 1, sp_b[s], pb)
        for r in range(3):
            t2[r] = pb[r] - pa[r]
        L = np.sqrt(t2[0] * t2[0] + t2[1] * t2[1] + t2[2] * t2[2])
        for r in range(3):
            u[r] = t2[r] / L
        ddot = 0.0 * qd[0]
        for jj in range(5):
            j = 5 * t + jj
            _cross_into(axes[j, 0], axes[j, 1], axes[j, 2], pb[0] - origins[j, 0],
                        pb[1] - origins[j, 1], pb[2] - origins[j, 2], t1)
            g[jj] = u[0] * t1[0] + u[1] * t1[1] + u[2] * t1[2]
            ddot += g[jj] * qd[j]
        for jj in range(5):
            D[5 * t + jj] += sp_c[s] * ddot * g[jj]
    for j in range(n):
        Mqd = 0.0 * qd[0]
        for i in range(n):
            Mqd += M[j, i] * qd[i]
        D[j] += jd[j] * qd[j] + cm * Mqd
    # static terms (static_terms)
    _static_into(q, R, o, axes, origins, lengths, cent, mass, gravity, sp_pair, sp_a, sp_b,
                 sp_k, sp_d0, kq, qrest, area, work[n:n + 5], dVdq, b)


@njit(cache=True, nogil=True)
def inverse_dynamics_batch(Q, V, A, P, lengths, cent, mass, inertia, gravity, sp_pair, sp_a,
                           sp_b, sp_k, sp_c, sp_d0, kq, qrest, jd, cm, area, tau, p):
    """Generalized torque and momentum along a trajectory, full model (MODEL.md 4, 6).

    tau = M(q) a + h(q, v) + dV/dq(q) - P b(q) + D(q, v), i.e. tau = M qdd - Theta with
    Theta = -h - dV/dq + P b - D, and p = M(q) v. The terms are those of
    :func:`dynamic_terms` and :func:`static_terms`, bit for bit, computed without
    allocating per sample. Each row is computed on its own (rows may be split over
    threads: the GIL is released).

    Parameters
    ----------
    Q, V, A : (T, n) coordinates, velocities and accelerations; P : (T,) Pa
    tau, p : (T, n)
        Filled with the torque and the momentum.
    """
    T, n = Q.shape
    N = lengths.shape[0] + 1
    R = np.empty((N, 3, 3))
    o = np.empty((N, 3))
    axes = np.empty((n, 3))
    origins = np.empty((n, 3))
    work = np.zeros((n + 16, 3))
    Jc = np.empty((3, n))
    Iw = np.empty((3, 3))
    g = np.empty(5)
    M = np.empty((n, n))
    h = np.empty(n)
    D = np.empty(n)
    dVdq = np.empty(n)
    b = np.empty(n)
    for k in range(T):
        q = np.ascontiguousarray(Q[k])
        chain_into(q, lengths, R, o, axes, origins)
        _terms_into(q, V[k], R, o, axes, origins, lengths, cent, mass, inertia, gravity,
                    sp_pair, sp_a, sp_b, sp_k, sp_c, sp_d0, kq, qrest, jd, cm, area, work, Jc,
                    Iw, g, M, h, D, dVdq, b)
        for i in range(n):
            acc = 0.0
            mom = 0.0
            for j in range(n):
                acc += M[i, j] * A[k, j]
                mom += M[i, j] * V[k, j]
            tau[k, i] = acc + h[i] + dVdq[i] - P[k] * b[i] + D[i]
            p[k, i] = mom


@njit(cache=True, nogil=True)
def static_batch(Q, P, lengths, cent, mass, gravity, sp_pair, sp_a, sp_b, sp_k, sp_d0, kq,
                 qrest, area, out):
    """Compute the static torque dV/dq(q) - P b(q) along a trajectory (MODEL.md 5).

    Parameters
    ----------
    Q : (T, n) coordinates; P : (T,) Pa
    out : (T, n)
        Filled with the torque, row by row (the GIL is released).
    """
    T, n = Q.shape
    N = lengths.shape[0] + 1
    R = np.empty((N, 3, 3))
    o = np.empty((N, 3))
    axes = np.empty((n, 3))
    origins = np.empty((n, 3))
    sw = np.zeros((5, 3))
    dVdq = np.empty(n)
    b = np.empty(n)
    for k in range(T):
        q = np.ascontiguousarray(Q[k])
        chain_into(q, lengths, R, o, axes, origins)
        _static_into(q, R, o, axes, origins, lengths, cent, mass, gravity, sp_pair, sp_a,
                     sp_b, sp_k, sp_d0, kq, qrest, area, sw, dVdq, b)
        for i in range(n):
            out[k, i] = dVdq[i] - P[k] * b[i]


@njit(cache=True, nogil=True)
def markers_batch(Q, lengths, discs, local, out):
    """Fill ``out`` (T, P, 3) with the marker positions along a trajectory, NaN for NaN rows.

    The positions of :func:`points`, bit for bit, without allocating per sample; each
    row on its own (the GIL is released).
    """
    T = Q.shape[0]
    n = 5 * lengths.shape[0]
    P = discs.shape[0]
    R = np.empty((lengths.shape[0] + 1, 3, 3))
    o = np.empty((lengths.shape[0] + 1, 3))
    axes = np.empty((n, 3))
    origins = np.empty((n, 3))
    x = np.empty(3 * P)
    J = np.empty((0, n))
    for k in range(T):
        if np.all(np.isfinite(Q[k])):
            chain_into(np.ascontiguousarray(Q[k]), lengths, R, o, axes, origins)
            points_into(R, o, axes, origins, discs, local, x, J, False)
            for a in range(P):
                for r in range(3):
                    out[k, a, r] = x[3 * a + r]
        else:
            out[k] = np.nan


#: the kernels :mod:`softobs.model.dynamics` and :mod:`softobs.calibrate` call, compiled
#: ahead of time (:mod:`softobs.compiled`), with the argument types they pass
_F1, _F2, _F3, _I1 = "f8[::1]", "f8[:, ::1]", "f8[:, :, ::1]", "i8[::1]"
_STATIC = (_F1, _F1, _F2, _F1, _F1, _I1, _F2, _F2, _F1, _F1, _F1, _F1, "f8")
AOT = Library(__name__, {
    "chain": (_F1, _F1),
    "points": (_F1, _F1, _I1, _F2),
    "potential": _STATIC[:-1],
    "static_terms": _STATIC,
    "static_jacobians": _STATIC,
    "dynamic_terms": (_F1, _F1, _F1, _F2, _F1, _F2, _I1, _F2, _F2, _F1, _F1, "f8"),
    "inverse_dynamics_batch": (_F2, _F2, _F2, _F1, _F1, _F2, _F1, _F2, _F1, _I1, _F2, _F2,
                               _F1, _F1, _F1, _F1, _F1, _F1, "f8", "f8", _F2 + "!",
                               _F2 + "!"),
    "static_batch": (_F2, _F1, _F1, _F2, _F1, _F1, _I1, _F2, _F2, _F1, _F1, _F1, _F1, "f8",
                     _F2 + "!"),
    "markers_batch": (_F2, _F1, _I1, _F2, _F3 + "!"),
})
