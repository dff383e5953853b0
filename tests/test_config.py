"""Tests of softobs.config.schema and softobs.config.parse: the shipped configs, the broadcasting
forms, every validation error (message and key path), and robustness to mangled input."""

from __future__ import annotations

import copy
import math
import re
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from softobs.config import schema
from softobs.config.parse import (
    PSI,
    DiscSpec,
    Gains,
    ObserverConfig,
    RobotConfig,
    load_observer_config,
    load_robot_config,
    pa_to_pressure,
    parse_observer_config,
    parse_robot_config,
    pressure_to_pa,
)
from softobs.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
ROBOT_YAML = ROOT / "configs" / "robot.yaml"
OBSERVER_YAML = ROOT / "configs" / "observer.yaml"
R = 0.016


# --------------------------------------------------------------------------------------
# Small configs built in the tests
# --------------------------------------------------------------------------------------


def base_robot() -> dict:
    """A valid three-disc robot (two threads, n = 10) as a plain dict."""
    return {
        "robot": {
            "name": "small",
            "discs": [
                {"radius": 0.02, "mass": 0.0},
                {"radius": 0.02, "mass": 0.01},
                {"radius": 0.01, "mass": 0.02},
            ],
            "disc_shape": "ring",
            "threads": {"length": [0.05, 0.06]},
            "gravity": [0.0, -9.81, 0.0],
            "rest": [0.0, 0.1, 0.0, 0.1, 0.0, 0.0, 0.2, 0.0, 0.2, 0.0],
            "springs": [
                {"origin_deg": 90, "insertion_deg": 90, "stiffness": 100.0},
                {"origin_deg": 270, "insertion_deg": 270, "stiffness": 100.0, "damping": 1.0},
            ],
            "joint_stiffness": 1.0,
            "markers": [
                {"name": "a", "disc": 2, "rim_deg": 90},
                {"name": "b", "disc": 3, "rim_deg": 180},
            ],
        }
    }


def dump(data: dict) -> str:
    return yaml.safe_dump(data, sort_keys=False)


_DELETE = object()


def robot_with(**changes) -> RobotConfig:
    """Parse the base robot with top-level robot keys replaced (_DELETE = remove)."""
    data = base_robot()
    for key, value in changes.items():
        if value is _DELETE:
            del data["robot"][key]
        else:
            data["robot"][key] = value
    return parse_robot_config(dump(data))


def observer_text(**observer) -> str:
    data = {"observer": {"operating_points": [1.5, 2.5, 3.0, 3.5]}}
    data["observer"].update(observer)
    return dump(data)


# --------------------------------------------------------------------------------------
# The shipped configs
# --------------------------------------------------------------------------------------


def test_reference_robot_matches_model_section_7():
    robot = load_robot_config(ROBOT_YAML)
    assert robot.name == "reference-4disc"
    assert (robot.n_discs, robot.n_threads, robot.n_coords) == (4, 3, 15)
    assert [d.radius for d in robot.discs] == [R] * 4
    assert [d.mass for d in robot.discs] == [0.0, 0.022, 0.026, 0.030]
    assert robot.disc_shape == "ring"
    for d in robot.discs:  # ring inertia
        assert d.inertia == pytest.approx((d.mass * R**2 / 2, d.mass * R**2 / 2, d.mass * R**2))
    assert robot.lengths == (0.07, 0.09, 0.07)
    assert robot.gravity == (0.0, -9.81, 0.0)
    assert robot.rest == (0.0, 0.15, 0.04, 0.15, 0.0, 0.0, 0.19, 0.04, 0.19, 0.0,
                          0.0, 0.15, 0.04, 0.15, 0.0)
    assert len(robot.springs) == 3
    for pair in robot.springs:
        assert [s.origin_deg for s in pair] == [45, 90, 135, 180, 225, 270, 315]
        assert all(s.insertion_deg == s.origin_deg for s in pair)
        assert all(s.stiffness == 1000.0 and s.damping == 2.0 for s in pair)
        assert all(s.rest_length is None for s in pair)
    assert robot.joint_stiffness == (1.5,) * 15
    assert robot.joint_damping == (0.0,) * 15
    assert robot.mass_damping == 30.0
    assert robot.pressure_area is None
    assert robot.effective_pressure_area == pytest.approx(math.pi * R**2)
    assert robot.marker_names == ("m1", "m2", "m3", "m4", "m5", "m6", "m7")
    assert [m.disc for m in robot.markers] == [2, 2, 3, 3, 4, 4, 4]
    at = {90: (R, R, 0.0), 270: (-R, R, 0.0), 180: (0.0, 2 * R, 0.0)}
    expected = [at[90], at[270], at[90], at[270], at[90], at[270], at[180]]
    for marker, position in zip(robot.markers, expected, strict=True):
        assert marker.position == pytest.approx(position, abs=1e-15)
    assert robot.coord_names[:6] == ("alpha1", "beta1", "gamma1", "psi1", "phi1", "alpha2")
    assert robot.coord_names[-1] == "phi3" and len(robot.coord_names) == 15
    assert robot.source == str(ROBOT_YAML)
    assert robot.text == ROBOT_YAML.read_text(encoding="utf-8")


