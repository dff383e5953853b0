"""The results folder of ``softobs estimate`` (FORMATS.md, "Estimation results").

``estimates.csv``, ``markers.csv``, ``contacts.csv``, ``summary.json`` and
``manifest.json``, all staged and renamed into place by
:class:`softobs.atomic.ResultsFolder`, so an interrupted run leaves the previous
results or the new ones, never a mixture. Everything is deterministic for the same
inputs except the timings in ``summary.json`` (``timings``) and the time stamp in
``manifest.json``.
"""

from __future__ import annotations

import datetime as _dt
import json
import os

import numpy as np

from softobs import __version__
from softobs.atomic import ResultsFolder, Table, sha256_file
from softobs.units import PRESSURE_UNITS

#: rows per block when a results table is built and written
BLOCK_ROWS = 16_384


def _blocks(T):
    return (slice(i, min(i + BLOCK_ROWS, T)) for i in range(0, max(T, 1), BLOCK_ROWS))


def estimates_frame(est, coords, pressure_unit="psi", rows=slice(None), forces=None,
                    tau=None, model=None) -> Table:
    """Build the estimates table.

    ``time, pressure, subsystem (1-based), measured, q_*, qd_*, p_*, tau_*`` and, with
    ``forces`` (T, 3), ``contact_fx, contact_fy, contact_fz`` (N, NaN outside contacts).
    ``tau`` (T, n): the structured torque estimate for ``tau_*``; the observer's own
    torque ``est.tau`` then follows as ``tau_observer_*``. ``model`` computes p^ at
    ``rows`` when the estimate does not store it.
    """
    scale = PRESSURE_UNITS[pressure_unit]
    cols = {"time": est.time[rows], "pressure": est.pressure[rows] / scale,
            "subsystem": est.subsystem[rows] + 1, "measured": est.measured[rows].astype(int)}
    pairs = [("q", est.q[rows]), ("qd", est.qd[rows]), ("p", momentum_rows(model, est, rows)),
             ("tau", (est.tau if tau is None else tau)[rows])]
    if tau is not None:
        pairs.append(("tau_observer", est.tau[rows]))
    for key, arr in pairs:
        for i, c in enumerate(coords):
            cols[f"{key}_{c}"] = arr[:, i]
    if forces is not None:
        for i, ax in enumerate("xyz"):
            cols[f"contact_f{ax}"] = forces[rows, i]
    return Table(cols)


def marker_rows(model, est, rows=slice(None)) -> np.ndarray:
    """Return the estimate's markers at ``rows``, (m, n_markers, 3) m.

    ``est.markers[rows]``, or the forward kinematics of ``est.q[rows]`` when the
    estimate does not store them (the same numbers: each sample on its own).
    """
    if est.markers is not None:
        return est.markers[rows]
    if model is None:
        raise ValueError("the estimate stores no markers: pass the model")
    return model.markers_batch(est.q[rows])


def momentum_rows(model, est, rows=slice(None)) -> np.ndarray:
    """Return the estimate's momentum p^ at ``rows``, (m, n).

    ``est.p[rows]``, or ``M(q^) qdot^`` there (``Model.momentum``, the same numbers) when
    the estimate does not store it.
    """
    if est.p is not None:
        return est.p[rows]
    if model is None:
        raise ValueError("the estimate stores no momentum: pass the model")
    return model.momentum(est.q[rows], est.qd[rows])


def marker_errors(est, log, model=None) -> np.ndarray:
    """Return the distance between measured and reconstructed markers, (T, n_markers) m.

    NaN where the marker is missing. ``model`` computes the reconstructed markers when
    the estimate does not store them (a block of samples at a time).
    """
    if est.markers is not None:
        return np.linalg.norm(log.markers - est.markers, axis=2)
    T = log.markers.shape[0]
    out = np.empty(log.markers.shape[:2])
    for b in _blocks(T):
        out[b] = np.linalg.norm(log.markers[b] - marker_rows(model, est, b), axis=2)
    return out


