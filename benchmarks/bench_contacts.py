"""Acceptance of the offline contact estimator (softobs.contact.structured), issue 16.

    python benchmarks/bench_contacts.py                       # every kind, 3 seeds each
    python benchmarks/bench_contacts.py --seeds 5 --singles 30 --cache build/bench-contacts

Logs of our own making: the scenarios in benchmarks/scenarios (configs/scenarios
format, nonlinear truth, reference robot, 0.05 mm marker noise unless stated), each
simulated with several seeds (noise and dropouts change with the seed), then the
default ``softobs estimate`` pipeline (configs/observer.yaml: the observer with its
zero-phase torque filter, then :func:`softobs.contact.analysis.analyse`, the
structured estimator):

- steady: 0.7 N on disc 4 at 2.5 psi, 1 % dropouts: tau error over the steady part
  (0.4 s after the onset to the end) / RMS of the true torque there (<= 4 %);
- ramp: free pressure ramp 1.5 -> 3.5 psi: RMS of the reported torque after 1 s /
  the steady contact's RMS torque (<= 2 %);
- overlap: disc 4 1.5-5 s and disc 2 3-6.5 s while the pressure ramps 2 -> 3.2 psi,
  1 % dropouts: both found, force error <= 20 %, direction <= 20 deg, onset and end
  within 50 ms, tau error (steady parts) <= 10 %;
- collisions: two 0.25-s collisions with 10 ms ramps on discs 3 and 4: both found,
  onset and end within 20 ms, force magnitude within 15 %, tau error <= 25 % (over
  the plateaus: a 0.25-s contact has no part 0.4 s after its onset);
- free_noisy: free motion at 0.15 mm marker noise: no contact;
- singles: issue 9's seeded single contacts (benchmarks/bench_identify.py): disc right
  >= 97 %, force error within 10 % >= 90 %.

A true contact's onset is its envelope's start (the force leaves zero), its end the
envelope's end plus the ramp (the force is back at zero). Force errors are
|f^ - f| / |f| in the world frame, f^ the contact's mean force over its steady part.
The static Cramer-Rao bound of each steady case is printed beside it
(:mod:`softobs.contact.bound`).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time as _time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_identify as bi  # noqa: E402

from softobs.atomic import write_csv  # noqa: E402
from softobs.config.parse import load_observer_config, load_robot_config  # noqa: E402
from softobs.contact.analysis import analyse  # noqa: E402
from softobs.contact.bound import contact_equilibrium, static_bound  # noqa: E402
from softobs.io.logs import read_log  # noqa: E402
from softobs.model.dynamics import Model, rim_point  # noqa: E402
from softobs.model.tables import compute_tables  # noqa: E402
from softobs.observe.observer import run_observer  # noqa: E402
from softobs.sim.scenario import load_scenario, run_scenario  # noqa: E402

KINDS = ("steady", "ramp", "overlap", "collisions", "free_noisy")
TARGETS = {
    "steady tau error": ("<=", 0.04), "ramp false torque": ("<=", 0.02),
    "overlap found": ("==", 2), "overlap force error": ("<=", 0.20),
    "overlap direction deg": ("<=", 20.0), "overlap onset/end ms": ("<=", 50.0),
    "overlap tau error": ("<=", 0.10), "collisions found": ("==", 2),
    "collisions onset/end ms": ("<=", 20.0), "collisions magnitude error": ("<=", 0.15),
    "collisions tau error": ("<=", 0.25), "free_noisy contacts": ("==", 0),
    "singles disc right": (">=", 0.97), "singles force within 10 %": (">=", 0.90),
}

_CTX: dict = {}


def context():
    if not _CTX:
        rcfg = load_robot_config(ROOT / "configs/robot.yaml")
        model = Model.from_config(rcfg)
        cfg = load_observer_config(ROOT / "configs/observer.yaml")
        _CTX.update(model=model, cfg=cfg, names=rcfg.marker_names,
                    tables=compute_tables(model, cfg.operating_points_pa))
    return _CTX


def randomized(scen, seed: int):
    """The scenario with each contact's rim angle and force direction drawn from the
    seed (uniform; same magnitude, disc and timing)."""
    contacts = []
    for i, c in enumerate(scen.contacts):
        rng = np.random.default_rng([2026, 16, seed, i])
        u = rng.standard_normal(3)
        u *= np.linalg.norm(c.force) / np.linalg.norm(u)
        local = ("rim", float(rng.uniform(0.0, 360.0)), 0.0)
        contacts.append(dataclasses.replace(c, local=local, force=tuple(u)))
    return dataclasses.replace(scen, contacts=tuple(contacts))


def simulate(kind: str, seed: int, cache: Path | None, randomize: bool = False):
    """The scenario of ``kind`` with ``seed``: (scenario, log)."""
    ctx = context()
    scen = load_scenario(ROOT / "benchmarks" / "scenarios" / f"{kind}.yaml")
    scen = dataclasses.replace(scen, seed=int(seed))
    if randomize:
        scen = randomized(scen, seed)
    tag = "r" if randomize else ""
    path = None if cache is None else cache / f"{kind}_{seed}{tag}.csv.gz"
    if path is None or not path.exists():
        df = run_scenario(scen, ctx["model"], ctx["tables"])
        if path is None:
            if "tmp" not in _CTX:
                _CTX["tmp"] = Path(tempfile.mkdtemp(prefix="bench_contacts_"))
            path = _CTX["tmp"] / f"{kind}_{seed}{tag}.csv.gz"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_csv(path, df)
    return scen, read_log(path, ctx["names"])


def run(log):
    """Observer + contact analysis of a log: (est, ContactAnalysis, seconds)."""
    ctx = context()
    tic = _time.perf_counter()
    est = run_observer(ctx["model"], ctx["tables"], ctx["cfg"], log.time, log.pressure,
                       log.markers)
    ca = analyse(ctx["model"], est, ctx["cfg"])
    return est, ca, _time.perf_counter() - tic


def truth_tau(log, coords):
    return np.column_stack([np.asarray(log.truth[f"true_tau_{c}"], float) for c in coords])


def angle_deg(a, b) -> float:
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def match(scen, contacts):
    """For each true contact the estimated point contact on its disc overlapping it most."""
    out = []
    for c in scen.contacts:
        t0, t1 = c.start, c.end + c.ramp
        best, ov = None, 0.0
        for e in contacts:
            if e.kind != "point" or e.disc != c.disc:
                continue
            o = min(t1, e.end) - max(t0, e.start)
            if o > ov:
                best, ov = e, o
        out.append(best)
    return out


def tau_error(time, tau_hat, tau_true, mask) -> float:
    e = tau_hat[mask] - tau_true[mask]
    return float(np.sqrt(np.mean(e ** 2)) / np.sqrt(np.mean(tau_true[mask] ** 2)))


def score_contact_case(kind, scen, log, est, ca, plateau=False) -> dict:
    ctx = context()
    coords = ctx["model"].coord_names
    tt = truth_tau(log, coords)
    se = ca.structured
    t = log.time
    mask = np.zeros(t.shape[0], dtype=bool)
    for c in scen.contacts:
        a = c.start + (c.ramp if plateau else 0.4)
        mask |= (t >= a) & (t <= c.end)
    found = match(scen, se.contacts)
    res = {"found": sum(f is not None for f in found),
           "reported": len(se.contacts),
           "tau_error": tau_error(t, se.tau, tt, mask),
           "tau_error_observer": tau_error(t, est.tau, tt, mask)}
    ferr, derr, merr, terr = [], [], [], []
    for c, e in zip(scen.contacts, found, strict=True):
        if e is None:
            continue
        f = np.asarray(c.force, float)
        ferr.append(float(np.linalg.norm(e.force - f) / np.linalg.norm(f)))
        derr.append(angle_deg(e.force, f))
        merr.append(abs(e.magnitude - np.linalg.norm(f)) / np.linalg.norm(f))
        terr += [1e3 * (e.start - c.start), 1e3 * (e.end - (c.end + c.ramp))]
    res.update(force_error=max(ferr, default=np.nan), direction=max(derr, default=np.nan),
               magnitude_error=max(merr, default=np.nan),
               onset_end_ms=max((abs(x) for x in terr), default=np.nan),
               times_ms=terr)
    return res


def steady_bound(scen, log, marker_noise=5e-5):
    """The static bound of the (first) contact of a steady scenario."""
    ctx = context()
    model = ctx["model"]
    c = scen.contacts[0]
    disc = c.disc - 1
    local = (rim_point(model.radius[disc], c.local[1], c.local[2]) if c.local[0] == "rim"
             else np.asarray(c.local, float))
    P = float(np.median(log.pressure))
    q = contact_equilibrium(model, P, disc, local, c.force, model.rest)
    n_steady = int(np.sum((log.time >= c.start + 0.4) & (log.time <= c.end)))
    return static_bound(model, q, P, disc, local, c.force, marker_noise, n_steady)


def singles(n_cases: int, cache: Path | None) -> dict:
    """issue 9's benchmark with the structured estimator."""
    ctx = context()
    model = ctx["model"]
    right = within = 0
    errs = []
    for seed in range(n_cases):
        case = bi.make_case(seed)
        t, P, q_true, _ = bi.simulate_case(case, cache)
        y, p = bi.measure_case(case, t, P, q_true, bi.MARKER_NOISE)
        est = run_observer(model, ctx["tables"], ctx["cfg"], t, p, y)
        se = analyse(model, est, ctx["cfg"]).structured
        hit = [c for c in se.contacts if c.kind == "point" and c.end >= bi.T_ON
               and c.start <= bi.T_OFF + bi.RAMP]
        if not hit:
            errs.append(np.inf)
            continue
        e = max(hit, key=lambda c: c.magnitude)
        f = np.asarray(case.force)
        err = float(np.linalg.norm(e.force - f) / np.linalg.norm(f))
        errs.append(err)
        right += e.disc == case.disc
        within += err <= 0.10
    return {"disc right": right / n_cases, "force within 10 %": within / n_cases,
            "median force error": float(np.median(errs)), "cases": n_cases}


