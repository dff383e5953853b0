"""The report of a results folder: paper-style figures, error tables and one HTML page.

``build_report(results_dir, out_dir)`` reads the five files of a results folder
(FORMATS.md, "Estimation results") and, when the input log named in its manifest is
still there and unchanged, the log's ``true_*`` columns; it writes into `out_dir`
(atomically, via :class:`softobs.atomic.ResultsFolder`):

- ``fig3_angles``, ``fig4_momenta``, ``fig5_torques``, ``fig6_markers``, ``timeline``,
  ``residuals``, ``pose3d`` (each ``.png`` and ``.pdf``);
- with truth: ``errors.png``/``.pdf`` and ``errors.csv`` (:func:`error_table`);
- ``animation.gif`` when Pillow is importable;
- ``index.html``, a self-contained page that references the PNGs beside it.

docs/report.md explains how to read it, and defines the error metrics.
"""

from __future__ import annotations

import datetime as _dt
import html
import json
import os
import re
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from softobs import __version__, limits
from softobs.atomic import ResultsFolder, csv_bytes, lies_in, sha256_file
from softobs.errors import ConfigError, DataError, LimitError
from softobs.units import PSI

__all__ = [
    "CONVERGENCE_FRACTION",
    "QUANTITIES",
    "REPRESENTATIVE",
    "Results",
    "Truth",
    "build_report",
    "convergence_time",
    "error_floor",
    "error_table",
    "load_results",
    "load_truth",
    "overshoot",
    "report_files",
    "settle_time",
    "truth_events",
]

#: Quantities of a results folder: key -> (name, unit).
QUANTITIES = {"q": ("angles", "rad"), "qd": ("angular velocities", "rad/s"),
              "p": ("generalized momenta", "kg m^2/s"), "tau": ("contact torques", "N m")}
#: The coordinates plotted in Figs. 3 and 4 unless ``all_coords`` (as in the paper).
REPRESENTATIVE = ("alpha1", "beta2", "gamma3", "psi2")
#: The convergence band: a fraction of the initial error.
CONVERGENCE_FRACTION = 0.10
#: A transient counts only if its error exceeds this many times the final error level.
DISTURBANCE_FACTOR = 2.0
#: Overshoot percents only for torques whose true range is at least this fraction of the
#: largest true torque range (the coordinates that carry the contact).
OVERSHOOT_MIN_RANGE = 0.25
#: Fig. 6 draws the first, the middle and the last marker unless ``all_coords``.
N_MARKERS_SHOWN = 3
#: Poses evenly spaced in time drawn in pose3d (plus one per contact).
N_POSES = 5
#: Frames of the GIF (<= 60).
GIF_FRAMES = 36
#: The start-up skip when the summary does not record one (older results), s.
STARTUP_SKIP_S = 1.0

_FIGURES = ("summary", "fig3_angles", "fig4_momenta", "fig5_torques", "fig6_markers",
            "timeline", "residuals", "pose3d", "coordinates")


# --------------------------------------------------------------------------- reading
@dataclass
class Results:
    """The contents of a results folder."""

    path: str
    estimates: pd.DataFrame
    markers: pd.DataFrame
    contacts: pd.DataFrame
    summary: dict
    manifest: dict
    coords: tuple
    marker_names: tuple

    @property
    def time(self) -> np.ndarray:
        """Sample times (T,), s."""
        return self.estimates["time"].to_numpy(dtype=float)

    def block(self, key: str, coords=None) -> np.ndarray:
        """(T, k) array of ``<key>_<coord>`` columns."""
        coords = self.coords if coords is None else coords
        return self.estimates[[f"{key}_{c}" for c in coords]].to_numpy(dtype=float)

    @property
    def n_sub(self) -> int:
        """Number of subsystems (operating points)."""
        ops = self.summary.get("settings", {}).get("operating_points_pa") or []
        sub = self.estimates["subsystem"].to_numpy()
        return max(len(ops), int(np.nanmax(sub)) if sub.size else 0)

    @property
    def op_psi(self) -> list:
        """Operating pressures, psi."""
        ops = self.summary.get("settings", {}).get("operating_points_pa") or []
        return [float(p) / PSI for p in ops]

    @property
    def pressure_unit(self) -> str:
        """The unit of the pressure column (summary ``pressure_unit``; psi before it)."""
        return str(self.summary.get("pressure_unit") or "psi")

    @property
    def pressure_psi(self) -> np.ndarray:
        """The pressure column in psi, (T,)."""
        from softobs.units import PRESSURE_UNITS

        scale = PRESSURE_UNITS.get(self.pressure_unit, PSI) / PSI
        return self.estimates["pressure"].to_numpy(dtype=float) * scale

    @property
    def skip(self) -> float:
        """The start-up skip of every headline number, s (summary ``startup_skip_s``)."""
        v = self.summary.get("startup_skip_s")
        return float(v) if isinstance(v, (int, float)) and v >= 0 else STARTUP_SKIP_S

    @property
    def intervals(self) -> list:
        """Contact intervals as (start, end) in s."""
        if self.contacts.empty:
            return []
        return [(float(a), float(b)) for a, b in
                zip(self.contacts["start"], self.contacts["end"], strict=True)]


@dataclass
class Truth:
    """The ``true_*`` columns of the input log, on the estimate's time grid."""

    blocks: dict = field(default_factory=dict)       # key -> (T, n)
    subsystem: np.ndarray | None = None              # (T,) 1-based
    source: str = ""
    note: str = ""

    def __bool__(self) -> bool:
        """Tell whether any truth column was found."""
        return bool(self.blocks)


def _rerun(results_dir: str) -> str:
    return f"rerun 'softobs estimate LOG -o {results_dir} --force'"


def _check_size(path: str, name: str) -> None:
    """Refuse a results file larger than the input limit before reading it."""
    limits.check(name, os.path.getsize(path), f"{path}: the file")


#: the stored forms of a results table, in the order looked for (``--compress``, ``--parquet``)
TABLE_SUFFIXES = (".csv", ".csv.gz", ".parquet")


def table_file(results_dir: str, stem: str) -> str:
    """Find the file of table `stem` ('estimates', ...) in a results folder.

    ``stem.csv``, ``stem.csv.gz`` or ``stem.parquet``: the first that exists, else
    ``stem.csv``.
    """
    for suffix in TABLE_SUFFIXES:
        p = os.path.join(results_dir, stem + suffix)
        if os.path.isfile(p):
            return p
    return os.path.join(results_dir, stem + ".csv")


def _read_csv(path: str, results_dir: str, required=()) -> pd.DataFrame:
    if not os.path.isfile(path):
        raise DataError(f"{path}: missing from the results folder; {_rerun(results_dir)}")
    _check_size(path, "input_bytes")
    try:
        if path.endswith(".parquet"):
            try:
                df = pd.read_parquet(path)
            except ImportError:
                raise DataError(f"{path}: reading parquet needs pyarrow "
                                "(pip install 'softobs[parquet]')") from None
        else:
            df = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: the file is empty; {_rerun(results_dir)}") from None
    except (OSError, UnicodeDecodeError, pd.errors.ParserError, ValueError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DataError(f"{path}: cannot be read as CSV ({msg}); {_rerun(results_dir)}") \
            from None
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)}; "
                        f"{_rerun(results_dir)}")
    return df