def markers_frame(est, log, rows=slice(None), err=None, model=None) -> Table:
    """Measured and reconstructed markers with their distance ``<m>_err`` (m)."""
    cols = {"time": est.time[rows]}
    meas, rec = log.markers[rows], marker_rows(model, est, rows)
    err = marker_errors(est, log, model)[rows] if err is None else err[rows]
    for i, m in enumerate(log.marker_names):
        for a, ax in enumerate("xyz"):
            cols[f"{m}_{ax}"] = meas[:, i, a]
        for a, ax in enumerate("xyz"):
            cols[f"{m}_{ax}_est"] = rec[:, i, a]
        cols[f"{m}_err"] = err[:, i]
    return Table(cols)


CONTACT_COLUMNS = ["start", "end", "peak_tau", "coord", "disc", "point", "fx", "fy", "fz",
                   "force", "force_std", "confidence", "rim_deg", "point_x", "point_y",
                   "point_z"]


#: contacts.csv of the structured contact estimator (softobs.contact.structured):
#: start/end (s, the force leaves/returns to zero) with their sd, kind ('point' or
#: 'not a point contact'), the point (disc, label, rim angle, world x, y, z at the
#: contact's mean pose), the mean force (world frame, N) with per-component sd, its
#: magnitude and sd, the fit's chi2 and dof, the disc confidence
STRUCTURED_COLUMNS = ["start", "end", "start_std", "end_std", "peak_tau", "coord", "kind",
                      "disc", "point", "rim_deg", "point_x", "point_y", "point_z",
                      "fx", "fy", "fz",
                      "fx_std", "fy_std", "fz_std", "force", "force_std", "chi2", "dof",
                      "confidence"]


def structured_frame(structured, coords) -> Table:
    """Build contacts.csv of the structured estimator: one row per contact.

    Rows of a :class:`softobs.contact.structured.StructuredEstimate` (overlapping
    intervals allowed), columns :data:`STRUCTURED_COLUMNS`.
    """
    return Table.from_rows([c.row(coords) for c in structured.contacts],
                           columns=STRUCTURED_COLUMNS)


def contacts_frame(intervals, coords, identified=None) -> Table:
    """Build the contacts table, one row per contact interval.

    With ``identified`` (softobs.contact.identify): the disc, the point, the force
    (world frame, N), its magnitude, sigma and the confidence.
    """
    rows = []
    for k, iv in enumerate(intervals):
        row = {"start": iv.start, "end": iv.end, "peak_tau": iv.peak_tau,
               "coord": coords[iv.coord]}
        if identified is not None:
            c = identified[k]
            row.update(c.row())
            # the point as world x, y, z (m) and its rim angle (deg), besides its label
            pw = np.asarray(c.point_world, dtype=float)
            row.update({"rim_deg": float("nan") if c.rim_deg is None else float(c.rim_deg),
                        "point_x": float(pw[0]), "point_y": float(pw[1]),
                        "point_z": float(pw[2])})
        rows.append(row)
    return Table.from_rows(rows, columns=CONTACT_COLUMNS)


def sample_forces(time, identified) -> np.ndarray:
    """Return the identified contact force per sample, (T, 3) N, NaN outside the contacts."""
    out = np.full((time.shape[0], 3), np.nan)
    for c in identified:
        idx = np.searchsorted(time, c.time)
        ok = (idx < time.shape[0]) & (time[np.minimum(idx, time.shape[0] - 1)] == c.time)
        out[idx[ok]] = c.per_sample_force[ok]
    return out


