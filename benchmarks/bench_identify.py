"""Acceptance of contact isolation and identification (softobs.contact.identify).

    python benchmarks/bench_identify.py                 # 30 cases, prints Markdown
    python benchmarks/bench_identify.py --cases 60 --jobs 2 --cache /tmp/bench-id

Each case is a seeded 3-s nonlinear simulation (240 Hz) of the reference robot at a
constant 3 psi with one point force from 1.0 s to 2.2 s (smooth 50-ms ramps): a random
disc in {2, 3, 4}, a random rim angle, a direction uniform on the sphere and a
magnitude uniform in 0.3-2 N; marker noise 0.05 mm. The default observer
(configs/observer.yaml) runs on the noisy log, :func:`softobs.contact.detect.detect` finds the
intervals (the config's settings unless ``--factor``, but no start-up skip unless
``--skip``: each case starts at its equilibrium, and the config's 1-s skip would
leave detection's noise floor nothing but the contact), and
:func:`softobs.contact.identify.identify` explains the interval that overlaps the true
contact. A case without a detected interval counts as a failure of every target.

Targets (the issue): the disc right in >= 90 % of the cases; the force magnitude within
20 % and its direction within 20 degrees in >= 80 % of the cases.
"""

from __future__ import annotations

import argparse
import sys
import time as _time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from softobs.config.parse import load_observer_config, load_robot_config  # noqa: E402
from softobs.contact.detect import detect  # noqa: E402
from softobs.contact.identify import identify  # noqa: E402
from softobs.model.dynamics import Model, rim_point  # noqa: E402
from softobs.model.tables import compute_tables  # noqa: E402
from softobs.observe.observer import run_observer  # noqa: E402
from softobs.sim.profiles import Envelope, PointForce, Table  # noqa: E402
from softobs.sim.simulate import (  # noqa: E402
    Effects,
    Truth,
    measure,
    sample_times,
    simulate_nonlinear,
)
from softobs.units import PSI  # noqa: E402

DURATION, RATE, PRESSURE_PSI = 3.0, 240.0, 3.0
T_ON, T_OFF, RAMP = 1.0, 2.2, 0.05
MARKER_NOISE = 5e-5


@dataclass(frozen=True)
class Case:
    seed: int
    disc: int            # 1-based
    rim_deg: float
    force: tuple         # world frame, N


def make_case(seed: int) -> Case:
    rng = np.random.default_rng([2026, seed])
    disc = int(rng.integers(2, 5))
    rim = float(rng.uniform(0.0, 360.0))
    u = rng.standard_normal(3)
    u /= np.linalg.norm(u)
    mag = float(rng.uniform(0.3, 2.0))
    return Case(seed, disc, rim, tuple(mag * u))


_CTX = {}


def _context():
    if not _CTX:
        rcfg = load_robot_config(ROOT / "configs/robot.yaml")
        model = Model.from_config(rcfg)
        cfg = load_observer_config(ROOT / "configs/observer.yaml")
        _CTX.update(model=model, cfg=cfg,
                    tables=compute_tables(model, cfg.operating_points_pa))
    return _CTX


def simulate_case(case: Case, cache: Path | None):
    """The noise-free truth of one case: time (T,), pressure (T,) Pa, q and tau (T, n);
    cached as .npz in ``cache`` (the measurement noise is drawn afterwards)."""
    path = None if cache is None else cache / f"truth{case.seed:04d}.npz"
    if path is not None and path.exists():
        d = np.load(path)
        return d["t"], d["P"], d["q"], d["tau"]
    model = _context()["model"]
    t = sample_times(DURATION, RATE, 0.0, None)
    pressure = Table((0.0,), (PRESSURE_PSI * PSI,))
    local = rim_point(model.radius[case.disc - 1], case.rim_deg)
    f = PointForce(case.disc - 1, tuple(local), case.force, Envelope(T_ON, T_OFF, RAMP))
    truth = simulate_nonlinear(model, t, pressure, [f], breakpoints=f.envelope.breakpoints)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, t=t, P=truth.pressure, q=truth.q, tau=truth.tau)
    return t, truth.pressure, truth.q, truth.tau


