"""Speed and scale of ``softobs estimate`` (issue 17): prints one table.

    python benchmarks/bench_speed.py [--repeat 5] [--minutes 60] [--cold] [--no-dask]
                                     [--only-long] [--steps]

- the whole ``softobs estimate data/experiment.csv.gz`` (50 s at 240 Hz, default settings,
  tables computed in memory), compiled kernels built: median wall and CPU time of the
  runs;
- the nonlinear measurement per sample (in this process, median of the runs);
- CSV output: the compiled formatter against pandas' writer with the same format;
- 4 copies of the 50-s log with ``--jobs 2`` against ``--jobs 1`` (and identical bytes);
- the same 4 logs through ``--dask`` on a local scheduler with 2 worker processes
  (identical bytes), when dask.distributed is installed;
- a log of ``--minutes`` minutes (the 50-s log tiled, made in a temporary folder):
  wall time and peak resident memory of the command;
- with ``--cold``: the first call with an empty cache (``NUMBA_CACHE_DIR``: the build of
  the compiled kernels, softobs.compiled), then the second;
- with ``--only-long``: only the long log's row;
- with ``--steps``: each step of the 50-s log's estimate (and of the long log's), wall and
  CPU time, from one run in a fresh process (the configs, model and tables; reading;
  the observer; the residual check; the offline torque; the contact analysis; writing).

Times are medians of ``--repeat`` runs; the machine's load is printed with them. The
``--jobs`` runs alternate in pairs (1 2, 2 1, 1 2, ...) and their speed-up is the median
of the ratios of each pair, with the smallest and the largest.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from softobs import one_blas_thread  # noqa: E402 - the package's start, without numpy

# as in the softobs command: one BLAS thread (a spinning one would count in the CPU times)
one_blas_thread()

LOG = ROOT / "data" / "experiment.csv.gz"
COMPARED = ("estimates.csv", "markers.csv", "contacts.csv")

MEASURE = """
import resource, subprocess, sys
r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
sys.exit(r.returncode)
"""


#: the console script, as users run it (its start-up settles the BLAS threads)
SCRIPT = Path(sys.executable).with_name("softobs")
COMMAND = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "softobs.cli"]


def softobs(*args, env=None) -> tuple[float, float]:
    """Run the command line; (wall s, CPU s of the child)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    tic = time.perf_counter()
    r = subprocess.run([*COMMAND, *map(str, args)], cwd=ROOT, capture_output=True, text=True,
                       env=env)
    wall = time.perf_counter() - tic
    if r.returncode != 0:
        raise SystemExit(f"softobs {' '.join(map(str, args))} failed:\n{r.stderr}")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def same_bytes(a: Path, b: Path, names) -> bool:
    return all((a / n / f).read_bytes() == (b / n / f).read_bytes()
               for n in names for f in COMPARED)


def med(xs) -> float:
    return statistics.median(xs)


def whole(tmp: Path, repeat: int) -> list:
    softobs("estimate", LOG, "-o", tmp / "warm", "--force", "--quiet")       # warm the cache
    runs = [softobs("estimate", LOG, "-o", tmp / "warm", "--force", "--quiet")
            for _ in range(repeat)]
    return [("whole estimate, 50-s log (warm)", f"{med([w for w, _ in runs]):.2f} s wall, "
             f"{med([c for _, c in runs]):.2f} s CPU", "<= 1.5 s")]


def measurement(repeat: int) -> list:
    import numpy as np

    from softobs.config.parse import load_observer_config, load_robot_config
    from softobs.io.readers import read_any
    from softobs.model import switching
    from softobs.model.dynamics import Model
    from softobs.model.tables import compute_tables
    from softobs.observe.measurement import measure_nonlinear

    rcfg = load_robot_config(ROOT / "configs" / "robot.yaml")
    ocfg = load_observer_config(ROOT / "configs" / "observer.yaml")
    model = Model.from_config(rcfg)
    tables = compute_tables(model, ocfg.operating_points_pa)
    log = read_any(str(LOG), rcfg.marker_names)
    sub = switching.sequence(tables.pressures, log.pressure, ocfg.hysteresis_pa)
    measure_nonlinear(model, tables, log.markers, sub)
    ts = []
    for _ in range(repeat):
        tic = time.process_time()
        m = measure_nonlinear(model, tables, log.markers, sub)
        ts.append(time.process_time() - tic)
    per = med(ts) / max(int(np.count_nonzero(m.measured)), 1) * 1e6
    return [("nonlinear measurement per sample", f"{per:.1f} us CPU", "<= 20 us")]


