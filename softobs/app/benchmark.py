"""``softobs benchmark``: the observer against the estimators a user would pick instead.

    python benchmarks/bench_methods.py [--quick] [-o benchmarks]

For every method of :mod:`softobs.observe.baselines` and every scenario (the shipped logs
data/*.csv.gz, a marker-noise sweep and a dropout sweep of contact.yaml) the RMS errors
of q, qdot and tau, the false torque in free motion, the convergence time and the
overshoot after a contact onset, and the speed; written to ``out_dir/RESULTS.md``
(Markdown tables, the verdict on the goal), ``out_dir/methods.csv`` and three plots.

Every method is tuned by one procedure (docs/benchmark.md): a grid of the same size
over its own knobs on a *training* scenario simulated here, which differs from every
test scenario (seed, pressure profile, contact disc, direction and timing), scored by
the RMS torque error; the grid's choice is then used unchanged on every test log.
``quick`` (for CI) skips the grid, using :data:`TUNED` (the choice of the last full
run, recorded below), and shortens every scenario to a few seconds.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import time as _time
from pathlib import Path

import numpy as np
import pandas as pd

from softobs.atomic import atomic_write_text
from softobs.config.parse import load_observer_config, load_robot_config, pressure_to_pa
from softobs.errors import ComputationError
from softobs.io.logs import Log, log_from_arrays, read_log
from softobs.model.dynamics import Model
from softobs.model.tables import compute_tables
from softobs.observe import baselines
from softobs.observe.baselines import CAUSAL, METHODS, run_method
from softobs.report.plots import new_figure, save_figure
from softobs.resources import shipped
from softobs.series import true_runs
from softobs.sim.scenario import load_scenario, parse_scenario, run_scenario

SHIPPED = ("contact", "ramp_free", "experiment", "case1", "case2", "case3")
NONLINEAR = ("contact", "ramp_free", "experiment")
SWEEPS = ("noise", "dropout")
NOISE_MM = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5)          # marker noise sigma, mm
DROPOUT_RATES = (0.0, 0.1, 0.3, 1.0, 3.0)            # gaps per marker per second
DROPOUT_MEAN = 0.1                                   # s, mean gap length
SKIP = 0.5            # s: errors are taken from here on (convergence is reported apart)
FREE_MARGIN = 0.25    # s: free motion = true tau 0 and this far from any contact
QUICK_DURATION = 2.5  # s

# Training scenarios (not test scenarios): the grid is scored on these only.
TRAIN_NONLINEAR = """
scenario:
  name: train_nonlinear
  description: "benchmark training log: a ramp 2 -> 3.2 psi, two contacts elsewhere"
  truth: nonlinear
  duration: 7.0
  rate: 240.0
  seed: 101
  pressure:
    type: smooth
    times:  [0.0, 0.5, 2.5, 7.0]
    values: [2.0, 2.0, 3.2, 3.2]
  contacts:
    - {disc: 2, rim_deg: 270, force: [0.0, 0.8, 0.0], start: 1.2, end: 2.0, ramp: 0.03}
    - {disc: 4, rim_deg: 90, force: [0.4, 0.5, -0.3], start: 3.5, end: 5.0, ramp: 0.1}
  noise:
    markers: 5.0e-5
"""
TRAIN_LPV = """
scenario:
  name: train_lpv
  description: "benchmark training log: contact torques in subsystem 2 (LPV truth)"
  truth: lpv
  duration: 5.0
  rate: 240.0
  seed: 102
  pressure: {type: constant, value: 2.5}
  lpv:
    subsystem: 2
    contact: {start: 1.5, end: 3.5, accel_max: 0.02}