def _finite(obj):
    """JSON-safe: non-finite floats become None (null), recursively."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _rms(x, owned=False):
    x = np.asarray(x, dtype=float)
    if not x.size:
        return float("nan")
    # ``owned``: x is a temporary of the caller's, squared in place (the same numbers)
    return float(np.sqrt(np.nanmean(np.square(x, out=x) if owned else x * x)))


def truth_errors(est, log, coords, settle: float = 1.0, tau=None, model=None) -> dict:
    """Compute the errors against the log's ``true_*`` columns.

    Overall and after ``settle`` s; ``tau`` is the reported torque (default ``est.tau``);
    ``model`` computes p^ when the estimate does not store it.
    """
    out = {}
    late = est.time >= est.time[0] + settle
    for key, arr in (("q", est.q), ("qd", est.qd), ("p", est.p),
                     ("tau", est.tau if tau is None else tau)):
        names = [f"true_{key}_{c}" for c in coords]
        if not all(n in log.truth for n in names):
            continue
        if arr is None:                        # p^ not stored: computed for the errors,
            arr = np.empty(est.q.shape)        # a block of samples at a time
            for b in _blocks(arr.shape[0]):
                arr[b] = momentum_rows(model, est, b)
        true = np.column_stack([log.truth[n] for n in names])
        err = arr - true
        out[key] = {"rmse": _rms(err), f"rmse_after_{settle:g}s": _rms(err[late]),
                    f"max_after_{settle:g}s": float(np.nanmax(np.abs(err[late])))
                    if late.any() else float("nan"),
                    "rms_truth": _rms(true)}
    return out


def _settings(cfg) -> dict:
    return {"form": cfg.form, "parameterization": cfg.parameterization, "model": cfg.model,
            "measurement": cfg.measurement, "method": cfg.method, "substeps": cfg.substeps,
            "gains": [dict(k1=g.k1, k2=g.k2, k3=g.k3, k4=g.k4, k5=g.k5, k6=g.k6, L=g.L)
                      for g in cfg.gains],
            "hysteresis_pa": cfg.hysteresis_pa, "torque_filter_s": cfg.torque_filter,
            "initial_q": cfg.initial_q if isinstance(cfg.initial_q, (str, float))
            else list(cfg.initial_q),
            "operating_points_pa": list(cfg.operating_points_pa)}


#: the start-up skip of every '_after_1s' number, s
STARTUP_SKIP_S = 1.0
#: how the three tables can be stored (``--compress``: csv.gz; ``--parquet``)
TABLE_FORMATS = ("csv", "csv.gz", "parquet")
_NO_PYARROW = "--parquet needs pyarrow: pip install 'softobs[parquet]'"


def check_table_format(table_format: str) -> None:
    """Refuse, before any work, a table format this installation cannot write.

    Raises
    ------
    ValueError
        Not one of :data:`TABLE_FORMATS`.
    ConfigError
        ``'parquet'`` without pyarrow (the ``softobs[parquet]`` extra).
    """
    import importlib.util

    from softobs.errors import ConfigError

    if table_format not in TABLE_FORMATS:
        raise ValueError(f"table_format must be one of {TABLE_FORMATS}, got {table_format!r}")
    if table_format == "parquet" and importlib.util.find_spec("pyarrow") is None:
        raise ConfigError(_NO_PYARROW)


def _named_floor(level: dict, coords) -> dict:
    """Return the detection level with its noise floor as a dict coord -> N m (was a list)."""
    nf = level.get("noise_floor")
    if isinstance(nf, (list, tuple)) and len(nf) == len(coords):
        level = {**level, "noise_floor": {c: float(v) for c, v in zip(coords, nf,
                                                                        strict=True)}}
    return level


def _write_table(rf, stem: str, frames, fmt: str) -> tuple[str, list]:
    """Write row blocks as ``stem.csv``, ``stem.csv.gz`` or ``stem.parquet``.

    Returns the file name and the column names. CSVs go through the folder's CSV writer
    (gzip: level 6, mtime 0); parquet needs pyarrow (the ``softobs[parquet]`` extra).
    """
    frames = iter(frames)
    first = next(frames)
    cols = [str(c) for c in first.columns]

    def again():
        yield first
        yield from frames

    if fmt == "parquet":
        from softobs.errors import ConfigError

        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise ConfigError(_NO_PYARROW) from None
        name = f"{stem}.parquet"
        writer = None
        try:
            for df in again():
                tab = pa.Table.from_pandas(df.to_pandas() if isinstance(df, Table) else df,
                                           preserve_index=False)
                if writer is None:
                    writer = pq.ParquetWriter(rf.file_path(name), tab.schema,
                                              compression="zstd")
                writer.write_table(tab)
        finally:
            if writer is not None:
                writer.close()
        return name, cols
    name = f"{stem}.{fmt}"
    rf.write_csv_frames(name, again())
    return name, cols


def write_results(out_dir, *, est, log, model, tables, cfg, contacts, warnings=(), inputs=(),
                  command="", configs=None, force=False, tables_note="", method="smo",
                  per_sample_forces=False, extra=None, pressure_unit="psi",
                  table_format="csv") -> dict:
    """Write the files of a results folder; returns the summary dict.

    ``contacts`` is what :func:`softobs.contact.analysis.analyse` found in ``est``; the
    writer analyses nothing itself. ``extra`` (a dict) adds keys to ``summary.json``.
    ``pressure_unit`` is the unit the log was read in (estimates.csv's ``pressure`` is
    written in it); ``table_format`` one of :data:`TABLE_FORMATS`. Besides the tables,
    ``summary.json`` and ``manifest.json``, ``columns.json`` gives the unit and meaning
    of every column and summary key.
    """
    from softobs.io.columns import columns_json

    check_table_format(table_format)
    coords = model.coord_names
    intervals, level, identified = contacts.intervals, contacts.level, contacts.identified
    structured = getattr(contacts, "structured", None)
    tau = None if structured is None else structured.tau
    missing = np.isnan(log.markers).any(axis=2)
    err = marker_errors(est, log, model)
    late = est.time >= est.time[0] + STARTUP_SKIP_S
    summary = {
        "softobs_version": __version__,
        "log": log.path,
        "method": method,
        "settings": _settings(cfg),
        "scheme": est.scheme,
        "tables": tables_note,
        "samples": int(est.time.shape[0]),
        "duration_s": float(est.time[-1] - est.time[0]),
        "measured_samples": int(est.measured.sum()),
        "unmeasured_samples": int((~est.measured).sum()),
        "missing_marker_samples": {m: int(missing[:, i].sum())
                                   for i, m in enumerate(log.marker_names)},
        "marker_residual_rms_m": _rms(err[~missing], owned=True),
        # (the elements of err[late][~missing[late]], in their order)
        "marker_residual_rms_after_1s_m": _rms(err[late[:, None] & ~missing], owned=True),
        "subsystem_samples": {str(j + 1): int((est.subsystem == j).sum())
                              for j in range(tables.n_points)},
        "contacts": len(intervals),
        "contact_detection": _named_floor(level, coords),
        "pressure_unit": pressure_unit,
        "startup_skip_s": STARTUP_SKIP_S,
        "table_format": table_format,
        "warnings": list(warnings),
        "warning_count": len(warnings),
        "timings": dict(est.timings),
    }
    summary.update(extra or {})
    if structured is not None:
        summary["contact_estimator"] = "structured"
        summary["not_point_contacts"] = sum(c.kind != "point" for c in structured.contacts)
    errors = truth_errors(est, log, coords, tau=tau, model=model)
    if errors:
        summary["errors_vs_truth"] = errors
    with ResultsFolder(out_dir, force=force, keep=inputs) as rf:
        T = est.time.shape[0]
        if not per_sample_forces:
            forces = None
        elif structured is not None:
            forces = structured.sample_forces()
        else:
            forces = sample_forces(est.time, identified)
        contacts_table = (contacts_frame(intervals, coords, identified) if structured is None
                          else structured_frame(structured, coords))
        tabs = dict((
            _write_table(rf, "estimates", (estimates_frame(est, coords, pressure_unit,
                                                           rows=b, forces=forces, tau=tau,
                                                           model=model)
                                           for b in _blocks(T)), table_format),
            _write_table(rf, "markers", (markers_frame(est, log, rows=b, err=err, model=model)
                                         for b in _blocks(T)), table_format),
            _write_table(rf, "contacts", [contacts_table], table_format)))
        rf.write_text("columns.json", json.dumps(
            columns_json(tabs, summary, coords=coords, markers=log.marker_names,
                         pressure_unit=pressure_unit), indent=2) + "\n")
        rf.write_text("summary.json", json.dumps(_finite(summary), indent=2, sort_keys=True,
                                                 allow_nan=False) + "\n")
        files = [*rf.files, "manifest.json"]
        manifest = {
            "softobs_version": __version__,
            "command": command,
            "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "inputs": {str(p): sha256_file(p) for p in inputs if os.path.isfile(p)},
            "configs": configs or {},
            "files": files,
        }
        rf.write_text("manifest.json", json.dumps(_finite(manifest), indent=2, sort_keys=True,
                                                  allow_nan=False) + "\n")
    return summary
