"""Acceptance numbers of the observer (issue 5) on the shipped data, and its speed.

    python benchmarks/bench_observer.py            # prints Markdown tables

Reads data/*.csv.gz (``make data`` regenerates them), runs the observer with
configs/observer-paper.yaml on the paper's noise-free LPV cases 1-3 and with the
default configs/observer.yaml on the nonlinear logs (for the torque rows with its filter
causal, as the observer runs online; the default's offline torques beside them), and
prints the achieved numbers next to the targets.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from softobs.config.parse import load_observer_config, load_robot_config  # noqa: E402
from softobs.contact.analysis import analyse  # noqa: E402
from softobs.errors import ComputationError  # noqa: E402
from softobs.io.logs import read_log  # noqa: E402
from softobs.model.dynamics import Model  # noqa: E402
from softobs.model.tables import compute_tables  # noqa: E402
from softobs.observe.observer import run_observer  # noqa: E402

DATA = ROOT / "data"


def truth(log, key, coords):
    return np.column_stack([log.truth[f"true_{key}_{c}"] for c in coords])


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def after_switch_error(t, err, switches, delay, length=1.0):
    """Largest |err| from ``delay`` after each switch until the next one, per switch."""
    return [float(np.abs(err[(t >= s + delay) & (t < s + length - 1e-9)]).max())
            for s in switches]


def step_metrics(t, tau_hat, tau, t0, delay=0.3, window=1.0):
    """Error after ``delay`` and overshoot, both relative to the largest step (case 3)."""
    before = tau[(t < t0)][-1]
    after = tau[(t >= t0)][0]
    step = after - before
    big = np.abs(step).max()
    sel = (t >= t0 + delay) & (t < t0 + window)
    err = np.abs(tau_hat[sel] - tau[sel]).max() / big
    span = (t >= t0) & (t < t0 + window)
    over = np.max((tau_hat[span] - after) * np.sign(step)) / big
    return err, max(over, 0.0)


def with_gains(cfg, **kw):
    """The config with every subsystem's gains changed (``L=20.0``, ``k2=20.0``)."""
    return dataclasses.replace(cfg, gains=tuple(dataclasses.replace(g, **kw)
                                                for g in cfg.gains))


def residual_mm(lg, e):
    """Marker residual RMS after the first second, mm (3-D distances, missing left out)."""
    late = lg.time >= 1.0
    miss = np.isnan(lg.markers).any(axis=2)
    return 1e3 * rms(np.linalg.norm(lg.markers - e.markers, axis=2)[late][~miss[late]])


def torque_errors(logs, coords):
    """The torque rows' two measures, as functions of a tau^ (T, n): relative to the
    contact's RMS torque in its steady window (contact.yaml, 2.5-4.0 s), the steady
    error on contact.yaml and the false torque after 1 s on ramp_free.yaml.
    """
    lg, ramp = logs["contact"], logs["ramp_free"]
    tt, tr = truth(lg, "tau", coords), truth(ramp, "tau", coords)
    steady = (lg.time >= 2.5) & (lg.time < 4.0)
    late = ramp.time >= 1.0
    contact_rms = rms(tt[steady])

    def steady_error(tau):
        return rms((tau - tt)[steady]) / contact_rms

    def false_torque(tau):
        return rms((tau - tr)[late]) / contact_rms

    return steady_error, false_torque


def departures(est, logs, coords, default, paper) -> list:
    """The numbers of docs/observer.md's departures from the paper: (what, measured)."""
    rows = []
    lg = logs["case1"]

    def case1(cfg):
        e = est("case1", cfg)
        return [max(after_switch_error(lg.time, getattr(e, k) - truth(lg, k, coords),
                                       [0, 1, 2, 3], 0.3)) for k in ("q", "qd")]

    # integration: implicit Euler against explicit Euler with substeps (case 1)
    for label, cfg in [("implicit Euler", paper)] + [
            (f"explicit Euler, {k} substep(s)", dataclasses.replace(paper, method="explicit",
                                                                   substeps=k))
            for k in (1, 4, 16)]:
        eq, eqd = case1(cfg)
        rows.append((f"case 1, {label}: max q / qdot error from 0.3 s after each switch",
                     f"{eq:.2g} rad / {eqd:.2g} rad/s"))
    # the paper's own state (q^, p^, tau^), explicit: corrections scaled by M_j or not
    for form in ("literal", "scaled"):
        for k in (4, 100):
            cfg = dataclasses.replace(paper, parameterization="torque", form=form,
                                      method="explicit", substeps=k)
            try:
                got = f"max q error {case1(cfg)[0]:.2g} rad"
            except ComputationError as exc:
                got = str(exc).split(";")[0]
            rows.append((f"case 1, torque state, {form} form, explicit, {k} substeps", got))
    # L and the torque filter (causal) on contact.yaml; L on ramp_free.yaml
    causal = dataclasses.replace(default, torque_filter_phase="causal")
    steady_error, false_torque = torque_errors(logs, coords)
    for L in (20.0, 100.0, 2000.0):
        errs = []
        for f in (0.0, 0.1, 0.25):
            e = est("contact", dataclasses.replace(with_gains(causal, L=L), torque_filter=f))
            errs.append(f"{100 * steady_error(e.tau):.3g} %")
        false = false_torque(est("ramp_free", with_gains(causal, L=L)).tau)
        rows.append((f"L = {L:g}: contact steady tau error with filter 0 / 0.1 / 0.25 s; "
                     "ramp_free false tau (0.25 s); contact marker residual",
                     f"{' / '.join(errs)}; {100 * false:.3g} %; "
                     f"{residual_mm(logs['contact'], e):.3g} mm"))
    # a linear gain k2 fits the noisy markers more tightly (experiment)
    lg = logs["experiment"]
    late = lg.time >= 1.0
    for k2 in (0.0, 20.0):
        e = est("experiment", with_gains(default, k2=k2))
        qerr = rms((e.q - truth(lg, "q", coords))[late])
        rows.append((f"experiment, k2 = {k2:g}: marker residual; q RMS error after 1 s",
                     f"{residual_mm(lg, e):.3g} mm; {qerr:.3g} rad"))
    return rows