"""

#: the tuning grids, 14-15 points each (docs/benchmark.md)
GRIDS = {
    "smo": {"L": (100.0, 500.0, 2000.0), "torque_filter": (0.03, 0.06, 0.12, 0.25, 0.5)},
    "momentum": {"L": (100.0, 500.0, 2000.0), "K_O": (2.0, 8.0, 16.0, 32.0, 64.0)},
    "ekf": {"q_tau": (1e-6, 1e-5, 1e-4, 1e-3, 1e-2), "q_v": (1e-6, 1e-4, 1e-2)},
    "rts": {"q_tau": (1e-6, 1e-5, 1e-4, 1e-3, 1e-2), "q_v": (1e-6, 1e-4, 1e-2)},
    "inversion": {"window": (0.05, 0.1, 0.15, 0.25, 0.4, 0.6, 1.0), "polyorder": (2, 4)},
}
#: LPV cases: noise-free, so the grids reach further towards no filtering; their
#: torques are M_j a ~ 1e-5 N m, so a random walk of the torque's own scale has
#: q_tau ~ (1e-5 N m)^2 / h ~ 1e-8 (N m)^2/s, and the EKF grid is centred there
GRIDS_LPV = {
    "smo": {"L": (200.0, 2000.0, 20000.0), "torque_filter": (0.0, 0.01, 0.03, 0.1, 0.3)},
    "momentum": {"L": (200.0, 2000.0, 20000.0), "K_O": (4.0, 16.0, 64.0, 256.0, 1024.0)},
    "ekf": {"q_tau": (1e-12, 1e-10, 1e-8, 1e-6, 1e-4), "q_v": (1e-6, 1e-4, 1e-2)},
    "rts": {"q_tau": (1e-12, 1e-10, 1e-8, 1e-6, 1e-4), "q_v": (1e-6, 1e-4, 1e-2)},
    "inversion": {"window": (0.02, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6), "polyorder": (2, 4)},
}
#: the grid's choice in the last full run (used by ``quick``; see RESULTS.md)
TUNED = {
    "nonlinear": {"smo": {"L": 500.0, "torque_filter": 0.06},
                  "momentum": {"L": 500.0, "K_O": 32.0},
                  "ekf": {"q_tau": 1e-3, "q_v": 1e-6},
                  "rts": {"q_tau": 1e-3, "q_v": 1e-6},
                  "inversion": {"window": 0.25, "polyorder": 4}},
    "lpv": {"smo": {"L": 200.0, "torque_filter": 0.0},
            "momentum": {"L": 200.0, "K_O": 1024.0},
            "ekf": {"q_tau": 1e-4, "q_v": 1e-6},
            "rts": {"q_tau": 1e-4, "q_v": 1e-6},
            "inversion": {"window": 0.02, "polyorder": 4}},
}
LABEL = {"smo": "smo (tuned)", "smo_default": "smo (shipped config)",
         "smo_rule": "smo (softobs tune)", "momentum": "momentum", "ekf": "ekf",
         "inversion": "inversion", "rts": "rts",
         "smo_contacts": "smo + offline contact estimator (shipped config)"}


@dataclasses.dataclass(frozen=True, eq=False)
class Case:
    """One test (or training) log with its truth."""

    name: str
    family: str          # 'shipped', 'noise', 'dropout' or 'train'
    truth_kind: str      # 'nonlinear' or 'lpv'
    value: float         # the sweep parameter (NaN for shipped logs)
    log: Log
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray


# ----------------------------------------------------------------------------- logs
def _truth(log: Log, coords, key):
    return np.column_stack([np.asarray(log.truth[f"true_{key}_{c}"], float) for c in coords])


def _case(name, family, kind, value, log, coords) -> Case:
    return Case(name, family, kind, value, log, _truth(log, coords, "q"),
                _truth(log, coords, "qd"), _truth(log, coords, "tau"))


def _truncate(log: Log, duration: float) -> Log:
    sel = log.time <= log.time[0] + duration + 1e-9
    return log_from_arrays(log.time[sel], log.pressure[sel], log.markers[sel],
                           log.marker_names, {k: v[sel] for k, v in log.truth.items()})


def _frame_to_log(df: pd.DataFrame, unit: str, names) -> Log:
    T = len(df)
    Y = np.stack([df[[f"{m}_{a}" for a in "xyz"]].to_numpy(float) for m in names], axis=1)
    truth = {c: df[c].to_numpy(float) for c in df.columns if c.startswith("true_")}
    return log_from_arrays(df["time"].to_numpy(float),
                           np.asarray(pressure_to_pa(df["pressure"].to_numpy(float), unit)),
                           Y.reshape(T, len(names), 3), names, truth)


def simulate_case(scen, model, tables, name, family, value, coords) -> Case:
    """Simulate a scenario into a :class:`Case`."""
    df = run_scenario(scen, model, tables)
    return _case(name, family, scen.truth, value,
                 _frame_to_log(df, scen.pressure_unit, model.marker_names), coords)


def _short(scen, quick):
    """Return the contact scenario shortened for ``quick``: contact from 1.0 s to 2.0 s."""
    if not quick:
        return scen
    contacts = tuple(dataclasses.replace(c, start=1.0, end=2.0) for c in scen.contacts)
    return dataclasses.replace(scen, duration=QUICK_DURATION, contacts=contacts)


def build_cases(scenarios, model, tables, quick, say) -> list[Case]:
    """Build the test cases: shipped logs (data/), then the sweeps (simulated here)."""
    coords = model.coord_names
    cases = []
    for name in scenarios:
        if name in SHIPPED:
            say(f"reading data/{name}.csv.gz")
            log = read_log(shipped("data", f"{name}.csv.gz"), model.marker_names)
            if quick:
                log = _truncate(log, QUICK_DURATION if name != "contact" else 3.0)
            kind = "lpv" if name.startswith("case") else "nonlinear"
            cases.append(_case(name, "shipped", kind, math.nan, log, coords))
    base = _short(load_scenario(shipped("scenarios", "contact.yaml")), quick)
    if "noise" in scenarios:
        for mm in ((0.0, 0.5) if quick else NOISE_MM):
            say(f"simulating contact.yaml with {mm} mm marker noise")
            eff = dataclasses.replace(base.effects, marker_noise=mm * 1e-3)
            cases.append(simulate_case(dataclasses.replace(base, effects=eff), model, tables,
                                       f"noise {mm:g} mm", "noise", mm, coords))
    if "dropout" in scenarios:
        for rate in ((1.0,) if quick else DROPOUT_RATES):
            say(f"simulating contact.yaml with {rate} dropouts per marker per second")
            eff = dataclasses.replace(base.effects, dropout_rate=rate,
                                      dropout_mean=DROPOUT_MEAN)
            cases.append(simulate_case(dataclasses.replace(base, effects=eff), model, tables,
                                       f"dropout {rate:g}/s", "dropout", rate, coords))
    return cases


# ----------------------------------------------------------------------------- scores
def contact_windows(t, tau):
    """(onset, end) sample index pairs where the true torque is not zero."""
    on = np.abs(tau).max(axis=1) > 1e-12 * max(np.abs(tau).max(), 1e-300)
    if not on.any():
        return []
    return [(s, e) for s, e in true_runs(on) if e - s >= 3]


def score(est, case: Case) -> dict:
    """RMS errors (after SKIP), false torque, convergence time and overshoot."""
    t = case.log.time
    sel = t >= t[0] + SKIP

    def rms(x, m):
        return float(np.sqrt(np.mean(np.square(x[m])))) if m.any() else math.nan

    out = {"rmse_q": rms(est.q - case.q, sel), "rmse_qd": rms(est.qd - case.qd, sel),
           "rmse_tau": rms(est.tau - case.tau, sel)}
    # free motion: true tau zero and FREE_MARGIN away from any contact
    on = np.abs(case.tau).max(axis=1) > 0.0
    near = np.zeros_like(on)
    if on.any():
        ton = t[on]
        idx = np.searchsorted(ton, t)
        lo = np.abs(t - ton[np.clip(idx - 1, 0, ton.size - 1)])
        hi = np.abs(ton[np.clip(idx, 0, ton.size - 1)] - t)
        near = np.minimum(lo, hi) < FREE_MARGIN
    free = sel & ~on & ~near
    out["false_tau"] = rms(est.tau, free)
    out["contact_tau"] = rms(est.tau - case.tau, sel & (on | near))
    # contact onsets: t90 of the projection on the steady torque, relative to the truth's
    conv, over = [], []
    for s, e in contact_windows(t, case.tau):
        half = s + (e - s) // 2
        tss = case.tau[half:e].mean(axis=0)
        norm = np.linalg.norm(tss)
        if not norm > 0.0:
            continue
        u = tss / norm
        ps = est.tau[s:e] @ u / norm
        pt = case.tau[s:e] @ u / norm
        k_est = np.nonzero(ps >= 0.9)[0]
        k_true = np.nonzero(pt >= 0.9)[0]
        if k_true.size:
            conv.append(t[s + k_est[0]] - t[s + k_true[0]] if k_est.size else math.inf)
        over.append(max(0.0, float(ps.max()) - 1.0))
    out["convergence"] = max(conv) if conv else math.nan
    out["overshoot"] = max(over) if over else math.nan
    return out


def _run(method, model, tables, cfg, case: Case, options):
    log = case.log
    tic = _time.perf_counter()
    est = run_method(method, model, tables, cfg, log.time, log.pressure, log.markers,
                     options=options)
    wall = _time.perf_counter() - tic
    return est, wall


# ----------------------------------------------------------------------------- tuning
def grid_points(grid: dict) -> list[dict]:
    """Return every combination of a grid's values, one dict of option -> value each."""
    keys = list(grid)
    return [dict(zip(keys, vals, strict=True)) for vals in itertools.product(*grid.values())]


