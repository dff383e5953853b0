"""Baseline estimators of q, qdot and the contact torques, on the observer's own model.

:func:`run_method` runs one of

- ``smo``: the switched sliding-mode observer itself
  (:func:`softobs.observe.observer.run_observer`);
- ``momentum``: the generalized-momentum observer of De Luca et al.
  (:mod:`softobs.observe.momentum`);
- ``ekf``: an extended Kalman filter on the state (q, qdot, tau)
  (:mod:`softobs.observe.ekf`);
- ``inversion`` (offline): Savitzky-Golay derivatives of q_m and the inverse dynamics
  (:mod:`softobs.observe.inversion`);
- ``rts`` (offline): the EKF followed by a Rauch-Tung-Striebel smoother
  (:mod:`softobs.observe.ekf`).

All of them use the same model as the observer (``cfg.model``: ``frozen``,
``linearized`` or ``nonlinear``), the same measurement (``cfg.measurement``) and the
same switching rule, and return the same :class:`softobs.observe.observer.Estimate`;
the shared preamble (time check, switching, measurement) runs once, in
:func:`run_method` (:mod:`softobs.observe.inputs`).
``options`` holds each method's tuning knobs (:data:`DEFAULTS`); docs/benchmark.md
explains how the benchmark chooses them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time as _time

from softobs.errors import ConfigError
from softobs.model.dynamics import Model
from softobs.model.tables import OperatingTables
from softobs.observe import ekf, inversion, momentum
from softobs.observe.inputs import prepare
from softobs.observe.observer import Estimate, model_torques, run_observer, with_gains

METHODS = ("smo", "momentum", "ekf", "inversion", "rts")
#: causal (online) methods; the others use the whole log
CAUSAL = {"smo": True, "momentum": True, "ekf": True, "inversion": False, "rts": False}

#: each method's options and their defaults (None: from the observer settings / the log);
#: the tuned knobs are the benchmark's choice on its training log (benchmarks/RESULTS.md)
DEFAULTS = {
    # L (rad/s^3) and the torque low-pass (s): None = the observer settings
    "smo": {"L": None, "torque_filter": None},
    # K_O (1/s): residual bandwidth; L: of the differentiator giving qdot
    "momentum": {"K_O": 32.0, "L": None},
    # sigma_m (m) marker noise and sigma_p (Pa) pressure noise: None = measured noise
    # floor of the log (softobs.observe.tune); q_tau ((N m)^2/s) random-walk intensity of tau;
    # q_v ((rad/s)^2/s) of qdot (model error); relinearize every so many samples or
    # when q moved by dq_relin (rad) or P by dp_relin (Pa); p0: initial std of (q, qdot,
    # tau); switch_reset: add the initial covariance at a switch of a switched model
    "ekf": {"sigma_m": None, "sigma_p": None, "q_tau": 1e-3, "q_v": 1e-6, "relin_every": 12,
            "dq_relin": 0.05, "dp_relin": 350.0, "p0": (0.02, 0.2, 0.02),
            "switch_reset": True},
    # Savitzky-Golay window (s) and polynomial order, on q_m and on P
    # split_at_switches: filter each stretch of one subsystem apart (switched models)
    "inversion": {"window": 0.25, "polyorder": 4, "split_at_switches": True},
    "rts": None,                       # the EKF's options (filled in below)
}
DEFAULTS["rts"] = dict(DEFAULTS["ekf"])

#: each method's checks of its option values
_CHECKS = {"momentum": momentum.check_options, "ekf": ekf.check_options,
           "rts": ekf.check_options, "inversion": inversion.check_options}


def single_thread_blas():
    """Return a context in which BLAS runs on one thread (threadpoolctl, when installed).

    The filters multiply 45 x 45 matrices thousands of times: a multi-threaded BLAS
    spends far longer starting threads than computing (30x slower on two busy cores).

    Returns
    -------
    contextlib.AbstractContextManager
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:                       # optional: slower, same numbers
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def method_options(method: str, options=None) -> dict:
    """Return the defaults of ``method`` updated with ``options``.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    options : dict, optional
        Option name -> value (:data:`DEFAULTS`).

    Returns
    -------
    dict

    Raises
    ------
    ConfigError
        For an unknown method or option, or an option value the method refuses.
    """
    if method not in METHODS:
        raise ConfigError(f"unknown method '{method}'; expected one of {', '.join(METHODS)}")
    opts = dict(DEFAULTS[method])
    for k, v in (options or {}).items():
        if k not in opts:
            raise ConfigError(f"method {method}: unknown option '{k}'; expected one of "
                              f"{', '.join(sorted(opts))}")
        opts[k] = v
    if method in _CHECKS:
        _CHECKS[method](opts)
    return opts


def _run_smo(model, tables, cfg, time, pressure, markers, opts):
    """Run the observer itself with the method's L and torque filter."""
    cfg = with_gains(cfg, L=opts["L"], torque_filter=opts["torque_filter"])
    tic = _time.perf_counter()
    est = run_observer(model, tables, cfg, time, pressure, markers)
    L = cfg.gains[0].L
    timings = dict(est.timings)
    timings["total_s"] = _time.perf_counter() - tic
    return dataclasses.replace(
        est, timings=timings,
        scheme=f"smo: sliding-mode observer (eq. 7), L = {L:g} rad/s^3, torque filter "
               f"{cfg.torque_filter:g} s, {cfg.model} model; {est.scheme}")


def _run_ekf(model, tables, cfg, inp, opts, timings):
    return ekf.run_ekf(model, tables, cfg, inp, opts, timings)


def _run_rts(model, tables, cfg, inp, opts, timings):
    return ekf.run_ekf(model, tables, cfg, inp, opts, timings, smooth=True)


#: the estimators that take the prepared log (:class:`softobs.observe.inputs.Inputs`)
_ESTIMATORS = {"momentum": momentum.run_momentum, "ekf": _run_ekf, "rts": _run_rts,
               "inversion": inversion.run_inversion}


def run_method(method: str, model: Model, tables: OperatingTables, cfg, time, pressure,
               markers, *, options=None) -> Estimate:
    """Estimate q, qdot, p and tau along a log with one of :data:`METHODS`.

    Parameters
    ----------
    method : {'smo', 'momentum', 'ekf', 'inversion', 'rts'}
        The estimator.
    model : Model
        The robot.
    tables : OperatingTables
        Its operating points.
    cfg : ObserverConfig
        The observer settings (``cfg.model``, ``cfg.measurement``, switching, initial
        state and, for smo and momentum, the differentiator gains).
    time : array_like, shape (T,)
        Sample times, s.
    pressure : array_like, shape (T,)
        Pressure, Pa.
    markers : array_like, shape (T, n_markers, 3)
        Marker positions, m, NaN where missing.
    options : dict, optional
        The method's options (:data:`DEFAULTS`).

    Returns
    -------
    Estimate
        Its ``scheme`` a one-line description of the method and its settings.
    """
    opts = method_options(method, options)
    with single_thread_blas():
        if method == "smo":
            return _run_smo(model, tables, cfg, time, pressure, markers, opts)
        tic = _time.perf_counter()
        timings = {}
        inp = prepare(model, tables, cfg, time, pressure, markers, timings)
        est = _ESTIMATORS[method](model, tables, cfg, inp, opts, timings)
        return dataclasses.replace(
            est, timings={**est.timings, "total_s": _time.perf_counter() - tic})


__all__ = ["CAUSAL", "DEFAULTS", "METHODS", "method_options", "model_torques",
           "run_method", "with_gains"]