def _read_json(path: str, results_dir: str) -> dict:
    if not os.path.isfile(path):
        raise DataError(f"{path}: missing from the results folder; {_rerun(results_dir)}")
    _check_size(path, "config_bytes")
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        depth = limits.json_depth(text)         # json.load recurses: bound it first
        if depth > limits.value("json_depth"):
            raise LimitError(limits.message("json_depth", f"{path}: the JSON nesting", depth))
        data = json.loads(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise DataError(f"{path}: cannot be read as JSON ({exc}); {_rerun(results_dir)}") \
            from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a JSON object; {_rerun(results_dir)}")
    return data


#: the JSON types of the keys the report reads (a hand-edited or hostile file is refused)
_MANIFEST_TYPES = {"inputs": dict, "configs": dict, "files": list, "softobs_version": str,
                   "command": str, "created": str}
_SUMMARY_TYPES = {"settings": dict, "log": str, "scheme": str, "tables": str,
                  "warnings": list}
_JSON_NAMES = {dict: "an object", list: "an array", str: "a string"}


def _check_types(data: dict, path: str, results_dir: str, spec: dict) -> None:
    """DataError when a key the report reads has another JSON type than softobs writes."""
    for key, typ in spec.items():
        if key in data and data[key] is not None and not isinstance(data[key], typ):
            raise DataError(f"{path}: key '{key}' is {type(data[key]).__name__}, expected "
                            f"{_JSON_NAMES[typ]}; {_rerun(results_dir)}")
    settings = data.get("settings")
    if isinstance(settings, dict):
        ops = settings.get("operating_points_pa")
        if ops is not None and not (isinstance(ops, list) and all(
                isinstance(p, (int, float)) and not isinstance(p, bool) for p in ops)):
            raise DataError(f"{path}: key 'settings.operating_points_pa' is not a list of "
                            f"numbers; {_rerun(results_dir)}")
        gains = settings.get("gains")
        if gains is not None and not (isinstance(gains, list) and
                                      all(isinstance(g, dict) for g in gains)):
            raise DataError(f"{path}: key 'settings.gains' is not a list of objects; "
                            f"{_rerun(results_dir)}")


def load_results(results_dir: str | os.PathLike[str]) -> Results:
    """Read and check a results folder.

    Raises
    ------
    DataError
        The folder or one of its files is missing, unreadable or malformed.
    """
    d = os.fspath(results_dir)
    if not os.path.isdir(d):
        what = "is not a folder" if os.path.exists(d) else "results folder not found"
        raise DataError(f"{d}: {what}; give the folder written by 'softobs estimate -o DIR'")
    j = os.path.join
    est_path = table_file(d, "estimates")
    est = _read_csv(est_path, d, ("time", "pressure", "subsystem", "measured"))
    coords = tuple(c[2:] for c in est.columns if c.startswith("q_"))
    need = [f"{k}_{c}" for k in QUANTITIES for c in coords]
    lacking = [c for c in need if c not in est.columns]
    if not coords or lacking:
        raise DataError(f"{est_path}: missing column(s) "
                        f"{', '.join(lacking[:6]) or 'q_*'}; {_rerun(d)}")
    if len(est) < 2:
        raise DataError(f"{est_path}: fewer than 2 samples; {_rerun(d)}")
    try:
        est = est.astype(float)
    except (TypeError, ValueError):
        raise DataError(f"{est_path}: non-numeric cells; {_rerun(d)}") from None
    mk_path = table_file(d, "markers")
    mk = _read_csv(mk_path, d, ("time",))
    names = tuple(c[:-4] for c in mk.columns if c.endswith("_err"))
    lacking = [f"{m}_{a}{s}" for m in names for a in "xyz" for s in ("", "_est")
               if f"{m}_{a}{s}" not in mk.columns]
    if lacking:
        raise DataError(f"{mk_path}: missing column(s) {', '.join(lacking[:6])};"
                        f" {_rerun(d)}")
    if len(mk) != len(est):
        raise DataError(f"{mk_path}: {len(mk)} rows but estimates.csv has "
                        f"{len(est)}; the folder is inconsistent, {_rerun(d)}")
    ct_path = table_file(d, "contacts")
    ct = _read_csv(ct_path, d, ("start", "end"))
    numeric = [c for c in ("start", "end", "peak_tau") if c in ct.columns]
    try:
        ct = ct.astype({c: float for c in numeric})
    except (TypeError, ValueError):
        raise DataError(f"{ct_path}: non-numeric cells in {', '.join(numeric)}; "
                        f"{_rerun(d)}") from None
    summary = _read_json(j(d, "summary.json"), d)
    manifest = _read_json(j(d, "manifest.json"), d)
    _check_types(summary, j(d, "summary.json"), d, _SUMMARY_TYPES)
    _check_types(manifest, j(d, "manifest.json"), d, _MANIFEST_TYPES)
    return Results(path=d, estimates=est, markers=mk, contacts=ct, summary=summary,
                   manifest=manifest, coords=coords, marker_names=names)


def _log_path(res: Results) -> tuple[str | None, str | None]:
    """Return the input log's path as recorded and its SHA-256 (None if not recorded).

    ``summary['log']`` first: the manifest's ``inputs`` are written with sorted keys, so
    their first key need not be the log.
    """
    inputs = res.manifest.get("inputs") or {}
    if not isinstance(inputs, dict):           # a hand-edited or hostile manifest
        inputs = {}
    log = res.summary.get("log") or next(iter(inputs), None)
    if not log or not isinstance(log, str):
        return None, None
    want = inputs.get(log)
    if want is None:
        ab = os.path.abspath(log)
        want = next((h for p, h in inputs.items() if os.path.abspath(p) == ab), None)
    return str(log), want


def _log_candidates(res: Results) -> list[str]:
    log, _ = _log_path(res)
    if not log:
        return []
    if os.path.isabs(log):
        return [log]
    # relative to the directory softobs estimate ran in: the current one, or an ancestor
    # of the results folder (results in build/estimate/x, log in build/logs/...)
    out = [log]
    here = os.path.abspath(res.path)
    while True:
        out.append(os.path.join(here, log))
        up = os.path.dirname(here)
        if up == here:
            break
        here = up
    return out


def load_truth(res: Results) -> Truth:
    """Load the input log's ``true_*`` columns, if the log exists and is unchanged.

    The log is ``summary['log']`` (also an input of the manifest); a relative path
    is tried against the current directory and every ancestor of the results folder. A
    log whose SHA-256 differs from the manifest's is not used (its truth would belong to
    another run). Without a usable log an empty :class:`Truth` with a `note` is returned.
    """
    log, want = _log_path(res)
    if not log:
        return Truth(note="the results name no input log (summary.json 'log')")
    found = [p for p in dict.fromkeys(_log_candidates(res)) if os.path.isfile(p)]
    if not found:
        return Truth(source=log, note=f"input log {log} not found; report made without truth")
    path = found[0]
    for p in found:
        try:
            if want is None or sha256_file(p) == want:
                path = p
                break
        except DataError:
            continue
    else:
        return Truth(source=path, note=f"input log {path} changed since the estimate "
                                        "(SHA-256 differs); its truth is not used")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            df = pd.read_csv(path, usecols=lambda c: c == "time" or str(c).startswith("true_"))
    except Exception as exc:  # noqa: BLE001 - any unreadable log: no truth, say why
        return Truth(source=path, note=f"input log {path} unreadable ({type(exc).__name__});"
                                        " report made without truth")
    if "time" not in df.columns or not any(c.startswith("true_") for c in df.columns):
        return Truth(source=path, note=f"input log {path} has no true_* columns "
                                        "(a measured log); report made without truth")
    t_log = pd.to_numeric(df["time"], errors="coerce").to_numpy(dtype=float)
    t = res.time
    same = len(t_log) == len(t) and np.allclose(t_log, t, rtol=0, atol=1e-9)

    def on_grid(col, step=False):
        v = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float)
        if same:
            return v
        ok = np.isfinite(t_log) & np.isfinite(v)
        if step:
            i = np.clip(np.searchsorted(t_log[ok], t, side="right") - 1, 0, ok.sum() - 1)
            return v[ok][i]
        return np.interp(t, t_log[ok], v[ok])

    blocks = {}
    for key in QUANTITIES:
        cols = [f"true_{key}_{c}" for c in res.coords]
        if all(c in df.columns for c in cols):
            blocks[key] = np.column_stack([on_grid(c) for c in cols])
    sub = on_grid("true_subsystem", step=True) if "true_subsystem" in df.columns else None
    note = f"truth from {path}" + ("" if same else " (interpolated onto the estimate times)")
    if not blocks:
        note = f"input log {path} has no complete true_q/qd/p/tau columns"
    return Truth(blocks=blocks, subsystem=sub, source=path, note=note)


