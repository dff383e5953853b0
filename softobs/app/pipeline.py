"""One log through the whole pipeline: read, estimate, analyse contacts, write.

``run_log`` is the work of ``softobs estimate`` for one log, and of ``make reproduce``
for each of its logs; each step is a function of the previous one's value:

1. read: :func:`softobs.io.readers.read_any` (any format, units, marker map);
2. estimate: :func:`softobs.observe.observer.run_observer` (or a baseline method);
3. analyse: :func:`softobs.contact.analysis.analyse` (intervals, identified contacts);
4. write: :func:`softobs.io.results.write_results` (one atomic results folder).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

from softobs.contact.analysis import analyse
from softobs.io import checks
from softobs.io.readers import read_any
from softobs.io.results import write_results
from softobs.observe.observer import run_observer

__all__ = ["LogRun", "ReadOptions", "estimate", "run_log"]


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


def estimate(method, model, tables, cfg, log):
    """Step 2: the estimate of one log by ``method`` (``'smo'``: the observer itself)."""
    if method == "smo":        # the default: no need to import the baselines
        return run_observer(model, tables, cfg, log.time, log.pressure, log.markers)
    from softobs.observe.baselines import run_method

    return run_method(method, model, tables, cfg, log.time, log.pressure, log.markers)


def run_log(path, out, *, rcfg, ocfg, model, tables, read: ReadOptions = ReadOptions(),
            method: str = "smo", tables_path: str | None = None, force: bool = False,
            command: str = "",
            configs: dict | None = None, tables_note: str = "",
            per_sample_forces: bool = False,
            progress: Callable[[str], None] | None = None,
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
    table_format : str, optional
        ``'csv'``, ``'csv.gz'`` (``--compress``) or ``'parquet'`` (``--parquet``).

    Returns
    -------
    LogRun
        The log, the estimate, the contacts and the summary.
    """
    tell = progress or (lambda _msg: None)
    log = read_any(path, rcfg.marker_names, fmt=read.fmt, marker_map=read.marker_map,
                   pressure_path=read.pressure_path, pressure_unit=read.pressure_unit,
                   marker_unit=read.marker_unit, hold_pressure=read.hold_pressure)
    checks.check_marker_scale(log, tables, read.marker_unit or "m")
    tell("read")
    est = estimate(method, model, tables, ocfg, log)
    contacts = analyse(model, est, ocfg)
    tell("estimated")
    warnings = [*log.warnings, *checks.pressure_warnings(log, tables),
                *checks.gap_warnings(log), *checks.estimate_warnings(log, est)]
    for w in warnings:
        tell(f"Warning: {w}")
    inputs = [path] + [p for p in (read.pressure_path, tables_path, read.marker_map,
                                   rcfg.source, ocfg.source) if p and os.path.isfile(p)]
    summary = write_results(out, est=est, log=log, model=model, tables=tables, cfg=ocfg,
                            contacts=contacts, warnings=warnings, inputs=inputs,
                            command=command, configs=configs, force=force,
                            tables_note=tables_note, method=method,
                            per_sample_forces=per_sample_forces,
                            pressure_unit=read.pressure_unit, table_format=table_format)
    tell("written")
    return LogRun(log, est, contacts, summary)
