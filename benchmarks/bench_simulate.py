"""Wall time of ``run_scenario`` for the shipped nonlinear scenarios.

configs/scenarios/experiment.yaml (50 s of manual-like inflation, noise, dropouts) and
contact.yaml (6 s, a 1 N contact at 3 psi), on the reference robot, with the solver
settings of each file. A short warm-up simulation first (so no JIT compilation is
timed), then one timed run each: these runs are long enough not to need repeats.
Prints a Markdown table.

Run: ``python benchmarks/bench_simulate.py``
"""

from __future__ import annotations

import time
from pathlib import Path

from softobs.config.parse import load_robot_config
from softobs.model.dynamics import Model
from softobs.sim.scenario import load_scenario, parse_scenario, run_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("experiment", "contact")

WARMUP = """
scenario:
  truth: nonlinear
  duration: 0.05
  pressure: {type: ramp, start: 2.9, end: 3.1, t0: 0.0, t1: 0.05}
  noise: {markers: 1.0e-4}
  dropouts: {rate: 1.0}
"""


def main() -> None:
    model = Model.from_config(load_robot_config(str(ROOT / "configs" / "robot.yaml")))
    run_scenario(parse_scenario(WARMUP, "<warm-up>"), model)
    rows = []
    for name in SCENARIOS:
        scen = load_scenario(ROOT / "configs" / "scenarios" / f"{name}.yaml")
        tic = time.perf_counter()
        df = run_scenario(scen, model)
        wall = time.perf_counter() - tic
        rows.append((name, scen.truth, scen.duration, len(df), scen.solver["method"], wall))
    print("| scenario | truth | simulated s | samples | solver | wall s | wall / simulated |")
    print("|---|---|---:|---:|---|---:|---:|")
    for name, truth, dur, T, method, wall in rows:
        print(f"| {name} | {truth} | {dur:g} | {T} | {method} | {wall:.2f} | "
              f"{wall / dur:.3f} |")
    print()
    print("one run each after a warm-up; wall time includes measurement effects and the "
          "log table")


if __name__ == "__main__":
    main()
