"""The calibration report (``softobs calibrate --report DIR``): an HTML page and figures.

- marker residual at every static hold, before (nominal parameters, q fitted) and after,
  against the hold's pressure, per log;
- the torque error on every calibration log before and after: the estimated torque
  (free logs) or its difference from the known loads' torque, RMS after the start-up;
- every fitted parameter's change from nominal with its posterior standard deviation
  (and the prior's);
- a hold-out check: the static fit repeated on all logs but one, and the left-out log's
  holds predicted (equilibria with its known loads, then the markers), nominal against
  calibrated.
"""

from __future__ import annotations

import html
import json
import os
from pathlib import Path

import numpy as np

from softobs.atomic import atomic_write_text
from softobs.calibrate.damping import load_torque
from softobs.calibrate.fit import equilibrium, fit
from softobs.calibrate.holds import load_points
from softobs.config.parse import load_observer_config
from softobs.errors import ComputationError
from softobs.model.dynamics import Model
from softobs.model.tables import compute_tables
from softobs.observe.observer import run_observer
from softobs.report.plots import _rc, new_figure, save_figure
from softobs.resources import shipped
from softobs.units import PSI

__all__ = ["build_calibration_report", "holdout_check", "torque_check"]


def torque_check(calib, ocfg, skip: float = 1.0) -> list[dict]:
    """RMS torque error (N m) on every calibration log, nominal and calibrated configs."""
    out = [{"log": s.path, "loads": bool(s.loads)} for s in calib.cal.logs]
    for label, cfg in (("nominal", calib.nominal), ("calibrated", calib.config)):
        model = Model.from_config(cfg)
        tables = compute_tables(model, ocfg.operating_points_pa, step=ocfg.pressure_step_pa,
                                tol=ocfg.tolerance, max_iter=ocfg.max_iterations)
        for row, spec, log in zip(out, calib.cal.logs, calib.logs, strict=True):
            est = run_observer(model, tables, ocfg, log.time, log.pressure, log.markers)
            e = est.tau - load_torque(model, est.q, est.time, load_points(model, spec.loads))
            sel = est.time >= est.time[0] + skip
            row[label] = float(np.sqrt(np.mean(np.sum(e[sel] ** 2, axis=1))))
    return out


def holdout_check(calib) -> list[dict]:
    """Leave one log out: marker RMS (m) of its holds predicted by the other logs' fit."""
    space, holds, res = calib.space, calib.holds, calib.result
    rows = []
    logs = sorted({h.log for h in holds})
    if len(logs) < 2:
        return rows
    zero = np.zeros(space.size)
    for i in logs:
        train = [h for h in holds if h.log != i]
        test = [(k, h) for k, h in enumerate(holds) if h.log == i]
        sub = fit(space, train)
        errs = {"nominal": [], "calibrated": []}
        for k, h in test:
            for label, theta in (("nominal", zero), ("calibrated", sub.theta)):
                try:
                    q = equilibrium(space, theta, h.pressure, h.loads, res.Q[k], steps=3)
                except ComputationError:
                    continue
                local = space.static_arrays(theta)[4]
                x = space.model.points(q, space.model.marker_disc, local)[0].reshape(-1)
                d = (x - h.y)[np.isfinite(h.y)]
                errs[label].append(float(np.sqrt(np.mean(d ** 2))))
        rows.append({"log": calib.cal.logs[i].path, "holds": len(test),
                     "nominal": float(np.sqrt(np.mean(np.square(errs["nominal"])))),
                     "calibrated": float(np.sqrt(np.mean(np.square(errs["calibrated"]))))})
    return rows