def test_reference_observer_defaults():
    obs = load_observer_config(OBSERVER_YAML)
    assert obs.pressure_unit == "psi"
    assert obs.operating_points_pa == pytest.approx([1.5 * PSI, 2.5 * PSI, 3.0 * PSI, 3.5 * PSI])
    assert obs.operating_points == pytest.approx((1.5, 2.5, 3.0, 3.5))
    assert obs.n_subsystems == 4
    assert (obs.form, obs.parameterization, obs.model, obs.measurement) == (
        "scaled", "acceleration", "nonlinear", "nonlinear")
    assert (obs.method, obs.substeps) == ("implicit", 1)
    assert obs.gains == (Gains(2.0, 0.0, 1.5, 0.0, 1.1, 0.0, 100.0),) * 4
    assert obs.hysteresis_pa == 0.0
    assert obs.initial_q == "operating_point" and obs.initial_qd == 0.0
    assert obs.contact_threshold is None
    assert (obs.contact_factor, obs.contact_release, obs.contact_min_duration) == (15.0, 0.5, 0.05)
    assert obs.pressure_step_pa == pytest.approx(0.05 * PSI)
    assert (obs.tolerance, obs.max_iterations) == (1e-10, 50)
    assert obs.torque_filter == 0.25
    assert obs.source == str(OBSERVER_YAML)
    assert obs.text == OBSERVER_YAML.read_text(encoding="utf-8")
    obs.check_against(load_robot_config(ROBOT_YAML))


def test_minimal_observer_equals_shipped_one():
    minimal = parse_observer_config("observer:\n  operating_points: [1.5, 2.5, 3.0, 3.5]\n")
    shipped = load_observer_config(OBSERVER_YAML)
    fields = [f for f in ObserverConfig.__dataclass_fields__ if f not in ("source", "text")]
    for name in fields:
        assert getattr(minimal, name) == getattr(shipped, name), name


def test_configs_are_frozen():
    robot = load_robot_config(ROBOT_YAML)
    with pytest.raises(AttributeError):
        robot.name = "x"  # type: ignore[misc]
    with pytest.raises(AttributeError):
        robot.discs[0].radius = 1.0  # type: ignore[misc]
    hash(robot)


def test_units():
    assert PSI == 0.45359237 * 9.80665 / 0.0254**2   # the definition of the psi
    assert pressure_to_pa(2.0, "psi") == 2.0 * PSI
    assert pressure_to_pa(3.0, "kPa") == 3000.0
    assert pressure_to_pa(5.0, "Pa") == 5.0
    assert pa_to_pressure(pressure_to_pa(1.25, "psi"), "psi") == pytest.approx(1.25)
    with pytest.raises(ValueError, match="unknown pressure unit 'bar'"):
        pressure_to_pa(1.0, "bar")
    obs = parse_observer_config(dump({"observer": {
        "operating_points": [10, 20], "pressure_unit": "kPa",
        "switching": {"hysteresis": 0.5}, "precompute": {"pressure_step": 1.0}}}))
    assert obs.operating_points_pa == (10000.0, 20000.0)
    assert obs.hysteresis_pa == 500.0 and obs.pressure_step_pa == 1000.0
    obs = parse_observer_config("observer: {operating_points: [0, 1000], pressure_unit: Pa}")
    assert obs.operating_points_pa == (0.0, 1000.0)
    assert obs.pressure_step_pa == pytest.approx(0.05 * PSI)  # default does not follow the unit


# --------------------------------------------------------------------------------------
# Broadcasting and resolved forms
# --------------------------------------------------------------------------------------


def test_base_robot_resolves():
    robot = parse_robot_config(dump(base_robot()))
    assert robot.source == "<string>"
    assert robot.n_coords == 10 and robot.coord_names[-1] == "phi2"
    assert robot.springs[0] == robot.springs[1] and len(robot.springs[0]) == 2
    assert robot.springs[0][0].damping == 0.0 and robot.springs[0][1].damping == 1.0
    assert robot.joint_stiffness == (1.0,) * 10
    assert robot.joint_damping == (0.0,) * 10 and robot.mass_damping == 0.0
    assert robot.markers[1].position == (0.0, 0.02, 0.0)  # rim 180 on disc 3 (r = 0.01)
    assert robot.markers[0].position == (0.02, 0.02, 0.0)


def test_rest_per_thread_equals_flat():
    flat = robot_with()
    nested = robot_with(rest=[[0.0, 0.1, 0.0, 0.1, 0.0], [0.0, 0.2, 0.0, 0.2, 0.0]])
    assert nested.rest == flat.rest


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (2.0, (2.0,) * 10),
        (3, (3.0,) * 10),
        ([1, 2, 3, 4, 5], (1.0, 2.0, 3.0, 4.0, 5.0) * 2),
        ([[1, 2, 3, 4, 5], [6, 7, 8, 9, 10]], tuple(float(i) for i in range(1, 11))),
        (list(range(10)), tuple(float(i) for i in range(10))),
    ],
)
def test_joint_stiffness_and_damping_forms(value, expected):
    assert robot_with(joint_stiffness=value).joint_stiffness == expected
    assert robot_with(joint_damping=value).joint_damping == expected