def csv_speed(tmp: Path, repeat: int) -> list:
    import pandas as pd

    from softobs.atomic import csv_bytes

    df = pd.read_csv(tmp / "warm" / "estimates.csv")
    csv_bytes(df)
    fast, slow = [], []
    for _ in range(repeat):           # wall time: the compiled formatter runs in threads
        tic = time.perf_counter()
        a = csv_bytes(df)
        fast.append(time.perf_counter() - tic)
        tic = time.perf_counter()
        b = csv_bytes(df, float_format=lambda x: "%.9g" % x)  # noqa: UP031 - pandas' path
        slow.append(time.perf_counter() - tic)
    mb = len(a) / 2**20
    return [(f"CSV output (estimates.csv, {mb:.0f} MB)",
             f"{mb / med(fast):.0f} MB/s wall, {med(slow) / med(fast):.1f}x pandas, "
             f"{'identical' if a == b else 'DIFFERENT'} bytes", ">= 5x")]


def many(tmp: Path, repeat: int, dask: bool) -> list:
    logs = tmp / "logs"
    logs.mkdir(exist_ok=True)
    names = [f"exp{i}" for i in range(1, 5)]
    for n in names:
        (logs / f"{n}.csv.gz").write_bytes(LOG.read_bytes())
    paths = [logs / f"{n}.csv.gz" for n in names]
    softobs("precompute", "-o", tmp / "t.npz", "--quiet")
    common = ["--tables", tmp / "t.npz", "--force", "--quiet"]
    # in turn, 1 2, 2 1, 1 2, ...: a drift of the machine's speed hits both alike
    t = {1: [], 2: []}
    for k in range(repeat):
        for jobs in ((1, 2) if k % 2 == 0 else (2, 1)):
            t[jobs].append(softobs("estimate", *paths, "-o", tmp / f"j{jobs}", *common,
                                   "--jobs", jobs)[0])
    t1, t2 = t[1], t[2]
    pairs = sorted(a / b for a, b in zip(t1, t2, strict=True))
    rows = [("4 logs, --jobs 2 against --jobs 1",
             f"{med(t1):.2f} s -> {med(t2):.2f} s ({med(pairs):.2f}x: median of {repeat} "
             f"pairs, {pairs[0]:.2f}-{pairs[-1]:.2f}x), "
             f"{'identical' if same_bytes(tmp / 'j1', tmp / 'j2', names) else 'DIFFERENT'} "
             f"bytes", ">= 1.5x, identical")]
    if dask:
        try:
            from distributed import LocalCluster
        except ImportError:
            return rows + [("4 logs through --dask", "dask.distributed not installed", "")]
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          host="127.0.0.1", dashboard_address=None) as cluster:
            softobs("estimate", *paths, "-o", tmp / "dk", *common, "--dask",
                    cluster.scheduler_address)                      # workers load the cache
            td = [softobs("estimate", *paths, "-o", tmp / "dk", *common, "--dask",
                          cluster.scheduler_address)[0] for _ in range(repeat)]
        rows.append(("4 logs through --dask (2 local workers)",
                     f"{med(td):.2f} s, " + ("identical" if same_bytes(tmp / "j1", tmp / "dk",
                                                                       names)
                                             else "DIFFERENT") + " bytes", "identical"))
    return rows


def long_log(tmp: Path, minutes: float, with_steps: bool = False) -> list:
    from bench_scale import tiled_log

    log = tmp / f"log_{minutes:g}min.csv"
    n = tiled_log(minutes, log)
    cmd = [sys.executable, "-c", MEASURE, *COMMAND, "estimate", str(log), "--tables",
           str(tmp / "t.npz"), "-o", str(tmp / "long"), "--force", "--quiet"]
    tic = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - tic
    if r.returncode != 0:
        raise SystemExit(f"estimate failed on the {minutes:g}-min log: {r.stderr}")
    peak = int(r.stdout.strip().splitlines()[-1]) / 1024.0
    rows = [(f"{minutes:g}-min 240 Hz log ({n:,} samples)", f"{wall:.1f} s wall, "
             f"{peak:.0f} MiB peak RSS", "<= 60 s, <= 1 GB (60 min)")]
    if with_steps:
        rows += steps(tmp, log, f"{minutes:g}-min log", "--tables", tmp / "t.npz")
    return rows


#: the steps of softobs.app.pipeline.run_log (and the configs, model and tables before it)
STEPS = ("resolve_tables", "read_root", "estimate", "check_residual", "offline_torque",
         "analyse", "write_results")