def tune_grid(method, model, tables, cfg, case: Case, grid: dict, say=None):
    """Every grid point on the training case: (best options, [(options, score dict)])."""
    rows = []
    for opts in grid_points(grid):
        try:
            est, _ = _run(method, model, tables, cfg, case, opts)
            sc = score(est, case)
        except ComputationError:
            sc = {"rmse_tau": math.inf, "false_tau": math.inf, "contact_tau": math.inf}
        if not np.isfinite(sc["rmse_tau"]):
            sc["rmse_tau"] = math.inf
        rows.append((opts, sc))
    best = min(rows, key=lambda r: r[1]["rmse_tau"])[0]
    if say:
        say(f"tuned {method} on {case.name}: {best}")
    return best, rows


# ----------------------------------------------------------------------------- run
def _settings():
    rcfg = load_robot_config(shipped("configs", "robot.yaml"))
    model = Model.from_config(rcfg)
    # the observers as estimators in their own right: causal torque filter, no
    # structured contact estimate (that one is offline; see the limit section)
    default = dataclasses.replace(load_observer_config(shipped("configs", "observer.yaml")),
                                  contact_estimator="none")
    paper = dataclasses.replace(load_observer_config(shipped("configs", "observer-paper.yaml")),
                                contact_estimator="none")
    tables = compute_tables(model, default.operating_points_pa)
    return model, tables, {"nonlinear": default, "lpv": paper}


def _warm(model, tables, cfgs):
    """Compile the kernels once, so that the timings are steady-state."""
    from softobs.sim.profiles import Table
    from softobs.sim.simulate import Effects, measure, sample_times, simulate_lpv

    t = sample_times(0.2, 240.0, 0.0, None)
    tr = simulate_lpv(tables, t, Table((0.0,), (float(tables.pressures[1]),)), subsystem=1)
    Y, P = measure(model, tr, Effects(marker_noise=1e-5), np.random.default_rng(0))
    for cfg in cfgs.values():
        for m in METHODS:
            run_method(m, model, tables, cfg, t, P, Y)


LIMIT_NOISE = 5e-5       # m, the shipped contact scenario's marker noise