def test_springs_per_pair():
    pair1 = [{"origin_deg": 0, "insertion_deg": 10, "stiffness": 5.0, "rest_length": 0.05}]
    pair2 = [{"origin_deg": 20, "insertion_deg": 30, "stiffness": 6.0},
             {"origin_deg": 40, "insertion_deg": 50, "stiffness": 7.0}]
    robot = robot_with(springs=[pair1, pair2])
    assert len(robot.springs) == 2
    assert robot.springs[0][0].rest_length == 0.05
    assert [s.stiffness for s in robot.springs[1]] == [6.0, 7.0]
    assert robot_with(springs=_DELETE).springs == ((), ())
    assert robot_with(springs=[]).springs == ((), ())


def test_threads_length_scalar_broadcasts():
    data = base_robot()
    data["robot"]["threads"]["length"] = 0.05
    assert parse_robot_config(dump(data)).lengths == (0.05, 0.05)


def test_inertia_from_shape_or_explicit():
    data = base_robot()
    data["robot"]["disc_shape"] = "disc"
    data["robot"]["discs"][2]["inertia"] = [1e-6, 2e-6, 3e-6]
    robot = parse_robot_config(dump(data))
    m, r = 0.01, 0.02
    assert robot.discs[1] == DiscSpec(r, m, (m * r * r / 4, m * r * r / 4, m * r * r / 2))
    assert robot.discs[2].inertia == (1e-6, 2e-6, 3e-6)


def test_marker_position_and_height():
    robot = robot_with(markers=[
        {"name": "p", "disc": 3, "position": [0.001, 0.002, 0.003]},
        {"name": "h", "disc": 2, "rim_deg": 90, "height": 0.004},
        {"name": "r", "disc": 1, "rim_deg": 30},
    ])
    assert robot.markers[0].position == (0.001, 0.002, 0.003)
    assert robot.markers[1].position == (0.02, 0.02, 0.004)
    assert robot.markers[2].position == pytest.approx(
        (0.02 * 0.5, 0.02 * (1 - math.cos(math.radians(30))), 0.0))
    assert robot.marker_names == ("p", "h", "r")


def test_yaml12_exponent_floats_and_pressure_area():
    text = dump(base_robot()).replace("mass: 0.01", "mass: 1e-2") + "  pressure_area: 2E-4\n"
    robot = parse_robot_config(text)
    assert robot.discs[1].mass == 0.01
    assert robot.pressure_area == 2e-4 == robot.effective_pressure_area


def test_observer_gains_per_operating_point():
    gains = [{"k1": 3.0}, {"L": 100.0}, {}, {"k2": 0.5, "k6": 1.0}]
    obs = parse_observer_config(observer_text(gains=gains))
    assert obs.gains[0] == Gains(k1=3.0)
    assert obs.gains[1] == Gains(L=100.0)
    assert obs.gains[2] == Gains()
    assert obs.gains[3] == Gains(k2=0.5, k6=1.0)
    shared = parse_observer_config(observer_text(gains={"L": 50}))
    assert shared.gains == (Gains(L=50.0),) * 4


def test_observer_initial_forms():
    robot = parse_robot_config(dump(base_robot()))
    obs = parse_observer_config(observer_text(initial={"q": "rest", "qd": [0.0] * 10}))
    assert obs.initial_q == "rest" and obs.initial_qd == (0.0,) * 10
    obs.check_against(robot)
    assert obs.initial_qd_vector(10) == (0.0,) * 10
    obs = parse_observer_config(observer_text(initial={"q": 0.1, "qd": 0.5}))
    assert obs.initial_q == 0.1 and obs.initial_q_vector(3) == (0.1, 0.1, 0.1)
    assert obs.initial_qd_vector(2) == (0.5, 0.5)
    obs = parse_observer_config(observer_text(initial={"q": list(range(10))}))
    assert obs.initial_q == tuple(float(i) for i in range(10))
    obs.check_against(robot)
    obs = parse_observer_config(observer_text(initial=None, contact=None))  # null sections
    assert obs.initial_q == "operating_point" and obs.contact_factor == 15.0


def test_observer_other_settings():
    obs = parse_observer_config(observer_text(
        form="literal", parameterization="torque", model="nonlinear", measurement="nonlinear",
        discretization={"method": "explicit", "substeps": 20},
        contact={"threshold": 0.02, "release": 1.0, "min_duration": 0},
        precompute={"tolerance": 1e-8, "max_iterations": 5}, torque_filter=0.02,
    ))
    assert obs.torque_filter == 0.02
    assert (obs.form, obs.parameterization, obs.model, obs.measurement) == (
        "literal", "torque", "nonlinear", "nonlinear")
    assert (obs.method, obs.substeps) == ("explicit", 20)
    assert (obs.contact_threshold, obs.contact_release, obs.contact_min_duration) == (
        0.02, 1.0, 0.0)
    assert (obs.tolerance, obs.max_iterations) == (1e-8, 5)


# --------------------------------------------------------------------------------------
# Robot errors
# --------------------------------------------------------------------------------------


def _set(path: str, value):
    """Mutation: set (or, with _DELETE, remove) the value at a dotted path with [i]."""

    def apply(data):
        keys = re.findall(r"[^.\[\]]+|\[\d+\]", path)
        node = data
        for key in keys[:-1]:
            node = node[int(key[1:-1])] if key.startswith("[") else node[key]
        last = keys[-1]
        if value is _DELETE:
            del node[last]
        elif last.startswith("["):
            node[int(last[1:-1])] = value
        else:
            node[last] = value
        return data

    return apply


