"""The methods benchmark (issue: baselines): ``make bench`` regenerates RESULTS.md.

    python benchmarks/bench_methods.py            # full: tuning grid, every scenario
    python benchmarks/bench_methods.py --quick    # CI: no grid, ~3-s logs, < 1 min

Writes benchmarks/RESULTS.md, benchmarks/methods.csv and benchmarks/methods_*.png
(``--quick``: into build/bench-quick/; softobs.app.benchmark; docs/benchmark.md explains
every number).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# one BLAS thread: the filters multiply small matrices, where threads only cost time
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from softobs.app.benchmark import main  # noqa: E402

if __name__ == "__main__":
    argv = sys.argv[1:]
    if "--quick" not in argv and not {"-o", "--out"} & set(argv):
        argv = ["-o", str(ROOT / "benchmarks"), *argv]   # the committed results
    sys.exit(main(argv))
