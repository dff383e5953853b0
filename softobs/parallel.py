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

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from softobs import cgroups
from softobs.errors import ConfigError

__all__ = ["ENV", "MIN_ROWS", "map_in_threads", "split_rows", "thread_count", "threads_set",
           "usable_cores"]

#: rows a thread gets at least (below it a thread's start-up outweighs its share)
MIN_ROWS = 4096
#: the environment variable that sets the threads of a batch (``1``: no threads)
ENV = "SOFTOBS_NUM_THREADS"


def thread_count() -> int:
    """Return the threads a batch may use: ``SOFTOBS_NUM_THREADS``, else the usable cores.

    Raises
    ------
    ConfigError
        When ``SOFTOBS_NUM_THREADS`` is set to anything but a whole number >= 1.
    """
    threads = threads_set()
    return usable_cores() if threads is None else threads


def threads_set() -> int | None:
    """Return the threads ``SOFTOBS_NUM_THREADS`` sets, or None when it is unset or blank.

    The ``softobs`` command calls it before any of its commands runs, so that a bad value
    stops every command before any work, not only those whose batches are long enough to
    be split.

    Raises
    ------
    ConfigError
        When ``SOFTOBS_NUM_THREADS`` is set to anything but a whole number >= 1.
    """
    value = os.environ.get(ENV, "").strip()
    if not value:
        return None
    try:
        threads = int(value)
    except ValueError:
        threads = 0
    if threads < 1:
        raise ConfigError(f"{ENV}={value!r}: not a whole number of threads >= 1; set it "
                          f"to 1 (no threads) or more, or unset it to use every core this "
                          f"process may use")
    return threads


def usable_cores() -> int:
    """Return the cores this process may use: its CPU affinity, at most its CPU quota.

    The affinity (``taskset``, a batch job's CPU set) where the system has one, else every
    core; a control group's CPU quota (a container's ``--cpus``, a systemd
    ``CPUQuota=``: :func:`softobs.cgroups.cpu_limit`) lowers it.

    Returns
    -------
    int
        At least 1.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):        # not Linux
        cores = os.cpu_count() or 1
    quota = cgroups.cpu_limit()
    if quota is not None:
        cores = min(cores, quota)
    return max(cores, 1)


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
    k = max(n_rows // MIN_ROWS, 1)            # a short batch asks for no thread count
    if k > 1:
        k = min(thread_count() if threads is None else max(int(threads), 1), k)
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
    k = len(items)
    if k > 1:                                  # one item asks for no thread count
        k = min(thread_count() if threads is None else max(int(threads), 1), k)
    if k <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(max_workers=k) as pool:
        return list(pool.map(fn, items))
