"""The disc-thread model: a thin class over the robot's arrays (MODEL.md 1-4).

:class:`Model` holds immutable, checked arrays (the robot in SI units) and calls the
compiled kernels of :mod:`softobs.model.kernels`. It knows nothing of YAML:
:meth:`Model.from_config` is the one bridge from a parsed
:class:`softobs.config.parse.RobotConfig`.

Equations of motion in momentum form (eq. 3, sign of MODEL.md 4)::

    p    = M(q) qdot
    pdot = dL/dq(q, qdot) + P b(q) + tau_c - D(q, qdot)
    dL/dq = dT/dq - dV/dq,   dT/dq = 1/2 qdot^T (dM/dq) qdot

tau_c is the generalized contact torque acting ON the robot and enters with a plus
sign, as the paper's observer (7) and proof (9) need (its eq. 3 writes -F_c).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from softobs.config.parse import coord_names
from softobs.errors import ComputationError
from softobs.model import kernels
from softobs.parallel import split_rows


def rim_point(radius: float, theta_deg: float, height: float = 0.0) -> np.ndarray:
    """Disc-frame point on the rim at ``theta_deg`` from the thread point (MODEL.md 2).

    rho(theta) = (r sin theta, r (1 - cos theta), h); theta = 0 is O_i, 180 the far side.
    """
    th = np.deg2rad(theta_deg)
    return np.array([radius * np.sin(th), radius * (1.0 - np.cos(th)), height])


def _frozen(value, dtype=float) -> np.ndarray:
    """Return a read-only C-contiguous copy of ``value`` (the model's own arrays' type)."""
    arr = np.array(value, dtype=dtype, order="C", copy=True)
    arr.setflags(write=False)
    return arr


def _as(name: str, value, shape: tuple, dtype=float) -> np.ndarray:
    """Normalise one array once and check its shape (python-control's ``_ssmatrix``)."""
    arr = np.array(value, dtype=dtype, copy=True)
    if arr.shape != shape:
        raise ValueError(f"Model.{name}: expected shape {shape}, got {arr.shape}")
    if dtype is float and not np.all(np.isfinite(arr)):
        raise ValueError(f"Model.{name}: must be finite")
    arr.setflags(write=False)
    return arr


class Terms(NamedTuple):
    """Everything the equations of motion need at one state (shapes for n coords)."""

    M: np.ndarray      # (n, n) mass matrix
    dTdq: np.ndarray   # (n,) 1/2 qd^T dM/dq qd
    h: np.ndarray      # (n,) velocity-form bias, Mdot qd - dT/dq
    dVdq: np.ndarray   # (n,) potential gradient
    b: np.ndarray      # (n,) pressure vector, Q = P b (N m / Pa)
    D: np.ndarray      # (n,) damping force (enters as -D)

    @property
    def dLdq(self) -> np.ndarray:
        """dL/dq = dT/dq - dV/dq, (n,)."""
        return self.dTdq - self.dVdq


@dataclass(frozen=True, eq=False)
class Model:
    """The disc-thread robot as arrays (SI units). Discs are 0-based here (0 = root).

    Parameters
    ----------
    lengths : (nt,) thread lengths, m
    radius : (N,) disc radii, m
    mass : (N,) disc masses, kg (the root's is ignored)
    inertia : (N, 3) principal inertias about the centroid in the disc frame, kg m^2
    gravity : (3,) m/s^2 in the root frame
    spring_pair : (S,) int, the thread (pair of discs t, t+1) of each wall spring
    spring_a, spring_b : (S, 3) spring ends in the frames of discs t and t+1, m
    spring_k, spring_c : (S,) stiffness N/m and damping N s/m
    spring_rest : (S,) rest lengths, m; NaN = the length in the rest pose
    joint_stiffness, joint_damping : (n,) N m/rad and N m s/rad
    rest : (n,) rest configuration q_rest, rad
    mass_damping : float, c_M in 1/s
    pressure_area : float, m^2
    marker_disc : (n_markers,) int; marker_local : (n_markers, 3) m
    marker_names : tuple of str
    name : str
    """

    lengths: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    gravity: np.ndarray
    spring_pair: np.ndarray
    spring_a: np.ndarray
    spring_b: np.ndarray
    spring_k: np.ndarray
    spring_c: np.ndarray
    spring_rest: np.ndarray
    joint_stiffness: np.ndarray
    joint_damping: np.ndarray
    rest: np.ndarray
    mass_damping: float
    pressure_area: float
    marker_disc: np.ndarray
    marker_local: np.ndarray
    marker_names: tuple
    name: str = "robot"

    def __post_init__(self):
        """Check every array's shape and value, and freeze it."""
        nt = np.size(self.lengths)
        if nt < 1:
            raise ValueError("Model.lengths: need at least one thread")
        N, n = nt + 1, 5 * nt
        S = np.size(self.spring_pair)
        nm = np.size(self.marker_disc)
        set_ = object.__setattr__
        set_(self, "lengths", _as("lengths", self.lengths, (nt,)))
        set_(self, "radius", _as("radius", self.radius, (N,)))
        set_(self, "mass", _as("mass", self.mass, (N,)))
        set_(self, "inertia", _as("inertia", self.inertia, (N, 3)))
        set_(self, "gravity", _as("gravity", self.gravity, (3,)))
        set_(self, "spring_pair", _as("spring_pair", self.spring_pair, (S,), np.int64))
        set_(self, "spring_a", _as("spring_a", np.reshape(self.spring_a, (S, 3)), (S, 3)))
        set_(self, "spring_b", _as("spring_b", np.reshape(self.spring_b, (S, 3)), (S, 3)))
        set_(self, "spring_k", _as("spring_k", self.spring_k, (S,)))
        set_(self, "spring_c", _as("spring_c", self.spring_c, (S,)))
        set_(self, "joint_stiffness", _as("joint_stiffness", self.joint_stiffness, (n,)))
        set_(self, "joint_damping", _as("joint_damping", self.joint_damping, (n,)))
        set_(self, "rest", _as("rest", self.rest, (n,)))
        set_(self, "marker_disc", _as("marker_disc", self.marker_disc, (nm,), np.int64))
        set_(self, "marker_local", _as("marker_local", np.reshape(self.marker_local, (nm, 3)),
                                       (nm, 3)))
        set_(self, "marker_names", tuple(str(m) for m in self.marker_names))
        set_(self, "mass_damping", float(self.mass_damping))
        set_(self, "pressure_area", float(self.pressure_area))
        if len(self.marker_names) != nm:
            raise ValueError(f"Model.marker_names: expected {nm} names")
        if np.any((self.spring_pair < 0) | (self.spring_pair >= nt)):
            raise ValueError(f"Model.spring_pair: thread indices must be in 0..{nt - 1}")
        if np.any((self.marker_disc < 0) | (self.marker_disc >= N)):
            raise ValueError(f"Model.marker_disc: disc indices must be in 0..{N - 1}")
        # rest lengths: NaN means "the length in the rest pose" (MODEL.md 3)
        rest_len = np.array(self.spring_rest, dtype=float).reshape(S)
        if np.any(np.isnan(rest_len)):
            q = self._q(self.rest)
            ends = _frozen(self.spring_pair + 1, np.int64)
            xa, _ = kernels.AOT.points(q, self.lengths, self.spring_pair, self.spring_a)
            xb, _ = kernels.AOT.points(q, self.lengths, ends, self.spring_b)
            d0 = np.linalg.norm(xb - xa, axis=1)
            rest_len = np.where(np.isnan(rest_len), d0, rest_len)
        set_(self, "spring_rest", _as("spring_rest", rest_len, (S,)))
        centroid = np.zeros((N, 3))
        centroid[:, 1] = self.radius
        centroid.setflags(write=False)
        set_(self, "centroid", centroid)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(cls, cfg) -> Model:
        """Build the arrays from a :class:`softobs.config.parse.RobotConfig`."""
        radius = [d.radius for d in cfg.discs]
        pair, a, b, k, c, rest = [], [], [], [], [], []
        for t, springs in enumerate(cfg.springs):
            for s in springs:
                pair.append(t)
                a.append(rim_point(radius[t], s.origin_deg))
                b.append(rim_point(radius[t + 1], s.insertion_deg))
                k.append(s.stiffness)
                c.append(s.damping)
                rest.append(np.nan if s.rest_length is None else s.rest_length)
        area = cfg.effective_pressure_area
        return cls(
            lengths=cfg.lengths, radius=radius, mass=[d.mass for d in cfg.discs],
            inertia=[d.inertia for d in cfg.discs], gravity=cfg.gravity,
            spring_pair=np.array(pair, dtype=np.int64), spring_a=np.reshape(a, (-1, 3)),
            spring_b=np.reshape(b, (-1, 3)), spring_k=k, spring_c=c, spring_rest=rest,
            joint_stiffness=cfg.joint_stiffness, joint_damping=cfg.joint_damping,
            rest=cfg.rest, mass_damping=cfg.mass_damping, pressure_area=area,
            marker_disc=np.array([m.disc - 1 for m in cfg.markers], dtype=np.int64),
            marker_local=np.reshape([m.position for m in cfg.markers], (-1, 3)),
            marker_names=tuple(m.name for m in cfg.markers), name=cfg.name,
        )

    # ------------------------------------------------------------------ sizes
    @property
    def n_discs(self) -> int:
        """Number of discs N."""
        return self.lengths.shape[0] + 1

    @property
    def n_threads(self) -> int:
        """Number of threads N - 1."""
        return self.lengths.shape[0]

    @property
    def n(self) -> int:
        """Number of generalized coordinates, 5 (N - 1)."""
        return 5 * self.lengths.shape[0]

    @property
    def n_markers(self) -> int:
        """Number of markers."""
        return self.marker_disc.shape[0]

    @property
    def coord_names(self) -> tuple[str, ...]:
        """Coordinate names, ``alpha1 beta1 gamma1 psi1 phi1 alpha2 ...``."""
        return coord_names(self.n_threads)

    # ------------------------------------------------------------------ kinematics
    def _q(self, q, name="q") -> np.ndarray:
        """Check q's shape; a contiguous, writeable float (or complex) array for the kernels.

        Writeable always: a read-only array is another type for numba, whose kernels would
        then be loaded twice.
        """
        q = np.asarray(q)
        if q.shape != (self.n,):
            raise ValueError(f"Model: {name} must have shape ({self.n},), got {q.shape}")
        if not np.iscomplexobj(q):
            q = q.astype(float, copy=False)
        q = np.ascontiguousarray(q)
        return q if q.flags.writeable else q.copy()

    def frames(self, q):
        """Disc frames at q: R (N, 3, 3), o (N, 3) (MODEL.md 1)."""
        R, o, _, _ = kernels.AOT.chain(self._q(q), self.lengths)
        return R, o

    def joint_axes(self, q):
        """Joint axes (n, 3) and points on them (n, 3), world frame."""
        _, _, axes, origins = kernels.AOT.chain(self._q(q), self.lengths)
        return axes, origins

    def points(self, q, discs, local):
        """World positions (P, 3) and Jacobians (P, 3, n) of points fixed on discs.

        ``discs`` (P,) are 0-based disc indices, ``local`` (P, 3) disc-frame coordinates.
        """
        discs = _frozen(np.atleast_1d(discs), np.int64)      # read-only, as the model's own
        local = _frozen(np.reshape(local, (-1, 3)))
        if discs.shape[0] != local.shape[0]:
            raise ValueError("Model.points: discs and local must have the same length")
        return kernels.AOT.points(self._q(q), self.lengths, discs, local)

    def centroids(self, q) -> np.ndarray:
        """Disc centroids c_i in the world frame, (N, 3)."""
        x, _ = self.points(q, np.arange(self.n_discs), self.centroid)
        return x

    def markers(self, q) -> np.ndarray:
        """Marker positions stacked m1_x, m1_y, m1_z, m2_x, ... (3 n_markers,)."""
        x, _ = kernels.AOT.points(self._q(q), self.lengths, self.marker_disc, self.marker_local)
        return x.reshape(-1)

    def marker_jacobian(self, q):
        """Marker positions (3 n_markers,) and their Jacobian C1 (3 n_markers, n)."""
        x, J = kernels.AOT.points(self._q(q), self.lengths, self.marker_disc, self.marker_local)
        return x.reshape(-1), J.reshape(-1, self.n)

    def tip_normal(self, q) -> np.ndarray:
        """Return the z axis of the last disc (the end cap) in the world frame, (3,)."""
        R, _ = self.frames(q)
        return R[-1, :, 2].copy()

    def tip_angle_deg(self, q) -> float:
        """Angle between the tip normal z_N and the root normal z_1, degrees."""
        return float(np.degrees(np.arccos(np.clip(self.tip_normal(q)[2], -1.0, 1.0))))

    # ------------------------------------------------------------------ energy
    def _static_args(self):
        return (self.lengths, self.centroid, self.mass, self.gravity, self.spring_pair,
                self.spring_a, self.spring_b, self.spring_k, self.spring_rest,
                self.joint_stiffness, self.rest)

    def potential(self, q) -> float:
        """Potential energy V(q), J (gravity + wall springs + joint stiffness)."""
        return kernels.AOT.potential(self._q(q), *self._static_args())

    def kinetic(self, q, qd) -> float:
        """Kinetic energy T = 1/2 qd^T M qd, J."""
        qd = self._q(qd, "qd")
        return 0.5 * float(qd @ self.mass_matrix(q) @ qd)

    def static(self, q):
        """dV/dq (n,) and the pressure vector b (n,) at q."""
        return kernels.AOT.static_terms(self._q(q), *self._static_args(), self.pressure_area)

    def grad_potential(self, q) -> np.ndarray:
        """dV/dq, (n,) N m."""
        return self.static(q)[0]

    def pressure_vector(self, q) -> np.ndarray:
        """b(q) = A J_cN^T z_N, (n,) N m/Pa; Q(q, P) = P b(q) (MODEL.md 3)."""
        return self.static(q)[1]

    # ------------------------------------------------------------------ dynamics
    def _dynamic(self, q, qd):
        return kernels.AOT.dynamic_terms(
            self._q(q), self._q(qd, "qd"), self.lengths, self.centroid, self.mass,
            self.inertia, self.spring_pair, self.spring_a, self.spring_b, self.spring_c,
            self.joint_damping, self.mass_damping)

    def mass_matrix(self, q) -> np.ndarray:
        """M(q), (n, n), symmetric positive definite away from beta = 0."""
        return self._dynamic(q, np.zeros(self.n))[0]

    def terms(self, q, qd) -> Terms:
        """All the terms of the equations of motion at (q, qd), one kernel pass each."""
        M, dTdq, h, D = self._dynamic(q, qd)
        dVdq, b = self.static(q)
        return Terms(M, dTdq, h, dVdq, b, D)

    def dLdq(self, q, qd) -> np.ndarray:
        """dL/dq = 1/2 qd^T dM/dq qd - dV/dq, (n,)."""
        return self.terms(q, qd).dLdq

    def generalized_force(self, q, qd, pressure, tau=None, terms=None) -> np.ndarray:
        """Return pdot = dL/dq + P b + tau_c - D, (n,) (eq. 3, MODEL.md 4)."""
        t = self.terms(q, qd) if terms is None else terms
        f = t.dLdq + pressure * t.b - t.D
        return f if tau is None else f + tau

    def forward_dynamics(self, q, qd, pressure, tau=None) -> np.ndarray:
        """Return qdd from M qdd = -dV/dq + P b + tau_c - D - h, (n,)."""
        t = self.terms(q, qd)
        rhs = -t.dVdq + pressure * t.b - t.D - t.h
        if tau is not None:
            rhs = rhs + tau
        return np.linalg.solve(t.M, rhs)

    def contact_torque(self, q, disc, local, force) -> np.ndarray:
        """tau_c = J_point^T f for a world-frame force (3,) at a point on a disc, (n,).

        ``disc`` is 0-based; ``local`` (3,) in that disc's frame (MODEL.md 3).
        """
        _, J = self.points(q, [disc], np.reshape(local, (1, 3)))
        return J[0].T @ np.asarray(force, dtype=float)

    # ------------------------------------------------------------------ statics
    def residual(self, q, pressure) -> np.ndarray:
        """Return the static residual r(q) = -dV/dq + P b(q), (n,) (MODEL.md 5)."""
        dVdq, b = self.static(q)
        return -dVdq + pressure * b

    def static_jacobians(self, q):
        """Exact d(dV/dq)/dq (n, n) and db/dq (n, n) by complex step.

        The kernels are generic in dtype, so dV/dq(q + i h e_j) gives column j to
        round-off with h = 1e-30 (no subtractive cancellation); compiled, in one call.
        """
        return kernels.AOT.static_jacobians(self._q(q), *self._static_args(), self.pressure_area)

    def stiffness(self, q, pressure) -> np.ndarray:
        """K = -dr/dq = d2V/dq2 - P db/dq, (n, n); not symmetric (follower force)."""
        H, B = self.static_jacobians(q)
        return H - pressure * B

    def check_mass_matrix(self, M, where: str) -> None:
        """Raise ComputationError unless M is symmetric positive definite."""
        try:
            np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            w = np.linalg.eigvalsh(0.5 * (M + M.T))
            raise ComputationError(
                f"{where}: the mass matrix is not positive definite (smallest eigenvalue "
                f"{w[0]:.3g}); a beta angle is probably at 0, where alpha and gamma turn "
                f"about one axis (MODEL.md 1)") from None

    # ------------------------------------------------------------------ batches
    # every sample on its own: the rows are split over threads (softobs.parallel), with
    # the bits of one call over all rows
    def inverse_dynamics(self, Q, V, A, P, out=None):
        """Return tau (T, n) and p (T, n) on a trajectory: tau = M(q) qdd - Theta(q, qd, P).

        ``out``: optional (tau, p), C-contiguous float64 (T, n) arrays to fill.
        """
        Q, V, A = (np.ascontiguousarray(x, dtype=float) for x in (Q, V, A))
        P = np.ascontiguousarray(P, dtype=float)
        if out is None:
            tau, p = np.empty(Q.shape), np.empty(Q.shape)
        else:
            tau, p = out
            for name, x in (("tau", tau), ("p", p)):
                if (not isinstance(x, np.ndarray) or x.shape != Q.shape
                        or x.dtype != np.float64 or not x.flags.c_contiguous):
                    raise ValueError(f"Model.inverse_dynamics: out {name} must be a "
                                     f"C-contiguous float64 array of shape {Q.shape}")
        split_rows(len(Q), lambda a, b: kernels.AOT.inverse_dynamics_batch(
            Q[a:b], V[a:b], A[a:b], P[a:b], self.lengths, self.centroid,
            self.mass, self.inertia, self.gravity, self.spring_pair, self.spring_a,
            self.spring_b, self.spring_k, self.spring_c, self.spring_rest,
            self.joint_stiffness, self.rest, self.joint_damping, self.mass_damping,
            self.pressure_area, tau[a:b], p[a:b]))
        return tau, p

    def momentum(self, Q, V) -> np.ndarray:
        """Return the momentum p = M(q) v along a trajectory.

        The p of :meth:`inverse_dynamics`, bit for bit (its kernel, which computes each
        row's p from q and v alone): for a caller that did not keep it (a long log's
        memory).

        Parameters
        ----------
        Q, V : (T, n) array_like
            Coordinates (rad) and their rates (rad/s).

        Returns
        -------
        (T, n) ndarray
            p, in kg m^2/s (the units of M qdot).
        """
        Q = np.ascontiguousarray(Q, dtype=float)
        return self.inverse_dynamics(Q, V, np.zeros(Q.shape), np.zeros(len(Q)))[1]

    def static_batch(self, Q, P) -> np.ndarray:
        """Compute the static torques dV/dq(q) - P b(q), (T, n), along a trajectory.

        For Q (T, n) and pressures P (T,) Pa: the inverse dynamics at rest, without its
        mass-matrix cost.
        """
        Q, P = np.ascontiguousarray(Q, dtype=float), np.ascontiguousarray(P, dtype=float)
        out, args = np.empty(Q.shape), self._static_args()
        split_rows(len(Q), lambda a, b: kernels.AOT.static_batch(
            Q[a:b], P[a:b], *args, self.pressure_area, out[a:b]))
        return out

    def markers_batch(self, Q) -> np.ndarray:
        """Marker positions (T, n_markers, 3) for coordinates Q (T, n); NaN rows stay NaN."""
        Q = np.ascontiguousarray(Q, dtype=float)
        out = np.empty((len(Q), len(self.marker_disc), 3))
        split_rows(len(Q), lambda a, b: kernels.AOT.markers_batch(
            Q[a:b], self.lengths, self.marker_disc, self.marker_local, out[a:b]))
        return out