ROBOT_ERRORS = [
    ("robot.disc_shap", "ring",
     "<string>: robot.disc_shap: unknown key; did you mean 'disc_shape'?"),
    ("robot.zzz", 1, "robot.zzz: unknown key; allowed keys: name, discs, disc_shape, threads"),
    ("robot.discs[2].radius", -0.01,
     "<string>: robot.discs[2].radius: expected a positive number, got -0.01"),
    ("robot.discs[1].radius", 0, "robot.discs[1].radius: expected a positive number, got 0"),
    ("robot.discs[1].radius", "big",
     "robot.discs[1].radius: expected a positive number, got 'big'"),
    ("robot.discs[1].radius", True, "robot.discs[1].radius: expected a positive number, got true"),
    ("robot.discs[1].radius", None, "robot.discs[1].radius: expected a positive number, got null"),
    ("robot.discs[1].radius", float("nan"), "robot.discs[1].radius: expected a finite number"),
    ("robot.discs[1].radius", float("inf"), "robot.discs[1].radius: expected a finite number"),
    ("robot.discs[1].radius", 10**400, re.compile(
        r"robot\.discs\[1\]\.radius: expected a positive number, "
        r"got an integer of about 40\d digits")),
    ("robot.discs[1].radius", _DELETE, "robot.discs[1].radius: required key is missing"),
    ("robot.discs[1].mass", -1.0, "robot.discs[1].mass: expected a non-negative number, got -1.0"),
    ("robot.discs[1].shape", "ring", "robot.discs[1].shape: unknown key; allowed keys: radius"),
    ("robot.discs[1].inertia", [1.0, 2.0],
     "robot.discs[1].inertia: expected a list of 3 numbers, got a list of length 2"),
    ("robot.discs[1].inertia", [1.0, -2.0, 1.0],
     "robot.discs[1].inertia[1]: expected a non-negative number, got -2.0"),
    ("robot.discs[1]", [0.02, 0.01], "robot.discs[1]: expected a mapping, got a list of length 2"),
    ("robot.discs", [{"radius": 0.02, "mass": 0.0}],
     "robot.discs: expected at least 2 discs (the root first), got 1"),
    ("robot.discs", {"radius": 0.02}, "robot.discs: expected a list, got a mapping"),
    ("robot.discs", _DELETE, "<string>: robot.discs: required key is missing"),
    ("robot.disc_shape", "rings",
     "robot.disc_shape: expected one of ring, disc, got 'rings' (did you mean 'ring'?)"),
    ("robot.name", 3, "robot.name: expected a string, got 3"),
    ("robot.name", "  ", "robot.name: expected a non-empty string"),
    ("robot.threads", _DELETE, "robot.threads: required key is missing"),
    ("robot.threads.length", [0.05],
     "robot.threads.length: expected a number or a list of 2 numbers, got a list of length 1"),
    ("robot.threads.length", [0.05, 0.0],
     "robot.threads.length[1]: expected a positive number, got 0.0"),
    ("robot.threads.length", -0.05, "robot.threads.length: expected a positive number, got -0.05"),
    ("robot.threads.lenght", 0.05, "robot.threads.lenght: unknown key; did you mean 'length'?"),
    ("robot.gravity", [0.0, -9.81],
     "robot.gravity: expected a list of 3 numbers, got a list of length 2"),
    ("robot.gravity", 9.81, "robot.gravity: expected a list of 3 numbers, got 9.81"),
    ("robot.gravity", [0.0, "down", 0.0], "robot.gravity[1]: expected a number, got 'down'"),
    ("robot.rest", [0.0, 0.1, 0.0, 0.1, 0.0],
     "robot.rest: expected a flat list of 10 numbers or 2 lists of 5 (one per thread), got a "
     "list of length 5"),
    ("robot.rest", [[0.0, 0.1, 0.0, 0.1, 0.0]],
     "robot.rest: expected 2 lists of 5 (one per thread), got a list of length 1"),
    ("robot.rest", [[0.0, 0.1, 0.0, 0.1, 0.0], [0.0, 0.1, 0.0]],
     "robot.rest[1]: expected a list of 5 numbers, got a list of length 3"),
    ("robot.rest", [[0.0, 0.1, 0.0, 0.1, 0.0], 0.5],
     "robot.rest[1]: expected a list of 5 numbers, got 0.5"),
    ("robot.rest", 0.1, "robot.rest: expected a flat list of 10 numbers"),
    ("robot.rest", _DELETE, "robot.rest: required key is missing"),
    ("robot.joint_stiffness", [1.0, 1.0, 1.0, 1.0],
     "robot.joint_stiffness: expected a number, a list of 5 numbers (every thread), a flat "
     "list of 10 numbers or 2 lists of 5 (one per thread), got a list of length 4"),
    ("robot.joint_stiffness", -1.0,
     "robot.joint_stiffness: expected a non-negative number, got -1.0"),
    ("robot.joint_stiffness", [1.0, 1.0, -1.0, 1.0, 1.0],
     "robot.joint_stiffness[2]: expected a non-negative number, got -1.0"),
    ("robot.joint_stiffness", [[1.0] * 5, [1.0] * 5, [1.0] * 5],
     "robot.joint_stiffness: expected 2 lists of 5 (one per thread), got a list of length 3"),
    ("robot.joint_stiffness", "stiff", "robot.joint_stiffness: expected a number, a list of 5"),
    ("robot.joint_damping", -0.1, "robot.joint_damping: expected a non-negative number, got -0.1"),
    ("robot.joint_damping", [[0.0] * 5, [0.0, 0.0, 0.0, 0.0, -2.0]],
     "robot.joint_damping[1][4]: expected a non-negative number, got -2.0"),
    ("robot.mass_damping", -30.0, "robot.mass_damping: expected a non-negative number, got -30.0"),
    ("robot.pressure_area", 0.0,
     "robot.pressure_area: expected a positive number or null, got 0.0"),
    ("robot.pressure_area", -1e-4, "robot.pressure_area: expected a positive number or null"),
    ("robot.springs[0].stiffness", -100.0,
     "robot.springs[0].stiffness: expected a non-negative number, got -100.0"),
    ("robot.springs[1].damping", -1.0,
     "robot.springs[1].damping: expected a non-negative number, got -1.0"),
    ("robot.springs[1].rest_length", -0.01,
     "robot.springs[1].rest_length: expected a non-negative number or null, got -0.01"),
    ("robot.springs[0].origin_deg", _DELETE,
     "robot.springs[0].origin_deg: required key is missing"),
    ("robot.springs[0].stifness", 1.0,
     "robot.springs[0].stifness: unknown key; did you mean 'stiffness'?"),
    ("robot.springs[0].insertion_deg", "90",
     "robot.springs[0].insertion_deg: expected a number, got '90'"),
    ("robot.springs", [[{"origin_deg": 0, "insertion_deg": 0, "stiffness": 1.0}]],
     "robot.springs: expected one list of springs per pair of neighbouring discs (2), got 1"),
    ("robot.springs", [[], {"origin_deg": 0, "insertion_deg": 0, "stiffness": 1.0}],
     "robot.springs[1]: expected a list of springs (as springs[0]), got a mapping"),
    ("robot.springs", [{"origin_deg": 0, "insertion_deg": 0, "stiffness": 1.0}, []],
     "robot.springs[1]: expected a mapping, got a list of length 0"),
    ("robot.springs", [[], [{"origin_deg": 0, "insertion_deg": 0, "stiffness": -1.0}]],
     "robot.springs[1][0].stiffness: expected a non-negative number, got -1.0"),
    ("robot.springs", {"origin_deg": 0}, "robot.springs: expected a list, got a mapping"),
    ("robot.markers[1].disc", 5,
     "robot.markers[1].disc: disc 5 does not exist; the robot has discs 1..3 (1 = root)"),
    ("robot.markers[1].disc", 0, "robot.markers[1].disc: disc 0 does not exist"),
    ("robot.markers[1].disc", 2.0, "robot.markers[1].disc: expected an integer, got 2.0"),
    ("robot.markers[1].disc", True, "robot.markers[1].disc: expected an integer, got true"),
    ("robot.markers[1].position", [0.0, 0.0, 0.0],
     "<string>: robot.markers[1]: give either rim_deg or position, not both"),
    ("robot.markers[1].rim_deg", _DELETE,
     "robot.markers[1]: give rim_deg (a rim point, degrees) or position"),
    ("robot.markers[1]", {"name": "b", "disc": 3, "position": [0.0, 0.0]},
     "robot.markers[1].position: expected a list of 3 numbers, got a list of length 2"),
    ("robot.markers[1]", {"name": "b", "disc": 3, "position": [0.0, 0.0, 0.0], "height": 0.1},
     "robot.markers[1].height: height goes with rim_deg"),
    ("robot.markers[1].name", "a",
     "robot.markers[1].name: duplicate marker name 'a' (also robot.markers[0])"),
    ("robot.markers[1].name", _DELETE, "robot.markers[1].name: required key is missing"),
    ("robot.markers[1].nmae", "c", "robot.markers[1].nmae: unknown key; did you mean 'name'?"),
    ("robot.markers[0].rim_deg", "ninety",
     "robot.markers[0].rim_deg: expected a number, got 'ninety'"),
    ("robot.markers", [], "robot.markers: expected at least one marker"),
    ("robot.markers", _DELETE, "robot.markers: required key is missing"),
    ("robot.markers", None, "robot.markers: expected at least one marker"),
]