def fmt(x, pct=False):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{100 * x:.2f} %" if pct else (f"{x:.3g}" if isinstance(x, float) else str(x))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds per kind (default 3)")
    ap.add_argument("--singles", type=int, default=30, help="single-contact cases (30)")
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--cache", type=Path, default=None, help="folder for simulated logs")
    ap.add_argument("--randomize", action="store_true",
                    help="draw each contact's rim angle and force direction from the seed")
    a = ap.parse_args(argv)
    kinds = [k for k in a.kinds.split(",") if k]
    rows, worst, timings = [], {}, []
    steady_rms = {}
    for kind in kinds:
        for i in range(a.seeds):
            seed = 1000 + 17 * i
            scen, log = simulate(kind, seed, a.cache, a.randomize)
            est, ca, sec = run(log)
            timings.append(sec)
            coords = context()["model"].coord_names
            if kind in ("steady", "overlap", "collisions"):
                r = score_contact_case(kind, scen, log, est, ca, plateau=kind == "collisions")
                if kind == "steady":
                    tt = truth_tau(log, coords)
                    c = scen.contacts[0]
                    m = (log.time >= c.start + 0.4) & (log.time <= c.end)
                    steady_rms[seed] = float(np.sqrt(np.mean(tt[m] ** 2)))
                    b = steady_bound(scen, log)
                    r["bound"] = b
                rows.append((kind, seed, r))
            else:
                se = ca.structured
                ref = np.mean(list(steady_rms.values())) if steady_rms else 0.0244
                late = log.time >= 1.0
                false = float(np.sqrt(np.mean(se.tau[late] ** 2)))
                false_obs = float(np.sqrt(np.mean(est.tau[late] ** 2)))
                rows.append((kind, seed, {"reported": len(se.contacts),
                                          "false_rel": false / ref,
                                          "false_rel_observer": false_obs / ref}))
    # the table
    print("| kind | seed | contacts reported / found | tau error (observer) | force error | "
          "direction | magnitude error | onset/end errors, ms | bound (15-coord / point) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for kind, seed, r in rows:
        if "tau_error" in r:
            b = r.get("bound")
            bound = (f"{100 * b.tau_rel_N:.2f} % / {100 * b.point_rel_N:.3f} % "
                     f"({b.samples} samples)") if b else "-"
            print(f"| {kind} | {seed} | {r['reported']} / {r['found']} | "
                  f"{fmt(r['tau_error'], True)} ({fmt(r['tau_error_observer'], True)}) | "
                  f"{fmt(r['force_error'], True)} | {fmt(r['direction'])} deg | "
                  f"{fmt(r['magnitude_error'], True)} | "
                  f"{', '.join(f'{x:+.0f}' for x in r['times_ms'])} | {bound} |")
            pre = kind
            worst.setdefault(f"{pre} found", []).append(r["found"])
            worst.setdefault(f"{pre} tau error", []).append(r["tau_error"])
            if kind != "steady":
                worst.setdefault(f"{pre} force error", []).append(r["force_error"])
                worst.setdefault(f"{pre} direction deg", []).append(r["direction"])
                worst.setdefault(f"{pre} magnitude error", []).append(r["magnitude_error"])
                worst.setdefault(f"{pre} onset/end ms", []).append(r["onset_end_ms"])
        else:
            print(f"| {kind} | {seed} | {r['reported']} reported | false torque "
                  f"{fmt(r['false_rel'], True)} (observer {fmt(r['false_rel_observer'], True)})"
                  f" of the steady contact's RMS | | | | | |")
            if kind == "ramp":
                worst.setdefault("ramp false torque", []).append(r["false_rel"])
            worst.setdefault(f"{kind} contacts", []).append(r["reported"])
    if a.singles:
        s = singles(a.singles, a.cache)
        print(f"\nsingles ({s['cases']} cases): disc right {100 * s['disc right']:.0f} %, "
              f"force within 10 % {100 * s['force within 10 %']:.0f} %, median force error "
              f"{100 * s['median force error']:.2f} %")
        worst["singles disc right"] = [s["disc right"]]
        worst["singles force within 10 %"] = [s["force within 10 %"]]
    print(f"\nobserver + contact analysis: median {np.median(timings):.2f} s per log\n")
    print("| target | worst over seeds | target | met |")
    print("|---|---|---|---|")
    for key, (op, lim) in TARGETS.items():
        if key not in worst:
            continue
        v = worst[key]
        if op == "<=":
            w = max(v)
            ok = w <= lim
        elif op == ">=":
            w = min(v)
            ok = w >= lim
        else:
            w = min(v) if "found" in key else max(v)
            ok = all(x == lim for x in v)
        print(f"| {key} | {fmt(w)} | {op} {lim:g} | {'yes' if ok else 'NO'} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