def _fig_residuals(calib, path):
    res = calib.result
    with _rc():
        fig = new_figure((7.0, 3.0))
        ax = fig.add_subplot(1, 1, 1)
        for i, spec in enumerate(calib.cal.logs):
            idx = [k for k, h in enumerate(calib.holds) if h.log == i]
            P = [calib.holds[k].pressure / PSI for k in idx]
            line = ax.semilogy(P, 1e3 * res.marker_rms_before[idx], "o", mfc="none",
                               label=f"{os.path.basename(spec.path)} before")[0]
            ax.semilogy(P, 1e3 * res.marker_rms_after[idx], "s", color=line.get_color(),
                        label="after")
        ax.set_xlabel("pressure (psi)")
        ax.set_ylabel("marker RMS at the hold (mm)")
        ax.set_title("Static holds: marker residual before (nominal) and after calibration")
        ax.legend(ncols=2, fontsize=6)
        save_figure(fig, path, dpi=120)


def _fig_parameters(calib, path):
    rep = calib.report["parameters"]
    fitted = [p for p in rep if p["fitted"]]
    groups = list(dict.fromkeys(p["group"] for p in fitted))
    with _rc():
        fig = new_figure((7.0, 1.9 * len(groups)))
        for g, group in enumerate(groups):
            ax = fig.add_subplot(len(groups), 1, g + 1)
            ps = [p for p in fitted if p["group"] == group]
            x = np.arange(len(ps))
            if ps[0]["relative"]:
                y = [100 * (p["estimate"] / p["nominal"] - 1) for p in ps]
                e = [100 * p["sd"] / p["nominal"] for p in ps]
                pr = [100 * p["prior_sd"] for p in ps]
                unit = "% change"
            else:
                scale = 1e3
                y = [scale * (p["estimate"] - p["nominal"]) for p in ps]
                e = [scale * p["sd"] for p in ps]
                pr = [scale * p["prior_sd"] for p in ps]
                unit = "mrad" if group == "rest" else "mm"
            ax.bar(x, pr, color="0.9", label="prior sd")
            ax.bar(x, [-v for v in pr], color="0.9")
            ax.errorbar(x, y, yerr=e, fmt="o", ms=3, capsize=2, label="estimate +- sd")
            ax.set_ylabel(f"{group}\n({unit})")
            ax.set_xticks(x, [p["name"] for p in ps], rotation=90, fontsize=5)
            if g == 0:
                ax.legend(fontsize=6)
        save_figure(fig, path, dpi=120)


def _fig_bars(rows, key_a, key_b, ylabel, title, path, scale=1e3):
    with _rc():
        fig = new_figure((7.0, 2.6))
        ax = fig.add_subplot(1, 1, 1)
        x = np.arange(len(rows))
        ax.bar(x - 0.2, [scale * r[key_a] for r in rows], 0.4, label=key_a)
        ax.bar(x + 0.2, [scale * r[key_b] for r in rows], 0.4, label=key_b)
        ax.set_xticks(x, [os.path.basename(r["log"]) for r in rows], fontsize=6)
        ax.set_yscale("log")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend()
        save_figure(fig, path, dpi=120)


def _table(header, rows) -> str:
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"]
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>")
    return "\n".join(out) + "</table>"