@pytest.mark.parametrize(("path", "value", "message"), ROBOT_ERRORS,
                         ids=[f"{p}={v!r}"[:60] for p, v, _ in ROBOT_ERRORS])
def test_robot_errors(path, value, message):
    text = dump(_set(path, value)(base_robot()))
    pattern = message if isinstance(message, re.Pattern) else re.escape(message)
    with pytest.raises(ConfigError, match=pattern):
        parse_robot_config(text)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("robot: [1, 2\n", "<string>: line 2, column 1: YAML syntax error: expected ',' or ']'"),
        ("robot:\n  name: a\n\tdiscs: []\n", "<string>: line 3, column 1: YAML syntax error: "),
        ("robot:\n  name: a\n  name: b\n",
         "<string>: line 3, column 3: YAML syntax error: duplicate key 'name'"),
        ("robot:\n  name: a\x00\n", "<string>: line 2, column 10: YAML syntax error: "
                                     "unacceptable character #x0000"),
        ("a: 2001-02-30\n", "<string>: line 1, column 4: YAML syntax error: cannot interpret"),
        ("", "<string>: the file is empty (or only comments); expected a mapping"),
        ("# only a comment\n", "<string>: the file is empty"),
        ("- robot\n", "<string>: expected a mapping at the top level, got a list of length 1"),
        ("42\n", "<string>: expected a mapping at the top level, got 42"),
        ("robto: {}\n", "<string>: robto: unknown key; did you mean 'robot'?"),
        ("observer: {}\n", "<string>: observer: unknown key; allowed keys: robot"),
        ("robot: 3\n", "<string>: robot: expected a mapping, got 3"),
        ("robot:\n", "<string>: robot.discs: required key is missing"),
        ("[" * 5000, "<string>: YAML syntax error"),
    ],
)
def test_robot_document_errors(text, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        parse_robot_config(text)


def test_merge_keys_are_not_duplicates():
    text = dump(base_robot()).replace("  springs:\n", (
        "  springs:\n"
        "  - &s {origin_deg: 0, insertion_deg: 0, stiffness: 1.0}\n"
        "  - {<<: *s, origin_deg: 10}\n"), 1)
    robot = parse_robot_config(text)
    assert [s.origin_deg for s in robot.springs[0][:2]] == [0.0, 10.0]
    assert robot.springs[0][1].stiffness == 1.0


def test_a_config_and_a_log_that_cannot_be_read_say_the_same(tmp_path):
    """One message for each fault, whether the file is a config or a log."""
    from softobs.config.schema import read_text
    from softobs.errors import DataError
    from softobs.io.text import read_bytes

    for path in (tmp_path / "nope.yaml", tmp_path, "/dev/null"):
        with pytest.raises(ConfigError) as config:
            read_text(path)
        with pytest.raises(DataError) as log:
            read_bytes(str(path))
        assert str(config.value) == str(log.value)


def test_file_errors_name_the_file(tmp_path):
    missing = tmp_path / "nope.yaml"
    said = f"{missing}: file not found (looked for {missing}); check the path"
    with pytest.raises(ConfigError, match=re.escape(said)):
        load_robot_config(missing)
    folder = f"{tmp_path}: is a folder, not a file; give the file's path"
    with pytest.raises(ConfigError, match=re.escape(folder)):
        load_observer_config(tmp_path)
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"robot:\n  name: \xff\xfe\n")
    with pytest.raises(ConfigError, match=re.escape(f"{bad}: line 2: not valid UTF-8 text")):
        load_robot_config(bad)
    data = base_robot()
    data["robot"]["discs"][2]["radius"] = -0.01
    path = tmp_path / "robot.yaml"
    path.write_text(dump(data), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_robot_config(str(path))
    assert str(info.value) == (
        f"{path}: robot.discs[2].radius: expected a positive number, got -0.01")


def test_text_is_exact(tmp_path):
    text = dump(base_robot()).replace("\n", "\r\n")
    path = tmp_path / "crlf.yaml"
    path.write_bytes(text.encode("utf-8"))
    robot = load_robot_config(path)
    assert robot.text == text and robot.source == str(path)


# --------------------------------------------------------------------------------------
# Observer errors
# --------------------------------------------------------------------------------------

OBSERVER_ERRORS = [
    ({"operating_points": _DELETE}, "<string>: observer.operating_points: required key is missing"),
    ({"operating_points": []}, "observer.operating_points: expected at least one operating point"),
    ({"operating_points": [1.5, 2.5, 2.5]},
     "observer.operating_points[2]: operating points must be strictly increasing; 2.5 follows 2.5"),
    ({"operating_points": [3.0, 1.0]}, "observer.operating_points[1]: operating points must be"),
    ({"operating_points": [-1.0, 1.0]},
     "observer.operating_points[0]: expected a non-negative number, got -1.0"),
    ({"operating_points": 1.5}, "observer.operating_points: expected a list of numbers, got 1.5"),
    ({"operating_point": [1.0]},
     "observer.operating_point: unknown key; did you mean 'operating_points'?"),
    ({"pressure_unit": "bar"}, "observer.pressure_unit: expected one of psi, kPa, Pa, got 'bar'"),
    ({"pressure_unit": "kpa"},
     "observer.pressure_unit: expected one of psi, kPa, Pa, got 'kpa' (did you mean 'kPa'?)"),
    ({"form": "mass"}, "observer.form: expected one of scaled, literal, got 'mass'"),
    ({"parameterization": "force"},
     "observer.parameterization: expected one of acceleration, torque"),
    ({"model": "frozzen"},
     "observer.model: expected one of frozen, linearized, nonlinear, got 'frozzen' (did you "
     "mean 'frozen'?)"),
    ({"measurement": 1}, "observer.measurement: expected one of linear, nonlinear, got 1"),
    ({"discretization": {"method": "rk4"}},
     "observer.discretization.method: expected one of implicit, explicit"),
    ({"discretization": {"substeps": 0}},
     "observer.discretization.substeps: expected an integer >= 1, got 0"),
    ({"discretization": {"substeps": 2.5}},
     "observer.discretization.substeps: expected an integer >= 1, got 2.5"),
    ({"discretization": {"substep": 2}},
     "observer.discretization.substep: unknown key; did you mean 'substeps'?"),
    ({"discretization": 4}, "observer.discretization: expected a mapping, got 4"),
    ({"gains": [{}, {}, {}]},
     "observer.gains: expected one mapping of gains shared by all subsystems, or a list with "
     "one mapping per operating point (4), got a list of length 3"),
    ({"gains": {"k7": 1.0}},
     "observer.gains.k7: unknown key; allowed keys: k1, k2, k3, k4, k5, k6, L"),
    ({"gains": {"l": 1.0}}, "observer.gains.l: unknown key; did you mean 'L'?"),
    ({"gains": {"L": 0}}, "observer.gains.L: expected a positive number, got 0"),
    ({"gains": {"k1": -2.0}}, "observer.gains.k1: expected a positive number, got -2.0"),
    ({"gains": {"k2": -0.1}}, "observer.gains.k2: expected a non-negative number, got -0.1"),
    ({"gains": [{}, {}, {"k6": -1}, {}]},
     "observer.gains[2].k6: expected a non-negative number, got -1"),
    ({"gains": 2.0},
     "observer.gains: expected a mapping of gains or a list of 4 mappings, got 2.0"),
    ({"switching": {"hysteresis": -0.1}},
     "observer.switching.hysteresis: expected a non-negative number, got -0.1"),
    ({"initial": {"q": "zero"}},
     "observer.initial.q: expected one of operating_point, rest, measurement, got 'zero'"),
    ({"initial": {"q": ["a"]}}, "observer.initial.q[0]: expected a number, got 'a'"),
    ({"initial": {"q": []}},
     "observer.initial.q: expected operating_point, rest, measurement, a number"),
    ({"initial": {"q": True}},
     "observer.initial.q: expected operating_point, rest, measurement, a number (rad, every "
     "coordinate) or a list of n numbers, got true"),
    ({"initial": {"qd": "still"}},
     "observer.initial.qd: expected a number (rad/s, every coordinate) or a list of n "
     "numbers, got 'still'"),
    ({"initial": {"p": 0}}, "observer.initial.p: unknown key; allowed keys: q, qd"),
    ({"initial": {"Qd": 0}}, "observer.initial.Qd: unknown key; did you mean 'qd'?"),
    ({"contact": {"threshold": -1.0}},
     "observer.contact.threshold: expected a positive number or null, got -1.0"),
    ({"contact": {"factor": 0}}, "observer.contact.factor: expected a positive number, got 0"),
    ({"contact": {"release": 0.0}},
     "observer.contact.release: expected a number in (0, 1], got 0.0"),
    ({"contact": {"release": 1.5}},
     "observer.contact.release: expected a number in (0, 1], got 1.5"),
    ({"contact": {"min_duration": -0.01}},
     "observer.contact.min_duration: expected a non-negative number, got -0.01"),
    ({"precompute": {"pressure_step": 0}},
     "observer.precompute.pressure_step: expected a positive number, got 0"),
    ({"precompute": {"tolerance": 0.0}},
     "observer.precompute.tolerance: expected a positive number, got 0.0"),
    ({"precompute": {"max_iterations": 0}},
     "observer.precompute.max_iterations: expected an integer >= 1, got 0"),
    ({"torque_filter": -0.01}, "observer.torque_filter: expected a non-negative number, got -0.01"),
    ({"precompute": {"max_iteration": 10}},
     "observer.precompute.max_iteration: unknown key; did you mean 'max_iterations'?"),
]


@pytest.mark.parametrize(("changes", "message"), OBSERVER_ERRORS,
                         ids=[repr(c)[:60] for c, _ in OBSERVER_ERRORS])
def test_observer_errors(changes, message):
    data = {"observer": {"operating_points": [1.5, 2.5, 3.0, 3.5]}}
    for key, value in changes.items():
        if value is _DELETE:
            del data["observer"][key]
        else:
            data["observer"][key] = value
    with pytest.raises(ConfigError, match=re.escape(message)):
        parse_observer_config(dump(data))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "<string>: the file is empty"),
        ("robot: {}\n", "<string>: robot: unknown key; allowed keys: observer"),
        ("observer:\n", "<string>: observer.operating_points: required key is missing"),
        ("operating_points: [1]\n",
         "<string>: operating_points: unknown key; allowed keys: observer"),
        ("observer: {operating_points: [1}\n",
         "<string>: line 1, column 32: YAML syntax error: expected ',' or ']'"),
    ],
)
def test_observer_document_errors(text, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        parse_observer_config(text)


def test_observer_check_against_robot():
    robot = parse_robot_config(dump(base_robot()), "small.yaml")
    obs = parse_observer_config(observer_text(initial={"q": [0.0] * 15}), "obs.yaml")
    with pytest.raises(ConfigError, match=re.escape(
            "obs.yaml: observer.initial.q: expected 10 numbers (one per coordinate of robot "
            "'small' in small.yaml")):
        obs.check_against(robot)
    obs = parse_observer_config(observer_text(initial={"qd": [0.0] * 3}), "obs.yaml")
    with pytest.raises(ConfigError, match=re.escape("obs.yaml: observer.initial.qd: expected 10")):
        obs.check_against(robot)


# --------------------------------------------------------------------------------------
# schema helpers directly
# --------------------------------------------------------------------------------------


def test_schema_helpers():
    root = schema.parse_document("a: {x: 1, y: [1, 2, 3], s: ring}\n", "f.yaml")
    a = root.get_section("a", required=True)
    assert a.get_float("x") == 1.0 and isinstance(a.get_float("x"), float)
    assert a.get_int("x", minimum=1) == 1
    assert a.get_floats("y", 3) == (1.0, 2.0, 3.0)
    assert a.get_broadcast("x", 3) == (1.0, 1.0, 1.0)
    assert a.get_broadcast("missing", 2, 0.5) == (0.5, 0.5)
    assert a.get_str("s", choices=("ring", "disc")) == "ring"
    assert a.get_float("missing", 7.0) == 7.0
    assert a.get_section("missing").data == {}
    assert [loc.path for _, loc in a.get_list("y")] == ["a.y[0]", "a.y[1]", "a.y[2]"]
    with pytest.raises(ConfigError, match=re.escape("f.yaml: a.y: expected a number or a list "
                                                    "of 2 numbers, got a list of length 3")):
        a.get_broadcast("y", 2)
    with pytest.raises(ConfigError, match=re.escape("f.yaml: a.s: expected true or false")):
        a.get_bool("s")
    with pytest.raises(ConfigError, match=re.escape("f.yaml: a.b: required key is missing")):
        a.get_section("b", required=True)
    with pytest.raises(ConfigError, match=re.escape("f.yaml: a.x: unknown key; this mapping")):
        a.check_keys(())
    assert schema.describe("x" * 1000).endswith("...'") and len(schema.describe("x" * 1000)) < 50


# --------------------------------------------------------------------------------------
# Robustness: mangled input raises ConfigError and nothing else
# --------------------------------------------------------------------------------------

PARSERS = (parse_robot_config, parse_observer_config)
SHIPPED = (ROBOT_YAML.read_text(encoding="utf-8"), OBSERVER_YAML.read_text(encoding="utf-8"))
FAST = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow])