# --------------------------------------------------------------------------- metrics
def error_floor(e) -> float:
    """Return the error level a run ends at: max |e| over its last 10 % (at least 2 samples)."""
    e = np.abs(np.asarray(e, dtype=float))
    tail = e[min(int(0.9 * e.size), max(e.size - 2, 0)):]
    tail = tail[np.isfinite(tail)]
    return float(tail.max()) if tail.size else float("nan")


def _settled_after(t, e, i0, i1, band) -> float | None:
    """Seconds from t[i0] after which e stays <= band until i1 (None: never)."""
    above = np.flatnonzero(e[i0:i1] > band)          # NaN counts as inside
    if above.size == 0:
        return 0.0
    last = i0 + int(above[-1])
    if last + 1 >= i1:
        return None
    return float(t[last + 1] - t[i0])


def convergence_time(t, e, fraction: float = CONVERGENCE_FRACTION,
                     floor: float | None = None) -> tuple[float, str]:
    """Time after which |error| stays within `fraction` of its initial value.

    The band is ``max(fraction * e(t0), floor)`` where `floor` is the error level the
    run ends at (:func:`error_floor`, by default); ``t_c`` is the first sample time after
    which ``e <= band`` at every later sample, reported as ``t_c - t0`` in s.

    Returns
    -------
    (seconds, status)
        status ``'converged'``; ``'not converged'`` (still outside the band at the last
        sample; seconds NaN); ``'no transient'`` when ``e(t0) <= 2 floor``
        (:data:`DISTURBANCE_FACTOR`), i.e. the estimate starts about within its final
        error level (seconds NaN).
    """
    t = np.asarray(t, dtype=float)
    e = np.abs(np.asarray(e, dtype=float))
    floor = error_floor(e) if floor is None else float(floor)
    e0 = e[0] if e.size else np.nan
    if not np.isfinite(e0) or not e0 > DISTURBANCE_FACTOR * floor:
        return float("nan"), "no transient"
    s = _settled_after(t, e, 0, e.size, max(fraction * e0, floor))
    return (float("nan"), "not converged") if s is None else (s, "converged")


def settle_time(t, e, events, fraction: float = CONVERGENCE_FRACTION,
                floor: float | None = None) -> tuple[float, int, int]:
    """Worst recovery time of |error| after the disturbances of a run.

    `events` are the times where the truth is disturbed (the start, subsystem switches,
    contact onsets and removals). In the window from one event to the next, with peak
    error ``e_pk``, the recovery time is the time from the event after which ``e`` stays
    within ``max(fraction * e_pk, floor)`` until the window ends; windows whose peak is
    not above ``2 floor`` (:data:`DISTURBANCE_FACTOR`, :func:`error_floor`) are not
    disturbances and are skipped.

    Returns
    -------
    (seconds, n_events, n_unsettled)
        The largest recovery time over the settled windows (NaN if none), the number of
        windows with a disturbance, and how many of them never settled.
    """
    t = np.asarray(t, dtype=float)
    e = np.abs(np.asarray(e, dtype=float))
    floor = error_floor(e) if floor is None else float(floor)
    edges = np.unique(np.searchsorted(t, np.asarray(sorted(events), dtype=float)))
    edges = np.unique(np.concatenate([[0], edges[edges < t.size], [t.size]]))
    worst, n, bad = float("nan"), 0, 0
    for i0, i1 in zip(edges[:-1], edges[1:], strict=True):
        seg = e[i0:i1]
        if i1 - i0 < 2 or not np.isfinite(seg).any():
            continue
        pk = float(np.nanmax(seg))
        if not pk > DISTURBANCE_FACTOR * floor:
            continue
        n += 1
        s = _settled_after(t, e, int(i0), int(i1), max(fraction * pk, floor))
        if s is None:
            bad += 1
        else:
            worst = s if not np.isfinite(worst) else max(worst, s)
    return worst, n, bad


def overshoot(est, true, min_range: float = 0.0) -> tuple[float, float]:
    """Overshoot of an estimate beyond the range of its truth.

    ``overshoot = max_t dist(est(t), [min true, max true])``, absolute and as a percent
    of the truth's range ``max true - min true``; the percent is NaN when that range is
    not above `min_range`. For a contact torque stepping from 0 to -0.5 N m and back,
    an estimate reaching -0.55 or +0.05 N m overshoots by 0.05 N m = 10 %.
    """
    est = np.asarray(est, dtype=float)
    true = np.asarray(true, dtype=float)
    ok = np.isfinite(est) & np.isfinite(true)
    if not ok.any():
        return float("nan"), float("nan")
    lo, hi = float(true[ok].min()), float(true[ok].max())
    out = np.maximum(est[ok] - hi, 0.0) + np.maximum(lo - est[ok], 0.0)
    ab = float(out.max())
    rng = hi - lo
    return ab, (100.0 * ab / rng if rng > max(min_range, 0.0) else float("nan"))


def truth_events(time, truth: Truth, subsystem=None, threshold: float = 0.05) -> list:
    """Return the times where the truth is disturbed.

    The start, every change of the true (else the estimated) subsystem, and every onset
    and removal of a true contact (max_i |true tau_i| crossing `threshold` x its largest
    value).
    """
    t = np.asarray(time, dtype=float)
    ev = [float(t[0])]
    sub = truth.subsystem if truth.subsystem is not None else subsystem
    if sub is not None:
        s = np.asarray(sub)
        ev += [float(x) for x in t[1:][s[1:] != s[:-1]]]
    tau = truth.blocks.get("tau")
    if tau is not None:
        mag = np.nanmax(np.abs(tau), axis=1)
        top = float(np.nanmax(mag)) if np.isfinite(mag).any() else 0.0
        if top > 0:
            on = mag > threshold * top
            ev += [float(x) for x in t[1:][on[1:] != on[:-1]]]
    return sorted(set(ev))