def limit_rows(model, marker_noise: float = LIMIT_NOISE) -> list[dict]:
    """Compute the static Cramer-Rao bound of contact.yaml's steady contact on every disc.

    The bound is :mod:`softobs.contact.bound`'s, for the contact's force, rim point and
    pressure moved to every movable disc.

    One row per disc: the relative error of the unstructured n-coordinate torque and of
    the torque of a point force at a known point, from one sample and from the
    scenario's steady samples (0.4 s after the onset to the end), the per-component sd
    of the force from one sample (mN), and the tau RMSE (mN m) the bound allows over
    those samples.
    """
    from softobs.contact.bound import contact_equilibrium, static_bound
    from softobs.model.dynamics import rim_point

    scen = load_scenario(shipped("scenarios", "contact.yaml"))
    c = scen.contacts[0]
    P = float(scen.pressure(0.5 * (c.start + c.end)))
    n_steady = int(np.floor((c.end - c.start - 0.4) * scen.rate + 1e-9)) + 1
    rows = []
    for disc in range(1, model.n_discs):
        local = (rim_point(model.radius[disc], c.local[1], c.local[2]) if c.local[0] == "rim"
                 else np.asarray(c.local, dtype=float))
        try:
            q = contact_equilibrium(model, P, disc, local, c.force, model.rest)
        except ComputationError:
            continue
        b = static_bound(model, q, P, disc, local, c.force, marker_noise, n_steady)
        rows.append({"method": "limit", "disc": disc + 1, "force_n": float(np.linalg.norm(
                     c.force)), "pressure_psi": P / 6894.757, "samples": n_steady,
                     "tau_rel_1": b.tau_rel_1, "tau_rel_N": b.tau_rel_N,
                     "point_rel_1": b.point_rel_1, "point_rel_N": b.point_rel_N,
                     "force_sd_1_mn": (1e3 * b.force_sd_1).tolist(),
                     "tau_rmse_N": b.tau_rel_N * b.tau_rms,
                     "point_tau_rmse_N": b.point_rel_N * b.tau_rms})
    return rows


def _limit_md(rows) -> list[str]:
    if not rows:
        return []
    r0 = rows[0]
    md = ["## The limit: static Cramer-Rao bound of a steady contact", "",
          f"contact.yaml's contact ({r0['force_n']:g} N at its rim point, "
          f"{r0['pressure_psi']:.3g} psi) on every movable disc, "
          f"{1e3 * LIMIT_NOISE:g} mm white marker noise at 240 Hz, K and C1 at the "
          f"contact's equilibrium, {r0['samples']} steady samples (0.4 s after the onset to "
          "the end). tau error: RMS over the coordinates / RMS of the true torque; "
          "'15-coordinate': any unstructured torque estimate; 'point': a point force at a "
          "known point (3 unknowns). No method can do better on average; the offline "
          "contact estimator of `softobs estimate` (docs/contacts.md) is the one built to "
          "approach the point-force row.", ""]
    md += [_md_table(["row", "disc", "15-coord, 1 sample", f"15-coord, {r0['samples']}",
                      "point, 1 sample", f"point, {r0['samples']}", "force sd x, y, z (mN), "
                      "1 sample", "tau RMSE bound mN m (15-coord / point)"],
                     [["limit", r["disc"], _fmt(r["tau_rel_1"], 100, 3) + " %",
                       _fmt(r["tau_rel_N"], 100, 3) + " %", _fmt(r["point_rel_1"], 100, 3)
                       + " %", _fmt(r["point_rel_N"], 100, 3) + " %",
                       ", ".join(f"{x:.3g}" for x in r["force_sd_1_mn"]),
                       f"{_fmt(r['tau_rmse_N'], 1e3)} / {_fmt(r['point_tau_rmse_N'], 1e3)}"]
                      for r in rows]), ""]
    return md


