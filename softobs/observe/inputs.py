"""The preamble every baseline estimator shares: the log's arrays, switching, q_m.

:func:`prepare` checks the log's time, runs the switching rule and the measurement once;
:func:`assemble` packs an estimator's arrays into the observer's
:class:`~softobs.observe.observer.Estimate`, so every method returns the same record.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass

import numpy as np

from softobs.errors import DataError
from softobs.model import switching
from softobs.model.dynamics import Model
from softobs.model.tables import OperatingTables
from softobs.observe.measurement import Measurement, measure
from softobs.observe.observer import (
    Estimate,
    differentiate,
    initial_from_measurement,
    with_gains,
)


@dataclass(frozen=True, eq=False)
class Inputs:
    """A log as the estimators see it (T samples, SI units).

    Attributes
    ----------
    time : ndarray, shape (T,)
        Strictly increasing sample times, s.
    pressure : ndarray, shape (T,)
        Measured pressure, Pa.
    markers : ndarray, shape (T, n_markers, 3)
        Marker positions, m, NaN where missing.
    subsystem : ndarray of int, shape (T,)
        The 0-based active subsystem (switching with hysteresis).
    meas : Measurement
        q_m (T, n), measured (T,) and cond (T,).
    """

    time: np.ndarray
    pressure: np.ndarray
    markers: np.ndarray
    subsystem: np.ndarray
    meas: Measurement


def prepare(model: Model, tables: OperatingTables, cfg, time, pressure, markers,
            timings: dict) -> Inputs:
    """Check a log, run the switching rule and measure q_m.

    Parameters
    ----------
    model : Model
        The robot.
    tables : OperatingTables
        The operating points.
    cfg : ObserverConfig
        The observer settings (``measurement``, ``hysteresis_pa``).
    time : array_like, shape (T,)
        Sample times, s.
    pressure : array_like, shape (T,)
        Pressure, Pa.
    markers : array_like, shape (T, n_markers, 3)
        Marker positions, m, NaN where missing.
    timings : dict
        Receives ``measurement_s``.

    Returns
    -------
    Inputs

    Raises
    ------
    DataError
        When the time is not strictly increasing or has fewer than 2 samples.
    """
    t = np.ascontiguousarray(time, dtype=float)
    p = np.ascontiguousarray(pressure, dtype=float)
    Y = np.asarray(markers, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2 or np.any(np.diff(t) <= 0):
        raise DataError("the log's time must be strictly increasing, with 2 samples or more")
    sub = switching.sequence(tables.pressures, p, cfg.hysteresis_pa)
    tic = _time.perf_counter()
    meas = measure(cfg.measurement, model, tables, Y, sub)
    timings["measurement_s"] = _time.perf_counter() - tic
    return Inputs(time=t, pressure=p, markers=Y, subsystem=sub, meas=meas)


def initial(cfg, model: Model, tables: OperatingTables, inp: Inputs):
    """Return the initial (q, qdot), each (n,), as the observer takes them.

    Parameters
    ----------
    cfg : ObserverConfig
        The observer settings.
    model : Model
        The robot.
    tables : OperatingTables
        The operating points.
    inp : Inputs
        The prepared log.

    Returns
    -------
    q0, qd0 : ndarray, shape (n,)
    """
    return initial_from_measurement(cfg, model, tables, inp.subsystem, inp.meas)


def differentiated(model: Model, tables: OperatingTables, cfg, inp: Inputs, L=None):
    """Differentiate q_m with Levant's differentiator (the observer's own loop).

    Parameters
    ----------
    model : Model
        The robot.
    tables : OperatingTables
        The operating points.
    cfg : ObserverConfig
        The observer settings.
    inp : Inputs
        The prepared log.
    L : float, optional
        The differentiator's L (rad/s^3) for every subsystem; None keeps the settings'.

    Returns
    -------
    q, qd, a : ndarray, shape (T, n)
        The smoothed q, its rate and its acceleration.
    """
    cfg = with_gains(cfg, L=L)
    q0, qd0 = initial(cfg, model, tables, inp)
    meas = inp.meas
    qm = np.where(meas.measured[:, None], meas.q, 0.0)
    Z = differentiate(cfg, tables, inp.time, qm, meas.measured, inp.subsystem, q0, qd0)
    return Z[:, 0].copy(), Z[:, 1].copy(), Z[:, 2].copy()


def assemble(model: Model, inp: Inputs, q, qd, p, tau, scheme: str,
             timings: dict) -> Estimate:
    """Pack an estimator's arrays into an :class:`Estimate`.

    Parameters
    ----------
    model : Model
        The robot (the markers of the estimated q).
    inp : Inputs
        The prepared log.
    q, qd, p, tau : ndarray, shape (T, n)
        The estimated coordinates, rates, momenta and contact torques (``tau_raw`` is
        ``tau``: the baselines have no separate torque filter).
    scheme : str
        A one-line description of the method and its settings.
    timings : dict
        Seconds per stage.

    Returns
    -------
    Estimate
    """
    meas = inp.meas
    return Estimate(time=inp.time, pressure=inp.pressure, subsystem=inp.subsystem,
                    measured=meas.measured, q=q, qd=qd, p=p, tau=tau, tau_raw=tau,
                    q_meas=np.where(meas.measured[:, None], meas.q, np.nan), cond=meas.cond,
                    markers=model.markers_batch(q), scheme=scheme, timings=timings)
