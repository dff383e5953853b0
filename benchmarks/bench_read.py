"""The read phase of ``softobs estimate`` on a long log: wall, CPU and system time, memory.

    python benchmarks/bench_read.py [--minutes 60] [--log LOG.csv] [--tables T.npz]
                                    [--threads 1 2] [--repeat 3]

Reads a log the way ``softobs estimate`` does (``softobs.app.pipeline.read_root``: read,
check, reject outliers, register) in a child process and prints, per run, the wall time,
the user and system CPU time of the read and the child's peak resident memory. The log
is data/experiment.csv.gz tiled to ``--minutes`` (inputs only) unless ``--log`` is given;
the tables are precomputed unless ``--tables`` is given. The system time is mostly the
first touch of new memory pages: on a virtual machine whose host backs pages lazily it
is the reader's largest cost, so the reader holds no copy of the file, of its text or of
its lines (``softobs.io.logs``, the plain reader).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from bench_scale import tiled_log

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import os, resource, sys, time
from softobs import one_blas_thread
one_blas_thread()
from softobs.app import pipeline
from softobs.config.parse import load_robot_config
from softobs.model.dynamics import Model
from softobs.model.tables import OperatingTables
from softobs.resources import shipped
rcfg = load_robot_config(str(shipped("configs", "robot.yaml")))
model = Model.from_config(rcfg)
tables = OperatingTables.load(sys.argv[2])
pipeline.read_root(str(shipped("data", "case1.csv.gz")), rcfg, model, tables)   # compiled
r0 = resource.getrusage(resource.RUSAGE_SELF)
t0 = time.perf_counter()
log, _ = pipeline.read_root(sys.argv[1], rcfg, model, tables)
wall = time.perf_counter() - t0
r1 = resource.getrusage(resource.RUSAGE_SELF)
print(log.n_samples, wall, r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime,
      r1.ru_maxrss / 1024)
"""


def run(log: Path, tables: Path, threads: int) -> list[float]:
    env = dict(os.environ, SOFTOBS_NUM_THREADS=str(threads))
    out = subprocess.run([sys.executable, "-c", CHILD, str(log), str(tables)], env=env,
                         cwd=ROOT, check=True, capture_output=True, text=True).stdout
    return [float(v) for v in out.split()]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--log", type=Path)
    ap.add_argument("--tables", type=Path)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        tables = args.tables
        if tables is None:
            tables = tmp / "t.npz"
            subprocess.run([sys.executable, "-m", "softobs.cli", "precompute", "-o",
                            str(tables), "--quiet"], check=True, cwd=ROOT,
                           stdout=subprocess.DEVNULL)
        log = args.log
        if log is None:
            log = tmp / f"log_{args.minutes:g}min.csv"
            tiled_log(args.minutes, log)
        size = log.stat().st_size / 2 ** 20
        print(f"{log.name}: {size:.0f} MiB")
        print("| threads | samples | wall s | user s | system s | peak RSS MiB |")
        print("|---|---|---|---|---|---|")
        for threads in args.threads:
            runs = [run(log, tables, threads) for _ in range(args.repeat)]
            med = [statistics.median(r[k] for r in runs) for k in range(5)]
            print(f"| {threads} | {int(med[0])} | {med[1]:.2f} | {med[2]:.2f} | {med[3]:.2f} "
                  f"| {med[4]:.0f} |")
        print(f"(medians of {args.repeat} runs each)")


if __name__ == "__main__":
    main()