def run_benchmark(scenarios=None, out_dir="benchmarks", *, methods=None, quick=False,
                  progress=None, step=None) -> pd.DataFrame:
    """Run the benchmark and write ``out_dir``/RESULTS.md, methods.csv and the plots.

    Parameters
    ----------
    scenarios : names among SHIPPED and SWEEPS ('noise', 'dropout'); None = all
    out_dir : folder for the outputs (created)
    methods : names among METHODS; None = all (plus the SMO with its shipped settings
        and with the settings of ``softobs tune``, as reference rows)
    quick : CI mode: no tuning grid (:data:`TUNED`), scenarios shortened to ~3 s
    progress : callable(str) for progress messages, or None
    step : callable(done, total) after each (scenario, method) run, or None (a bar)

    Returns
    -------
    pandas.DataFrame, one row per (scenario, method)
    """
    from softobs.observe.tune import tune

    say = progress or (lambda msg: None)
    scenarios = list(SHIPPED + SWEEPS) if scenarios is None else list(scenarios)
    bad = [s for s in scenarios if s not in SHIPPED + SWEEPS]
    if bad:
        raise ValueError(f"unknown scenario(s) {', '.join(bad)}; expected names among "
                         f"{', '.join(SHIPPED + SWEEPS)}")
    methods = list(METHODS) if methods is None else list(methods)
    for m in methods:
        baselines.method_options(m)                   # raises for an unknown name
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tic0 = _time.perf_counter()
    model, tables, cfgs = _settings()
    say("compiling the kernels")
    _warm(model, tables, cfgs)
    cases = build_cases(scenarios, model, tables, quick, say)
    kinds = sorted({c.truth_kind for c in cases})
    # tuning on the training scenarios
    tuned, tuning, rule_reports = {}, {}, {}
    for kind in kinds:
        if quick:
            tuned[kind] = {m: dict(TUNED[kind][m]) for m in methods}
            continue
        say(f"simulating the {kind} training scenario")
        scen = parse_scenario(TRAIN_NONLINEAR if kind == "nonlinear" else TRAIN_LPV,
                              f"<benchmark train_{kind}>")
        train = simulate_case(scen, model, tables, f"train_{kind}", "train", math.nan,
                              model.coord_names)
        grids = GRIDS if kind == "nonlinear" else GRIDS_LPV
        rule_reports[train.name] = tune(model, tables, cfgs[kind], train.log)[1]
        tuned[kind] = {}
        for m in methods:
            best, rows = tune_grid(m, model, tables, cfgs[kind], train, grids[m], say)
            tuned[kind][m] = best
            tuning[(kind, m)] = rows
    # the test runs
    rows = []
    extra = ["smo_default", "smo_rule", "smo_contacts"] if "smo" in methods else []
    total = len(cases) * (len(methods) + len(extra))
    for case in cases:
        cfg = cfgs[case.truth_kind]
        variants = [(m, m, tuned[case.truth_kind][m], cfg) for m in methods]
        for v in extra:
            if v == "smo_default":
                variants.append((v, "smo", None, cfg))
            elif v == "smo_contacts":
                variants.append((v, "smo", None,
                                 dataclasses.replace(cfg, contact_estimator="structured")))
            else:
                cfg_rule, rep = tune(model, tables, cfg, case.log)
                rule_reports[case.name] = rep
                variants.append((v, "smo", None, cfg_rule))
        for key, m, opts, c in variants:
            say(f"{case.name}: {LABEL[key]}")
            row = {"scenario": case.name, "family": case.family, "truth": case.truth_kind,
                   "value": case.value, "method": key, "label": LABEL[key],
                   "causal": CAUSAL[m], "samples": case.log.time.shape[0],
                   "options": repr(opts if opts is not None else
                                   {"L": c.gains[0].L, "torque_filter": c.torque_filter})}
            try:
                est, wall = _run(m, model, tables, c, case, opts)
                if key == "smo_contacts":          # offline: the structured torque
                    from softobs.contact.analysis import analyse

                    tic = _time.perf_counter()
                    est = dataclasses.replace(est, tau=analyse(model, est, c).structured.tau)
                    wall += _time.perf_counter() - tic
                    row["causal"] = False
                row.update(score(est, case))
                row["samples_per_s"] = case.log.time.shape[0] / wall
                row["scheme"] = est.scheme
            except ComputationError as exc:
                row.update({k: math.nan for k in ("rmse_q", "rmse_qd", "rmse_tau",
                                                  "false_tau", "convergence", "overshoot",
                                                  "samples_per_s")})
                row["scheme"] = f"failed: {exc}"
            rows.append(row)
            if step is not None:
                step(len(rows), total)
    df = pd.DataFrame(rows)
    limits = limit_rows(model)
    elapsed = _time.perf_counter() - tic0
    write_report(df, out, tuned=tuned, tuning=tuning, quick=quick, elapsed=elapsed,
                 rule_reports=rule_reports, limits=limits)
    say(f"wrote {out / 'RESULTS.md'}")
    return df


