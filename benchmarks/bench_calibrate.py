"""Acceptance of ``softobs calibrate`` on lab robots it has never seen.

    python benchmarks/bench_calibrate.py                   # seeds 14 (shipped), 101, 202
    python benchmarks/bench_calibrate.py --seeds 14,7 --cache build/bench_calibrate

Each seed is a lab robot (:func:`softobs.calibrate.lab.perturb_robot`: wall springs
+-25 %, joint stiffness +-40 %, damping +-30 %, rest pose +-0.02 rad, two markers 3 deg
off) with the logs of :mod:`softobs.calibrate.example` (seed 14 is the shipped
``data/calibration``; others are simulated into ``--cache`` once, a few minutes each):
a free sweep 0 -> 3.5 -> 0 psi with 2-s holds and three known loads (0.25-0.3 N on discs
2, 3, 4) to calibrate on; a free sine-pressure log and an unknown 0.55 N contact on
disc 3 held out. The nominal config is the starting point. For each robot config
(nominal, the true one, calibrated on all four logs, calibrated on the sweep alone) the
default estimator runs on the held-out logs (:func:`softobs.calibrate.holdout.evaluate`).

Targets (the issue): contact tau error <= 12 %; contact found on the right disc with
force error <= 10 % and direction <= 10 deg; false torque in free motion <= 10 % of the
contact RMS (<= 15 % calibrated on the free sweep alone); calibrating 80 s of 240 Hz
logs in under 2 minutes (timed on the four logs plus the sweep and one load log again,
92 s of logs).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from softobs.calibrate.config import load_calibration  # noqa: E402
from softobs.calibrate.example import make_example  # noqa: E402
from softobs.calibrate.holdout import evaluate  # noqa: E402
from softobs.calibrate.run import calibrate  # noqa: E402
from softobs.config.parse import load_observer_config, load_robot_config  # noqa: E402
from softobs.io.logs import read_log  # noqa: E402
from softobs.resources import shipped  # noqa: E402

CONTACT_FORCE, CONTACT_DISC = (0.0, 0.55, 0.0), 3


def _example(seed: int, cache: Path) -> Path:
    ship = shipped("data", "calibration")
    if seed == 14 and (ship / "CAL.yaml").exists():
        return ship
    folder = cache / f"seed{seed}"
    if not (folder / "contact.csv.gz").exists():
        print(f"simulating the example of seed {seed} into {folder} ...", file=sys.stderr)
        make_example(folder, seed, say=lambda m: print("  " + m, file=sys.stderr))
    return folder


def _fmt(x, pct=True):
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{100 * x:.1f} %" if pct else f"{x:.1f}"


def run(seeds, cache: Path) -> list[dict]:
    """Calibrate and evaluate every seed; return one row per (seed, config)."""
    nominal = load_robot_config(shipped("configs", "robot.yaml"))
    ocfg = load_observer_config(shipped("configs", "observer.yaml"))
    rows = []
    for seed in seeds:
        folder = _example(seed, cache)
        cal = load_calibration(folder / "CAL.yaml")
        tic, cpu = time.perf_counter(), time.process_time()
        full = calibrate(cal, nominal, ocfg, suggest=False)
        t_full, c_full = time.perf_counter() - tic, time.process_time() - cpu
        sweep_only = dataclasses.replace(cal, logs=cal.logs[:1])
        alone = calibrate(sweep_only, nominal, ocfg, suggest=False)
        timing = dataclasses.replace(cal, logs=cal.logs + cal.logs[:2])
        tic, cpu = time.perf_counter(), time.process_time()
        big = calibrate(timing, nominal, ocfg, suggest=False)
        t_big, c_big = time.perf_counter() - tic, time.process_time() - cpu
        seconds = sum(lg.time[-1] - lg.time[0] for lg in big.logs)
        cl = read_log(folder / "contact.csv.gz", nominal.marker_names)
        fl = read_log(folder / "sine_free.csv.gz", nominal.marker_names)
        configs = [("nominal", nominal), ("true", load_robot_config(folder / "lab_robot.yaml")),
                   ("calibrated", full.config), ("sweep only", alone.config)]
        for label, rcfg in configs:
            r = evaluate(rcfg, ocfg, cl, fl, CONTACT_FORCE, CONTACT_DISC)
            r.update(seed=seed, config=label)
            if label == "calibrated":
                r.update(cal_seconds=t_full, cal_cpu=c_full, timing_logs_s=seconds,
                         timing_s=t_big, timing_cpu=c_big)
            rows.append(r)
            print(f"seed {seed} {label:<11} tau {_fmt(r['tau_error'])}  force "
                  f"{_fmt(r['force_error'])} disc {r['disc']}  false {_fmt(r['false_ratio'])}",
                  file=sys.stderr)
    return rows


def table(rows) -> str:
    """Format the rows as a Markdown table."""
    head = ("| seed | config | contact tau error (bias) | disc | force error | direction | "
            "false torque / contact RMS | calibration time |")
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        t = (f"{r['cal_seconds']:.0f} s wall, {r['cal_cpu']:.0f} s CPU; "
             f"{r['timing_logs_s']:.0f} s of logs: {r['timing_s']:.0f} s wall, "
             f"{r['timing_cpu']:.0f} s CPU") if "cal_seconds" in r else ""
        disc = "not found" if not r["found"] else f"{r['disc']}" + (
            "" if r["right_disc"] else " (wrong)")
        dirn = "-" if not r["found"] else f"{r['direction_deg']:.1f} deg"
        lines.append(f"| {r['seed']} | {r['config']} | {_fmt(r['tau_error'])} "
                     f"({_fmt(r['tau_bias'])}) | {disc} | "
                     f"{_fmt(r['force_error'])} | {dirn} | {_fmt(r['false_ratio'])} | {t} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """Command line."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="14,101,202")
    ap.add_argument("--cache", default=str(ROOT / "build" / "bench_calibrate"))
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    rows = run(seeds, Path(args.cache))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
