"""Row-parallel batches: a per-sample kernel's rows split over threads, the same bits.

The batch kernels of the model (inverse dynamics, static torques, marker positions) compute
every sample on its own and release the GIL, so the rows of a long trajectory can be
split into contiguous parts, one thread each, with the same results bit for bit as one
call over all rows. The number of threads is ``SOFTOBS_NUM_THREADS`` if set, else the
cores this process may use (:func:`usable_cores`: its CPU affinity, and a container's or
a batch job's CPU quota); the processes of ``softobs estimate --jobs N`` and of dask run
on one thread unless ``SOFTOBS_NUM_THREADS`` says otherwise.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from softobs.errors import ConfigError

__all__ = ["ENV", "MIN_ROWS", "cpu_quota", "map_in_threads", "split_rows", "thread_count",
           "usable_cores"]

#: rows a thread gets at least (below it a thread's start-up outweighs its share)
MIN_ROWS = 4096
#: the environment variable that sets the threads of a batch (``1``: no threads)
ENV = "SOFTOBS_NUM_THREADS"
#: where the control groups are mounted (Linux), and this process's groups
CGROUP_ROOT = "/sys/fs/cgroup"
CGROUP_SELF = "/proc/self/cgroup"


def thread_count() -> int:
    """Return the threads a batch may use: ``SOFTOBS_NUM_THREADS``, else the usable cores.

    Raises
    ------
    ConfigError
        When ``SOFTOBS_NUM_THREADS`` is set to anything but a whole number >= 1.
    """
    value = os.environ.get(ENV, "").strip()
    if value:
        try:
            threads = int(value)
        except ValueError:
            threads = 0
        if threads < 1:
            raise ConfigError(f"{ENV}={value!r}: not a whole number of threads >= 1; set it "
                              f"to 1 (no threads) or more, or unset it to use every core")
        return threads
    return usable_cores()


def usable_cores() -> int:
    """Return the cores this process may use: its CPU affinity, at most its CPU quota.

    The affinity (``taskset``, a batch scheduler's CPU set) where the system has one, else
    every core; a CPU quota (a container's ``--cpus``, a systemd or Slurm limit:
    :func:`cpu_quota`) lowers it. At least 1.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):        # not Linux
        cores = os.cpu_count() or 1
    quota = cpu_quota()
    if quota is not None:
        cores = min(cores, quota)
    return max(cores, 1)


def cpu_quota(root: str | None = None, groups: str | None = None) -> int | None:
    """Return the whole CPUs this process's control groups allow (rounded up), or None.

    cgroup v2: the smallest ``quota / period`` of ``cpu.max`` in this process's group and
    every group above it (``max``: no limit at that level); cgroup v1:
    ``cpu.cfs_quota_us / cpu.cfs_period_us`` of the ``cpu`` controller's group (-1: none).
    None when there is no limit or nothing can be read (not Linux, no control groups).

    Parameters
    ----------
    root : str, optional
        The control groups' mount point (default :data:`CGROUP_ROOT`).
    groups : str, optional
        The file naming this process's groups (default :data:`CGROUP_SELF`).

    Returns
    -------
    int or None
    """
    root = CGROUP_ROOT if root is None else root
    groups = CGROUP_SELF if groups is None else groups
    try:
        with open(groups) as fh:
            lines = fh.read().splitlines()
    except OSError:
        lines = []
    limits = []
    for line in lines:
        _, controllers, path = (line.split(":", 2) + ["", ""])[:3]
        if controllers == "" and line.startswith("0::"):      # v2: the unified hierarchy
            limits += _v2_limits(root, path)
        elif "cpu" in controllers.split(","):                 # v1: the cpu controller
            limits += _v1_limits(os.path.join(root, controllers), path)
    if not lines:                    # no groups file: the mount's own group (a container)
        limits += _v2_limits(root, "/")
    return min(limits) if limits else None


def _read_words(path: str) -> list[str]:
    try:
        with open(path) as fh:
            return fh.read().split()
    except OSError:
        return []


def _cpus(quota: str, period: str) -> int | None:
    """Return the whole CPUs of a quota and a period in microseconds (rounded up), or None."""
    try:
        q, p = int(quota), int(period)
    except ValueError:                       # 'max' (v2), or an unreadable file
        return None
    if q <= 0 or p <= 0:                     # -1: no limit (v1)
        return None
    return max(math.ceil(q / p), 1)


def _v2_limits(root: str, path: str) -> list[int]:
    """Return the limits of ``cpu.max`` from the group ``path`` up to the mount's own group.

    The path may name groups the mount does not show (a container's view of the host's
    hierarchy): the levels that exist under ``root`` are read, the mount's own group last.
    """
    parts = [p for p in path.strip("/").split("/") if p and p != ".."]
    limits = []
    for k in range(len(parts), -1, -1):
        words = _read_words(os.path.join(root, *parts[:k], "cpu.max"))
        if len(words) == 2:
            cpus = _cpus(*words)
            if cpus is not None:
                limits.append(cpus)
    return limits


def _v1_limits(mount: str, path: str) -> list[int]:
    """Return the limit of the v1 ``cpu`` controller: of the group ``path``, else the mount's."""
    for where in (os.path.join(mount, *[p for p in path.strip("/").split("/") if p]), mount):
        quota = _read_words(os.path.join(where, "cpu.cfs_quota_us"))
        period = _read_words(os.path.join(where, "cpu.cfs_period_us"))
        if quota and period:
            cpus = _cpus(quota[0], period[0])
            return [] if cpus is None else [cpus]
    return []


def split_rows(n_rows: int, run: Callable[[int, int], None], *,
               threads: int | None = None) -> None:
    """Call ``run(start, stop)`` over contiguous parts of ``range(n_rows)``, in threads.

    Parameters
    ----------
    n_rows : int
        Rows of the batch, T.
    run : callable
        ``run(start, stop)`` computes rows ``start .. stop - 1`` (into arrays it owns);
        the parts do not overlap and together cover every row once.
    threads : int, optional
        At most this many threads (default :func:`thread_count`); each gets at least
        :data:`MIN_ROWS` rows, and a short batch runs in the calling thread.
    """
    k = min(thread_count() if threads is None else max(int(threads), 1),
            max(n_rows // MIN_ROWS, 1))
    if k <= 1:
        run(0, n_rows)
        return
    edges = [n_rows * i // k for i in range(k + 1)]
    with ThreadPoolExecutor(max_workers=k - 1) as pool:
        futures = [pool.submit(run, edges[i], edges[i + 1]) for i in range(1, k)]
        run(edges[0], edges[1])             # the first part in the calling thread
        for f in futures:
            f.result()                      # a worker's exception is raised here


def map_in_threads(fn: Callable, items, *, threads: int | None = None) -> list:
    """Return ``[fn(x) for x in items]``, the calls spread over threads, in order.

    For calls that spend their time in compiled code that releases the GIL (the CSV
    formatter's blocks); with one thread or one item, a plain loop in the calling thread.

    Parameters
    ----------
    fn : callable
        Called once per item.
    items : iterable
        The arguments.
    threads : int, optional
        At most this many threads (default :func:`thread_count`).

    Returns
    -------
    list
        ``fn``'s results, in the order of ``items``; a call's exception is raised here.
    """
    items = list(items)
    k = min(thread_count() if threads is None else max(int(threads), 1), len(items))
    if k <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(max_workers=k) as pool:
        return list(pool.map(fn, items))