def measure_case(case: Case, t, P, q, marker_noise: float):
    """Noisy markers (T, n_markers, 3) and pressure (T,) of a case, seeded by its seed."""
    model = _context()["model"]
    zeros = np.zeros_like(q)
    truth = Truth(t, P, q, zeros, zeros, zeros)
    rng = np.random.default_rng([2026, case.seed, 1])
    return measure(model, truth, Effects(marker_noise=marker_noise), rng)


def angle_deg(a, b) -> float:
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def run_case(args):
    case, cache, factor, skip, signal, shape, marker_noise = args
    ctx = _context()
    model, cfg, tables = ctx["model"], ctx["cfg"], ctx["tables"]
    t, P, q_true, tau_true = simulate_case(case, cache)
    y, p = measure_case(case, t, P, q_true, marker_noise)
    est = run_observer(model, tables, cfg, t, p, y)
    fac = cfg.contact_factor if factor is None else factor
    skp = cfg.contact_skip if skip is None else skip
    intervals, level = detect(t, est.tau, threshold=cfg.contact_threshold, factor=fac,
                              release=cfg.contact_release,
                              min_duration=cfg.contact_min_duration, skip=skp)
    hit = [iv for iv in intervals if iv.end >= T_ON and iv.start <= T_OFF + RAMP]
    false = [iv for iv in intervals if iv not in hit]
    out = {"case": case, "intervals": len(intervals), "false": len(false),
           "detected": bool(hit)}
    if not hit:
        return out
    iv = max(hit, key=lambda i: i.peak_tau)
    tic = _time.perf_counter()
    ce = identify(model, est, [iv], signal=signal, noise_options={"shape": shape})[0]
    out["seconds"] = _time.perf_counter() - tic
    # what identification makes of the false intervals (start-up transients)
    out["false_est"] = identify(model, est, false, signal=signal,
                                noise_options={"shape": shape}) if false else []
    f_true = np.asarray(case.force)
    mid = (t >= 1.5) & (t <= 2.2)
    x_true, _ = model.points(q_true[mid].mean(axis=0), [case.disc - 1],
                             rim_point(model.radius[case.disc - 1], case.rim_deg)[None])
    x_hat, _ = model.points(q_true[mid].mean(axis=0), [ce.disc - 1], ce.point_local[None])
    err = ce.force - f_true
    out.update(
        est=ce, disc=ce.disc, mag_err=(ce.magnitude - np.linalg.norm(f_true))
        / np.linalg.norm(f_true), dir_err=angle_deg(ce.force, f_true),
        point_err_mm=1e3 * float(np.linalg.norm(x_hat[0] - x_true[0])),
        rim_err=(float(abs((ce.rim_deg - case.rim_deg + 180) % 360 - 180))
                 if ce.rim_deg is not None and ce.disc == case.disc else float("nan")),
        z=float(np.sqrt(err @ np.linalg.solve(ce.force_cov, err) / 3.0)),
        # how far the force lies from the disc plane (the point is poorly determined
        # when the line of action nearly lies in it)
        out_of_plane=float(np.degrees(np.arcsin(abs(
            model.frames(q_true[mid].mean(axis=0))[0][case.disc - 1][:, 2] @ f_true)
            / np.linalg.norm(f_true)))),
        # the true torque in units of the detector's noise floor (filtered torque)
        tau_snr=float(np.max(np.abs(tau_true[mid].mean(axis=0))
                             / np.asarray(level["noise_floor"]))),
    )
    return out