def main():
    rcfg = load_robot_config(ROOT / "configs/robot.yaml")
    model = Model.from_config(rcfg)
    default = load_observer_config(ROOT / "configs/observer.yaml")
    paper = load_observer_config(ROOT / "configs/observer-paper.yaml")
    tables = compute_tables(model, default.operating_points_pa, robot_yaml=rcfg.text,
                            observer_yaml=default.text)
    coords = model.coord_names
    logs = {n: read_log(DATA / f"{n}.csv.gz", model.marker_names)
            for n in ("case1", "case2", "case3", "contact", "ramp_free", "experiment")}
    # warm the compiled kernels so that the timings below are steady-state
    run_observer(model, tables, default, logs["case1"].time, logs["case1"].pressure,
                 logs["case1"].markers)
    rows = []

    runs = {}

    def est(name, cfg):
        """The observer on log ``name`` with ``cfg``; a run asked for again is not redone."""
        if (name, cfg) not in runs:
            lg = logs[name]
            runs[name, cfg] = run_observer(model, tables, cfg, lg.time, lg.pressure,
                                           lg.markers)
        return runs[name, cfg]

    # case 1: angles within 1e-3 rad, 0.3 s after each switch
    lg = logs["case1"]
    e = est("case1", paper)
    errs = after_switch_error(lg.time, e.q - truth(lg, "q", coords), [0, 1, 2, 3], 0.3)
    rows.append(("case 1", "max |q^ - q| from 0.3 s after each switch", "< 1e-3 rad",
                 f"{max(errs):.1e} rad", max(errs) < 1e-3))
    # case 2: velocities within 1e-2 rad/s, 0.5 s after each switch
    lg = logs["case2"]
    e = est("case2", paper)
    errs = after_switch_error(lg.time, e.qd - truth(lg, "qd", coords), [0, 1, 2, 3], 0.5)
    rows.append(("case 2", "max |qd^ - qd| from 0.5 s after each switch", "< 1e-2 rad/s",
                 f"{max(errs):.1e} rad/s", max(errs) < 1e-2))
    # case 3: tau within 5 % of the step 0.3 s after it, overshoot <= 10 %
    lg = logs["case3"]
    e = est("case3", paper)
    tt = truth(lg, "tau", coords)
    for t0, what in ((2.0, "start"), (4.0, "end")):
        err, over = step_metrics(lg.time, e.tau, tt, t0)
        rows.append(("case 3", f"contact {what}: max |tau^ - tau| / step, from 0.3 s",
                     "<= 5 %", f"{100 * err:.2g} %", err <= 0.05))
        rows.append(("case 3", f"contact {what}: overshoot / step", "<= 10 %",
                     f"{100 * over:.2g} %", over <= 0.10))
    # contact.yaml and ramp_free.yaml: the observer's own torque, online, as issue 5 asks:
    # its low-pass causal (the paper's). The default config runs it forward and backward
    # (offline, zero phase: torque_filter_phase auto), which leaks a 0.25-s filter's
    # tails into the 1.5-s steady window from both of its ends; and it writes tau_* from
    # the structured contact estimate: both beside it, for comparison.
    causal = dataclasses.replace(default, torque_filter_phase="causal")
    steady_error, false_torque = torque_errors(logs, coords)
    model_errs = {}
    for name in ("frozen", "linearized", "nonlinear"):
        model_errs[name] = steady_error(est("contact", dataclasses.replace(causal,
                                                                         model=name)).tau)
    rows.append(("contact", f"steady tau RMS error / contact RMS (observer, {default.model},"
                 " causal filter)", "<= 10 %", f"{100 * model_errs[default.model]:.2g} %",
                 model_errs[default.model] <= 0.10))
    for name in ("frozen", "linearized"):
        rows.append(("contact", f"  same with model {name}", "(for comparison)",
                     f"{100 * model_errs[name]:.3g} %", None))
    e = est("contact", default)
    written = analyse(model, e, default).structured
    rows.append(("contact", "  same, default config: zero-phase filter (tau_observer_*)",
                 "(for comparison)", f"{100 * steady_error(e.tau):.3g} %", None))
    rows.append(("contact", "  same, default config: the written tau_* (structured)",
                 "(for comparison)", f"{100 * steady_error(written.tau):.3g} %", None))
    false = false_torque(est("ramp_free", causal).tau)
    rows.append(("ramp_free", "false tau RMS (after 1 s) / contact RMS (observer, causal "
                 "filter)", "<= 5 %", f"{100 * false:.2g} %", false <= 0.05))
    for name in ("frozen", "linearized"):
        f2 = false_torque(est("ramp_free", dataclasses.replace(causal, model=name)).tau)
        rows.append(("ramp_free", f"  same with model {name}", "(for comparison)",
                     f"{100 * f2:.3g} %", None))
    e2 = est("ramp_free", default)
    written = analyse(model, e2, default).structured
    rows.append(("ramp_free", "  same, default config: zero-phase filter (tau_observer_*)",
                 "(for comparison)", f"{100 * false_torque(e2.tau):.3g} %", None))
    rows.append(("ramp_free", "  same, default config: the written tau_* (structured)",
                 "(for comparison)", f"{100 * false_torque(written.tau):.3g} %", None))
    # experiment: marker residual after the first second
    res = residual_mm(logs["experiment"], est("experiment", default))
    sigma = 0.1                                                      # mm, per axis
    rows.append(("experiment", "marker residual RMS after 1 s / (sqrt(3) sigma), 3-D noise",
                 "<= 2", f"{res / (np.sqrt(3) * sigma):.2f} ({res:.3f} mm)",
                 res <= 2 * np.sqrt(3) * sigma))
    rows.append(("experiment", "  the same against the per-axis sigma = 0.1 mm", "(stricter)",
                 f"{res / sigma:.2f}", None))

    print("## Acceptance (issue 5)\n")
    print("| log | quantity | target | achieved | pass |")
    print("|---|---|---|---|---|")
    for r in rows:
        ok = "" if r[4] is None else ("yes" if r[4] else "**no**")
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {ok} |")

    print("\n## Departures from the paper (docs/observer.md)\n")
    print("| run | measured |")
    print("|---|---|")
    for what, got in departures(est, logs, coords, default, paper):
        print(f"| {what} | {got} |")

    # speed on the 50-s, 240 Hz experiment
    lg = logs["experiment"]
    duration = lg.time[-1] - lg.time[0]
    speed = []
    for label, kw in (("frozen model, linear measurement", dict(model="frozen",
                                                                measurement="linear")),
                      ("nonlinear model, nonlinear measurement", dict(model="nonlinear",
                                                                      measurement="nonlinear"))):
        cfg = dataclasses.replace(default, **kw)
        best = np.inf
        for _ in range(3):
            tic = time.perf_counter()
            e = run_observer(model, tables, cfg, lg.time, lg.pressure, lg.markers)
            best = min(best, time.perf_counter() - tic)
        speed.append((label, best, duration / best, e.timings))
    with tempfile.TemporaryDirectory() as tmp:
        tab = Path(tmp) / "t.npz"
        tables.save(tab)
        cmd = [sys.executable, "-m", "softobs.cli", "estimate", str(DATA / "experiment.csv.gz"),
               "--tables", str(tab), "-o", str(Path(tmp) / "out"), "--force", "--quiet"]
        subprocess.run(cmd, check=True, cwd=ROOT)         # warm caches
        tic = time.perf_counter()
        subprocess.run(cmd, check=True, cwd=ROOT)
        whole = time.perf_counter() - tic
    print("\n## Speed on the 50-s, 240 Hz experiment log (12,001 samples)\n")
    print("| run | wall time | x real time | target |")
    print("|---|---|---|---|")
    targets = (">= 200x", ">= 20x")
    for (label, best, factor, tm), target in zip(speed, targets, strict=True):
        parts = ", ".join(f"{k.replace('_s', '')} {v * 1e3:.0f} ms" for k, v in tm.items())
        print(f"| observer, {label} ({parts}) | {best:.3f} s | {factor:.0f}x | {target} |")
    print(f"| whole `softobs estimate` (process start, CSV read and write) | {whole:.2f} s "
          f"| {duration / whole:.0f}x | < 5 s |")


if __name__ == "__main__":
    main()
