"""Scale (issue 7): a one-hour 240 Hz log, about 864,000 samples, in < 2 GB and linear time.

    python benchmarks/bench_scale.py [--minutes 15 60]

Tiles data/experiment.csv.gz (50 s, 240 Hz, 0.1 mm noise, dropouts) into logs of the
given lengths (inputs only, no truth columns), runs the whole ``softobs estimate``
command on each in a child process, and prints wall time, peak resident memory of that
process and seconds per hour of log. The logs are written to a temporary folder.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]

MEASURE = """
import resource, subprocess, sys
r = subprocess.run(sys.argv[1:])
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
sys.exit(r.returncode)
"""


def tiled_log(minutes: float, path: Path) -> int:
    base = pd.read_csv(ROOT / "data" / "experiment.csv.gz")
    base = base[[c for c in base.columns if not c.startswith("true_")]]
    period = base["time"].iloc[-1] + (base["time"].iloc[1] - base["time"].iloc[0])
    reps = int(np.ceil(minutes * 60.0 / period))
    parts = []
    for r in range(reps):
        part = base.copy()
        part["time"] = part["time"] + r * period
        parts.append(part)
    df = pd.concat(parts, ignore_index=True)
    df = df[df["time"] < minutes * 60.0]
    df.to_csv(path, index=False, float_format="%.9g")
    return len(df)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[15.0, 60.0])
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        tables = tmp / "t.npz"
        subprocess.run([sys.executable, "-m", "softobs.cli", "precompute", "-o", str(tables),
                        "--quiet"], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        for minutes in args.minutes:
            log = tmp / f"log_{minutes:g}min.csv"
            n = tiled_log(minutes, log)
            cmd = [sys.executable, "-c", MEASURE, sys.executable, "-m", "softobs.cli",
                   "estimate", str(log), "--tables", str(tables), "-o", str(tmp / "out"),
                   "--force", "--quiet"]
            tic = time.perf_counter()
            r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
            wall = time.perf_counter() - tic
            if r.returncode != 0:
                raise SystemExit(f"estimate failed on the {minutes:g}-min log: {r.stderr}")
            peak_mb = int(r.stdout.strip().splitlines()[-1]) / 1024.0   # ru_maxrss in KiB
            size_mb = log.stat().st_size / 2**20
            rows.append((minutes, n, size_mb, wall, peak_mb, wall / (minutes / 60.0)))
    print("| log | samples | CSV size | wall time | peak memory | s per hour of log |")
    print("|---|---|---|---|---|---|")
    for minutes, n, size, wall, peak, per_h in rows:
        print(f"| {minutes:g} min | {n:,} | {size:.0f} MB | {wall:.1f} s | {peak:.0f} MB | "
              f"{per_h:.0f} |")


if __name__ == "__main__":
    main()