def quantiles(x, qs=(50, 80, 90, 100)):
    x = np.asarray([v for v in x if np.isfinite(v)])
    if not x.size:
        return ["-"] * len(qs)
    return [np.percentile(x, q) for q in qs]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=30)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--cache", type=Path, default=None,
                    help="folder for the simulated logs (reused when present)")
    ap.add_argument("--factor", type=float, default=None,
                    help="detection factor (default: the config's contact.factor)")
    ap.add_argument("--skip", type=float, default=0.0,
                    help="detection skip, s (default 0: every case starts at its "
                         "equilibrium; the config's contact.skip of 1 s would leave the "
                         "noise floor only contact samples, see docs/contacts.md)")
    ap.add_argument("--signal", choices=("raw", "filtered"), default="raw",
                    help="torque record to explain (default raw)")
    ap.add_argument("--marker-noise", type=float, default=MARKER_NOISE,
                    help=f"marker noise sigma, m (default {MARKER_NOISE:g}, the issue's)")
    ap.add_argument("--noise-shape", choices=("model", "diagonal"), default="model")
    ap.add_argument("--quiet", action="store_true", help="no per-case table")
    a = ap.parse_args(argv)
    cases = [make_case(s) for s in range(a.first_seed, a.first_seed + a.cases)]
    tic = _time.perf_counter()
    jobs = [(c, a.cache, a.factor, a.skip, a.signal, a.noise_shape, a.marker_noise)
            for c in cases]
    if a.jobs > 1:
        with ProcessPoolExecutor(a.jobs) as ex:
            res = list(ex.map(run_case, jobs))
    else:
        res = [run_case(j) for j in jobs]
    wall = _time.perf_counter() - tic
    N = len(res)
    cfg = _context()["cfg"]
    fac = cfg.contact_factor if a.factor is None else a.factor
    skp = cfg.contact_skip if a.skip is None else a.skip

    print("## Contact isolation and identification\n")
    print(f"{N} cases (seeds {a.first_seed}..{a.first_seed + N - 1}): {DURATION:g} s at "
          f"{RATE:g} Hz, {PRESSURE_PSI:g} psi, one force {T_ON:g}-{T_OFF:g} s (ramp "
          f"{1e3 * RAMP:g} ms) on disc 2/3/4, random rim point and direction, 0.3-2 N; "
          f"marker noise {1e3 * a.marker_noise:g} mm; default observer; detection factor "
          f"{fac:g}, skip {skp:g} s; torque {a.signal}, noise shape {a.noise_shape}. Wall time "
          f"{wall:.0f} s.\n")
    det = [r for r in res if r["detected"]]
    print(f"Detected: {len(det)}/{N}; false intervals: {sum(r['false'] for r in res)}\n")

    print("### Confusion (rows: true disc, columns: identified)\n")
    print("| true \\ identified | 2 | 3 | 4 | missed |")
    print("|---|---|---|---|---|")
    for d in (2, 3, 4):
        rows = [r for r in res if r["case"].disc == d]
        cnt = [sum(1 for r in rows if r.get("disc") == k) for k in (2, 3, 4)]
        miss = sum(1 for r in rows if not r["detected"])
        print(f"| {d} | " + " | ".join(str(c) for c in cnt) + f" | {miss} |")

    ok_disc = np.array([r.get("disc") == r["case"].disc for r in res])
    ok_mag = np.array([r["detected"] and abs(r["mag_err"]) <= 0.20 for r in res])
    ok_dir = np.array([r["detected"] and r["dir_err"] <= 20.0 for r in res])
    print("\n### Targets\n")
    print("| quantity | target | achieved | pass |")
    print("|---|---|---|---|")
    for name, ok, target in (("disc identified correctly", ok_disc, 0.90),
                             ("force magnitude within 20 %", ok_mag, 0.80),
                             ("force direction within 20 deg", ok_dir, 0.80),
                             ("magnitude and direction both", ok_mag & ok_dir, None)):
        pct = 100.0 * ok.mean()
        tgt = f">= {100 * target:.0f} %" if target is not None else "(info)"
        pas = "" if target is None else ("yes" if ok.mean() >= target else "**no**")
        print(f"| {name} | {tgt} | {pct:.0f} % ({ok.sum()}/{N}) | {pas} |")

    print("\n### Error distribution (detected cases)\n")
    print("| error | 50 % | 80 % | 90 % | max |")
    print("|---|---|---|---|---|")
    for name, vals, fmt in (
            ("magnitude, |rel.| %", [100 * abs(r["mag_err"]) for r in det], "{:.1f}"),
            ("direction, deg", [r["dir_err"] for r in det], "{:.1f}"),
            ("contact point, mm (world)", [r["point_err_mm"] for r in det], "{:.1f}"),
            ("rim angle, deg (right disc)", [r["rim_err"] for r in det], "{:.1f}"),
            ("force error / its sigma (rms over x, y, z)", [r["z"] for r in det], "{:.2f}"),
            ("confidence", [r["est"].confidence for r in det], "{:.2f}"),
            ("point confidence", [r["est"].point_confidence for r in det], "{:.2f}"),
            ("identify time per interval, ms", [1e3 * r["seconds"] for r in det], "{:.0f}")):
        qs = quantiles(vals)
        print(f"| {name} | " + " | ".join(v if isinstance(v, str) else fmt.format(v)
                                         for v in qs) + " |")
    fe = [e for r in det for e in r["false_est"]]
    if fe:
        print(f"\nFalse intervals ({len(fe)}), identified: confidence "
              + ", ".join(f"{e.confidence:.2f}" for e in fe) + "; |f| / sigma "
              + ", ".join(f"{e.magnitude / e.magnitude_std:.1f}" for e in fe))
    wrong = [r for r in det if r["disc"] != r["case"].disc]
    right = [r for r in det if r["disc"] == r["case"].disc]
    if right and wrong:
        c_ok = np.median([r["est"].confidence for r in right])
        c_bad = np.median([r["est"].confidence for r in wrong])
        print(f"\nMedian confidence: right disc {c_ok:.2f}, wrong disc {c_bad:.2f}")

    bad = [r for r in det if r["disc"] != r["case"].disc or abs(r["mag_err"]) > 0.2
           or r["dir_err"] > 20.0]
    if bad:
        print("Detected cases outside a target: " + "; ".join(
            f"seed {r['case'].seed}: confidence {r['est'].confidence:.2f}, "
            f"|f| / sigma {r['est'].magnitude / r['est'].magnitude_std:.1f}" for r in bad)
            + f" (median |f| / sigma of all detected cases: "
            f"{np.median([r['est'].magnitude / r['est'].magnitude_std for r in det]):.0f})")
    far = [r for r in det if r["point_err_mm"] > 5.0]
    near = [r for r in det if r["point_err_mm"] <= 5.0]
    if far and near:
        pc_far = np.median([r["est"].point_confidence for r in far])
        pc_near = np.median([r["est"].point_confidence for r in near])
        print(f"Contact point more than 5 mm off: {len(far)}/{len(det)} (median point "
              f"confidence {pc_far:.2f}, against {pc_near:.2f} for the others; median "
              f"out-of-plane angle of their forces "
              f"{np.median([r['out_of_plane'] for r in far]):.0f} deg, against "
              f"{np.median([r['out_of_plane'] for r in near]):.0f})")

    if not a.quiet:
        print("\n### Cases\n")
        print("| seed | disc | rim | |f| N | out-of-plane deg | peak SNR | id disc | conf | "
              "mag err % | dir err deg | point err mm | rim id ± half-width (alt, point conf) |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for r in res:
            c = r["case"]
            head = (f"| {c.seed} | {c.disc} | {c.rim_deg:.0f} | "
                    f"{np.linalg.norm(c.force):.2f} | ")
            if not r["detected"]:
                print(head + "- | - | missed | | | | | |")
                continue
            e = r["est"]
            rim = ("centre" if e.rim_deg is None else f"{e.rim_deg:.0f} ± "
                   f"{e.rim_halfwidth_deg:.0f} ({e.alt_rim_deg:.0f}, "
                   f"{e.point_confidence:.2f})")
            print(head + f"{r['out_of_plane']:.0f} | {r['tau_snr']:.0f} | {e.disc} | "
                  f"{e.confidence:.2f} | {100 * r['mag_err']:+.1f} | {r['dir_err']:.1f} | "
                  f"{r['point_err_mm']:.1f} | {rim} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
