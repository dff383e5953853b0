"""Scenario files for ``softobs simulate`` (configs/scenarios/*.yaml).

Parsed once into an immutable :class:`Scenario`; :func:`run_scenario` turns it into a
log table (FORMATS.md "Simulated logs"). Schema, every key but ``truth``, ``duration``
and ``pressure`` optional::

    scenario:
      name: contact
      description: free text
      truth: nonlinear            # lpv | nonlinear
      duration: 6.0               # s
      rate: 240.0                 # Hz
      seed: 0                     # every random draw comes from this seed
      pressure_unit: psi          # psi | kPa | Pa, for every pressure in this file and the log
      pressure:                   # the true chamber pressure
        type: table               # constant | steps | ramp | table | smooth | sine | csv
        # constant: value | steps, table, smooth: times, values | ramp: start, end, t0, t1
        # sine: mean, amplitude, frequency (Hz), phase (rad) | csv: file (time, pressure)
      initial: {q: equilibrium, qd: 0.0}    # nonlinear: equilibrium | rest | list of n
      contacts:                   # nonlinear: point forces on the robot, world frame
        - {disc: 3, rim_deg: 180, force: [0.0, 1.0, 0.0], start: 2.0, end: 4.0, ramp: 0.05}
      lpv:                        # truth: lpv only
        subsystem: null           # 1-based subsystem to hold; null = switch on pressure
        on_switch: reset          # reset | continuous
        acceleration: 0.0         # rad/s^2, a number or n numbers (paper case 2)
        initial_qd: 0.0           # rad/s, a number or n numbers
        contact: {start: 2.0, end: 4.0, accel_max: 0.015}   # or torque_max (N m)
      noise: {markers: 0.0, marker_bias: 0.0, pressure: 0.0, jitter: 0.0}  # m, m, unit, s
      dropouts: {rate: 0.0, mean_length: 0.1}   # gaps per marker per second, s
      solver: {method: Radau, rtol: 1.0e-7, atol: 1.0e-9}
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from softobs import limits
from softobs.config.parse import pressure_to_pa
from softobs.config.schema import Section, load_document, parse_document, to_float, to_floats
from softobs.errors import ConfigError
from softobs.model.dynamics import Model, rim_point
from softobs.sim.profiles import Envelope, PointForce, Sine, Table
from softobs.sim.simulate import (
    Effects,
    measure,
    sample_times,
    simulate_lpv,
    simulate_nonlinear,
    to_frame,
)

PROFILE_KEYS = {
    "constant": ("value",), "steps": ("times", "values"), "table": ("times", "values"),
    "smooth": ("times", "values"), "ramp": ("start", "end", "t0", "t1"),
    "sine": ("mean", "amplitude", "frequency", "phase"), "csv": ("file",),
}


@dataclass(frozen=True)
class ContactSpec:
    """A point force from the file: disc 1-based, local point (3,), force (3,) N."""

    disc: int
    local: tuple
    force: tuple
    start: float
    end: float
    ramp: float


@dataclass(frozen=True)
class LpvSpec:
    """The ``lpv`` section of a scenario: the switched LPV plant's settings."""

    subsystem: int | None = None          # 0-based
    on_switch: str = "reset"
    acceleration: tuple | float = 0.0
    initial_qd: tuple | float = 0.0
    contact_start: float | None = None
    contact_end: float | None = None
    accel_max: float | None = None
    torque_max: float | None = None


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario file: what to simulate, its truth and effects, SI units."""

    name: str
    description: str
    truth: str
    duration: float
    rate: float
    seed: int
    pressure_unit: str
    pressure: object                      # Table | Sine, in Pa
    initial_q: object                     # 'equilibrium' | 'rest' | tuple
    initial_qd: object
    contacts: tuple
    lpv: LpvSpec
    effects: Effects
    solver: dict = field(default_factory=dict)
    source: str = "<string>"
    text: str = ""


def _profile(sec: Section, unit: str, base: Path):
    kind = sec.get_str("type", choices=tuple(PROFILE_KEYS))
    sec.check_keys(("type", *PROFILE_KEYS[kind]))
    if kind == "constant":
        return Table((0.0,), (pressure_to_pa(sec.get_float("value", nonnegative=True), unit),))
    if kind == "ramp":
        t0, t1 = sec.get_float("t0", nonnegative=True), sec.get_float("t1", nonnegative=True)
        if not t1 > t0:
            raise sec.at("t1").error(f"expected a time after t0 = {t0}, got {t1}")
        v = [pressure_to_pa(sec.get_float(k, nonnegative=True), unit) for k in ("start", "end")]
        return Table((t0, t1), tuple(v))
    if kind == "sine":
        return Sine(pressure_to_pa(sec.get_float("mean"), unit),
                    pressure_to_pa(sec.get_float("amplitude", nonnegative=True), unit),
                    sec.get_float("frequency", positive=True), sec.get_float("phase", 0.0))
    if kind == "csv":
        path = base / sec.get_str("file", nonempty=True)
        if path.is_char_device() or path.is_block_device():
            raise sec.at("file").error(f"{path}: is a device, not a file")
        if path.is_file():
            limits.check("input_bytes", path.stat().st_size, f"{path}: the file")
        try:
            df = pd.read_csv(path)
            times = df["time"].to_numpy(float)
            values = df["pressure"].to_numpy(float)
        except (OSError, KeyError, ValueError) as exc:
            raise sec.at("file").error(f"cannot read a time/pressure table from {path}: "
                                       f"{exc}") from None
        if times.size < 1 or np.any(np.diff(times) <= 0) or not np.all(np.isfinite(values)):
            raise sec.at("file").error(f"{path}: time must increase strictly and every "
                                       f"pressure must be a number")
        return Table(tuple(times), tuple(pressure_to_pa(values, unit)))
    times = sec.get_floats("times")
    values = sec.get_floats("values", len(times), nonnegative=True)
    if len(times) == 0 or np.any(np.diff(times) <= 0):
        raise sec.at("times").error("expected a non-empty, strictly increasing list of times")
    interp = {"steps": "steps", "table": "linear", "smooth": "smooth"}[kind]
    return Table(tuple(times), tuple(float(pressure_to_pa(v, unit)) for v in values), interp)


def _q_spec(value, loc, words):
    if isinstance(value, str):
        if value not in words:
            raise loc.error(f"expected one of {', '.join(words)} or a list of numbers, "
                            f"got '{value}'")
        return value
    if isinstance(value, list):
        return tuple(to_floats(value, loc))
    return to_float(value, loc)


def _contacts(sec: Section, key: str = "contacts") -> tuple:
    out = []
    for item, loc in sec.get_list(key, []) or []:
        if not isinstance(item, dict):
            raise loc.error("expected a mapping {disc, rim_deg or position, force, start, end}")
        c = Section(item, loc)
        c.check_keys(("disc", "rim_deg", "height", "position", "force", "start", "end", "ramp"))
        disc = c.get_int("disc", minimum=2)
        if ("rim_deg" in c) == ("position" in c):
            raise loc.error("give exactly one of rim_deg or position")
        local = (("rim", c.get_float("rim_deg"), c.get_float("height", 0.0))
                 if "rim_deg" in c else tuple(c.get_floats("position", 3)))
        start, end = c.get_float("start", nonnegative=True), c.get_float("end")
        if not end > start:
            raise c.at("end").error(f"expected a time after start = {start}, got {end}")
        out.append(ContactSpec(disc, local, tuple(c.get_floats("force", 3)), start, end,
                               c.get_float("ramp", 0.0, nonnegative=True)))
    return tuple(out)


def parse_contacts(sec: Section, key: str = "contacts") -> tuple:
    """Read the point forces under ``key`` of a section (the ``contacts`` format).

    Parameters
    ----------
    sec : Section
        The mapping that holds the list (a scenario, or a calibration log entry).
    key : str, optional
        Its key (``contacts`` in scenarios, ``loads`` in calibration files).

    Returns
    -------
    tuple of ContactSpec
        Disc 1-based (>= 2; the caller checks the upper bound against its robot).
    """
    return _contacts(sec, key)


def _lpv(sec: Section) -> LpvSpec:
    sec.check_keys(("subsystem", "on_switch", "acceleration", "initial_qd", "contact"))
    sub = sec.get("subsystem", None)
    if sub is not None:
        sub = sec.get_int("subsystem", minimum=1) - 1
    c = sec.get_section("contact")
    c.check_keys(("start", "end", "accel_max", "torque_max"))
    amax = c.get_float("accel_max", None, positive=True, nullable=True)
    tmax = c.get_float("torque_max", None, positive=True, nullable=True)
    start = c.get_float("start", None, nonnegative=True, nullable=True)
    end = c.get_float("end", None, nullable=True)
    if c.data:
        if start is None or end is None or not end > start:
            raise c.loc.error("a contact needs start and end, with end after start")
        if (amax is None) == (tmax is None):
            raise c.loc.error("give exactly one of accel_max (rad/s^2) or torque_max (N m)")
    return LpvSpec(sub, sec.get_str("on_switch", "reset", choices=("reset", "continuous")),
                   _q_spec(sec.get("acceleration", 0.0), sec.at("acceleration"), ()),
                   _q_spec(sec.get("initial_qd", 0.0), sec.at("initial_qd"), ()),
                   start, end, amax, tmax)


def parse_scenario(text: str, source: str = "<string>", base=None) -> Scenario:
    """Parse a scenario text; ``base`` is the folder for relative file paths."""
    root = parse_document(text, source)
    root.check_keys(("scenario",))
    sec = root.get_section("scenario", required=True)
    sec.check_keys(("name", "description", "truth", "duration", "rate", "seed",
                    "pressure_unit", "pressure", "initial", "contacts", "lpv", "noise",
                    "dropouts", "solver"))
    base = Path(source).parent if base is None else Path(base)
    unit = sec.get_str("pressure_unit", "psi", choices=("psi", "kPa", "Pa"))
    truth = sec.get_str("truth", choices=("lpv", "nonlinear"))
    ini = sec.get_section("initial")
    ini.check_keys(("q", "qd"))
    noise = sec.get_section("noise")
    noise.check_keys(("markers", "marker_bias", "pressure", "jitter"))
    drop = sec.get_section("dropouts")
    drop.check_keys(("rate", "mean_length"))
    solver = sec.get_section("solver")
    solver.check_keys(("method", "rtol", "atol"))
    scen = Scenario(
        name=sec.get_str("name", Path(source).stem), description=sec.get_str("description", ""),
        truth=truth, duration=sec.get_float("duration", positive=True),
        rate=sec.get_float("rate", 240.0, positive=True), seed=sec.get_int("seed", 0, minimum=0),
        pressure_unit=unit, pressure=_profile(sec.get_section("pressure", required=True), unit,
                                              base),
        initial_q=_q_spec(ini.get("q", "equilibrium"), ini.at("q"), ("equilibrium", "rest")),
        initial_qd=_q_spec(ini.get("qd", 0.0), ini.at("qd"), ()),
        contacts=_contacts(sec), lpv=_lpv(sec.get_section("lpv")),
        effects=Effects(
            marker_noise=noise.get_float("markers", 0.0, nonnegative=True),
            marker_bias=noise.get_float("marker_bias", 0.0, nonnegative=True),
            pressure_noise=float(pressure_to_pa(noise.get_float("pressure", 0.0,
                                                                nonnegative=True), unit)),
            jitter=noise.get_float("jitter", 0.0, nonnegative=True),
            dropout_rate=drop.get_float("rate", 0.0, nonnegative=True),
            dropout_mean=drop.get_float("mean_length", 0.1, positive=True)),
        solver=dict(method=solver.get_str("method", "Radau", choices=("Radau", "BDF")),
                    rtol=solver.get_float("rtol", 1e-7, positive=True),
                    atol=solver.get_float("atol", 1e-9, positive=True)),
        source=source, text=text)
    if truth == "lpv" and scen.contacts:
        raise sec.at("contacts").error("point forces need truth: nonlinear; the LPV plant "
                                       "takes generalized torques under lpv.contact")
    if truth == "nonlinear" and sec.get_section("lpv").data:
        raise sec.at("lpv").error("lpv settings need truth: lpv")
    check_cost(scen)
    return scen


#: the largest plausible pressure of a scenario, Pa (as the log reader's)
MAX_PRESSURE_PA = 1.0e8


def check_cost(scen: Scenario) -> int:
    """Count the samples the scenario asks for, refused beyond the limit.

    Checked when the scenario is read, before any work: ``duration x rate`` samples of
    markers, truth and pressure (``SOFTOBS_MAX_SAMPLES``).

    Parameters
    ----------
    scen : Scenario
        The parsed scenario.

    Returns
    -------
    int
        Its number of samples.

    Raises
    ------
    LimitError
        Too many samples.
    """
    n = scen.duration * scen.rate + 1.0
    limits.check("samples", n, f"{scen.source}: scenario.duration {scen.duration:g} s x "
                               f"scenario.rate {scen.rate:g} Hz")
    t = np.linspace(0.0, scen.duration, int(min(n, 10_001)))
    with np.errstate(all="ignore"):
        p = np.asarray(scen.pressure(t), dtype=float)
    if not np.all(np.abs(p) <= MAX_PRESSURE_PA):
        raise ConfigError(f"{scen.source}: scenario.pressure reaches {np.nanmax(np.abs(p)):.3g} "
                          f"Pa, not a chamber pressure (at most {MAX_PRESSURE_PA:g} Pa); check "
                          f"the values and scenario.pressure_unit")
    limits.check("samples", scen.effects.dropout_rate * scen.duration,
                 f"{scen.source}: scenario.dropouts.rate {scen.effects.dropout_rate:g} /s x "
                 f"scenario.duration {scen.duration:g} s (marker gaps)")
    return int(n)


def load_scenario(path) -> Scenario:
    """Read and parse a scenario file."""
    text, _ = load_document(path)
    return parse_scenario(text, str(path))


def _vector(value, n, what, source):
    if isinstance(value, tuple):
        if len(value) != n:
            raise ConfigError(f"{source}: {what}: expected {n} numbers (one per coordinate), "
                              f"got {len(value)}")
        return np.array(value, dtype=float)
    return np.full(n, float(value))


def _check_contacts(scen: Scenario, model: Model):
    forces = []
    for i, c in enumerate(scen.contacts):
        if c.disc > model.n_discs:
            raise ConfigError(f"{scen.source}: scenario.contacts[{i}].disc: the robot has "
                              f"discs 1..{model.n_discs}, got {c.disc}")
        k = c.disc - 1
        local = (rim_point(model.radius[k], c.local[1], c.local[2]) if c.local[0] == "rim"
                 else np.array(c.local))
        forces.append(PointForce(k, tuple(local), c.force, Envelope(c.start, c.end, c.ramp)))
    return forces


def run_scenario(scen: Scenario, model: Model, tables=None, progress=None) -> pd.DataFrame:
    """Simulate a scenario and return its log table (FORMATS.md).

    ``tables`` (:class:`softobs.model.tables.OperatingTables`) is needed for ``truth: lpv``.
    The random draws come from ``numpy.random.default_rng(scen.seed)`` in a fixed order:
    LPV contact torques, sample-time jitter, then the measurement effects.
    """
    rng = np.random.default_rng(scen.seed)
    n = model.n
    if scen.truth == "lpv":
        if tables is None:
            raise ValueError("run_scenario: truth 'lpv' needs operating-point tables")
        lp = scen.lpv
        if lp.subsystem is not None and lp.subsystem >= tables.n_points:
            raise ConfigError(f"{scen.source}: scenario.lpv.subsystem: the tables have "
                              f"subsystems 1..{tables.n_points}, got {lp.subsystem + 1}")
        torque_fn, events = None, ()
        if lp.contact_start is not None:
            if lp.accel_max is not None:        # tau = M_j a, a_i ~ U[-accel_max, 0]
                j = lp.subsystem if lp.subsystem is not None else 0
                tau = tables.M[j] @ (-lp.accel_max * rng.uniform(size=n))
            else:                               # tau_i ~ U[-torque_max, 0] (the paper)
                tau = -lp.torque_max * rng.uniform(size=n)
            env = Envelope(lp.contact_start, lp.contact_end, 0.0)

            def torque_fn(t, tau=tau, env=env):
                return env(t) * tau

            events = env.breakpoints
        time = sample_times(scen.duration, scen.rate, scen.effects.jitter, rng)
        truth = simulate_lpv(tables, time, scen.pressure, subsystem=lp.subsystem,
                             on_switch=lp.on_switch,
                             acceleration=_vector(lp.acceleration, n, "scenario.lpv."
                                                  "acceleration", scen.source),
                             torque_fn=torque_fn, events=events,
                             qd0=_vector(lp.initial_qd, n, "scenario.lpv.initial_qd",
                                         scen.source))
    else:
        forces = _check_contacts(scen, model)
        time = sample_times(scen.duration, scen.rate, scen.effects.jitter, rng)
        q0 = None
        if isinstance(scen.initial_q, tuple):
            q0 = _vector(scen.initial_q, n, "scenario.initial.q", scen.source)
        elif scen.initial_q == "rest":
            q0 = model.rest
        breaks = set(scen.pressure.breakpoints)
        for f in forces:
            breaks.update(f.envelope.breakpoints)
        truth = simulate_nonlinear(model, time, scen.pressure, forces, q0=q0,
                                   qd0=_vector(scen.initial_qd, n, "scenario.initial.qd",
                                               scen.source),
                                   breakpoints=tuple(sorted(breaks)), progress=progress,
                                   **scen.solver)
    markers, pressure = measure(model, truth, scen.effects, rng)
    # the log's pressure is in psi, the FORMATS.md default that estimate reads, whatever
    # unit the scenario file used for its own numbers
    return to_frame(model, truth, markers, pressure, "psi")
