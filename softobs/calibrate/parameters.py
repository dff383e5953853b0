"""The parameter vector of a calibration, and the robot config it stands for.

Every parameter is an offset from the nominal robot, so that the prior is centred on
zero with one spread per group:

- ``springs``: log of each wall spring's stiffness, per pair of discs (S values);
- ``joint_stiffness``: log of each coordinate's joint stiffness (n values);
- ``rest``: offset of each rest-pose angle, rad (n values);
- ``damping``: log of each spring damper that is not zero, of the mass damping and of
  each joint damper that is not zero;
- ``markers``: offset of each marker's position in its disc frame, m (3 per marker).

The rest lengths of springs without an explicit ``rest_length`` follow the rest pose
(a spring is stress-free in the rest configuration, MODEL.md 3), so a rest-pose offset
moves them too; :meth:`ParameterSpace.static_arrays` computes them, generic in dtype
(complex input gives complex-step derivatives).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from softobs.calibrate.config import GROUPS
from softobs.config.parse import MarkerSpec, RobotConfig, SpringSpec, parse_robot_config
from softobs.model import kernels
from softobs.model.dynamics import Model

__all__ = ["ParameterSpace", "robot_yaml"]

#: groups whose parameters are logs of a positive value (else absolute offsets)
LOG_GROUPS = ("springs", "joint_stiffness", "damping")
STATIC_GROUPS = ("springs", "joint_stiffness", "rest", "markers")


@dataclass(frozen=True, eq=False)
class ParameterSpace:
    """The parameters of a calibration around a nominal robot.

    Parameters
    ----------
    rcfg : RobotConfig
        The nominal robot.
    groups : sequence of str
        The groups identified (others stay at their nominal values).
    prior : dict
        Prior spread per group.

    Attributes
    ----------
    names : tuple of str
        One per parameter (``k pair2 90deg``, ``kq beta1``, ``rest psi3``, ``m5 y``...).
    group : tuple of str
        The group of each parameter.
    sd : (p,) ndarray
        Prior standard deviation of each parameter (log units or rad or m).
    """

    rcfg: RobotConfig
    groups: tuple
    prior: dict

    def __post_init__(self):
        """Build the parameter list from the nominal robot."""
        model = Model.from_config(self.rcfg)
        set_ = object.__setattr__
        set_(self, "model", model)
        names, group, where = [], [], []
        coords = model.coord_names
        pairs = [(t, s) for t, springs in enumerate(self.rcfg.springs)
                 for s in springs]
        for g in GROUPS:
            if g not in self.groups:
                continue
            if g == "springs":
                for i, (t, s) in enumerate(pairs):
                    names.append(f"k pair{t + 1} {s.origin_deg:g}deg")
                    where.append(("k", i))
            elif g == "joint_stiffness":
                for j, c in enumerate(coords):
                    if model.joint_stiffness[j] > 0.0:
                        names.append(f"kq {c}")
                        where.append(("kq", j))
            elif g == "rest":
                for j, c in enumerate(coords):
                    names.append(f"rest {c}")
                    where.append(("rest", j))
            elif g == "damping":
                for i, (t, s) in enumerate(pairs):
                    if model.spring_c[i] > 0.0:
                        names.append(f"c pair{t + 1} {s.origin_deg:g}deg")
                        where.append(("c", i))
                if model.mass_damping > 0.0:
                    names.append("mass_damping")
                    where.append(("cm", 0))
                for j, c in enumerate(coords):
                    if model.joint_damping[j] > 0.0:
                        names.append(f"cq {c}")
                        where.append(("cq", j))
            elif g == "markers":
                for m, name in enumerate(model.marker_names):
                    for a, axis in enumerate("xyz"):
                        names.append(f"{name} {axis}")
                        where.append(("marker", 3 * m + a))
            group += [g] * (len(names) - len(group))
        set_(self, "names", tuple(names))
        set_(self, "group", tuple(group))
        set_(self, "where", tuple(where))
        set_(self, "sd", np.array([self.prior[g] for g in group], dtype=float))
        rest_free = np.array([s.rest_length is None for _, s in pairs], dtype=bool)
        set_(self, "rest_free", rest_free)

    # ------------------------------------------------------------------ sizes
    @property
    def size(self) -> int:
        """Number of parameters p."""
        return len(self.names)

    def indices(self, groups) -> np.ndarray:
        """Return the indices (k,) of the parameters in ``groups``."""
        return np.array([i for i, g in enumerate(self.group) if g in groups], dtype=np.int64)

    def kind_index(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        """Return the parameter indices (k,) of one kind and the array entries (k,) they change.

        Kinds: ``k``, ``kq``, ``rest``, ``c``, ``cm``, ``cq``, ``marker``.
        """
        sel = [(i, j) for i, (kk, j) in enumerate(self.where) if kk == kind]
        if not sel:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        a = np.array(sel, dtype=np.int64)
        return a[:, 0], a[:, 1]

    # ------------------------------------------------------------------ arrays
    def static_arrays(self, theta):
        """Stiffness, rest pose, spring rest lengths and marker positions at ``theta``.

        Parameters
        ----------
        theta : (p,) float or complex

        Returns
        -------
        k : (S,) spring stiffness, N/m
        kq : (n,) joint stiffness, N m/rad
        rest : (n,) rest pose, rad
        d0 : (S,) spring rest lengths, m
        local : (n_markers, 3) marker positions in their disc frames, m
        """
        m = self.model
        dt = np.result_type(np.asarray(theta).dtype, float)
        k = m.spring_k.astype(dt)
        kq = m.joint_stiffness.astype(dt)
        rest = m.rest.astype(dt)
        local = m.marker_local.reshape(-1).astype(dt)
        i, j = self.kind_index("k")
        k[j] = k[j] * np.exp(theta[i])
        i, j = self.kind_index("kq")
        kq[j] = kq[j] * np.exp(theta[i])
        i, j = self.kind_index("rest")
        rest[j] = rest[j] + theta[i]
        i, j = self.kind_index("marker")
        local[j] = local[j] + theta[i]
        d0 = m.spring_rest.astype(dt)
        if self.rest_free.any():
            rc = np.ascontiguousarray(rest)
            xa, _ = kernels.AOT.points(rc, m.lengths, m.spring_pair, m.spring_a)
            xb, _ = kernels.AOT.points(rc, m.lengths, m.spring_pair + 1, m.spring_b)
            diff = xb - xa
            L = np.sqrt(np.sum(diff * diff, axis=1))
            d0 = np.where(self.rest_free, L, d0)
        return k, kq, rest, d0, local.reshape(-1, 3)

    def damping_arrays(self, theta):
        """Spring dampers (S,), mass damping and joint dampers (n,) at ``theta`` (p,)."""
        m = self.model
        c = m.spring_c.copy()
        cq = m.joint_damping.copy()
        cm = m.mass_damping
        i, j = self.kind_index("c")
        c[j] = c[j] * np.exp(theta[i])
        i, _ = self.kind_index("cm")
        if i.size:
            cm = cm * math.exp(theta[i[0]])
        i, j = self.kind_index("cq")
        cq[j] = cq[j] * np.exp(theta[i])
        return c, cm, cq

    # ------------------------------------------------------------------ values
    def nominal_values(self) -> np.ndarray:
        """Physical nominal value of every parameter (p,) (N/m, N m/rad, rad, 1/s, m)."""
        return self.values(np.zeros(self.size))

    def values(self, theta) -> np.ndarray:
        """Physical value of every parameter (p,) at ``theta`` (p,)."""
        k, kq, rest, _, local = self.static_arrays(np.asarray(theta, float))
        c, cm, cq = self.damping_arrays(np.asarray(theta, float))
        arrays = {"k": k, "kq": kq, "rest": rest, "c": c, "cq": cq, "marker": local.reshape(-1),
                  "cm": np.array([cm])}
        return np.array([arrays[kind][j] for kind, j in self.where], dtype=float)

    def value_sd(self, theta, sd) -> np.ndarray:
        """Convert standard deviations of ``theta`` (p,) to those of the physical values (p,)."""
        vals = self.values(theta)
        is_log = np.array([g in LOG_GROUPS for g in self.group])
        return np.where(is_log, np.abs(vals) * np.asarray(sd), np.asarray(sd))

    def config(self, theta, name: str | None = None) -> RobotConfig:
        """Build the robot config (springs per pair, markers by position) at ``theta`` (p,)."""
        theta = np.asarray(theta, dtype=float)
        k, kq, rest, _, local = self.static_arrays(theta)
        c, cm, cq = self.damping_arrays(theta)
        cfg = self.rcfg
        springs, i = [], 0
        for pair in cfg.springs:
            row = []
            for s in pair:
                row.append(dataclasses.replace(s, stiffness=float(k[i]), damping=float(c[i])))
                i += 1
            springs.append(tuple(row))
        markers = tuple(MarkerSpec(mk.name, mk.disc, tuple(float(x) for x in local[m]))
                        for m, mk in enumerate(cfg.markers))
        new = dataclasses.replace(
            cfg, name=name or cfg.name, springs=tuple(springs),
            joint_stiffness=tuple(float(x) for x in kq), rest=tuple(float(x) for x in rest),
            joint_damping=tuple(float(x) for x in cq), mass_damping=float(cm), markers=markers)
        return new


# ---------------------------------------------------------------------------- writing
def _num(x: float) -> str:
    return f"{float(x):.10g}"


def _list(xs) -> str:
    return "[" + ", ".join(_num(x) for x in xs) + "]"


def _spring(s: SpringSpec) -> str:
    out = (f"{{origin_deg: {_num(s.origin_deg)}, insertion_deg: {_num(s.insertion_deg)}, "
           f"stiffness: {_num(s.stiffness)}, damping: {_num(s.damping)}")
    if s.rest_length is not None:
        out += f", rest_length: {_num(s.rest_length)}"
    return out + "}"


def _per_thread(values, n_threads: int) -> str:
    rows = [values[5 * t:5 * t + 5] for t in range(n_threads)]
    if all(tuple(r) == tuple(rows[0]) for r in rows):
        return _list(rows[0])
    return "[" + (",\n" + " " * 4).join(_list(r) for r in rows) + "]"


def robot_yaml(cfg: RobotConfig, header: str = "") -> str:
    """Write a robot config in the robot schema (FORMATS.md), springs per pair if they differ.

    Parameters
    ----------
    cfg : RobotConfig
        The robot (marker positions are written as ``position``, inertias explicitly).
    header : str, optional
        Comment lines put at the top (each prefixed with ``# ``).

    Returns
    -------
    str
        The YAML text; :func:`softobs.config.parse.parse_robot_config` reads it back to
        the same values (to 10 significant digits).
    """
    lines = [f"# {h}".rstrip() for h in header.splitlines()]
    lines += ["robot:", f"  name: {cfg.name}", "  discs:"]
    for d in cfg.discs:
        lines.append(f"    - {{radius: {_num(d.radius)}, mass: {_num(d.mass)}, "
                     f"inertia: {_list(d.inertia)}}}")
    lines += [f"  disc_shape: {cfg.disc_shape}", "  threads:",
              f"    length: {_list(cfg.lengths)}", f"  gravity: {_list(cfg.gravity)}",
              f"  rest: {_per_thread(cfg.rest, cfg.n_threads)}", "  springs:"]
    if all(p == cfg.springs[0] for p in cfg.springs):
        lines += [f"    - {_spring(s)}" for s in cfg.springs[0]]
    else:
        for t, pair in enumerate(cfg.springs):
            lines.append(f"    # pair {t + 1}: discs {t + 1} and {t + 2}")
            for i, s in enumerate(pair):
                lines.append(("    - - " if i == 0 else "      - ") + _spring(s))
    area = "null" if cfg.pressure_area is None else _num(cfg.pressure_area)
    lines += [f"  joint_stiffness: {_per_thread(cfg.joint_stiffness, cfg.n_threads)}",
              f"  joint_damping: {_per_thread(cfg.joint_damping, cfg.n_threads)}",
              f"  mass_damping: {_num(cfg.mass_damping)}", f"  pressure_area: {area}",
              "  markers:"]
    for mk in cfg.markers:
        lines.append(f"    - {{name: {mk.name}, disc: {mk.disc}, position: {_list(mk.position)}}}")
    text = "\n".join(lines) + "\n"
    parse_robot_config(text, "<calibrated>")     # a writer that cannot write garbage
    return text
