"""Wall time of ``compute_tables`` for the reference robot.

K = 4: the paper's operating points (1.5, 2.5, 3.0, 3.5 psi); K = 50: evenly spaced
over 0.08 .. 4.0 psi (the points must be >= 0 and strictly increasing). Continuation
step, tolerance and iteration limit are those of configs/observer.yaml. One warm-up
call first (so no JIT compilation is timed), then the median of REPEATS runs. Prints a
Markdown table.

Run: ``python benchmarks/bench_precompute.py``
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from softobs.config.parse import load_observer_config, load_robot_config
from softobs.model.dynamics import Model
from softobs.model.tables import compute_tables
from softobs.units import PSI

ROOT = Path(__file__).resolve().parents[1]
REPEATS = 3


def main() -> None:
    rcfg = load_robot_config(str(ROOT / "configs" / "robot.yaml"))
    ocfg = load_observer_config(str(ROOT / "configs" / "observer.yaml"))
    model = Model.from_config(rcfg)
    kw = dict(step=ocfg.pressure_step_pa, tol=ocfg.tolerance, max_iter=ocfg.max_iterations)
    cases = [("paper points 1.5, 2.5, 3.0, 3.5 psi", np.array(ocfg.operating_points_pa)),
             ("0.08 .. 4.0 psi, evenly spaced", np.linspace(0.08, 4.0, 50) * PSI)]
    compute_tables(model, cases[0][1], **kw)               # warm-up
    rows = []
    for label, pressures in cases:
        runs = []
        for _ in range(REPEATS):
            tic = time.perf_counter()
            t = compute_tables(model, pressures, **kw)
            runs.append(time.perf_counter() - tic)
        rows.append((len(pressures), label, float(np.median(runs)), min(runs),
                     float(t.residual.max())))
    print("| K | operating points | median s | min s | ms per point | max residual N m |")
    print("|---:|---|---:|---:|---:|---:|")
    for K, label, med, mn, res in rows:
        print(f"| {K} | {label} | {med:.3f} | {mn:.3f} | {1e3 * med / K:.1f} | {res:.1e} |")
    print()
    print(f"continuation step {ocfg.pressure_step_pa / PSI:g} psi, tolerance "
          f"{ocfg.tolerance:g} N m, median of {REPEATS} runs after a warm-up")


if __name__ == "__main__":
    main()
