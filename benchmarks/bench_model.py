"""Cost of one model evaluation against the number of discs N.

Times ``Model.terms(q, qd)`` (M, dL/dq and b together, one kernel pass each) and
``Model.forward_dynamics(q, qd, P)`` for N = 4, 8 and 16 discs. The N-disc robots are
the reference robot (configs/robot.yaml) with more discs: the same disc, thread, rest
angles, springs, joint stiffness and damping per thread, two rim markers per disc and
one extra on the tip. Prints a Markdown table with the median of several repeats
(after a warm-up, so no JIT compilation is timed) and the growth exponent
log(t_b / t_a) / log(N_b / N_a) between neighbouring N.

Run: ``python benchmarks/bench_model.py``
"""

from __future__ import annotations

import math
import time

import numpy as np

from softobs.config.parse import parse_robot_config
from softobs.model.dynamics import Model
from softobs.units import PSI

DISCS = (4, 8, 16)
REPEATS = 7          # timed blocks; the median is reported
MIN_BLOCK = 0.2      # s: each block runs the call often enough to last about this long


def robot_yaml(n_discs: int) -> str:
    """A robot config like configs/robot.yaml with ``n_discs`` discs."""
    nt = n_discs - 1
    discs = "\n".join(["    - {radius: 0.016, mass: 0.0}"]
                      + ["    - {radius: 0.016, mass: 0.026}"] * nt)
    rest = ",\n         ".join(["0.0, 0.15, 0.04, 0.15, 0.0"] * nt)
    springs = "\n".join(f"    - {{origin_deg: {a}, insertion_deg: {a}, stiffness: 1000.0, "
                        f"damping: 2.0}}" for a in range(45, 360, 45))
    markers, k = [], 1
    for d in range(2, n_discs + 1):
        for rim in (90, 270) + ((180,) if d == n_discs else ()):
            markers.append(f"    - {{name: m{k}, disc: {d}, rim_deg: {rim}}}")
            k += 1
    return f"""\
robot:
  name: bench-{n_discs}disc
  discs:
{discs}
  disc_shape: ring
  threads:
    length: [{", ".join(["0.07"] * nt)}]
  gravity: [0.0, -9.81, 0.0]
  rest: [{rest}]
  springs:
{springs}
  joint_stiffness: [1.5, 1.5, 1.5, 1.5, 1.5]
  joint_damping: 0.0
  mass_damping: 30.0
  pressure_area: null
  markers:
{chr(10).join(markers)}
"""


def time_call(fn) -> float:
    """Median seconds per call of ``fn()`` over REPEATS blocks, after a warm-up."""
    fn()
    tic = time.perf_counter()
    fn()
    once = max(time.perf_counter() - tic, 1e-7)
    loops = max(1, int(MIN_BLOCK / once))
    blocks = []
    for _ in range(REPEATS):
        tic = time.perf_counter()
        for _ in range(loops):
            fn()
        blocks.append((time.perf_counter() - tic) / loops)
    return float(np.median(blocks))


def main() -> None:
    rng = np.random.default_rng(0)
    rows = []
    for N in DISCS:
        cfg = parse_robot_config(robot_yaml(N), f"<bench {N} discs>")
        model = Model.from_config(cfg)
        q = model.rest + 0.05 * rng.standard_normal(model.n)
        qd = 0.5 * rng.standard_normal(model.n)
        t_terms = time_call(lambda m=model, q=q, qd=qd: m.terms(q, qd))
        t_fd = time_call(lambda m=model, q=q, qd=qd: m.forward_dynamics(q, qd, 3.0 * PSI))
        rows.append((N, model.n, model.n_markers, t_terms, t_fd))

    print("| N discs | n coords | markers | terms (M, dL/dq, b) us | forward_dynamics us |")
    print("|---:|---:|---:|---:|---:|")
    for N, n, nm, a, b in rows:
        print(f"| {N} | {n} | {nm} | {a * 1e6:.1f} | {b * 1e6:.1f} |")
    print()
    print("| N range | exponent terms | exponent forward_dynamics |")
    print("|---|---:|---:|")
    for (N0, _, _, a0, b0), (N1, _, _, a1, b1) in zip(rows[:-1], rows[1:], strict=True):
        r = math.log(N1 / N0)
        print(f"| {N0} -> {N1} | {math.log(a1 / a0) / r:.2f} | {math.log(b1 / b0) / r:.2f} |")
    print()
    print(f"median of {REPEATS} blocks of >= {MIN_BLOCK:g} s after a warm-up; "
          "exponent = log(t_b/t_a) / log(N_b/N_a)")


if __name__ == "__main__":
    main()