def error_table(time, est_blocks: dict, truth: Truth, coords, subsystem=None,
                skip: float = STARTUP_SKIP_S) -> pd.DataFrame:
    """One row per quantity and coordinate, plus one ``all`` row per quantity.

    Columns: ``quantity, coord, unit, rmse, rmse_after_skip`` (after the first `skip` s,
    the start-up transient), ``max_error, initial_error, final_error,
    convergence_time_s, convergence, settle_time_s, disturbances, unsettled,
    overshoot, overshoot_pct`` (overshoot for tau only); see docs/report.md. The ``all``
    row uses the whole error matrix for RMSE and max and the RMS over the coordinates
    ``sqrt(mean_i e_i(t)^2)`` for the time-based metrics; its overshoot is the largest of
    the coordinates'. The overshoot percent is given only for the coordinates whose true
    torque range is at least 25 % of the largest one (those that carry the contact).
    """
    rows = []
    t = np.asarray(time, dtype=float)
    late = t >= t[0] + skip
    events = truth_events(t, truth, subsystem)
    for key, true in truth.blocks.items():
        unit = QUANTITIES[key][1]
        est = np.asarray(est_blocks[key], dtype=float)
        ab = np.abs(est - true)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            rms_t = np.sqrt(np.nanmean(ab * ab, axis=1))
            ranges = np.nanmax(true, axis=0) - np.nanmin(true, axis=0)
        big = float(np.nanmax(ranges)) if np.isfinite(ranges).any() else 0.0

        def row(coord, e, ov, ovp, rmse, mx, key=key, unit=unit):
            tc, status = convergence_time(t, e)
            ts, n_ev, bad = settle_time(t, e, events)
            el = e[late]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                r_late = float(np.sqrt(np.nanmean(el * el))) if el.size else float("nan")
            return {"quantity": key, "coord": coord, "unit": unit, "rmse": rmse,
                    "rmse_after_skip": r_late,
                    "max_error": mx, "initial_error": float(e[0]),
                    "final_error": error_floor(e), "convergence_time_s": tc,
                    "convergence": status, "settle_time_s": ts, "disturbances": n_ev,
                    "unsettled": bad, "overshoot": ov, "overshoot_pct": ovp}

        per = []
        for i, c in enumerate(coords):
            e = ab[:, i]
            ov, ovp = overshoot(est[:, i], true[:, i],
                                OVERSHOOT_MIN_RANGE * big if big > 0 else np.inf) \
                if key == "tau" else (np.nan, np.nan)
            per.append(row(c, e, ov, ovp, float(np.sqrt(np.nanmean(e * e))),
                           float(np.nanmax(e))))
        ovs = np.array([r["overshoot"] for r in per], dtype=float)
        ovp = np.array([r["overshoot_pct"] for r in per], dtype=float)
        rows.append(row("all", rms_t,
                        float(np.nanmax(ovs)) if np.isfinite(ovs).any() else np.nan,
                        float(np.nanmax(ovp)) if np.isfinite(ovp).any() else np.nan,
                        float(np.sqrt(np.nanmean(ab * ab))), float(np.nanmax(ab))))
        rows.extend(per)
    return pd.DataFrame(rows, columns=ERROR_COLUMNS)


ERROR_COLUMNS = ["quantity", "coord", "unit", "rmse", "rmse_after_skip", "max_error",
                 "initial_error", "final_error", "convergence_time_s", "convergence",
                 "settle_time_s",
                 "disturbances", "unsettled", "overshoot", "overshoot_pct"]


# --------------------------------------------------------------------------- model
def _load_model(res: Results, robot):
    from softobs.config.parse import load_robot_config, parse_robot_config
    from softobs.model.dynamics import Model

    if robot is not None:
        cfg = load_robot_config(robot)
        where = os.fspath(robot)
    else:
        text = (res.manifest.get("configs") or {}).get("robot_yaml")
        where = os.path.join(res.path, "manifest.json")
        if not text:
            raise DataError(f"{where}: records no robot config (configs.robot_yaml); pass "
                            "--robot FILE for the 3-D poses")
        try:
            cfg = parse_robot_config(text, f"{where} (configs.robot_yaml)")
        except ConfigError as exc:
            raise DataError(f"{exc}; pass --robot FILE for the 3-D poses") from None
    model = Model.from_config(cfg)
    if tuple(model.coord_names) != tuple(res.coords):
        raise DataError(f"{where}: the robot has coordinates {len(model.coord_names)} "
                        f"({model.coord_names[0]}..{model.coord_names[-1]}) but "
                        f"estimates.csv has {len(res.coords)}; pass the robot config the "
                        "estimate used (--robot FILE)")
    return model


# --------------------------------------------------------------------------- selection
def _pick_coords(coords, wanted, all_coords) -> list:
    if all_coords:
        return list(coords)
    out = [c for c in wanted if c in coords]
    for c in coords:
        if len(out) >= min(4, len(coords)):
            break
        if c not in out:
            out.append(c)
    return out


def _torque_coords(res: Results, truth: Truth, all_coords) -> list:
    """Pick the 4 coordinates with the largest true |tau| peak (else estimated), in order."""
    if all_coords:
        return list(res.coords)
    src = truth.blocks.get("tau")
    if src is None or not np.nanmax(np.abs(src)) > 0:
        src = res.block("tau")
    peak = np.nanmax(np.abs(src), axis=0)
    top = sorted(np.argsort(-peak, kind="stable")[:min(4, len(res.coords))])
    return [res.coords[i] for i in top]


