"""Shared fixtures: the shipped reference robot (MODEL.md 7) and its tables."""

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


@pytest.fixture(scope="session")
def robot_cfg():
    from softobs.config.parse import load_robot_config

    return load_robot_config(str(CONFIGS / "robot.yaml"))


@pytest.fixture(scope="session")
def observer_cfg():
    from softobs.config.parse import load_observer_config

    return load_observer_config(str(CONFIGS / "observer.yaml"))


@pytest.fixture(scope="session")
def model(robot_cfg):
    from softobs.model.dynamics import Model

    return Model.from_config(robot_cfg)


@pytest.fixture(scope="session")
def tables(model, observer_cfg):
    from softobs.model.tables import compute_tables

    return compute_tables(model, observer_cfg.operating_points_pa)


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Build the compiled kernels (softobs.compiled) once, before any test runs.

    A first build takes about a minute: here rather than inside a test that times its
    subprocesses.
    """
    from softobs.app.warm import load_kernels

    load_kernels()
