"""The calibration example: a lab robot, its scenarios, its logs and its CAL.yaml.

``python -m softobs.calibrate.example DIR [--seed S] [--robot nominal.yaml]`` writes

- ``lab_robot.yaml``: the nominal robot perturbed by :func:`softobs.calibrate.lab.perturb_robot`
  (the "real" robot, unknown to the calibration);
- ``scenarios/*.yaml``: a free pressure sweep 0 -> 3.5 -> 0 psi with 2-s holds, three
  known loads of 0.25-0.3 N on discs 2, 3 and 4 in different directions (holds at three
  pressures), and two held-out logs: a free sine-pressure log and an unknown 0.55 N
  contact at 2.8 psi;
- the logs ``*.csv.gz`` simulated on the lab robot (nonlinear truth, 240 Hz, 0.05 mm
  marker noise). The calibration logs hold only what a lab records (time, pressure,
  markers); the held-out logs also keep ``true_tau_*`` for the benchmark;
- ``CAL.yaml`` naming the four calibration logs and their loads.

The shipped example is ``data/calibration`` (seed 14); the benchmark makes others.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from softobs.atomic import atomic_write_text, write_csv
from softobs.calibrate.lab import perturb_robot
from softobs.calibrate.parameters import robot_yaml
from softobs.config.parse import load_robot_config
from softobs.model.dynamics import Model
from softobs.sim.scenario import parse_scenario, run_scenario

__all__ = ["CALIBRATION_LOGS", "HELD_OUT", "LOADS", "cal_yaml", "make_example",
           "scenario_texts"]

#: (log name, disc, rim_deg, force) of the known-load logs
LOADS = (("load_disc2", 2, 180, (0.0, 0.3, 0.0)),
         ("load_disc3", 3, 90, (0.25, 0.0, 0.0)),
         ("load_disc4", 4, 180, (0.0, -0.21, -0.21)))
CALIBRATION_LOGS = ("sweep", *(name for name, *_ in LOADS))
HELD_OUT = ("sine_free", "contact")
_SOLVER = "  solver: {method: Radau, rtol: 1.0e-5, atol: 1.0e-7}\n"
_NOISE = "  noise: {markers: 5.0e-5}\n"


def _head(name, desc, duration, seed):
    return (f"scenario:\n  name: {name}\n  description: \"{desc}\"\n  truth: nonlinear\n"
            f"  duration: {duration:g}\n  rate: 240.0\n  seed: {seed}\n")


def _smooth(levels, hold=2.0, ramp=0.3):
    times, values = [], []
    for i, v in enumerate(levels):
        times += [i * hold, (i + 1) * hold - ramp]
        values += [v, v]
    return times[:-1], values[:-1]


def scenario_texts(seed: int) -> dict:
    """Write the six scenario texts of an example (name -> YAML); ``seed`` sets the noise."""
    out = {}
    levels = [0.0, 0.7, 1.4, 2.1, 2.8, 3.5, 2.8, 2.1, 1.4, 0.7, 0.0]
    t, v = _smooth(levels)
    out["sweep"] = (_head("sweep", "free pressure sweep 0 -> 3.5 -> 0 psi, 2-s holds",
                          2.0 * len(levels), seed)
                    + "  pressure:\n    type: smooth\n"
                    + f"    times: [{', '.join(f'{x:g}' for x in t)}]\n"
                    + f"    values: [{', '.join(f'{x:g}' for x in v)}]\n" + _NOISE + _SOLVER)
    for k, (name, disc, rim, force) in enumerate(LOADS):
        t, v = _smooth([0.5, 2.0, 3.5], hold=4.0)
        f = ", ".join(f"{x:g}" for x in force)
        out[name] = (_head(name, f"known load on disc {disc}, holds at 0.5, 2 and 3.5 psi",
                           12.0, seed + 1 + k)
                     + "  pressure:\n    type: smooth\n"
                     + f"    times: [{', '.join(f'{x:g}' for x in t)}]\n"
                     + f"    values: [{', '.join(f'{x:g}' for x in v)}]\n"
                     + f"  contacts:\n    - {{disc: {disc}, rim_deg: {rim}, force: [{f}], "
                     + "start: 0.5, end: 20.0, ramp: 0.2}\n" + _NOISE + _SOLVER)
    out["sine_free"] = (_head("sine_free", "held out: free, sine pressure 2 +- 1 psi, 0.3 Hz",
                              10.0, seed + 7)
                        + "  pressure: {type: sine, mean: 2.0, amplitude: 1.0, "
                        + "frequency: 0.3, phase: 0.0}\n" + _NOISE + _SOLVER)
    out["contact"] = (_head("contact", "held out: unknown 0.55 N contact on disc 3 at 2.8 psi",
                            8.0, seed + 8)
                      + "  pressure: {type: constant, value: 2.8}\n"
                      + "  contacts:\n    - {disc: 3, rim_deg: 180, force: [0.0, 0.55, 0.0], "
                      + "start: 2.5, end: 6.5, ramp: 0.1}\n" + _NOISE + _SOLVER)
    return out


def cal_yaml() -> str:
    """Write the CAL.yaml text of an example (logs next to it)."""
    lines = ["# Calibration of the lab robot from a free sweep and three known loads",
             "# (softobs calibrate CAL.yaml -o calibrated.yaml; docs/calibrate.md).",
             "calibration:", "  logs:", "    - log: sweep.csv.gz          # free motion"]
    for name, disc, rim, force in LOADS:
        f = ", ".join(f"{x:g}" for x in force)
        lines += [f"    - log: {name}.csv.gz", "      loads:",
                  f"        - {{disc: {disc}, rim_deg: {rim}, force: [{f}], start: 0.5, "
                  "end: 20.0, ramp: 0.2}"]
    lines += ["  parameters: [springs, joint_stiffness, rest, damping, markers]",
              "  prior: {springs: 0.3, joint_stiffness: 0.5, rest: 0.05, damping: 0.5, "
              "markers: 0.005}"]
    return "\n".join(lines) + "\n"


def _strip(df, keep_truth: bool):
    cols = [c for c in df.columns if not c.startswith("true_")]
    if keep_truth:
        cols += [c for c in df.columns if c.startswith("true_tau_")]
    return df[cols]


def make_example(out, seed: int = 14, nominal=None, names=None, say=print) -> Path:
    """Write a calibration example into the folder ``out`` (see the module docstring).

    Parameters
    ----------
    out : path-like
        The folder (created).
    seed : int, optional
        Seeds the lab robot's perturbation and the logs' noise.
    nominal : path-like, optional
        The nominal robot (default: the shipped reference robot).
    names : sequence of str, optional
        Only these logs (default: all six).
    say : callable, optional
        Progress messages.

    Returns
    -------
    pathlib.Path
        The folder.
    """
    from softobs.resources import shipped

    out = Path(out)
    (out / "scenarios").mkdir(parents=True, exist_ok=True)
    rcfg = load_robot_config(nominal or shipped("configs", "robot.yaml"))
    lab = perturb_robot(rcfg, np.random.default_rng(seed), name=f"{rcfg.name}-lab{seed}")
    atomic_write_text(out / "lab_robot.yaml", robot_yaml(
        lab, f"A lab robot: {rcfg.name} perturbed (seed {seed}) as a real one differs from\n"
             "its config. The truth the calibration should find; not read by it."))
    model = Model.from_config(lab)
    atomic_write_text(out / "CAL.yaml", cal_yaml())
    for name, text in scenario_texts(seed).items():
        atomic_write_text(out / "scenarios" / f"{name}.yaml", text)
        if names is not None and name not in names:
            continue
        say(f"simulating {name}")
        scen = parse_scenario(text, str(out / "scenarios" / f"{name}.yaml"))
        df = run_scenario(scen, model)
        write_csv(out / f"{name}.csv.gz", _strip(df, name in HELD_OUT), float_format="%.7g")
    return out


def main(argv=None) -> int:
    """Command line: ``python -m softobs.calibrate.example DIR [--seed S]``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--robot", default=None)
    ap.add_argument("--only", default=None, help="comma-separated log names")
    args = ap.parse_args(argv)
    names = args.only.split(",") if args.only else None
    make_example(args.out, args.seed, args.robot, names,
                 say=lambda m: print(m, file=sys.stderr))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
