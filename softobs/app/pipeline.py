"""One log through the whole pipeline: read, estimate, analyse contacts, write.

``run_log`` is the work of ``softobs estimate`` for one log, and of ``make reproduce``
for each of its logs; each step is a function of the previous one's value:

1. read: :func:`softobs.io.readers.read_any` (any format, units, marker map), then
   :func:`read_root`: the unit check and the registration to the root-disc frame by the
   base markers (:func:`softobs.io.registration.register_log`);
2. estimate: :func:`softobs.observe.observer.run_observer` (or a baseline method);
   and the marker-residual check (:func:`softobs.observe.residual.check_residual`);
3. analyse: :func:`softobs.contact.analysis.analyse` (intervals, identified contacts);
4. write: :func:`softobs.io.results.write_results` (one atomic results folder).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from softobs.contact.analysis import analyse, reads_raw_torque
from softobs.contact.structured import offline_torque
from softobs.io import checks, registration
from softobs.io.outliers import reject_outliers
from softobs.io.readers import input_files, read_any
from softobs.io.results import marker_rows, write_results
from softobs.observe.observer import run_observer
from softobs.observe.residual import check_residual, lag_warning

__all__ = ["LogRun", "ReadOptions", "estimate", "read_root", "run_log", "without_base"]


@dataclass(frozen=True)
class ReadOptions:
    """How to read a log (the keywords of :func:`softobs.io.readers.read_any`)."""

    fmt: str = "auto"
    marker_map: str | None = None
    pressure_path: str | None = None
    pressure_unit: str = "psi"
    marker_unit: str | None = None
    hold_pressure: bool = False


@dataclass(frozen=True)
class LogRun:
    """One log's way through the pipeline: each step's value."""

    log: object        #: softobs.io.logs.Log, as read
    est: object        #: softobs.observe.observer.Estimate
    contacts: object   #: softobs.contact.analysis.ContactAnalysis
    summary: dict      #: summary.json's content


#: the samples from which a log's steps give their freed memory back (about 9 minutes at
#: 240 Hz): a shorter log's arrays are small, and the pages given back would only be
#: faulted in again by the next step
TRIM_SAMPLES = 1 << 17


def release_memory(samples: int) -> None:
    """Return the freed heap to the system (glibc's malloc_trim; elsewhere nothing).

    Between the steps of a long log (``samples`` >= :data:`TRIM_SAMPLES`): the arrays a
    step freed would otherwise stay resident and add to the next step's peak.
    """
    if samples < TRIM_SAMPLES:
        return
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def read_root(path, rcfg, model, tables, read: ReadOptions = ReadOptions()):
    """Step 1: read a log and bring its markers into the root-disc frame.

    Parameters
    ----------
    path : str
        The log.
    rcfg, model, tables : RobotConfig, Model, OperatingTables
        The robot (its markers, the base markers among them) and its tables (its size).
    read : ReadOptions, optional
        How to read the log.

    Returns
    -------
    log : softobs.io.logs.Log
        Markers (T, n_markers, 3) in the root-disc frame, m.
    reg : softobs.io.registration.Registration or None
        The registration by the base markers (None without base markers).
    """
    log = read_any(path, rcfg.marker_names, fmt=read.fmt, marker_map=read.marker_map,
                   pressure_path=read.pressure_path, pressure_unit=read.pressure_unit,
                   marker_unit=read.marker_unit, hold_pressure=read.hold_pressure)
    checks.check_plausible(log)
    log, outlier_warning = reject_outliers(log)     # a single absurd cell: dropped, counted
    if outlier_warning:
        log = dataclasses.replace(log, warnings=(*log.warnings, outlier_warning))
    checks.check_marker_scale(log, tables, read.marker_unit or "m")
    return registration.register_log(log, model.marker_disc, model.marker_local,
                                      read.marker_unit or "m")


def without_base(log, marker_disc):
    """Blank the log's base markers (NaN): they carry no information about q.

    Parameters
    ----------
    log : softobs.io.logs.Log
        Markers (T, n_markers, 3).
    marker_disc : (n_markers,) int
        0-based disc of each marker.

    Returns
    -------
    softobs.io.logs.Log
    """
    base = registration.base_indices(marker_disc)
    if base.size == 0:
        return log
    y = np.array(log.markers, dtype=float)
    y[:, base] = np.nan
    return dataclasses.replace(log, markers=y)


#: a momentum array above this (bytes; for the 15 coordinates of the shipped robot, a
#: 240-Hz log of about 39 minutes) is not kept: the writer computes p^ a block at a time
#: (one more inverse-dynamics pass, the same numbers)
MOMENTUM_KEPT_BYTES = 1 << 26


def estimate(method, model, tables, cfg, log):
    """Step 2: the estimate of one log by ``method`` (``'smo'``: the observer itself)."""
    if method == "smo":        # the default: no need to import the baselines
        # the reconstructed markers are not stored (a long log's largest array): the
        # residual check and the writer compute them a block of samples at a time;
        # likewise a long log's momentum
        keep_p = log.markers.shape[0] * tables.n * 8 <= MOMENTUM_KEPT_BYTES
        return run_observer(model, tables, cfg, log.time, log.pressure, log.markers,
                            store_markers=False, store_momentum=keep_p)
    from softobs.observe.baselines import run_method

    return run_method(method, model, tables, cfg, log.time, log.pressure, log.markers)


def run_log(path, out, *, rcfg, ocfg, model, tables, read: ReadOptions = ReadOptions(),
            method: str = "smo", tables_path: str | None = None, force: bool = False,
            command: str = "",
            configs: dict | None = None, tables_note: str = "",
            per_sample_forces: bool = False,
            progress: Callable[[str], None] | None = None,
            markers_frame: str = "root", force_residual: bool = False,
            table_format: str = "csv") -> LogRun:
    """Read, estimate, analyse and write one log.

    Parameters
    ----------
    path : str
        The log.
    out : str or os.PathLike
        Its results folder (written atomically).
    rcfg, ocfg : RobotConfig, ObserverConfig
        The configs (``ocfg`` with any command-line overrides applied).
    model, tables : Model, OperatingTables
        The robot's model and its operating-point tables.
    read : ReadOptions, optional
        How to read the log.
    method : str, optional
        The estimator (``softobs.observe.baselines.METHODS``).
    tables_path : str, optional
        The tables file the tables came from, for the manifest's input hashes.
    force : bool, optional
        Replace an existing results folder written by softobs.
    command, configs, tables_note : optional
        Provenance for ``manifest.json`` and ``summary.json``.
    per_sample_forces : bool, optional
        Add the identified force per sample to ``estimates.csv``.
    progress : callable, optional
        Called with ``'read'``, ``'estimated'``, ``'written'`` and with ``'Warning: ...'``
        messages as the run goes.
    markers_frame : {'root', 'tracker'}, optional
        The frame of ``markers.csv``: the root disc's, or the tracker's (the inverse of
        the registration, to overlay the raw export).
    force_residual : bool, optional
        Write even when the marker residual exceeds what the noise allows (flagged in
        ``summary.json``) instead of stopping with a DataError.
    table_format : str, optional
        ``'csv'``, ``'csv.gz'`` (``--compress``) or ``'parquet'`` (``--parquet``).

    Returns
    -------
    LogRun
        The log, the estimate, the contacts and the summary.
    """
    tell = progress or (lambda _msg: None)
    log, reg = read_root(path, rcfg, model, tables, read)
    checks.check_cost(log, ocfg.substeps)
    T = log.n_samples
    release_memory(T)
    tell("read")
    est = estimate(method, model, tables, ocfg, without_base(log, model.marker_disc))
    raw = reads_raw_torque(ocfg, est)
    if not raw:
        # nothing after this reads the unfiltered torque: not kept (a long log's memory)
        est = dataclasses.replace(est, tau_raw=None)
    release_memory(T)
    check = check_residual(log, est, model, tables, reg=reg,
                           marker_unit=read.marker_unit or "m", force=force_residual)
    release_memory(T)
    # the measurement q_m is not written, and the analysis reads it only for its
    # offline torque: made first, then q_m is dropped (a long log's memory)
    record = None
    if not raw:
        record = offline_torque(model, est)
        est = dataclasses.replace(est, q_meas=None)     # the analysis needs q_m no more
        release_memory(T)
    contacts = analyse(model, est, ocfg, record)
    record = None
    if est.q_meas is not None:                       # the raw-torque analysis read it
        est = dataclasses.replace(est, q_meas=None)
    release_memory(T)
    tell("estimated")
    warnings = [*log.warnings,
                *checks.pressure_warnings(log, tables),
                *checks.gap_warnings(log), *checks.estimate_warnings(log, est)]
    extra = {"marker_check": check}
    lag = lag_warning(log.path, check)
    if lag:
        warnings.append(lag)
    if check.get("forced"):
        warnings.append(f"{log.path}: written with --force-residual although the marker "
                        f"residual exceeds what the noise allows; likely cause: "
                        f"{check['cause']}")
    if reg is not None:
        extra["registration"] = registration.summary(reg)
        if reg.skipped:
            warnings.append(f"{log.path}: the base moves, and {reg.skipped} sample(s) had too "
                            f"few base markers for a transform: skipped (measured = 0)")
    for w in warnings:
        tell(f"Warning: {w}")
    inputs = input_files([path], marker_map=read.marker_map, pressure_path=read.pressure_path,
                         tables_path=tables_path, configs=(rcfg.source, ocfg.source))
    log_w, est_w = log, est
    if markers_frame == "tracker" and reg is not None:
        log_w = dataclasses.replace(log, markers=registration.to_tracker(reg, log.markers))
        est_w = dataclasses.replace(est, markers=registration.to_tracker(
            reg, marker_rows(model, est)))
    summary = write_results(out, est=est_w, log=log_w, model=model, tables=tables, cfg=ocfg,
                            contacts=contacts, warnings=warnings, inputs=inputs,
                            command=command, configs=configs, force=force,
                            tables_note=tables_note, method=method,
                            per_sample_forces=per_sample_forces, extra=extra,
                            pressure_unit=read.pressure_unit, table_format=table_format)
    tell("written")
    return LogRun(log, est, contacts, summary)
