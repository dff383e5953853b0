"""Operating-point tables of the switched LPV system (eqs. 4-5, MODEL.md 5).

At every operating pressure P_j the equilibrium q_j and the matrices around it:
M_j, dLdq_j = -dV/dq(q_j), Q_j = P_j b(q_j), b_j, K_j = -dr/dq(q_j), the damping
matrix D_j = dD/dqdot (D is linear in qdot), the marker Jacobian C1_j and the marker
positions y_j. Saved as an ``.npz`` without pickles, written byte-for-byte
deterministically (fixed zip time stamps, sorted keys).
"""

from __future__ import annotations

import io
import math
import os
import zipfile
from dataclasses import dataclass, fields

import numpy as np

from softobs import __version__, limits
from softobs.atomic import atomic_write_bytes
from softobs.errors import ComputationError, DataError, LimitError
from softobs.model.dynamics import Model, rim_point
from softobs.model.statics import continuation
from softobs.units import PSI

#: condition number of C1 above which an operating point is refused
MAX_COND_C1 = 1e6


@dataclass(frozen=True, eq=False)
class OperatingTables:
    """The switched LPV system's data; K operating points, n coordinates, m = 3 markers.

    Array keys and shapes are those of FORMATS.md (SI units), plus ``D`` (K, n, n),
    ``residual`` (K,), ``tip`` (K, 3), ``tip_angle`` (K,) deg, ``cond_M``, ``cond_C1``,
    ``smin_C1``, ``f_min``, ``f_max`` (K,) Hz.
    """

    pressures: np.ndarray
    coords: np.ndarray
    marker_names: np.ndarray
    q: np.ndarray
    M: np.ndarray
    dLdq: np.ndarray
    Q: np.ndarray
    b: np.ndarray
    K: np.ndarray
    D: np.ndarray
    C1: np.ndarray
    y: np.ndarray
    residual: np.ndarray
    tip: np.ndarray
    tip_angle: np.ndarray
    cond_M: np.ndarray
    cond_C1: np.ndarray
    smin_C1: np.ndarray
    f_min: np.ndarray
    f_max: np.ndarray
    robot_yaml: str = ""
    observer_yaml: str = ""
    softobs_version: str = __version__

    @property
    def n_points(self) -> int:
        """Number of operating points K."""
        return self.pressures.shape[0]

    @property
    def n(self) -> int:
        """Number of generalized coordinates n."""
        return self.q.shape[1]

    @property
    def Theta(self) -> np.ndarray:
        """Frozen model terms dLdq_j + Q_j, (K, n) (eq. 5)."""
        return self.dLdq + self.Q

    # ----------------------------------------------------------------- file I/O
    def to_bytes(self) -> bytes:
        """Return the ``.npz`` bytes, identical for identical tables."""
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(fields(self), key=lambda f: f.name):
                value = getattr(self, f.name)
                arr = np.asarray(value) if not isinstance(value, str) else np.array(value)
                info = zipfile.ZipInfo(f.name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                data = io.BytesIO()
                np.lib.format.write_array(data, np.require(arr, requirements='C'),
                                         allow_pickle=False)   # keeps 0-d strings 0-d
                zf.writestr(info, data.getvalue())
        return buf.getvalue()

    def save(self, path) -> None:
        """Write the tables to ``path`` atomically."""
        atomic_write_bytes(path, self.to_bytes())

    @classmethod
    def load(cls, path) -> OperatingTables:
        """Read tables written by :meth:`save`; DataError for anything else.

        Only the known arrays are read, each bounded in size before it is loaded
        (``SOFTOBS_MAX_TABLE_MB``; a text member by ``SOFTOBS_MAX_CONFIG_MB``), and the
        tables are checked before use (:func:`validate_tables`): dtypes, shapes, finite
        values, positive-definite M, a C1 of full rank.
        """
        names = [f.name for f in fields(cls)]
        data = _read_npz(path, names)
        missing = [k for k in names if k not in data]
        if len(missing) == len(names):     # an .npz of something else altogether
            raise DataError(f"{path}: not a softobs tables file (an .npz archive without "
                            f"any of the tables' arrays); {_GIVE}")
        if missing:
            raise DataError(f"{path}: tables file lacks {', '.join(missing)}; it was written "
                            f"by another softobs version (rerun 'softobs precompute')")
        kw = {}
        for k in names:
            v = data[k]
            if k in _TEXT_KEYS:
                if v.dtype.kind != "U" or v.ndim != 0:
                    raise DataError(f"{path}: key '{k}' is not a text (dtype {v.dtype}, shape "
                                    f"{v.shape}); {_RERUN}")
                v = str(v[()])
            elif k in _NAME_KEYS:
                if v.dtype.kind != "U" or v.ndim != 1:
                    raise DataError(f"{path}: key '{k}' is not a list of names (dtype "
                                    f"{v.dtype}, shape {v.shape}); {_RERUN}")
            elif v.dtype.kind not in "fiu" or v.dtype.kind == "b":
                raise DataError(f"{path}: key '{k}' holds {v.dtype} values, expected numbers; "
                                f"{_RERUN}")
            else:
                v = v.astype(float)
            kw[k] = v
        if kw["q"].ndim != 2:
            raise DataError(f"{path}: key 'q' has shape {kw['q'].shape}, expected (K, n); "
                            f"{_RERUN}")
        t = cls(**kw)
        Kp, n = t.q.shape
        expected = {"pressures": (Kp,), "M": (Kp, n, n), "K": (Kp, n, n), "D": (Kp, n, n),
                    "dLdq": (Kp, n), "Q": (Kp, n), "b": (Kp, n), "coords": (n,),
                    "C1": (Kp, 3 * len(t.marker_names), n), "y": (Kp, 3 * len(t.marker_names))}
        for k, shape in expected.items():
            if getattr(t, k).shape != shape:
                raise DataError(f"{path}: key '{k}' has shape {getattr(t, k).shape}, "
                                f"expected {shape}")
        validate_tables(t, str(path))
        return t

    def summary_rows(self) -> list[dict]:
        """One dict per operating point for the printed summary table."""
        return [dict(point=j + 1, psi=self.pressures[j] / PSI, residual=self.residual[j],
                     tip_x=self.tip[j, 0], tip_y=self.tip[j, 1], tip_z=self.tip[j, 2],
                     tip_angle=self.tip_angle[j], cond_M=self.cond_M[j],
                     cond_C1=self.cond_C1[j], smin_C1=self.smin_C1[j],
                     f_min=self.f_min[j], f_max=self.f_max[j])
                for j in range(self.n_points)]


_TEXT_KEYS = ("robot_yaml", "observer_yaml", "softobs_version")
_NAME_KEYS = ("coords", "marker_names")
_RERUN = "the file is damaged or not softobs's; rerun 'softobs precompute'"
#: the fix for a file that is not tables at all (never its own path as precompute's -o:
#: that would overwrite it)
_GIVE = "give the tables' path, or make tables with 'softobs precompute -o build/tables.npz'"
#: the arrays whose every value must be finite
_FINITE_KEYS = ("pressures", "q", "M", "dLdq", "Q", "b", "K", "D", "C1", "y")


#: arrays of angles (rad) and positions (m): beyond MAX_ABS_POSITION they are damage
_POSITION_KEYS = ("q", "y", "tip")
MAX_ABS_POSITION = 1.0e3


def _read_npz(path, names) -> dict[str, np.ndarray]:
    """Read the members `names` of an ``.npz`` (no pickles), each bounded before it is read."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise DataError(f"{path}: tables file not found; make one with "
                        f"'softobs precompute -o {path}'")
    if os.path.isdir(path):
        raise DataError(f"{path}: is a folder, not a tables file; {_GIVE}")
    if not os.path.isfile(path) or not zipfile.is_zipfile(path):
        raise DataError(f"{path}: not a softobs tables file (not an .npz archive); {_GIVE}")
    cap_array = limits.value("table_bytes")
    cap_text = limits.value("config_bytes")
    out = {}
    try:
        with zipfile.ZipFile(path) as zf:
            members = {i.filename: i for i in zf.infolist()}
            for k in names:
                info = members.get(k + ".npy")
                if info is None:
                    continue
                cap, lim = (cap_text, "config_bytes") if k in _TEXT_KEYS else \
                    (cap_array, "table_bytes")
                if info.file_size > cap + 1024:          # + the .npy header
                    raise LimitError(limits.message(lim, f"{path}: member '{k}'",
                                                    info.file_size))
                with zf.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) \
                        else np.lib.format.read_array_header_2_0
                    shape, _, dtype = read_header(fh)
                    if dtype.hasobject:
                        raise DataError(f"{path}: key '{k}' holds Python objects (pickles "
                                        f"are never loaded); {_RERUN}")
                    nbytes = math.prod(shape) * dtype.itemsize
                    if nbytes > cap:
                        raise LimitError(limits.message(lim, f"{path}: member '{k}'", nbytes))
                with zf.open(info) as fh:
                    out[k] = np.lib.format.read_array(fh, allow_pickle=False)
    except (DataError, LimitError):
        raise
    except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError, EOFError ...
        raise DataError(f"{path}: not a softobs tables file ({exc}); {_GIVE}") from None
    return out


def check_tables_match(t: OperatingTables, model: Model, path: str) -> None:
    """DataError when the tables' coordinates or markers are not the model's.

    Parameters
    ----------
    t : OperatingTables
        Tables as read.
    model : Model
        The robot they are used with.
    path : str
        The tables file, for messages.
    """
    coords = [str(c) for c in t.coords]
    markers = [str(m) for m in t.marker_names]
    if coords != list(model.coord_names) or markers != list(model.marker_names):
        raise DataError(f"{path}: the tables' coordinates ({', '.join(coords[:4])}, ...) and "
                        f"markers ({', '.join(markers[:8])}) are not those of robot "
                        f"{model.name!r}; rerun 'softobs precompute' for this robot")


def validate_tables(t: OperatingTables, path: str) -> None:
    """Refuse tables a run cannot use; the message names the key and the point.

    Parameters
    ----------
    t : OperatingTables
        Tables as read (shapes already checked).
    path : str
        The file, for messages.

    Raises
    ------
    DataError
        Pressures not strictly increasing, a NaN or infinite value in the matrices, an
        M not symmetric positive definite, a C1 of deficient rank.
    """
    def at(j):
        return f"operating point {j + 1} ({t.pressures[j] / PSI:.4g} psi)"

    for k in _FINITE_KEYS:
        a = getattr(t, k)
        bad = ~np.isfinite(a)
        if bad.any():
            j = int(np.argwhere(bad)[0][0]) if a.ndim > 1 else int(np.argmax(bad))
            where = at(j) if a.ndim > 1 and np.isfinite(t.pressures[j]) else \
                f"operating point {j + 1}"
            raise DataError(f"{path}: key '{k}' has {int(bad.sum())} NaN or infinite "
                            f"value(s), first at {where}; {_RERUN}")
    for k in _POSITION_KEYS:                   # angles in rad, positions in m
        worst = float(np.max(np.abs(getattr(t, k)))) if getattr(t, k).size else 0.0
        if worst > MAX_ABS_POSITION:
            raise DataError(f"{path}: key '{k}' has a value of {worst:.3g}, not an angle "
                            f"(rad) or a position (m) of a robot; {_RERUN}")
    if t.n_points < 1 or not np.all(np.diff(t.pressures) > 0):
        raise DataError(f"{path}: key 'pressures' is not strictly increasing "
                        f"({t.pressures[:6].tolist()}); {_RERUN}")
    for j in range(t.n_points):
        M = t.M[j]
        scale = max(float(np.max(np.abs(M))), 1e-300)
        if not np.allclose(M, M.T, rtol=1e-8, atol=1e-12 * scale):
            raise DataError(f"{path}: key 'M' is not symmetric at {at(j)}; {_RERUN}")
        w = np.linalg.eigvalsh(M)
        if not w[0] > 0:
            raise DataError(f"{path}: key 'M' is not positive definite at {at(j)} (smallest "
                            f"eigenvalue {w[0]:.3g}); {_RERUN}")
        s = np.linalg.svd(t.C1[j], compute_uv=False)
        if s.size < t.n or not s[-1] > s[0] / MAX_COND_C1:
            smin = s[-1] if s.size == t.n else 0.0
            raise DataError(f"{path}: key 'C1' (the marker Jacobian) is rank-deficient at "
                            f"{at(j)} (smallest singular value {smin:.3g}, largest "
                            f"{s[0]:.3g}): the tables are damaged, not the markers; rerun "
                            f"'softobs precompute'")


def damping_matrix(model: Model, q) -> np.ndarray:
    """D_j = dD/dqdot at q, (n, n); exact, since D is linear in qdot (MODEL.md 3)."""
    n = model.n
    eye = np.eye(n)
    return np.column_stack([model.terms(q, eye[i]).D for i in range(n)])


def natural_frequencies(M, K) -> np.ndarray:
    """Undamped linearized frequencies sqrt|eig(M^-1 K)| / 2 pi, sorted, Hz."""
    lam = np.linalg.eigvals(np.linalg.solve(M, K))
    return np.sort(np.sqrt(np.abs(lam)) / (2 * np.pi))


def _marker_hint(model: Model, q, v) -> str:
    """Name the rim point whose motion best shows the unobserved direction v (n,)."""
    best = (0.0, 1, 0)
    for k in range(1, model.n_discs):
        for th in range(0, 360, 45):
            _, J = model.points(q, [k], rim_point(model.radius[k], th)[None, :])
            g = np.linalg.norm(J[0] @ v)
            if g > best[0]:
                best = (g, k + 1, th)
    return f"a marker on disc {best[1]} at rim {best[2]} deg would help"


def check_point(model: Model, q, M, C1, where: str) -> tuple[float, float, float]:
    """Refuse a non-positive-definite M or a (nearly) rank-deficient C1 (MODEL.md 5).

    Returns (cond M, cond C1, smallest singular value of C1).
    """
    model.check_mass_matrix(M, where)
    U, s, Vt = np.linalg.svd(C1)
    if s.size < C1.shape[1]:           # fewer rows than coordinates: rank < n
        s = np.concatenate([s, np.zeros(C1.shape[1] - s.size)])
    cond_C1 = s[0] / s[-1] if s[-1] > 0 else np.inf
    if not cond_C1 < MAX_COND_C1:
        kind = "rank-deficient" if s[-1] <= s[0] * 1e-12 else "nearly singular"
        raise ComputationError(
            f"{where}: the marker Jacobian C1 is {kind} (condition number {cond_C1:.3g}, "
            f"smallest singular value {s[-1]:.3g} m/rad): the markers cannot determine q "
            f"(at least {-(-C1.shape[1] // 3)} markers are needed); "
            f"{_marker_hint(model, q, Vt[-1])}")
    return float(np.linalg.cond(M)), float(cond_C1), float(s[-1])


def compute_tables(model: Model, pressures, *, step: float = 0.05 * PSI, tol: float = 1e-10,
                   max_iter: int = 50, robot_yaml: str = "", observer_yaml: str = "",
                   progress=None) -> OperatingTables:
    """Solve and tabulate the operating points (MODEL.md 5).

    Parameters
    ----------
    model : the robot
    pressures : (K,) operating pressures, Pa, strictly increasing
    step, tol, max_iter : continuation step (Pa), residual tolerance (N m), Newton limit
    robot_yaml, observer_yaml : the config texts, stored for provenance and checks
    progress : callable(done, total) or None
    """
    eqs = continuation(model, pressures, step=step, tol=tol, max_iter=max_iter,
                       progress=progress)
    n, K = model.n, len(eqs)
    out = {k: [] for k in ("q", "M", "dLdq", "Q", "b", "K", "D", "C1", "y", "residual", "tip",
                           "tip_angle", "cond_M", "cond_C1", "smin_C1", "f_min", "f_max")}
    for eq in eqs:
        q, P = eq.q, eq.pressure
        t = model.terms(q, np.zeros(n))
        y, C1 = model.marker_jacobian(q)
        where = f"operating point {P / PSI:.4g} psi"
        cM, cC, smin = check_point(model, q, t.M, C1, where)
        Kj = model.stiffness(q, P)
        f = natural_frequencies(t.M, Kj)
        out["q"].append(q)
        out["M"].append(t.M)
        out["dLdq"].append(-t.dVdq)
        out["Q"].append(P * t.b)
        out["b"].append(t.b)
        out["K"].append(Kj)
        out["D"].append(damping_matrix(model, q))
        out["C1"].append(C1)
        out["y"].append(y)
        out["residual"].append(eq.residual)
        out["tip"].append(model.frames(q)[1][-1])
        out["tip_angle"].append(model.tip_angle_deg(q))
        out["cond_M"].append(cM)
        out["cond_C1"].append(cC)
        out["smin_C1"].append(smin)
        out["f_min"].append(f[0])
        out["f_max"].append(f[-1])
    arrays = {k: np.array(v, dtype=float) for k, v in out.items()}
    assert arrays["q"].shape == (K, n)
    return OperatingTables(
        pressures=np.array([eq.pressure for eq in eqs]),
        coords=np.array(model.coord_names), marker_names=np.array(model.marker_names),
        robot_yaml=robot_yaml, observer_yaml=observer_yaml, **arrays)