def check_message(exc: ConfigError) -> None:
    """A message the command line can print as one ``Error: ...`` line."""
    message = str(exc)
    assert message.startswith(("<string>: ", "/")) and "\n" not in message
    message.encode("utf-8")


def only_config_error(parse, text):
    try:
        parse(text)
    except ConfigError as exc:
        check_message(exc)


_KNOWN_KEYS = sorted({
    "robot", "observer", "name", "discs", "radius", "mass", "inertia", "disc_shape",
    "threads", "length", "gravity", "rest", "springs", "origin_deg", "insertion_deg",
    "stiffness", "damping", "rest_length", "joint_stiffness", "joint_damping",
    "mass_damping", "pressure_area", "markers", "disc", "rim_deg", "height", "position",
    "operating_points", "pressure_unit", "form", "parameterization", "model",
    "measurement", "discretization", "method", "substeps", "gains", "k1", "k6", "L",
    "switching", "hysteresis", "initial", "q", "qd", "contact", "threshold", "factor",
    "release", "min_duration", "precompute", "pressure_step", "tolerance",
    "max_iterations",
})
scalars = (st.none() | st.booleans() | st.integers() | st.floats()
           | st.text(max_size=10) | st.sampled_from(["ring", "psi", "rest", "m1", "1e-3"]))
