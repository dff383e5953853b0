"""Before/after numbers of a calibration example (``make calibrate-demo``).

    python -m softobs.calibrate.demo data/calibration build/calibrate-demo/calibrated.yaml

Runs the default estimator with the nominal, the calibrated and the true (lab) robot
on the example's held-out logs (:func:`softobs.calibrate.holdout.evaluate`) and compares
the calibrated parameters with the lab robot's.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from softobs.calibrate.holdout import evaluate
from softobs.config.parse import load_observer_config, load_robot_config
from softobs.io.logs import read_log
from softobs.resources import shipped

__all__ = ["main", "parameter_errors"]


def parameter_errors(cfg, truth) -> dict:
    """Mean relative errors of springs, joint stiffness and mass damping; rest RMS (rad)."""
    k = np.array([s.stiffness for p in cfg.springs for s in p])
    kt = np.array([s.stiffness for p in truth.springs for s in p])
    kq, kqt = np.array(cfg.joint_stiffness), np.array(truth.joint_stiffness)
    return {"springs": float(np.mean(np.abs(k / kt - 1))),
            "joint_stiffness": float(np.mean(np.abs(kq / kqt - 1))),
            "rest_rad": float(np.sqrt(np.mean((np.array(cfg.rest) - truth.rest) ** 2))),
            "mass_damping": float(abs(cfg.mass_damping / truth.mass_damping - 1)),
            "markers_mm": float(1e3 * np.sqrt(np.mean(
                (np.array([m.position for m in cfg.markers])
                 - np.array([m.position for m in truth.markers])) ** 2)))}


def main(argv=None) -> int:
    """Print the before/after table."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    folder, calibrated = Path(argv[0]), argv[1]
    nominal = load_robot_config(shipped("configs", "robot.yaml"))
    ocfg = load_observer_config(shipped("configs", "observer.yaml"))
    truth = load_robot_config(folder / "lab_robot.yaml")
    cl = read_log(folder / "contact.csv.gz", nominal.marker_names)
    fl = read_log(folder / "sine_free.csv.gz", nominal.marker_names)
    rows = [("nominal", nominal), ("calibrated", load_robot_config(calibrated)),
            ("true (lab)", truth)]
    print(f"{'held-out check':<12} {'contact tau err':>15} {'disc':>5} {'force err':>9} "
          f"{'dir':>6} {'false tau / contact':>20}")
    for label, cfg in rows:
        r = evaluate(cfg, ocfg, cl, fl, (0.0, 0.55, 0.0), 3)
        disc = str(r["disc"]) if r["found"] else "none"
        fe = f"{100 * r['force_error']:.1f} %" if r["found"] else "-"
        de = f"{r['direction_deg']:.1f}" if r["found"] else "-"
        print(f"{label:<12} {100 * r['tau_error']:>13.1f} % {disc:>5} {fe:>9} {de:>6} "
              f"{100 * r['false_ratio']:>18.1f} %")
    print("\nparameter errors against the lab robot:")
    print(f"{'':<12} {'springs':>8} {'joints':>8} {'rest':>10} {'c_M':>6} {'markers':>8}")
    for label, cfg in rows[:2]:
        e = parameter_errors(cfg, truth)
        print(f"{label:<12} {100 * e['springs']:>6.1f} % {100 * e['joint_stiffness']:>6.1f} % "
              f"{e['rest_rad'] * 1e3:>5.2f} mrad {100 * e['mass_damping']:>4.0f} % "
              f"{e['markers_mm']:>5.2f} mm")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