def build_calibration_report(calib, out, ocfg=None, say=None) -> list[str]:
    """Write the calibration report into the folder ``out``.

    Parameters
    ----------
    calib : softobs.calibrate.run.Calibration
    out : path-like
        The report folder (created).
    ocfg : ObserverConfig, optional
        The estimator for the torque check (default: the shipped observer config).
    say : callable, optional
        Progress messages.

    Returns
    -------
    list of str
        The files written (``index.html`` first).
    """
    tell = say or (lambda _m: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ocfg = ocfg or load_observer_config(shipped("configs", "observer.yaml"))
    tell("report: torque check on the calibration logs")
    torque = torque_check(calib, ocfg)
    tell("report: hold-out check (leave one log out)")
    hold = holdout_check(calib)
    files = {"residuals.png": lambda p: _fig_residuals(calib, p),
             "parameters.png": lambda p: _fig_parameters(calib, p),
             "torque.png": lambda p: _fig_bars(
                 torque, "nominal", "calibrated", "RMS torque error (mN m)",
                 "Estimated torque on the calibration logs (minus the known loads)", p),
             "holdout.png": lambda p: _fig_bars(
                 hold, "nominal", "calibrated", "marker RMS (mm)",
                 "Hold-out: each log's holds predicted from the other logs' fit", p)
             if hold else None}
    written = []
    for name, draw in files.items():
        if name == "holdout.png" and not hold:
            continue
        draw(out / name)
        written.append(str(out / name))
    rep = calib.report
    idn = rep["identifiability"]
    sug = idn.get("suggestion")
    parts = ["<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
             "<title>softobs calibration</title><style>body{font-family:sans-serif;"
             "max-width:60em;margin:auto}table{border-collapse:collapse}td,th{border:1px "
             "solid #ccc;padding:2px 6px;font-size:85%}</style></head><body>",
             f"<h1>Calibration of {html.escape(calib.nominal.name)}</h1>",
             f"<p>{html.escape(rep['calibration'])}, {html.escape(rep['date'])}. "
             f"{html.escape(rep['fit']['method'])}; {rep['fit']['holds_used']} of "
             f"{rep['fit']['holds']} holds, {rep['fit']['seconds']:.1f} s.</p>",
             "<h2>Logs</h2>", _table(
                 ["log", "samples", "loads", "holds", "rejected", "marker RMS before (mm)",
                  "after (mm)"],
                 [[os.path.basename(lg["log"]), lg["samples"], lg["loads"], lg["holds"],
                   lg["rejected_holds"], f"{1e3 * lg['marker_rms_before_m']:.3f}",
                   f"{1e3 * lg['marker_rms_after_m']:.3f}"] for lg in rep["logs"]]),
             "<img src='residuals.png' width='100%'>",
             "<h2>Torque on the calibration logs</h2>", _table(
                 ["log", "known loads", "nominal (mN m)", "calibrated (mN m)"],
                 [[os.path.basename(r["log"]), r["loads"], f"{1e3 * r['nominal']:.2f}",
                   f"{1e3 * r['calibrated']:.2f}"] for r in torque]),
             "<img src='torque.png' width='100%'>"]
    if hold:
        parts += ["<h2>Hold-out check</h2>", _table(
            ["left-out log", "holds", "nominal (mm)", "calibrated on the others (mm)"],
            [[os.path.basename(r["log"]), r["holds"], f"{1e3 * r['nominal']:.3f}",
              f"{1e3 * r['calibrated']:.3f}"] for r in hold]),
            "<img src='holdout.png' width='100%'>"]
    parts += ["<h2>Parameters</h2>",
              f"<p>{idn['n_determined']} parameter combinations are determined (known 3 "
              f"times better than the prior); {len(idn['at_prior'])} parameters stay near "
              f"their prior: {html.escape(', '.join(idn['at_prior']) or 'none')}.</p>"]
    if sug:
        parts.append(f"<p>Extra log that would help most: a known load of {sug['force']:g} N "
                     f"on disc {sug['disc']} along {sug['direction']} (world) at "
                     f"{sug['pressure_psi']:g} psi.</p>")
    parts += ["<img src='parameters.png' width='100%'>", _table(
        ["parameter", "nominal", "estimate", "sd", "sd / prior sd"],
        [[p["name"], f"{p['nominal']:.5g}", f"{p['estimate']:.5g}", f"{p['sd']:.2g}",
          f"{p['sd_ratio']:.2f}"] for p in rep["parameters"]]), "</body></html>"]
    atomic_write_text(out / "index.html", "\n".join(parts) + "\n")
    atomic_write_text(out / "checks.json", json.dumps({"torque": torque, "holdout": hold},
                                                     indent=2, sort_keys=True) + "\n")
    return [str(out / "index.html"), *written, str(out / "checks.json")]