keys = st.sampled_from(_KNOWN_KEYS) | st.text(max_size=8)
values = st.recursive(
    scalars,
    lambda children: st.lists(children, max_size=6) | st.dictionaries(keys, children, max_size=6),
    max_leaves=30,
)


@FAST
@given(text=st.text(max_size=300))
def test_random_text_raises_only_config_error(text):
    for parse in PARSERS:
        only_config_error(parse, text)


@FAST
@given(data=st.binary(max_size=200))
def test_random_bytes_file_raises_only_config_error(data):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "c.yaml"
        path.write_bytes(data)
        for load in (load_robot_config, load_observer_config):
            try:
                load(path)
            except ConfigError as exc:
                check_message(exc)


@FAST
@given(top=st.sampled_from(["robot", "observer"]), body=values)
def test_random_mappings_raise_only_config_error(top, body):
    text = yaml.safe_dump({top: body})
    for parse in PARSERS:
        only_config_error(parse, text)


def _leaf_paths(node, prefix=()):
    if isinstance(node, dict):
        for key, value in node.items():
            yield prefix + (key,)
            yield from _leaf_paths(value, prefix + (key,))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield prefix + (i,)
            yield from _leaf_paths(value, prefix + (i,))


_SHIPPED_DATA = [yaml.safe_load(t) for t in SHIPPED]
_SHIPPED_PATHS = [list(_leaf_paths(d)) for d in _SHIPPED_DATA]


@FAST
@given(which=st.integers(0, 1), pick=st.integers(0, 10**6), value=values,
       delete=st.booleans())
def test_mutated_shipped_configs_raise_only_config_error(which, pick, value, delete):
    data = copy.deepcopy(_SHIPPED_DATA[which])
    path = _SHIPPED_PATHS[which][pick % len(_SHIPPED_PATHS[which])]
    node = data
    for key in path[:-1]:
        node = node[key]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    for parse in PARSERS:
        only_config_error(parse, yaml.safe_dump(data))


@FAST
@given(which=st.integers(0, 1), start=st.integers(0, 5000), cut=st.integers(0, 40),
       insert=st.text(max_size=12))
def test_mangled_shipped_text_raises_only_config_error(which, start, cut, insert):
    text = SHIPPED[which]
    start %= len(text)
    mangled = text[:start] + insert + text[start + cut:]
    for parse in PARSERS:
        only_config_error(parse, mangled)