def _pick_markers(names, all_coords) -> list:
    if all_coords or len(names) <= N_MARKERS_SHOWN:
        return list(names)
    idx = sorted({0, len(names) // 2, len(names) - 1})
    return [names[i] for i in idx]


def _contact_point_local(model, disc0: int, point: str):
    """Disc-frame point of a contacts.csv ``point`` label ('rim 180.6', 'centre', ...)."""
    from softobs.model.dynamics import rim_point

    text = str(point).strip()
    if text.startswith("rim"):
        return rim_point(model.radius[disc0], float(text.split()[1]))
    if text.startswith("cent"):
        return np.array([0.0, model.radius[disc0], 0.0])
    return None


def contact_forces(model, res: Results, t, q, tau) -> list[dict]:
    """Return, per identified contact, its world point, force and force per sample.

    The point and force at its midpoint, and the force per sample over the interval
    (least squares J(q^)^T f = tau^ at the identified point). Contacts without a
    disc/point (older results) are skipped.
    """
    ct = res.contacts
    if ct is None or "disc" not in ct.columns or "point" not in ct.columns:
        return []
    out = []
    for k_row, (_, row) in enumerate(ct.iterrows()):
        if not np.isfinite(row.get("disc", np.nan)):
            continue
        k = int(row["disc"]) - 1
        local = _contact_point_local(model, k, row["point"])
        if local is None:
            continue
        sel = np.nonzero((t >= row["start"]) & (t <= row["end"]))[0]
        if sel.size == 0:
            continue
        per = np.empty((sel.size, 3))
        for m, i in enumerate(sel):
            _, J = model.points(q[i], [k], local[None, :])
            per[m] = np.linalg.lstsq(J[0].T, tau[i], rcond=None)[0]
        mid = sel[sel.size // 2]
        x, _ = model.points(q[mid], [k], local[None, :])
        force = np.array([row["fx"], row["fy"], row["fz"]], dtype=float)
        out.append({"row": k_row, "disc": k + 1,
                    "point_world": x[0], "force": force, "per_sample": per, "time": t[sel],
                    "label": f"disc {k + 1}, {row['point']}: |f| = {np.linalg.norm(force):.3g}"
                             f" N, confidence {row.get('confidence', float('nan')):.2f}"})
    return out


def _pose_times(res: Results) -> tuple[list, list, list]:
    """Sample indices, labels and kinds of the poses drawn in pose3d."""
    t = res.time
    idx, labels, kinds = [], [], []
    for v in np.linspace(t[0], t[-1], N_POSES):
        i = int(np.argmin(np.abs(t - v)))
        idx.append(i)
        labels.append(f"t = {t[i]:.2f} s")
        kinds.append("time")
    for k, (a, b) in enumerate(res.intervals):
        i = int(np.argmin(np.abs(t - (a + b) / 2)))
        idx.append(i)
        labels.append(f"contact {k + 1} midpoint, t = {t[i]:.2f} s")
        kinds.append("contact")
    return idx, labels, kinds


def report_files(*, truth: bool, gif: bool, forces: bool = False) -> list[str]:
    """Return the names a report folder holds (what :func:`build_report` writes).

    ``forces``: the results identify at least one contact (contacts.csv with a disc).
    """
    names = [f"{f}.{ext}" for f in _FIGURES for ext in ("png", "pdf")
             if ext == "png" or f not in PNG_ONLY]
    if truth:
        names += ["errors.png", "errors.pdf", "errors.csv"]
    if forces:
        names += ["forces.png", "forces.pdf", "deflection.png"]
    if gif:
        names.append("animation.gif")
    return [*names, "index.html"]


# --------------------------------------------------------------------------- HTML
_CSS = """
*{box-sizing:border-box}
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0 auto;
max-width:1100px;padding:.6em 1em 2em;color:#222;line-height:1.4;overflow-wrap:anywhere}
h1{font-size:1.45em;margin:.2em 0}h2{font-size:1.2em;border-bottom:1px solid #ccc;
margin-top:1.6em}h3{font-size:1.02em;margin:1em 0 .3em}
.top{display:flex;flex-wrap:wrap;gap:.4em 1.2em;align-items:baseline;font-size:.9em}
nav.toc a{margin-right:.9em}
.scroll{max-width:100%;overflow-x:auto}
table{border-collapse:collapse;margin:.4em 0;font-size:.88em}
th,td{border:1px solid #ccc;padding:2px 7px;text-align:left;vertical-align:top}
th{background:#f2f2f2}td.n{text-align:right;font-variant-numeric:tabular-nums;
white-space:nowrap}
table.kv th{white-space:nowrap;font-weight:600}
.findings{display:flex;flex-wrap:wrap;gap:.4em 1.5em;align-items:flex-start}
.headline{font-size:.95em}.headline td{border:none;padding:1px 8px 1px 0}
.headline th{border:none;background:none;padding:1px 10px 1px 0;font-weight:normal;
color:#555;white-space:nowrap}
figure{margin:.8em 0}figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:.88em;color:#444}code,pre{font-size:.85em}
pre{background:#f6f6f6;padding:.6em;overflow-x:auto;white-space:pre}
.note{color:#8a5300}.warn{background:#fff4e0;border-left:4px solid #e69500;
padding:.4em .8em;margin:.6em 0}.warn ul{margin:.2em 0;padding-left:1.2em}
details{margin:.5em 0}summary{cursor:pointer;font-weight:600}
"""


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _num(x, digits=4) -> str:
    if x is None:
        return "&mdash;"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    try:
        v = float(x)
    except (TypeError, ValueError):
        return _e(x)
    if not np.isfinite(v):
        return "&mdash;"
    return f"{v:.{digits}g}"


def _kv_table(pairs, cls="kv") -> str:
    rows = "".join(f"<tr><th>{_e(k)}</th><td>{v}</td></tr>" for k, v in pairs)
    return f"<div class='scroll'><table class='{cls}'>{rows}</table></div>"


def _value(v) -> str:
    """Format a value as readable text: dicts as 'key = value' lists, lists comma-separated."""
    if isinstance(v, dict):
        return ", ".join(f"{_e(k)} = {_value(x)}" for k, x in v.items()) or "&mdash;"
    if isinstance(v, (list, tuple)):
        return ", ".join(_value(x) for x in v) or "&mdash;"
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return _num(v, 6)
    return _e(v)


def _settings_html(summary) -> str:
    s = dict(summary.get("settings") or {})
    pairs = []
    gains = s.pop("gains", None)
    ops = s.pop("operating_points_pa", None)
    if ops:
        pairs.append(("operating points", _e(", ".join(f"{p / PSI:g}" for p in ops)) +
                      " psi"))
    for k in sorted(s):
        pairs.append((k, _value(s[k])))
    if gains:
        if all(g == gains[0] for g in gains):
            pairs.append(("gains (every subsystem)", _value(gains[0])))
        else:
            for j, g in enumerate(gains):
                pairs.append((f"gains, subsystem {j + 1}", _value(g)))
    pairs.append(("scheme", _e(summary.get("scheme", ""))))
    pairs.append(("tables", _e(summary.get("tables", ""))))
    return _kv_table(pairs)


def _manifest_html(manifest, truth: Truth) -> str:
    pairs = [("softobs version", _e(manifest.get("softobs_version", ""))),
             ("command", f"<code>{_e(manifest.get('command', ''))}</code>"),
             ("created", _e(manifest.get("created", "")))]
    log = truth.source
    for p, h in (manifest.get("inputs") or {}).items():
        used = " (truth read from here)" if truth and log and \
            os.path.abspath(log) == os.path.abspath(p) else ""
        pairs.append((f"input {os.path.basename(p)}",
                      f"<code>{_e(p)}</code><br><code>sha256 {_e(h)}</code>{_e(used)}"))
    pairs.append(("files", _e(", ".join(manifest.get("files") or []))))
    out = _kv_table(pairs)
    for key, val in sorted((manifest.get("configs") or {}).items()):
        if isinstance(val, str) and val.strip():
            out += f"<details><summary>{_e(key)}</summary><pre>{_e(val)}</pre></details>"
        elif val:
            out += f"<p>{_e(key)}: {_value(val)}</p>"
    return out


def _mm(v):
    return None if v is None else float(v) * 1e3


def noise_floor_of(summary: dict, coords) -> dict:
    """Return the summary's contact_detection.noise_floor as {coord: N m}.

    A list (older results) is matched to the coordinates in order.
    """
    nf = (summary.get("contact_detection") or {}).get("noise_floor")
    if isinstance(nf, dict):
        return {str(k): v for k, v in nf.items()}
    if isinstance(nf, list) and len(nf) == len(coords):
        return dict(zip(coords, nf, strict=True))
    return {}


def _truth_after(summary, key, skip) -> float | None:
    e = (summary.get("errors_vs_truth") or {}).get(key) or {}
    return e.get(f"rmse_after_{skip:g}s")


def _contact_rows(ct: pd.DataFrame) -> list[dict]:
    rows = []
    for _, r in ct.iterrows():
        d = {k: r[k] for k in ct.columns}
        rows.append(d)
    return rows


def _contact_brief(k: int, r: dict) -> str:
    """'1: disc 3, rim 180.6, |f| 1.02 &plusmn; 0.05 N, 2.00-4.00 s' (HTML)."""
    span = f"{float(r['start']):.2f}&ndash;{float(r['end']):.2f} s"
    d = r.get("disc")
    if d is not None and d == d:
        return (f"{k + 1}: disc {int(float(d))}, {_e(r.get('point', ''))}, |f| "
                f"{_num(r.get('force'), 3)} &plusmn; {_num(r.get('force_std'), 2)} N, {span}")
    return f"{k + 1}: peak |tau| {_num(r.get('peak_tau'), 3)} N m at {_e(r.get('coord'))}, {span}"


def _headline_html(res: Results, truth: Truth) -> str:
    s = res.summary
    skip = res.skip
    t = res.time
    late = t >= t[0] + skip
    p = res.estimates["pressure"].to_numpy(dtype=float)
    pl = p[late] if late.any() else p
    unit = res.pressure_unit
    pairs = [("log", f"<code>{_e(s.get('log', ''))}</code>"),
             ("duration", f"{_num(s.get('duration_s'))} s, {_num(s.get('samples'))} samples"),
             ("start-up skip", f"the first {skip:g} s (hatched in the figures) are left out "
                               "of every number here"),
             ("pressure", f"{_num(np.nanmin(pl))} to {_num(np.nanmax(pl))} {_e(unit)}"),
             ("contacts", "<br>".join(_contact_brief(k, r) for k, r in
                                      enumerate(_contact_rows(res.contacts)))
              if not res.contacts.empty else "none detected"),
             ("marker residual RMS",
              _num(_mm(s.get("marker_residual_rms_after_1s_m"))) + f" mm (after {skip:g} s)")]
    for key, name in (("tau", "contact torque"), ("q", "angle")):
        v = _truth_after(s, key, skip)
        if v is not None:
            pairs.append((f"{name} RMSE vs truth",
                          f"{_num(v, 3)} {QUANTITIES[key][1]} (after {skip:g} s)"))
    pairs.append(("method", _e(s.get("method", "smo"))))
    n_w = len(s.get("warnings") or [])
    pairs.append(("warnings", f"{n_w} (listed above)" if n_w else "none"))
    return _kv_table(pairs, cls="headline")


def _contacts_html(ct: pd.DataFrame) -> str:
    if ct.empty:
        return "<p>No contact detected.</p>"
    cols = ct.columns
    head = ["#", "interval [s]", "duration [s]", "disc", "point", "point x, y, z [mm]",
            "|f| &plusmn; std [N]", "f = (fx, fy, fz) [N]", "confidence", "peak |tau| [N m]"]
    body = ""
    for k, r in enumerate(_contact_rows(ct)):
        ident = "disc" in cols and r.get("disc") == r.get("disc")
        xyz = "&mdash;"
        if ident and all(c in cols for c in ("point_x", "point_y", "point_z")):
            xyz = ", ".join(_num(1e3 * float(r[c]), 4) for c in ("point_x", "point_y",
                                                                 "point_z"))
        cells = [str(k + 1), f"{_num(r['start'])} &ndash; {_num(r['end'])}",
                 _num(float(r["end"]) - float(r["start"])),
                 _num(int(float(r["disc"]))) if ident else "&mdash;",
                 _e(r.get("point", "")) if ident else "&mdash;", xyz,
                 (f"{_num(r.get('force'), 3)} &plusmn; {_num(r.get('force_std'), 2)}"
                  if ident else "&mdash;"),
                 (", ".join(_num(r.get(c), 3) for c in ("fx", "fy", "fz")) if ident
                  else "&mdash;"),
                 _num(r.get("confidence"), 2) if ident else "&mdash;",
                 f"{_num(r.get('peak_tau'), 3)} at {_e(r.get('coord', ''))}"]
        body += "<tr class='contact'>" + "".join(
            f"<td class='n'>{c}</td>" if i in (0, 1, 2, 3, 6, 8) else f"<td>{c}</td>"
            for i, c in enumerate(cells)) + "</tr>"
    return ("<div class='scroll'><table><tr>" + "".join(f"<th>{h}</th>" for h in head) +
            f"</tr>{body}</table></div>"
            "<p class='small'>point: where on the disc the force acts ('rim &lt;angle&gt;': "
            "degrees around the rim from the thread's attachment); x, y, z: that point in "
            "the world (root-disc) frame. std: one standard deviation of |f|. confidence: "
            "how much better the chosen disc explains the torques than the best other "
            "disc (0 = a tie, near 1 = unambiguous; not a probability that the contact is "
            "real). peak |tau|: the largest estimated torque in the interval and its "
            "coordinate. Units and meanings of every column: <a href='../columns.json'>"
            "columns.json</a> (when the report sits in its results folder).</p>")


_ERROR_COLS = [("coord", "coordinate"), ("unit", "unit"), ("rmse_after_skip", "RMSE after skip"),
               ("rmse", "RMSE (whole run)"), ("max_error", "max |error|"),
               ("initial_error", "initial |error|"), ("final_error", "final |error|"),
               ("convergence_time_s", "convergence [s]"), ("convergence", "status"),
               ("settle_time_s", "settle [s]"), ("disturbances", "disturbances"),
               ("unsettled", "unsettled"), ("overshoot", "overshoot"),
               ("overshoot_pct", "overshoot [%]")]


def _errors_html(tab: pd.DataFrame, skip: float) -> str:
    cols = [c for c in _ERROR_COLS if c[0] in tab.columns]

    def table(df):
        head = "<tr><th>quantity</th>" + "".join(f"<th>{_e(t)}</th>" for _, t in cols) + \
            "</tr>"
        body = ""
        for _, r in df.iterrows():
            cells = "".join(f"<td>{_e(r[c])}</td>" if c in ("coord", "unit", "convergence")
                            else f"<td class='n'>{_num(r[c])}</td>" for c, _ in cols)
            body += f"<tr><td>{_e(r['quantity'])}</td>{cells}</tr>"
        return f"<div class='scroll'><table>{head}{body}</table></div>"

    out = table(tab[tab["coord"] == "all"])
    out += ("<details><summary>every coordinate</summary>" +
            table(tab[tab["coord"] != "all"]) + "</details>")
    out += (f"<p>RMSE after skip: after the first {skip:g} s (the start-up transient), the "
            "number the summary and the terminal give; RMSE and max |error| otherwise over "
            "the whole run (rows 'all': every coordinate; "
            "the time-based columns use the RMS over the coordinates). Final |error|: the "
            "largest |error| over the last 10 % of the run. Convergence: the time after "
            f"which |error| stays within {CONVERGENCE_FRACTION:.0%} of its initial value "
            "(or the final level, if larger); 'no transient' when the initial error is "
            f"not above {DISTURBANCE_FACTOR:g} &times; the final level. Settle: the worst "
            "time, over the disturbances of the truth (start, subsystem switches, contact "
            f"onsets and removals), to return within {CONVERGENCE_FRACTION:.0%} of the "
            "disturbance's peak error; 'unsettled' counts those that never do. Overshoot "
            "(tau): how far the estimate leaves the range of the true torque, absolute and "
            "in % of that range. Full table: <a href='errors.csv'>errors.csv</a>; "
            "definitions in docs/report.md.</p>")
    return out


def _detection_html(res: Results) -> str:
    det = dict(res.summary.get("contact_detection") or {})
    if not det:
        return ""
    nf = noise_floor_of(res.summary, res.coords)
    det.pop("noise_floor", None)
    pairs = [(k, _value(v)) for k, v in sorted(det.items())]
    out = _kv_table(pairs)
    if nf:
        out += ("<details><summary>noise floor of tau per coordinate [N m]</summary>"
                "<div class='scroll'><table><tr>" +
                "".join(f"<th>{_e(c)}</th>" for c in nf) + "</tr><tr>" +
                "".join(f"<td class='n'>{_num(v, 3)}</td>" for v in nf.values()) +
                "</tr></table></div><p>The free-motion noise floor: the 25th percentile, "
                "over 0.5 s windows, of the RMS of tau_i. A contact starts where some "
                "|tau_i| exceeds threshold &times; its noise floor.</p></details>")
    return out


#: figures of the page only, without a PDF copy
PNG_ONLY = ("summary", "deflection", "coordinates")


def _figure_html(name, caption, *, pdf=None) -> str:
    pdf = name not in PNG_ONLY if pdf is None else pdf
    links = f" [<a href='{name}.pdf'>PDF</a>]" if pdf else ""
    return (f"<figure id='fig-{_e(name)}'><img src='{name}.png' alt='{_e(caption)}'>"
            f"<figcaption>{_e(caption)}{links}</figcaption></figure>")


_SECTIONS = (("findings", "Findings"), ("figures", "The paper's figures"),
             ("coordinates", "Coordinates"), ("quality", "Quality"),
             ("provenance", "Provenance and settings"))


def _page(res: Results, truth: Truth, tab, figs: dict, gif_note, model_name,
          index_href: str | None = None) -> str:
    """Build the HTML page; `figs` maps a section id to its [(name, caption), ...]."""
    title = f"softobs report: {os.path.basename(os.path.abspath(res.path))}"
    back = (f"<a href='{_e(index_href)}'>&larr; index of all runs</a>" if index_href else
            "<a href='../'>&larr; the results folder</a>")
    toc = "".join(f"<a href='#{i}'>{_e(n)}</a>" for i, n in _SECTIONS)
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<meta name='viewport' content='width=device-width, initial-scale=1'>"
             f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>",
             f"<div class='top'>{back}<nav class='toc'>{toc}</nav></div>",
             f"<h1>{_e(title)}</h1>"]
    warns = res.summary.get("warnings") or []
    if warns:
        parts.append("<div class='warn' id='warnings'><strong>Warnings</strong><ul>" +
                     "".join(f"<li>{_e(w)}</li>" for w in warns) + "</ul></div>")
    parts += ["<h2 id='findings'>Findings</h2>", "<div class='findings'>",
              _headline_html(res, truth), "</div>"]
    for name, caption in figs.get("findings", ()):
        parts.append(_figure_html(name, caption))
    parts += ["<h3 id='contacts'>Contacts</h3>", _contacts_html(res.contacts),
              "<h2 id='figures'>The paper's figures</h2>"]
    for name, caption in figs.get("figures", ()):
        parts.append(_figure_html(name, caption))
    if gif_note is None:
        parts.append("<figure><img src='animation.gif' alt='estimated pose over time'>"
                     "<figcaption>The estimated pose over time (dots: markers of the "
                     "estimate, crosses: measured).</figcaption></figure>")
    else:
        parts.append(f"<p class='note'>{_e(gif_note)}</p>")
    parts.append("<h2 id='coordinates'>Coordinates</h2>")
    parts.append(f"<p>Each thread i (from disc i to disc i+1) has five angles, "
                 f"<code>alpha_i beta_i gamma_i psi_i phi_i</code> (rad): the columns "
                 f"<code>q_alpha1</code> ... of estimates.csv. "
                 f"{_e(', '.join(res.coords[:5]))} are thread 1's.</p>")
    for name, caption in figs.get("coordinates", ()):
        parts.append(_figure_html(name, caption))
    parts.append("<h2 id='quality'>Quality</h2>")
    for name, caption in figs.get("quality", ()):
        parts.append(_figure_html(name, caption))
    if tab is not None:
        parts += ["<h3>Errors against the truth</h3>", _errors_html(tab, res.skip)]
    else:
        parts.append(f"<p class='note'>{_e(truth.note)}</p>")
    parts += ["<h3>Contact detection</h3>", _detection_html(res)]
    parts += ["<h2 id='provenance'>Provenance and settings</h2>",
              f"<p>Results folder <code>{_e(os.path.abspath(res.path))}</code>, robot "
              f"<code>{_e(model_name)}</code>; report made by softobs {_e(__version__)} on "
              f"{_dt.date.today().isoformat()}. {_e(truth.note) if truth else ''}</p>",
              "<details><summary>settings</summary>", _settings_html(res.summary),
              "</details>", "<details><summary>run: command, inputs, files</summary>",
              _manifest_html(res.manifest, truth), "</details>"]
    s = res.summary
    extra = [("samples measured / unmeasured",
              f"{_num(s.get('measured_samples'))} / {_num(s.get('unmeasured_samples'))}"),
             ("marker residual RMS, whole run",
              _num(_mm(s.get("marker_residual_rms_m"))) + " mm"),
             ("missing-marker samples", _value(s.get("missing_marker_samples", {}))),
             ("samples per subsystem", _value(s.get("subsystem_samples", {}))),
             ("timings [s]", _value(s.get("timings", {})))]
    parts += ["<details><summary>counts and timings</summary>", _kv_table(extra),
              "</details>", "</body></html>\n"]
    return "\n".join(parts)


_REF = re.compile(r"""(?:src|href)\s*=\s*['"]([^'"#]+)['"]""")


def _check_refs(text: str, folder: str) -> None:
    for ref in _REF.findall(text):
        if "://" in ref or ref.startswith("../"):    # outside the report folder
            continue
        p = os.path.join(folder, ref)
        if not os.path.isfile(p) or os.path.getsize(p) == 0:
            raise RuntimeError(f"report: index.html references {ref}, which was not written")


# --------------------------------------------------------------------------- main
def _representative(res: Results, located: list[dict]) -> int:
    """Pick the sample index of the moment the summary draws.

    The middle of the strongest identified contact, else of the largest contact, else
    the highest pressure after the start-up skip.
    """
    t = res.time
    if located:
        c = max(located, key=lambda c: float(np.linalg.norm(c["force"])))
        return int(np.argmin(np.abs(t - c["time"][c["time"].size // 2])))
    if res.intervals:
        k = int(np.nanargmax(res.contacts["peak_tau"].to_numpy(dtype=float))) \
            if "peak_tau" in res.contacts.columns else 0
        a, b = res.intervals[k]
        return int(np.argmin(np.abs(t - (a + b) / 2)))
    late = np.flatnonzero(t >= t[0] + res.skip)
    if late.size == 0:
        return t.size - 1
    p = res.pressure_psi[late]
    return int(late[int(np.nanargmax(p))]) if np.isfinite(p).any() else int(late[-1])


def _summary_contacts(res: Results, located: list[dict]) -> list[dict]:
    by_row = {c["row"]: c for c in located}
    out = []
    for k, (a, b) in enumerate(res.intervals):
        c = by_row.get(k)
        r = res.contacts.iloc[k]
        if c is not None:
            label = f"disc {c['disc']}: {np.linalg.norm(c['force']):.3g} N"
        else:
            label = f"{r.get('coord', '?')}: {float(r.get('peak_tau', np.nan)):.2g} N m"
        out.append({"start": a, "end": b, "label": label,
                    "point": None if c is None else c["point_world"],
                    "force": None if c is None else c["force"]})
    return out


def _index_href(out_dir: str) -> str | None:
    """Find the index of all runs two levels up (``make reproduce``'s), if it is there."""
    p = os.path.normpath(os.path.join(os.path.abspath(out_dir), os.pardir, os.pardir,
                                      "index.html"))
    return "../../index.html" if os.path.isfile(p) else None


def build_report(results_dir, out_dir, *, robot=None, all_coords: bool = False,
                 force: bool = False, index_href: str | None = None, progress=None) -> str:
    """Write the report of the results folder `results_dir` into `out_dir`.

    Parameters
    ----------
    results_dir : str or os.PathLike
        A folder written by ``softobs estimate`` (CSV, gzip-compressed CSV or parquet).
    out_dir : str or os.PathLike
        The report folder (``DIR/report`` by default in the CLI); replaced atomically.
    robot : str or os.PathLike, optional
        Robot config for the 3-D poses; default the one recorded in the manifest.
    all_coords : bool
        Plot all coordinates (and every marker) instead of a representative selection.
    force : bool
        Replace an existing, non-empty `out_dir`.
    index_href : str, optional
        Link back to an index of runs (relative to the page); default
        ``../../index.html`` when that file exists, else a link to the results folder.
    progress : callable, optional
        ``progress(done, total)`` after each figure.

    Returns
    -------
    str
        Path of ``index.html``.

    Raises
    ------
    DataError
        The results folder or one of its files is missing or unreadable; `out_dir`
        exists and `force` is False; `out_dir` would replace the results themselves.
    """
    from softobs.report import plots

    res = load_results(results_dir)
    out_abs = os.path.abspath(os.fspath(out_dir))
    if lies_in(res.path, out_abs):      # through a link too
        raise DataError(f"{os.fspath(out_dir)}: the report folder would replace the results "
                        "folder itself; choose another -o (default DIR/report)")
    if not force and os.path.isdir(out_abs) and os.listdir(out_abs):
        raise DataError(f"{os.fspath(out_dir)}: report folder exists; pass --force to "
                        "replace it or choose another -o")
    ResultsFolder(out_dir, force=force).check()   # --force: only a folder softobs wrote
    if index_href is None:
        index_href = _index_href(out_abs)
    tell = progress or (lambda done, total: None)
    total, done = 14, [0]

    def step():
        done[0] += 1
        tell(done[0], total)

    model = _load_model(res, robot)
    truth = load_truth(res)
    t = res.time
    skip = res.skip
    sub = res.estimates["subsystem"].to_numpy(dtype=float).round().astype(int)
    n_sub, ops = res.n_sub, res.op_psi
    contacts = res.intervals
    shade = {"subsystem": sub, "n_sub": n_sub, "op_psi": ops}
    est_blocks = {k: res.block(k) for k in QUANTITIES}
    gif = plots.pillow_available()
    step()

    with ResultsFolder(out_dir, force=force) as rf:
        def paths(name):
            return [rf.file_path(f"{name}.png"), rf.file_path(f"{name}.pdf")]

        def true_of(key, cs):
            b = truth.blocks.get(key)
            return None if b is None else b[:, [res.coords.index(c) for c in cs]]

        figs = {"findings": [], "figures": [], "coordinates": [], "quality": []}
        skip_note = f" Dotted hatching: the start-up skip (first {skip:g} s), left out of " \
                    "the axis limits and of every number."
        q_all = res.block("q")
        mk = res.markers
        located = contact_forces(model, res, t, q_all, res.block("tau"))
        step()
        i_rep = _representative(res, located)
        plots.plot_summary(model, q_all[i_rep], float(t[i_rep]), t, res.pressure_psi, sub,
                           [rf.file_path("summary.png")], n_sub=n_sub, op_psi=ops,
                           contacts=_summary_contacts(res, located), skip=skip)
        figs["findings"].append((
            "summary", "Left: the estimated pose at the moment marked (the strongest "
            "contact's middle), each identified contact force as an arrow to scale. Right: "
            "the measured pressure [psi] (dotted: the operating points), the active "
            "subsystem, and each detected contact as a bar labelled with its disc and "
            "force." + skip_note))
        step()
        vs = "estimated vs true" if truth else "estimated (no truth available)"
        cq = _pick_coords(res.coords, REPRESENTATIVE, all_coords)
        plots.plot_angles(t, res.block("q", cq), true_of("q", cq), cq, paths("fig3_angles"),
                          title=f"Fig. 3: {vs} angles q", skip=skip, **shade)
        figs["figures"].append(("fig3_angles", "Estimated (solid) vs true (dashed) angles q "
                                "[rad]; background: active subsystem, light to dark with "
                                "pressure." + skip_note))
        step()
        plots.plot_momenta(t, res.block("p", cq), true_of("p", cq), cq,
                           paths("fig4_momenta"),
                           title=f"Fig. 4: {vs} generalized momenta p", skip=skip,
                           **shade)
        figs["figures"].append(("fig4_momenta", "Estimated (solid) vs true (dashed) "
                                "generalized momenta p [kg m^2/s]."))
        step()
        ct = _torque_coords(res, truth, all_coords)
        plots.plot_torques(t, res.block("tau", ct), true_of("tau", ct), ct,
                           paths("fig5_torques"), contacts=contacts,
                           title=f"Fig. 5: {vs} contact torques τ", skip=skip, **shade)
        figs["figures"].append(("fig5_torques", "Estimated (solid) vs true (dashed) "
                                "generalized contact torques tau [N m] (the coordinates "
                                "with the largest torques); red hatched: detected contact "
                                "intervals." + skip_note))
        step()
        names = _pick_markers(res.marker_names, all_coords)
        meas = np.stack([mk[[f"{m}_{a}" for a in "xyz"]].to_numpy(dtype=float)
                         for m in names], axis=1)
        rec = np.stack([mk[[f"{m}_{a}_est" for a in "xyz"]].to_numpy(dtype=float)
                        for m in names], axis=1)
        plots.plot_markers(t, meas, rec, names, paths("fig6_markers"),
                           title="Fig. 6: measured vs reconstructed marker coordinates",
                           skip=skip, **shade)
        figs["figures"].append(("fig6_markers", "Measured (thin black) vs reconstructed "
                                "(blue, forward kinematics of the estimate) marker "
                                "coordinates [m]."))
        step()
        plots.plot_timeline(t, res.pressure_psi, sub,
                            paths("timeline"), n_sub=n_sub, op_psi=ops, contacts=contacts,
                            true_subsystem=truth.subsystem,
                            unmeasured=res.estimates["measured"].to_numpy() == 0,
                            title="Pressure and active subsystem")
        figs["figures"].append(("timeline", "Measured pressure [psi] and the active "
                                "subsystem; hatched: detected contacts."))
        step()
        if located:
            plots.plot_forces([c["per_sample"] for c in located], [c["time"] for c in located],
                              [c["label"] for c in located], paths("forces"),
                              title="Identified contact forces (world frame)")
            figs["figures"].append(("forces", "Contact force per contact, from the "
                                    "identified disc and point (contacts.csv): per sample, "
                                    "the least-squares f with J(q^)^T f = tau^."))
            c = max(located, key=lambda c: float(np.linalg.norm(c["force"])))
            i_mid = int(np.argmin(np.abs(t - c["time"][c["time"].size // 2])))
            # the ghost: 0.3 s before the contact, after the start-up skip if there is room
            t0c = float(c["time"][0])
            i_before = int(np.clip(np.searchsorted(t, max(t0c - 0.3, min(t[0] + skip, t0c)))
                                   - 1, 0, t.size - 1))
            plots.plot_deflection(model, q_all[i_before], q_all[i_mid],
                                  [rf.file_path("deflection.png")],
                                  point=c["point_world"], force=c["force"], disc=c["disc"],
                                  labels=(f"before the contact (t = {t[i_before]:.2f} s)",
                                          f"in contact (t = {t[i_mid]:.2f} s)"))
            figs["figures"].append(("deflection", f"Close-up of the deflection under the "
                                    f"strongest contact ({c['label']}): the pose just before "
                                    "it (grey ghost) and in it (blue), the force as an arrow "
                                    f"to scale ({plots.FORCE_ARROW_M_PER_N * 1e3:g} mm per "
                                    "N), seen from the side the force pushes and from the "
                                    "perpendicular side."))
        step()
        idx, labels, kinds = _pose_times(res)
        mk_all = np.stack([mk[[f"{m}_{a}" for a in "xyz"]].to_numpy(dtype=float)
                           for m in res.marker_names], axis=1)
        arrows = [(c["point_world"], c["force"]) for c in located]
        plots.plot_pose3d(model, q_all[idx], labels, paths("pose3d"), kinds=kinds,
                          measured=mk_all[idx], title="Estimated poses", forces=arrows)
        figs["figures"].append(("pose3d", "Estimated robot pose at evenly spaced times and "
                                "at each contact's midpoint: disc circles, thread (disc "
                                "origins), markers."))
        step()
        rf.write_bytes("coordinates.png", plots.coordinates_png())
        figs["coordinates"].append(("coordinates", "One thread's five angles: alpha turns "
                                    "disc i's x axis onto the tilt axis n, beta tilts the "
                                    "thread about n, gamma twists about the thread, psi and "
                                    "phi tilt disc i+1 at its end (about x, then y)."))
        step()
        all_names = list(res.marker_names)
        err_mm = mk[[f"{m}_err" for m in all_names]].to_numpy(dtype=float) * 1e3
        missing = np.stack([mk[[f"{m}_{a}" for a in "xyz"]].isna().any(axis=1).to_numpy()
                            for m in all_names], axis=1)
        plots.plot_residuals(t, err_mm, missing, all_names, paths("residuals"),
                             title="Marker residuals", skip=skip)
        figs["quality"].append(("residuals", "Distance between measured and reconstructed "
                                "markers [mm]; shaded: the marker is missing." + skip_note))
        step()
        tab = None
        if truth:
            tab = error_table(t, est_blocks, truth, res.coords, subsystem=sub, skip=skip)
            errs = {k: np.abs(est_blocks[k] - v) for k, v in truth.blocks.items()}
            plots.plot_errors(t, errs, {k: QUANTITIES[k][1].replace("^2", "²")
                                        for k in errs}, paths("errors"), contacts=contacts,
                              title="Estimation errors against the truth", skip=skip,
                              **shade)
            figs["quality"].append(("errors", "|estimate - truth| (log scale): RMS over the "
                                    "coordinates and the largest coordinate error."))
            rf.write_bytes("errors.csv", csv_bytes(tab, float_format="%.6g"))
        step()
        gif_note = None
        if gif:
            plots.animate_poses(model, t, q_all, rf.file_path("animation.gif"),
                                frames=GIF_FRAMES, measured=mk_all)
        else:
            gif_note = "Animation skipped: Pillow is not installed."
        step()
        text = _page(res, truth, tab, figs, gif_note, model.name, index_href=index_href)
        _check_refs(text, rf.staging)
        rf.write_text("index.html", text)
        final = os.path.join(rf.path, "index.html")
    return final