STEP_TIMER = """
import json, os, sys, time
tic0 = time.perf_counter()
import softobs.cli as cli
import softobs.app.pipeline as pl
import softobs.app.batch
imported = time.perf_counter() - tic0
steps = {}
def timed(mod, name):
    f = getattr(mod, name)
    def g(*a, **k):
        t, c = time.perf_counter(), time.process_time()
        try:
            return f(*a, **k)
        finally:
            w0, c0 = steps.get(name, (0.0, 0.0))
            steps[name] = (w0 + time.perf_counter() - t, c0 + time.process_time() - c)
    setattr(mod, name, g)
for name in json.loads(sys.argv[1]):
    timed(cli if hasattr(cli, name) and not hasattr(pl, name) else pl, name)
try:
    cli.main(standalone_mode=False, args=sys.argv[2:])
except SystemExit:
    pass
total = time.perf_counter() - tic0
print(json.dumps({"imports": imported, "total": total, "steps": steps}))
os._exit(0)
"""


def steps(tmp: Path, log: Path, label: str, *extra) -> list:
    """Time each step of one estimate in a fresh process (wall and CPU, s)."""
    cmd = [sys.executable, "-c", STEP_TIMER, json.dumps(STEPS), "estimate", str(log), "-o",
           str(tmp / "steps"), "--force", "--quiet", *map(str, extra)]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"the step timing failed:\n{r.stderr}")
    got = json.loads(r.stdout.strip().splitlines()[-1])
    # from the timer's first line: the interpreter's own start is not in these two
    rows = [(f"{label}: imports (after Python's start)", f"{got['imports']:.2f} s wall", "")]
    for name in STEPS:
        if name in got["steps"]:
            w, c = got["steps"][name]
            rows.append((f"{label}: {name}", f"{w:.2f} s wall, {c:.2f} s CPU", ""))
    rows.append((f"{label}: whole run (after Python's start)", f"{got['total']:.2f} s wall",
                 ""))
    return rows


def cold(tmp: Path) -> list:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp / "numba-cache"))
    w0, c0 = softobs("estimate", LOG, "-o", tmp / "cold", "--force", "--quiet", env=env)
    w1, c1 = softobs("estimate", LOG, "-o", tmp / "cold", "--force", "--quiet", env=env)
    return [("first call, empty cache (the kernels built)", f"{w0:.1f} s wall, {c0:.1f} s CPU "
             f"(then {w1:.1f} s wall, {c1:.1f} s CPU)", "")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--minutes", type=float, default=60.0,
                    help="length of the long log (0: skip it)")
    ap.add_argument("--cold", action="store_true", help="also time an empty kernel cache")
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--only-long", action="store_true", help="only the long log's row")
    ap.add_argument("--steps", action="store_true",
                    help="also time each step of the 50-s log's estimate (and of the long "
                         "log's, with --minutes), in a fresh process")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.only_long:
            softobs("precompute", "-o", tmp / "t.npz", "--quiet")
            rows += long_log(tmp, args.minutes or 60.0, args.steps)
            return _table(rows, args.repeat)
        rows += whole(tmp, args.repeat)
        if args.steps:
            rows += steps(tmp, LOG, "50-s log")
        rows += measurement(args.repeat)
        rows += csv_speed(tmp, args.repeat)
        rows += many(tmp, args.repeat, not args.no_dask)
        if args.minutes > 0:
            rows += long_log(tmp, args.minutes, args.steps)
        if args.cold:
            rows += cold(tmp)
    _table(rows, args.repeat)


def stale_bytecode() -> list[str]:
    """The package's modules without a current ``.pyc`` (each run then compiles them)."""
    stale = []
    for source in sorted((ROOT / "softobs").rglob("*.py")):
        cached = Path(importlib.util.cache_from_source(str(source)))
        try:
            header = cached.read_bytes()[:16]
        except OSError:
            stale.append(str(source.relative_to(ROOT)))
            continue
        stat = source.stat()
        # a timestamp pyc: magic, flags 0, then the source's mtime and size (PEP 552)
        if (header[:4] != importlib.util.MAGIC_NUMBER or header[4:8] != bytes(4)
                or int.from_bytes(header[8:12], "little") != int(stat.st_mtime) & 0xFFFFFFFF
                or int.from_bytes(header[12:16], "little") != stat.st_size & 0xFFFFFFFF):
            stale.append(str(source.relative_to(ROOT)))
    return stale


def _table(rows, repeat: int) -> None:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"softobs estimate, speed and scale ({os.cpu_count()} cores, load average "
          f"{load:.1f}; medians of {repeat} runs)")
    stale = stale_bytecode()
    if stale:
        print(f"{len(stale)} of the package's modules have no current bytecode: every run "
              f"compiles them (`python -m compileall -q softobs` writes it)")
    print()
    print("| quantity | measured | target |")
    print("|---|---|---|")
    for name, value, target in rows:
        print(f"| {name} | {value} | {target} |")


if __name__ == "__main__":
    main()