def main(argv=None) -> int:
    """``python benchmarks/bench_methods.py [--quick] [-o DIR] [--scenario S]...``."""
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", default=None,
                    help="output folder (default: build/benchmark/, with --quick build/bench-quick/"
                         ", so that no run overwrites the committed results unless told)")
    ap.add_argument("--quick", action="store_true", help="CI mode: no grid, short logs")
    ap.add_argument("--scenario", action="append", default=None,
                    help=f"one of {', '.join(SHIPPED + SWEEPS)} (repeatable; default all)")
    ap.add_argument("--method", action="append", default=None,
                    help=f"one of {', '.join(METHODS)} (repeatable; default all)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    say = None if args.quiet else (lambda msg: print(msg, flush=True))
    out = args.out or ("build/bench-quick" if args.quick else "build/benchmark")
    os.makedirs(out, exist_ok=True)
    run_benchmark(args.scenario, out, methods=args.method, quick=args.quick, progress=say)
    return 0


# ----------------------------------------------------------------------------- report
def _fmt(x, scale=1.0, digits=3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    if isinstance(x, float) and math.isinf(x):
        return "never"
    return f"{x * scale:.{digits}g}"


def _md_table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def verdict(df: pd.DataFrame) -> tuple[list[str], list[list]]:
    """Judge the goal plainly: returns (sentences, table rows).

    The goal: smo (tuned) the best causal tau estimator on every shipped nonlinear
    scenario and within 1.5x of the best offline one.
    """
    lines, rows = [], []
    ok_all = True
    for name in NONLINEAR:
        d = df[(df.scenario == name) & df.method.isin(METHODS)]
        if d.empty or "smo" not in set(d.method):
            continue
        err = dict(zip(d.method, d.rmse_tau, strict=True))
        causal = {m: e for m, e in err.items() if CAUSAL[m] and np.isfinite(e)}
        offline = {m: e for m, e in err.items() if not CAUSAL[m] and np.isfinite(e)}
        best_c = min(causal, key=causal.get)
        smo = err["smo"]
        is_best = best_c == "smo"
        if offline:
            best_o = min(offline, key=offline.get)
            ratio = smo / offline[best_o]
            within = ratio <= 1.5
        else:
            best_o, ratio, within = None, math.nan, True
        ok_all &= is_best and within
        rows.append([name, _fmt(smo, 1e3), f"{best_c} ({_fmt(causal[best_c], 1e3)})",
                     "yes" if is_best else f"**no** ({smo / causal[best_c]:.2f}x the best)",
                     f"{best_o} ({_fmt(offline[best_o], 1e3)})" if best_o else "—",
                     f"{ratio:.2f}" if np.isfinite(ratio) else "—",
                     "yes" if within else "**no**"])
        if not is_best:
            lines.append(f"- **{name}**: the SMO is *not* the most accurate causal estimator "
                         f"of tau: {best_c} has {_fmt(causal[best_c], 1e3)} mN m RMS error, "
                         f"the SMO {_fmt(smo, 1e3)} mN m ({smo / causal[best_c]:.2f}x).")
        if not within:
            lines.append(f"- **{name}**: the SMO's error is {ratio:.2f}x that of the best "
                         f"offline method ({best_o}, {_fmt(offline[best_o], 1e3)} mN m), "
                         f"beyond the 1.5x of the goal.")
    if rows:
        lines.insert(0, "**Goal met** on every shipped nonlinear scenario." if ok_all else
                     "**Goal not met.** In plain words:")
    d = df[df.scenario.isin(NONLINEAR) & (df.method == "smo_default")]
    ekf = df[df.scenario.isin(NONLINEAR) & (df.method == "ekf")]
    if not d.empty and not ekf.empty:
        e = dict(zip(ekf.scenario, ekf.rmse_tau, strict=True))
        parts = [f"{r.scenario} {_fmt(r.rmse_tau, 1e3)} (ekf {_fmt(e.get(r.scenario), 1e3)})"
                 for r in d.itertuples()]
        lines.append("- With its shipped settings (configs/observer.yaml, chosen by hand, not "
                     "by the benchmark's procedure) the SMO's tau RMSE is "
                     + ", ".join(parts) + " mN m.")
    return lines, rows


def dominance(tuning, a="smo", b="ekf", kind="nonlinear"):
    """Compare two methods' settings on the training grid.

    Counts how many of a's settings some setting of b beats on both the false torque
    and the contact error, and how many of a's beat every one of b's.
    """
    ra, rb = tuning.get((kind, a)), tuning.get((kind, b))
    if not ra or not rb:
        return None
    pb = [(e["false_tau"], e["contact_tau"]) for _, e in rb]
    beaten = sum(any(f < x["false_tau"] and c < x["contact_tau"] for f, c in pb)
                 for _, x in ra)
    wins = sum(all(x["false_tau"] < f and x["contact_tau"] < c for f, c in pb)
               for _, x in ra)
    return beaten, wins, len(ra)


def _plots(df, out: Path):
    colors = {"smo": "tab:blue", "smo_default": "tab:cyan", "smo_rule": "tab:purple",
              "momentum": "tab:orange", "ekf": "tab:green", "inversion": "tab:red",
              "rts": "tab:brown", "smo_contacts": "tab:gray"}
    files = []
    for fam, xlabel, fname in (("noise", "marker noise sigma, mm", "methods_noise.png"),
                               ("dropout", "dropouts per marker per second (mean 0.1 s)",
                                "methods_dropout.png")):
        d = df[df.family == fam]
        if d.empty:
            continue
        fig = new_figure((10, 4), layout=None)
        axes = fig.subplots(1, 2)
        for key, g in d.groupby("method", sort=False):
            g = g.sort_values("value")
            style = "-" if CAUSAL.get(key, True) else "--"
            for ax, col, scale in ((axes[0], "rmse_tau", 1e3), (axes[1], "rmse_q", 1e3)):
                ax.plot(g.value, g[col] * scale, style, marker="o", color=colors.get(key),
                        label=LABEL[key])
        axes[0].set_ylabel("tau RMS error, mN m")
        axes[1].set_ylabel("q RMS error, mrad")
        for ax in axes:
            ax.set_xlabel(xlabel)
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
        axes[0].legend(fontsize=8)
        fig.suptitle(f"contact.yaml, {fam} sweep (dashed: offline)")
        fig.tight_layout()
        save_figure(fig, out / fname, dpi=110)
        files.append(fname)
    d = df[(df.family == "shipped") & df.scenario.isin(NONLINEAR)]
    if not d.empty:
        fig = new_figure((6.5, 4.5), layout=None)
        ax = fig.subplots()
        pts = []
        for key, g in d.groupby("method", sort=False):
            x = float(np.nanmedian(g.samples_per_s))
            y = float(np.nanmean(g.rmse_tau)) * 1e3
            pts.append((key, x, y))
            ax.scatter([x], [y], s=60, color=colors.get(key),
                       marker="o" if CAUSAL.get(key, True) else "s")
            ax.annotate(LABEL[key], (x, y), textcoords="offset points", xytext=(5, 4),
                        fontsize=8)
        front = sorted([p for p in pts if not any(q[1] >= p[1] and q[2] < p[2] or
                                                   q[1] > p[1] and q[2] <= p[2]
                                                   for q in pts)], key=lambda p: p[1])
        ax.plot([p[1] for p in front], [p[2] for p in front], "k:", lw=1, label="Pareto front")
        ax.set_xscale("log")
        ax.set_xlabel("samples per second (median over the logs; log is 240 Hz)")
        ax.set_ylabel("tau RMS error, mN m (mean of 3 nonlinear logs)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title("accuracy vs speed (circles causal, squares offline)")
        fig.tight_layout()
        save_figure(fig, out / "methods_pareto.png", dpi=110)
        files.append("methods_pareto.png")
    return files


def _tradeoff_plot(tuning, tuned, out: Path):
    colors = {"smo": "tab:blue", "momentum": "tab:orange", "ekf": "tab:green",
              "inversion": "tab:red", "rts": "tab:brown"}
    fig = new_figure((6.5, 4.8), layout=None)
    ax = fig.subplots()
    any_ = False
    for (kind, m), rows in tuning.items():
        if kind != "nonlinear":
            continue
        pts = np.array([(e["false_tau"], e["contact_tau"]) for _, e in rows], float) * 1e3
        ok = np.all(np.isfinite(pts), axis=1)
        if not ok.any():
            continue
        any_ = True
        pts = pts[ok]
        style = "o" if CAUSAL[m] else "s"
        ax.scatter(pts[:, 0], pts[:, 1], s=14, marker=style, color=colors[m], alpha=0.6,
                   label=m + ("" if CAUSAL[m] else " (offline)"))
        front = sorted(p for p in pts.tolist() if not any(
            (q[0] <= p[0] and q[1] < p[1]) or (q[0] < p[0] and q[1] <= p[1])
            for q in pts.tolist()))
        ax.plot([p[0] for p in front], [p[1] for p in front], "-", color=colors[m], lw=1)
        best = [e for o, e in rows if o == tuned[kind][m]]
        if best and np.isfinite(best[0]["false_tau"]):
            ax.scatter([best[0]["false_tau"] * 1e3], [best[0]["contact_tau"] * 1e3], s=120,
                       facecolors="none", edgecolors=colors[m], linewidths=1.5)
    if not any_:
        return None
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("false torque in free motion, RMS, mN m")
    ax.set_ylabel("torque error around the contacts, RMS, mN m")
    ax.set_title("nonlinear training log: what each method's tuning trades")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, out / "methods_tradeoff.png", dpi=110)
    return "methods_tradeoff.png"


def write_report(df, out: Path, *, tuned, tuning, quick, elapsed, rule_reports,
                 limits=()) -> None:
    """RESULTS.md, methods.csv and the plots into ``out``."""
    atomic_write_text(out / "methods.csv", df.to_csv(index=False, float_format="%.6g"))
    figs = _plots(df, out)
    trade = _tradeoff_plot(tuning, tuned, out) if tuning else None
    if trade:
        figs.append(trade)
    md = ["# Benchmark: the observer against the estimators a user would pick instead", "",
          "Generated by `make bench` (`python benchmarks/bench_methods.py`, or "
          "`softobs benchmark`); do not edit by hand. Definitions, the tuning procedure and "
          "how to read the numbers: [docs/benchmark.md](../docs/benchmark.md).", "",
          f"Mode: **{'quick (CI: no tuning grid, logs shortened to ~3 s)' if quick else 'full'}**;"
          f" run time {elapsed:.0f} s on {os.cpu_count()} cores. Errors are RMS over all 15 "
          f"coordinates and over the samples from {SKIP} s on; tau in mN m.", ""]
    lines, vrows = verdict(df)
    if vrows:
        md += ["## Verdict on the goal", "",
               "Goal: the default method (smo) is the most accurate *causal* estimator of tau "
               "on every shipped nonlinear scenario at the shipped noise, and within 1.5x of "
               "the best *offline* method. Every method tuned by the same procedure (a grid "
               "on the same training scenario).", ""]
        md += [_md_table(["scenario", "smo tau RMSE", "best causal", "smo best causal?",
                          "best offline", "smo / best offline", "within 1.5x?"], vrows), ""]
        dom = dominance(tuning)
        if dom:
            lines.append(f"- Independent of the tuning choice: on the training log, {dom[0]} of "
                         f"the SMO's {dom[2]} grid settings are beaten by some EKF setting on "
                         f"*both* the false torque and the contact error; {dom[1]} beat every "
                         f"EKF setting on both (see the trade-off plot under Tuning).")
        md += lines + [""]
    md += _limit_md(list(limits))
    ship = df[df.family == "shipped"]
    if not ship.empty:
        md += ["## Shipped scenarios", "",
               "false tau: RMS of the estimate where the true torque is zero (free motion, "
               f"{FREE_MARGIN} s away from contacts); convergence: when the estimate's "
               "projection on the steady contact torque reaches 90 %, minus when the "
               "truth's does (negative: an offline method anticipates); overshoot: of "
               "that projection above 100 %.", ""]
        rows = []
        for _, r in ship.iterrows():
            rows.append([r.scenario, r.label, "yes" if r.causal else "no",
                         _fmt(r.rmse_tau, 1e3), _fmt(r.false_tau, 1e3), _fmt(r.rmse_q, 1e3),
                         _fmt(r.rmse_qd), _fmt(r.convergence, 1e3),
                         _fmt(r.overshoot, 100, 2), _fmt(r.samples_per_s, 1, 3)])
        md += [_md_table(["scenario", "method", "causal", "tau RMSE", "false tau",
                          "q RMSE mrad", "qd RMSE rad/s", "convergence ms", "overshoot %",
                          "samples/s"], rows), ""]
    for fam, title, unit in (("noise", "Marker-noise sweep (contact.yaml)", "mm"),
                             ("dropout", "Dropout sweep (contact.yaml, mean gap 0.1 s)",
                              "/s")):
        d = df[df.family == fam]
        if d.empty:
            continue
        vals = sorted(d.value.unique())
        md += [f"## {title}", "", "tau RMSE, mN m (q RMSE, mrad, in brackets):", ""]
        rows = []
        for key in d.method.unique():
            g = d[d.method == key].set_index("value")
            rows.append([LABEL[key]] + [f"{_fmt(g.rmse_tau[v], 1e3)} ({_fmt(g.rmse_q[v], 1e3)})"
                                        for v in vals])
        md += [_md_table(["method"] + [f"{v:g} {unit}" for v in vals], rows), ""]
        fname = "methods_noise.png" if fam == "noise" else "methods_dropout.png"
        if fname in figs:
            md += [f"![{fam} sweep]({fname})", ""]
    if "methods_pareto.png" in figs:
        d = ship[ship.scenario.isin(NONLINEAR)]
        rows = []
        for key, g in d.groupby("method", sort=False):
            rows.append([LABEL[key], "yes" if CAUSAL[key if key in CAUSAL else "smo"]
                         else "no", _fmt(float(np.nanmean(g.rmse_tau)), 1e3),
                         _fmt(float(np.nanmedian(g.samples_per_s)), 1, 3),
                         _fmt(float(np.nanmedian(g.samples_per_s)) / 240.0, 1, 3)])
        md += ["## Accuracy vs speed", "",
               "Mean tau RMSE over the shipped nonlinear logs and the median speed (the "
               "logs are 240 Hz, so samples/s / 240 is the factor over real time; "
               "measurement included).", "",
               _md_table(["method", "causal", "mean tau RMSE", "samples/s", "x real time"],
                         rows), "", "![Pareto plot](methods_pareto.png)", ""]
    md += ["## Tuning", ""]
    if quick:
        md += ["Quick mode: no grid; every method uses the choice of the last full run "
               "(`softobs.app.benchmark.TUNED`).", ""]
    rows = []
    for kind, per in tuned.items():
        for m, opts in per.items():
            score_ = ""
            if (kind, m) in tuning:
                score_ = _fmt(min(e["rmse_tau"] for _, e in tuning[(kind, m)]), 1e3)
            grid = (GRIDS if kind == "nonlinear" else GRIDS_LPV)[m]
            rows.append([kind, m, ", ".join(f"{k} = {v:g}" for k, v in opts.items()),
                         "; ".join(f"{k} in {{{', '.join(f'{x:g}' for x in vs)}}}"
                                   for k, vs in grid.items()), score_])
    md += [_md_table(["truth", "method", "chosen", "grid", "training tau RMSE"], rows), ""]
    if "methods_tradeoff.png" in figs:
        md += ["Every grid point on the nonlinear training log, as the two errors it trades: "
               "the false torque in free motion against the torque error during and just "
               "after the contacts. A method whose points lie below and left of another's "
               "is better whatever the tuning; the circled point is the grid's choice.", "",
               "![trade-off](methods_tradeoff.png)", ""]
    for (kind, m), grid_rows in tuning.items():
        md += [f"<details><summary>{kind} training grid of {m}</summary>", "",
               _md_table(["options", "tau RMSE", "contact tau RMSE", "false tau"],
                         [[", ".join(f"{k} = {v:g}" for k, v in o.items()),
                           _fmt(e["rmse_tau"], 1e3), _fmt(e.get("contact_tau"), 1e3),
                           _fmt(e.get("false_tau"), 1e3)] for o, e in grid_rows]),
               "", "</details>", ""]
    # softobs tune on the shipped logs
    rows = []
    shipped_names = set(df[df.family == "shipped"].scenario)
    for name, rep in rule_reports.items():
        if name not in shipped_names and not name.startswith("train_"):
            continue
        rows.append([name, _fmt(rep["sigma_markers_m"], 1e3), _fmt(rep["sigma_pressure_pa"]),
                     _fmt(rep["sigma_tau_nm"], 1e3), _fmt(rep["jerk_bound_data"]),
                     _fmt(rep["jerk_bound_pressure"]), _fmt(rep["jerk_bound_contact"]),
                     _fmt(rep["L"]), _fmt(rep["torque_filter_s"])])
    if rows:
        md += ["## `softobs tune` on the shipped logs", "",
               "The rule of docs/benchmark.md (\"Gain guidance\"): noise floors measured "
               "from third differences, L = 2 x the largest bound on |q'''|, torque filter "
               "= sigma_tau sqrt(h / q_tau). The row *smo (softobs tune)* above runs the "
               "observer with these settings; the train_* rows apply the rule to the "
               "training logs, to compare with the grid's choice.", "",
               _md_table(["log", "sigma_m mm", "sigma_p Pa", "sigma_tau mN m",
                          "q''' data", "q''' pressure", "q''' contact", "L rad/s^3",
                          "torque filter s"], rows), ""]
    atomic_write_text(out / "RESULTS.md", "\n".join(md))
