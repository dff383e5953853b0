"""Robot and observer configurations: YAML in, immutable, fully resolved dataclasses out.

The files are described in ``FORMATS.md`` ("Configs (YAML)") and their meaning in
``MODEL.md`` (sections 2, 3, 6, 7). Every value is validated here, once; the rest of
softobs can trust a :class:`RobotConfig` or an :class:`ObserverConfig` completely.
Problems raise :class:`~softobs.errors.ConfigError` with the file and key path, e.g.
``robot.yaml: robot.discs[2].radius: expected a positive number, got -0.01`` (list
indices in key paths are 0-based; see :mod:`softobs.config.schema`).

API
---
``load_robot_config(path) -> RobotConfig``,
``parse_robot_config(text, source='<string>') -> RobotConfig``
    The robot: discs (:class:`DiscSpec`), threads, rest configuration, wall springs
    (:class:`SpringSpec`), joint stiffness and damping, mass damping, pressure area and
    markers (:class:`MarkerSpec`), all resolved (inertias from the disc shape, marker
    positions from rim angles, per-thread values broadcast).
``load_observer_config(path) -> ObserverConfig``,
``parse_observer_config(text, source='<string>') -> ObserverConfig``
    The observer settings; pressures converted to Pa, gains (:class:`Gains`) one per
    operating point. ``ObserverConfig.check_against(robot)`` checks what needs the robot.
``pressure_to_pa(value, unit)``, ``pa_to_pressure(value, unit)``
    Pressure conversions with the units of :mod:`softobs.units` (1 psi = 6894.757293168361 Pa).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from os import PathLike
from typing import Any

from softobs.config.schema import (
    REQUIRED,
    Loc,
    Section,
    describe,
    load_document,
    parse_document,
    to_float,
    to_floats,
    to_list,
    to_section,
    to_str,
)
from softobs.units import PRESSURE_UNITS, PSI

__all__ = [
    "COORDINATE_BASES",
    "coord_names",
    "default_pressure_area",
    "DiscSpec",
    "Gains",
    "MarkerSpec",
    "ObserverConfig",
    "RobotConfig",
    "SpringSpec",
    "load_observer_config",
    "load_robot_config",
    "pa_to_pressure",
    "parse_observer_config",
    "parse_robot_config",
    "pressure_to_pa",
]

# ---------------------------------------------------------------------------------------
# Units
# ---------------------------------------------------------------------------------------


def pressure_to_pa(value: Any, unit: str) -> Any:
    """Convert a pressure (number or array) from ``unit`` to Pa.

    Parameters
    ----------
    value : float or array_like
        Pressure in ``unit``.
    unit : {'psi', 'kPa', 'Pa'}
        Its unit.

    Returns
    -------
    float or ndarray
        Pressure in Pa.

    Raises
    ------
    ValueError
        For an unknown unit (a programming error: files are validated before).
    """
    try:
        factor = PRESSURE_UNITS[unit]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown pressure unit {unit!r}; expected one of {', '.join(PRESSURE_UNITS)}"
        ) from None
    return value * factor


def pa_to_pressure(value: Any, unit: str) -> Any:
    """Convert a pressure (number or array) from Pa to ``unit``.

    The inverse of :func:`pressure_to_pa`.
    """
    return value / pressure_to_pa(1.0, unit)


# ---------------------------------------------------------------------------------------
# Robot
# ---------------------------------------------------------------------------------------

#: Names of the five coordinates of a thread, in order (MODEL.md 1).
COORDINATE_BASES = ("alpha", "beta", "gamma", "psi", "phi")
_PER_THREAD = len(COORDINATE_BASES)


def coord_names(n_threads: int) -> tuple[str, ...]:
    """Return the coordinate names ``alpha1 beta1 gamma1 psi1 phi1 alpha2 ...`` (MODEL.md 1).

    Parameters
    ----------
    n_threads : int
        N - 1, the number of threads.

    Returns
    -------
    tuple of str
        Length 5 n_threads.
    """
    return tuple(f"{base}{i}" for i in range(1, n_threads + 1) for base in COORDINATE_BASES)


def default_pressure_area(tip_radius: float) -> float:
    """Return the default pressure area A = pi r_N^2, m^2, of the tip disc's radius (m).

    Parameters
    ----------
    tip_radius : float
        r_N, m.

    Returns
    -------
    float
    """
    return math.pi * tip_radius ** 2

_DISC_SHAPES = ("ring", "disc")
_ROBOT_KEYS = (
    "name", "discs", "disc_shape", "threads", "gravity", "rest", "springs",
    "joint_stiffness", "joint_damping", "mass_damping", "pressure_area", "markers",
)
_DISC_KEYS = ("radius", "mass", "inertia")
_THREAD_KEYS = ("length",)
_SPRING_KEYS = ("origin_deg", "insertion_deg", "stiffness", "damping", "rest_length")
_MARKER_KEYS = ("name", "disc", "rim_deg", "height", "position")


@dataclass(frozen=True)
class DiscSpec:
    """One disc.

    Attributes
    ----------
    radius : float
        m, > 0.
    mass : float
        kg, >= 0 (irrelevant for the root disc).
    inertia : tuple of 3 float
        Principal inertia about the centroid in the disc frame, kg m^2: the explicit
        ``inertia`` of the file, else from ``disc_shape``: ring (m r^2/2, m r^2/2, m r^2)
        or disc (m r^2/4, m r^2/4, m r^2/2).
    """

    radius: float
    mass: float
    inertia: tuple[float, float, float]


@dataclass(frozen=True)
class SpringSpec:
    """One wall spring from disc i (rim angle ``origin_deg``) to disc i+1 (``insertion_deg``).

    Attributes
    ----------
    origin_deg, insertion_deg : float
        Rim angles, degrees (MODEL.md 2).
    stiffness : float
        N/m, >= 0.
    damping : float
        N s/m along the spring, >= 0 (default 0).
    rest_length : float or None
        m; ``None`` = its length in the rest configuration.
    """

    origin_deg: float
    insertion_deg: float
    stiffness: float
    damping: float = 0.0
    rest_length: float | None = None


@dataclass(frozen=True)
class MarkerSpec:
    """One marker fixed on a disc.

    Attributes
    ----------
    name : str
        Unique name (CSV columns ``<name>_x`` ...).
    disc : int
        1-based disc number, 1 = root.
    position : tuple of 3 float
        In the disc frame, m: from ``rim_deg`` theta and optional ``height`` h as
        (r sin theta, r (1 - cos theta), h), r the disc radius, or the explicit
        ``position``.
    """

    name: str
    disc: int
    position: tuple[float, float, float]


@dataclass(frozen=True)
class RobotConfig:
    """The robot, fully resolved (see ``FORMATS.md`` and ``MODEL.md`` 2-3, 7).

    Attributes
    ----------
    name : str
    discs : tuple of DiscSpec
        N >= 2 discs, root first.
    disc_shape : {'ring', 'disc'}
        Shape used for discs without an explicit inertia.
    lengths : tuple of float
        N-1 thread lengths, m.
    gravity : tuple of 3 float
        m/s^2 in the root-disc frame.
    rest : tuple of float
        Rest configuration, flat, 5(N-1) values, rad.
    springs : tuple of tuple of SpringSpec
        One tuple of springs per neighbouring pair (N-1 of them).
    joint_stiffness, joint_damping : tuple of float
        Flat, 5(N-1) values, N m/rad and N m s/rad, >= 0.
    mass_damping : float
        Mass-proportional damping c_M, 1/s, >= 0.
    pressure_area : float or None
        m^2; ``None`` = pi r_N^2 (see :attr:`effective_pressure_area`).
    markers : tuple of MarkerSpec
    source : str
        The file as given, or ``'<string>'``.
    text : str
        The exact YAML text read.
    """

    name: str
    discs: tuple[DiscSpec, ...]
    disc_shape: str
    lengths: tuple[float, ...]
    gravity: tuple[float, float, float]
    rest: tuple[float, ...]
    springs: tuple[tuple[SpringSpec, ...], ...]
    joint_stiffness: tuple[float, ...]
    joint_damping: tuple[float, ...]
    mass_damping: float
    pressure_area: float | None
    markers: tuple[MarkerSpec, ...]
    source: str = "<string>"
    text: str = field(default="", repr=False)

    @property
    def n_discs(self) -> int:
        """Number of discs N."""
        return len(self.discs)

    @property
    def n_threads(self) -> int:
        """Number of threads N-1."""
        return len(self.discs) - 1

    @property
    def n_coords(self) -> int:
        """Number of generalized coordinates n = 5(N-1)."""
        return _PER_THREAD * self.n_threads

    @property
    def coord_names(self) -> tuple[str, ...]:
        """``('alpha1', 'beta1', 'gamma1', 'psi1', 'phi1', 'alpha2', ...)``."""
        return coord_names(self.n_threads)

    @property
    def marker_names(self) -> tuple[str, ...]:
        """Marker names in file order."""
        return tuple(m.name for m in self.markers)

    @property
    def n_markers(self) -> int:
        """Number of markers."""
        return len(self.markers)

    @property
    def effective_pressure_area(self) -> float:
        """The pressure area A: ``pressure_area`` if given, else pi r_N^2."""
        if self.pressure_area is not None:
            return self.pressure_area
        return default_pressure_area(self.discs[-1].radius)


def _resolve_inertia(shape: str, mass: float, radius: float) -> tuple[float, float, float]:
    mr2 = mass * radius * radius
    if shape == "ring":
        return (mr2 / 2.0, mr2 / 2.0, mr2)
    return (mr2 / 4.0, mr2 / 4.0, mr2 / 2.0)


def _read_discs(sec: Section, shape: str) -> tuple[DiscSpec, ...]:
    items = sec.get_list("discs")
    if len(items) < 2:
        raise sec.at("discs").error(
            f"expected at least 2 discs (the root first), got {len(items)}"
        )
    discs = []
    for value, loc in items:
        d = to_section(value, loc, nullable=False)
        d.check_keys(_DISC_KEYS)
        radius = d.get_float("radius", positive=True)
        mass = d.get_float("mass", nonnegative=True)
        inertia = d.get_floats("inertia", 3, None, nonnegative=True, nullable=True)
        if inertia is None:
            inertia = _resolve_inertia(shape, mass, radius)
        discs.append(DiscSpec(radius=radius, mass=mass, inertia=tuple(inertia)))
    return tuple(discs)


def _per_thread(
    sec: Section,
    key: str,
    n_threads: int,
    default: Any,
    *,
    broadcast: bool,
    nonnegative: bool = False,
) -> tuple[float, ...]:
    """Read five values per thread, flat.

    Accepts a flat list of 5(N-1) or one list of five per thread; with ``broadcast``
    also one number or one list of five (every thread). ``default`` (a number, or
    REQUIRED) applies when the key is absent.
    """
    n = _PER_THREAD * n_threads
    if key not in sec:
        return (float(sec.get(key, default)),) * n
    value, loc = sec.get(key), sec.at(key)
    forms = f"a flat list of {n} numbers or {n_threads} lists of {_PER_THREAD} (one per thread)"
    if broadcast:
        forms = f"a number, a list of {_PER_THREAD} numbers (every thread), " + forms
    if isinstance(value, list) and value and isinstance(value[0], list):
        if len(value) != n_threads:
            raise loc.error(
                f"expected {n_threads} lists of {_PER_THREAD} (one per thread), "
                f"got {describe(value)}"
            )
        out: list[float] = []
        for i, item in enumerate(value):
            out.extend(to_floats(item, loc.index(i), _PER_THREAD, nonnegative=nonnegative))
        return tuple(out)
    if isinstance(value, list):
        if len(value) == n:
            return to_floats(value, loc, n, nonnegative=nonnegative)
        if broadcast and len(value) == _PER_THREAD:
            return to_floats(value, loc, _PER_THREAD, nonnegative=nonnegative) * n_threads
        raise loc.error(f"expected {forms}, got {describe(value)}")
    if broadcast and isinstance(value, (int, float)) and not isinstance(value, bool):
        return (to_float(value, loc, nonnegative=nonnegative),) * n
    raise loc.error(f"expected {forms}, got {describe(value)}")


def _read_spring(value: Any, loc: Loc) -> SpringSpec:
    s = to_section(value, loc, nullable=False)
    s.check_keys(_SPRING_KEYS)
    return SpringSpec(
        origin_deg=s.get_float("origin_deg"),
        insertion_deg=s.get_float("insertion_deg"),
        stiffness=s.get_float("stiffness", nonnegative=True),
        damping=s.get_float("damping", 0.0, nonnegative=True),
        rest_length=s.get_float("rest_length", None, nonnegative=True, nullable=True),
    )


def _read_springs(sec: Section, n_threads: int) -> tuple[tuple[SpringSpec, ...], ...]:
    items = sec.get_list("springs", [])
    loc = sec.at("springs")
    if items and isinstance(items[0][0], list):  # one list per pair
        if len(items) != n_threads:
            raise loc.error(
                f"expected one list of springs per pair of neighbouring discs ({n_threads}), "
                f"got {len(items)}; or give one list of springs for every pair"
            )
        pairs = []
        for value, pair_loc in items:
            if not isinstance(value, list):
                raise pair_loc.error(
                    f"expected a list of springs (as springs[0]), got {describe(value)}"
                )
            pairs.append(tuple(_read_spring(v, l) for v, l in to_list(value, pair_loc)))
        return tuple(pairs)
    shared = tuple(_read_spring(v, l) for v, l in items)
    return (shared,) * n_threads


def _sincos_deg(deg: float) -> tuple[float, float]:
    """Return sin and cos of an angle in degrees, exact at multiples of 90 degrees."""
    quarter, rest = divmod(deg, 90.0)
    if rest == 0.0:
        return ((0.0, 1.0), (1.0, 0.0), (0.0, -1.0), (-1.0, 0.0))[int(quarter) % 4]
    theta = math.radians(deg)
    return math.sin(theta), math.cos(theta)


def _read_marker(value: Any, loc: Loc, discs: tuple[DiscSpec, ...]) -> MarkerSpec:
    m = to_section(value, loc, nullable=False)
    m.check_keys(_MARKER_KEYS)
    name = m.get_str("name", nonempty=True)
    disc = m.get_int("disc")
    if not 1 <= disc <= len(discs):
        raise m.at("disc").error(
            f"disc {disc} does not exist; the robot has discs 1..{len(discs)} (1 = root)"
        )
    has_rim, has_pos = "rim_deg" in m, "position" in m
    if has_rim and has_pos:
        raise loc.error("give either rim_deg or position, not both")
    if not has_rim and not has_pos:
        raise loc.error(
            "give rim_deg (a rim point, degrees) or position ([x, y, z] in the disc frame, m)"
        )
    if has_pos:
        if "height" in m:
            raise m.at("height").error(
                "height goes with rim_deg; with position, give z in the position"
            )
        position = m.get_floats("position", 3)
    else:
        sin, cos = _sincos_deg(m.get_float("rim_deg"))
        height = m.get_float("height", 0.0)
        r = discs[disc - 1].radius
        position = (r * sin, r * (1.0 - cos), height)
    return MarkerSpec(name=name, disc=disc, position=tuple(position))


def _read_markers(sec: Section, discs: tuple[DiscSpec, ...]) -> tuple[MarkerSpec, ...]:
    items = sec.get_list("markers")
    if not items:
        raise sec.at("markers").error("expected at least one marker")
    markers: list[MarkerSpec] = []
    first: dict[str, Loc] = {}
    for value, loc in items:
        marker = _read_marker(value, loc, discs)
        if marker.name in first:
            raise loc.key("name").error(
                f"duplicate marker name {marker.name!r} (also {first[marker.name].path})"
            )
        first[marker.name] = loc
        markers.append(marker)
    return tuple(markers)


def _robot_from_section(root: Section, text: str) -> RobotConfig:
    root.check_keys(("robot",))
    sec = root.get_section("robot", required=True)
    sec.check_keys(_ROBOT_KEYS)
    name = sec.get_str("name", "robot", nonempty=True)
    shape = sec.get_str("disc_shape", "ring", choices=_DISC_SHAPES)
    discs = _read_discs(sec, shape)
    n_threads = len(discs) - 1
    threads = sec.get_section("threads", required=True)
    threads.check_keys(_THREAD_KEYS)
    lengths = threads.get_broadcast("length", n_threads, positive=True)
    gravity = sec.get_floats("gravity", 3)
    rest = _per_thread(sec, "rest", n_threads, REQUIRED, broadcast=False)
    springs = _read_springs(sec, n_threads)
    joint_stiffness = _per_thread(
        sec, "joint_stiffness", n_threads, 0.0, broadcast=True, nonnegative=True)
    joint_damping = _per_thread(
        sec, "joint_damping", n_threads, 0.0, broadcast=True, nonnegative=True)
    mass_damping = sec.get_float("mass_damping", 0.0, nonnegative=True)
    pressure_area = sec.get_float("pressure_area", None, positive=True, nullable=True)
    markers = _read_markers(sec, discs)
    return RobotConfig(
        name=name, discs=discs, disc_shape=shape, lengths=lengths, gravity=gravity,
        rest=rest, springs=springs, joint_stiffness=joint_stiffness,
        joint_damping=joint_damping, mass_damping=mass_damping, pressure_area=pressure_area,
        markers=markers, source=root.loc.source, text=text,
    )


def parse_robot_config(text: str, source: str = "<string>") -> RobotConfig:
    """Parse and validate a robot config given as text.

    Parameters
    ----------
    text : str
        The YAML text (top-level key ``robot``).
    source : str
        Name of the file for messages and :attr:`RobotConfig.source`.

    Returns
    -------
    RobotConfig

    Raises
    ------
    ConfigError
        On any syntax or validation error, with the key path.
    """
    return _robot_from_section(parse_document(text, source), text)


def load_robot_config(path: str | PathLike[str]) -> RobotConfig:
    """Read, parse and validate a robot config file.

    Parameters
    ----------
    path : str or path-like
        The file (e.g. ``configs/robot.yaml``); messages name it as given.

    Returns
    -------
    RobotConfig

    Raises
    ------
    ConfigError
        If the file is missing or unreadable, or on any syntax or validation error.
    """
    text, root = load_document(path)
    return _robot_from_section(root, text)


# ---------------------------------------------------------------------------------------
# Observer
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Gains:
    """Gains of one subsystem's observer (MODEL.md 6).

    Attributes
    ----------
    k1, k3, k5 : float
        Levant's lambda_2, lambda_1, lambda_0, > 0 (defaults 2.0, 1.5, 1.1).
    k2, k4, k6 : float
        Linear gains, >= 0 (default 0).
    L : float
        > 0; with mass scaling a bound on the third time derivative of q, rad/s^3
        (default 100).
    """

    k1: float = 2.0
    k2: float = 0.0
    k3: float = 1.5
    k4: float = 0.0
    k5: float = 1.1
    k6: float = 0.0
    L: float = 100.0


# (key, positive): positive -> > 0, else >= 0; the defaults are the fields of Gains.
_GAIN_KEYS: tuple[tuple[str, bool], ...] = (
    ("k1", True), ("k2", False), ("k3", True), ("k4", False), ("k5", True), ("k6", False),
    ("L", True),
)


@dataclass(frozen=True)
class ObserverConfig:
    """Observer settings (MODEL.md 5-6), pressures in Pa.

    Attributes
    ----------
    operating_points_pa : tuple of float
        Operating pressures P_j, Pa, strictly increasing.
    pressure_unit : {'psi', 'kPa', 'Pa'}
        Unit the file used for pressures.
    form : {'scaled', 'literal'}
        Mass-scaled corrections or the paper's literal form (MODEL.md 6.1).
    parameterization : {'acceleration', 'torque'}
        MODEL.md 6.2.
    model : {'frozen', 'linearized', 'nonlinear'}
        Model for Theta.
    measurement : {'linear', 'nonlinear'}
        How q_m is obtained from the markers.
    method : {'implicit', 'explicit'}
        Discretization.
    substeps : int
        Substeps per sample interval, >= 1.
    gains : tuple of Gains
        One per operating point.
    hysteresis_pa : float
        Switching hysteresis band, Pa, >= 0.
    initial_q : str or float or tuple of float
        ``'operating_point'``, ``'rest'``, one number (every coordinate, rad) or n
        numbers (see :meth:`check_against`, :meth:`initial_q_vector`).
    initial_qd : float or tuple of float
        One number (rad/s, every coordinate) or n numbers.
    contact_threshold : float or None
        N m; ``None`` = ``contact_factor`` x the free-motion noise floor.
    contact_factor : float
        > 0.
    contact_release : float
        Release at ``contact_release`` x threshold, in (0, 1].
    contact_min_duration : float
        s, >= 0.
    contact_skip : float
        s, >= 0: contacts are not detected in the first ``contact_skip`` seconds, while
        the observer converges from its initial estimate.
    pressure_step_pa : float
        Continuation step of the equilibrium solve, Pa, > 0.
    tolerance : float
        Equilibrium residual tolerance, N m, > 0.
    max_iterations : int
        >= 1.
    torque_filter : float
        Time constant of the first-order low-pass applied to tau^, s, >= 0; 0 = none
        (read by :mod:`softobs.observe.observer`; default 0.25).
    contact_estimator : {'structured', 'none'}
        ``structured``: the offline contact estimator (:mod:`softobs.contact.structured`)
        gives tau_* and contacts.csv; ``none``: the observer's torque and the per-interval
        detection and identification of earlier versions, unchanged.
    torque_filter_phase : {'auto', 'zero', 'causal'}
        The torque low-pass run forward and backward (zero phase, offline) or forward
        only (causal, the paper's); ``auto``: zero with the structured contact
        estimator, causal with ``contact_estimator: none``.
    source : str
    text : str
        The exact YAML text read.
    """

    operating_points_pa: tuple[float, ...]
    pressure_unit: str = "psi"
    form: str = "scaled"
    parameterization: str = "acceleration"
    model: str = "nonlinear"
    measurement: str = "nonlinear"
    method: str = "implicit"
    substeps: int = 1
    gains: tuple[Gains, ...] = ()
    hysteresis_pa: float = 0.0
    initial_q: str | float | tuple[float, ...] = "operating_point"
    initial_qd: float | tuple[float, ...] = 0.0
    contact_threshold: float | None = None
    contact_factor: float = 15.0
    contact_release: float = 0.5
    contact_min_duration: float = 0.05
    contact_skip: float = 1.0
    pressure_step_pa: float = 0.05 * PSI
    tolerance: float = 1.0e-10
    max_iterations: int = 50
    torque_filter: float = 0.25
    contact_estimator: str = "structured"
    torque_filter_phase: str = "auto"
    source: str = "<string>"
    text: str = field(default="", repr=False)

    @property
    def n_subsystems(self) -> int:
        """Number of operating points (subsystems) K."""
        return len(self.operating_points_pa)

    @property
    def operating_points(self) -> tuple[float, ...]:
        """Operating pressures in :attr:`pressure_unit`."""
        return tuple(pa_to_pressure(p, self.pressure_unit) for p in self.operating_points_pa)

    def check_against(self, robot: RobotConfig) -> None:
        """Check what needs the robot: the lengths of list-valued ``initial.q``/``qd``.

        Parameters
        ----------
        robot : RobotConfig

        Raises
        ------
        ConfigError
            ``<file>: observer.initial.q: expected n numbers ...``.
        """
        n = robot.n_coords
        for key, value in (("q", self.initial_q), ("qd", self.initial_qd)):
            if isinstance(value, tuple) and len(value) != n:
                raise Loc(self.source, f"observer.initial.{key}").error(
                    f"expected {n} numbers (one per coordinate of robot {robot.name!r} in "
                    f"{robot.source}, {', '.join(robot.coord_names[:2])}, ...), got a list "
                    f"of length {len(value)}"
                )

    def initial_q_vector(self, n: int) -> str | tuple[float, ...]:
        """``'operating_point'`` or ``'rest'`` as is, else n initial coordinates, rad."""
        if isinstance(self.initial_q, (str, tuple)):
            return self.initial_q
        return (float(self.initial_q),) * n

    def initial_qd_vector(self, n: int) -> tuple[float, ...]:
        """Return n initial velocities, rad/s."""
        if isinstance(self.initial_qd, tuple):
            return self.initial_qd
        return (float(self.initial_qd),) * n


# --- Table-driven readers. Each reader gets (section, key, ctx, default); ctx holds the
# values read so far (by attribute name), e.g. the pressure unit; default is the
# ObserverConfig field's (the one home of every default).

_Reader = Callable[[Section, str, dict[str, Any], Any], Any]


def _field_defaults(cls) -> dict[str, Any]:
    """Return each field's default of a dataclass (``dataclasses.MISSING`` when none)."""
    return {f.name: f.default for f in dataclasses.fields(cls)}


def _choice(*choices: str) -> _Reader:
    return lambda s, k, ctx, default: s.get_str(k, default, choices=choices)


def _number(**checks: bool) -> _Reader:
    return lambda s, k, ctx, default: s.get_float(k, default, **checks)


def _integer(minimum: int) -> _Reader:
    return lambda s, k, ctx, default: s.get_int(k, default, minimum=minimum)


def _pressure(**checks: bool) -> _Reader:
    """Read a pressure in the file's unit; the default (absent key) is in Pa.

    So that the default does not change with ``pressure_unit``.
    """

    def read(s: Section, k: str, ctx: dict[str, Any], default_pa: float) -> float:
        if k not in s:
            return default_pa
        return pressure_to_pa(s.get_float(k, **checks), ctx["pressure_unit"])

    return read


def _read_operating_points(s: Section, k: str, ctx: dict[str, Any],
                           default: Any) -> tuple[float, ...]:
    values = s.get_floats(k, nonnegative=True)
    loc = s.at(k)
    if not values:
        raise loc.error("expected at least one operating point")
    for i in range(1, len(values)):
        if not values[i] > values[i - 1]:
            raise loc.index(i).error(
                f"operating points must be strictly increasing; {values[i]!r} follows "
                f"{values[i - 1]!r}"
            )
    return tuple(pressure_to_pa(v, ctx["pressure_unit"]) for v in values)


def _read_gain_mapping(value: Any, loc: Loc) -> Gains:
    g = to_section(value, loc)
    g.check_keys([key for key, _ in _GAIN_KEYS])
    defaults = _field_defaults(Gains)
    return Gains(**{
        key: g.get_float(key, defaults[key], positive=positive, nonnegative=not positive)
        for key, positive in _GAIN_KEYS
    })


def _read_gains(s: Section, k: str, ctx: dict[str, Any], default: Any) -> tuple[Gains, ...]:
    n = len(ctx["operating_points_pa"])
    value, loc = s.get(k, None), s.at(k)
    if isinstance(value, list):
        if len(value) != n:
            raise loc.error(
                f"expected one mapping of gains shared by all subsystems, or a list with one "
                f"mapping per operating point ({n}), got a list of length {len(value)}"
            )
        return tuple(_read_gain_mapping(v, loc.index(i)) for i, v in enumerate(value))
    if value is not None and not isinstance(value, dict):
        raise loc.error(
            f"expected a mapping of gains or a list of {n} mappings, got {describe(value)}"
        )
    return (_read_gain_mapping(value, loc),) * n


_INITIAL_Q_WORDS = ("operating_point", "rest", "measurement")


def _read_number_or_list(value: Any, loc: Loc, what: str) -> float | tuple[float, ...]:
    if isinstance(value, list):
        if not value:
            raise loc.error(f"expected {what}, got an empty list")
        return to_floats(value, loc)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return to_float(value, loc)
    raise loc.error(f"expected {what}, got {describe(value)}")


def _read_initial_q(s: Section, k: str, ctx: dict[str, Any],
                    default: str) -> str | float | tuple[float, ...]:
    value, loc = s.get(k, default), s.at(k)
    if isinstance(value, str):
        return to_str(value, loc, choices=_INITIAL_Q_WORDS)
    return _read_number_or_list(
        value, loc, "operating_point, rest, measurement, a number (rad, every coordinate) or "
        "a list of n numbers")


def _read_initial_qd(s: Section, k: str, ctx: dict[str, Any],
                     default: float) -> float | tuple[float, ...]:
    if k not in s:
        return default
    return _read_number_or_list(
        s.get(k), s.at(k), "a number (rad/s, every coordinate) or a list of n numbers")


def _read_release(s: Section, k: str, ctx: dict[str, Any], default: float) -> float:
    value = s.get_float(k, default)
    if not 0.0 < value <= 1.0:
        raise s.at(k).error(f"expected a number in (0, 1], got {describe(s.get(k))}")
    return value


@dataclass(frozen=True)
class _Key:
    """One observer setting: dataclass attribute, key path under ``observer:``, reader."""

    attr: str
    path: tuple[str, ...]
    read: _Reader


# Read in this order (a reader may use what earlier ones read, via ctx). To add a
# setting: one line here and one field in ObserverConfig.
_OBSERVER_KEYS: tuple[_Key, ...] = (
    _Key("pressure_unit", ("pressure_unit",), _choice(*PRESSURE_UNITS)),
    _Key("operating_points_pa", ("operating_points",), _read_operating_points),
    _Key("form", ("form",), _choice("scaled", "literal")),
    _Key("parameterization", ("parameterization",), _choice("acceleration", "torque")),
    _Key("model", ("model",), _choice("frozen", "linearized", "nonlinear")),
    _Key("measurement", ("measurement",), _choice("linear", "nonlinear")),
    _Key("method", ("discretization", "method"), _choice("implicit", "explicit")),
    _Key("substeps", ("discretization", "substeps"), _integer(1)),
    _Key("gains", ("gains",), _read_gains),
    _Key("hysteresis_pa", ("switching", "hysteresis"), _pressure(nonnegative=True)),
    _Key("initial_q", ("initial", "q"), _read_initial_q),
    _Key("initial_qd", ("initial", "qd"), _read_initial_qd),
    _Key("contact_threshold", ("contact", "threshold"), _number(positive=True, nullable=True)),
    _Key("contact_factor", ("contact", "factor"), _number(positive=True)),
    _Key("contact_release", ("contact", "release"), _read_release),
    _Key("contact_min_duration", ("contact", "min_duration"), _number(nonnegative=True)),
    _Key("contact_skip", ("contact", "skip"), _number(nonnegative=True)),
    _Key("pressure_step_pa", ("precompute", "pressure_step"), _pressure(positive=True)),
    _Key("tolerance", ("precompute", "tolerance"), _number(positive=True)),
    _Key("max_iterations", ("precompute", "max_iterations"), _integer(1)),
    _Key("torque_filter", ("torque_filter",), _number(nonnegative=True)),
    _Key("contact_estimator", ("contact", "estimator"), _choice("structured", "none")),
    _Key("torque_filter_phase", ("torque_filter_phase",), _choice("auto", "zero", "causal")),
)


def _allowed_keys() -> dict[tuple[str, ...], list[str]]:
    """Return the allowed keys of every (sub)section, from the table, in table order."""
    allowed: dict[tuple[str, ...], list[str]] = {}
    for key in _OBSERVER_KEYS:
        for depth in range(len(key.path)):
            names = allowed.setdefault(key.path[:depth], [])
            if key.path[depth] not in names:
                names.append(key.path[depth])
    return allowed


def _observer_from_section(root: Section, text: str) -> ObserverConfig:
    root.check_keys(("observer",))
    sections: dict[tuple[str, ...], Section] = {(): root.get_section("observer", required=True)}
    allowed = _allowed_keys()
    sections[()].check_keys(allowed[()])
    values: dict[str, Any] = {}
    defaults = _field_defaults(ObserverConfig)
    for key in _OBSERVER_KEYS:
        *parents, leaf = key.path
        for depth in range(1, len(parents) + 1):
            prefix = tuple(parents[:depth])
            if prefix not in sections:
                sub = sections[prefix[:-1]].get_section(prefix[-1])
                sub.check_keys(allowed[prefix])
                sections[prefix] = sub
        values[key.attr] = key.read(sections[tuple(parents)], leaf, values, defaults[key.attr])
    return ObserverConfig(**values, source=root.loc.source, text=text)


def parse_observer_config(text: str, source: str = "<string>") -> ObserverConfig:
    """Parse and validate an observer config given as text.

    Parameters
    ----------
    text : str
        The YAML text (top-level key ``observer``).
    source : str
        Name of the file for messages and :attr:`ObserverConfig.source`.

    Returns
    -------
    ObserverConfig

    Raises
    ------
    ConfigError
        On any syntax or validation error, with the key path.
    """
    return _observer_from_section(parse_document(text, source), text)


def load_observer_config(path: str | PathLike[str]) -> ObserverConfig:
    """Read, parse and validate an observer config file.

    Parameters
    ----------
    path : str or path-like
        The file (e.g. ``configs/observer.yaml``).

    Returns
    -------
    ObserverConfig

    Raises
    ------
    ConfigError
        If the file is missing or unreadable, or on any syntax or validation error.
    """
    text, root = load_document(path)
    return _observer_from_section(root, text)

