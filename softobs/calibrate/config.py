"""The calibration file (CAL.yaml): parsed once into frozen dataclasses.

Schema (paths relative to the file; ``loads`` in the ``contacts`` format of the scenario
files: disc 1-based, ``rim_deg`` (optional ``height``) or ``position``, world-frame
``force`` in N, ``start``, ``end``, ``ramp`` in s)::

    calibration:
      logs:
        - log: sweep.csv.gz                  # free motion: no contact
        - log: weight_disc4.csv.gz           # a known load
          loads:
            - {disc: 4, rim_deg: 180, force: [0.0, -0.3, 0.0], start: 2.0, end: 14.0,
               ramp: 0.2}
          # optional per log: pressure (a separate pressure file), pressure_unit,
          # marker_unit, format (as softobs estimate)
      parameters: [springs, joint_stiffness, rest, damping, markers]   # default: all
      prior: {springs: 0.3, joint_stiffness: 0.5, rest: 0.05, damping: 0.5, markers: 0.005}

Prior spreads: relative (log-normal sd) for ``springs``, ``joint_stiffness`` and
``damping``; absolute for ``rest`` (rad) and ``markers`` (m, per coordinate of the
marker's position in its disc frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path

from softobs.config.schema import Section, load_document, parse_document, to_section, to_str
from softobs.sim.scenario import ContactSpec, parse_contacts

__all__ = ["GROUPS", "DEFAULT_PRIOR", "CalibrationConfig", "LogSpec", "load_calibration",
           "parse_calibration"]

#: the parameter groups, in the order of the parameter vector
GROUPS = ("springs", "joint_stiffness", "rest", "damping", "markers")

#: default prior spreads (relative for stiffness and damping, rad, m)
DEFAULT_PRIOR = {"springs": 0.3, "joint_stiffness": 0.5, "rest": 0.05, "damping": 0.5,
                 "markers": 0.005}

_LOG_KEYS = ("log", "loads", "pressure", "pressure_unit", "marker_unit", "format")


@dataclass(frozen=True)
class LogSpec:
    """One calibration log.

    Attributes
    ----------
    path : str
        The log, resolved against the calibration file's folder.
    loads : tuple of softobs.sim.scenario.ContactSpec
        Known point forces (empty: free motion).
    pressure_path : str or None
        A separate pressure file, resolved likewise.
    pressure_unit, marker_unit, fmt : str or None
        How to read it (as ``softobs estimate``).
    where : str
        The entry's place in the file, for messages (``CAL.yaml: calibration.logs[1]``).
    """

    path: str
    loads: tuple[ContactSpec, ...]
    pressure_path: str | None
    pressure_unit: str
    marker_unit: str | None
    fmt: str
    where: str


@dataclass(frozen=True)
class CalibrationConfig:
    """A parsed calibration file.

    Attributes
    ----------
    logs : tuple of LogSpec
    parameters : tuple of str
        The groups to identify (a subset of :data:`GROUPS`, in that order).
    prior : dict
        Prior spread per group (every group of :data:`GROUPS`).
    source, text : str
        The file as given and its exact text.
    """

    logs: tuple[LogSpec, ...]
    parameters: tuple[str, ...]
    prior: dict
    source: str = "<string>"
    text: str = ""


def _log(value, loc, base: Path) -> LogSpec:
    sec = to_section(value, loc, nullable=False)
    sec.check_keys(_LOG_KEYS)
    path = sec.get_str("log", nonempty=True)
    pressure = sec.get_str("pressure") if sec.get("pressure", None) is not None else None
    unit = (sec.get_str("marker_unit", choices=("m", "cm", "mm"))
            if sec.get("marker_unit", None) is not None else None)
    return LogSpec(
        path=str(base / path), loads=parse_contacts(sec, "loads"),
        pressure_path=None if pressure is None else str(base / pressure),
        pressure_unit=sec.get_str("pressure_unit", "psi", choices=("psi", "kPa", "Pa")),
        marker_unit=unit,
        fmt=sec.get_str("format", "auto", choices=("auto", "softobs", "motive", "vicon", "c3d")),
        where=f"{loc.source}: {loc.path}")


def _from_section(root: Section, text: str, base: Path) -> CalibrationConfig:
    root.check_keys(("calibration",))
    sec = root.get_section("calibration", required=True)
    sec.check_keys(("logs", "parameters", "prior"))
    items = sec.get_list("logs")
    if not items:
        raise sec.at("logs").error("expected at least one log")
    logs = tuple(_log(v, loc, base) for v, loc in items)
    params = GROUPS
    if "parameters" in sec:
        chosen = []
        for v, loc in sec.get_list("parameters"):
            name = to_str(v, loc, choices=GROUPS)
            if name in chosen:
                raise loc.error(f"'{name}' is listed twice")
            chosen.append(name)
        if not chosen:
            raise sec.at("parameters").error(f"expected some of {', '.join(GROUPS)}")
        params = tuple(g for g in GROUPS if g in chosen)
    prior = dict(DEFAULT_PRIOR)
    psec = sec.get_section("prior")
    psec.check_keys(GROUPS)
    for g in GROUPS:
        prior[g] = psec.get_float(g, DEFAULT_PRIOR[g], positive=True)
    return CalibrationConfig(logs, params, prior, root.loc.source, text)


def parse_calibration(text: str, source: str = "<string>", base=None) -> CalibrationConfig:
    """Parse a calibration text.

    Parameters
    ----------
    text : str
        The YAML text (top-level key ``calibration``).
    source : str, optional
        Its name for messages.
    base : path-like, optional
        Folder the log paths are relative to (default: the folder of ``source``).

    Returns
    -------
    CalibrationConfig

    Raises
    ------
    ConfigError
        With the file and key path of the problem.
    """
    base = Path(source).parent if base is None else Path(base)
    return _from_section(parse_document(text, source), text, base)


def load_calibration(path: str | PathLike[str]) -> CalibrationConfig:
    """Read and parse a calibration file; log paths are relative to its folder.

    Parameters
    ----------
    path : path-like
        The CAL.yaml file.

    Returns
    -------
    CalibrationConfig
    """
    text, root = load_document(path)
    return _from_section(root, text, Path(path).parent)
