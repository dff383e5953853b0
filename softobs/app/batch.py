"""Many logs through :func:`softobs.app.pipeline.run_log`, here, in processes or on dask.

In this process, in a pool of processes (``--jobs N``) or on a dask.distributed cluster
(``--dask ADDRESS``).

The work of one log is :func:`run_one`, a module-level function of picklable values
(:class:`Shared`, the log's path and its results folder), so the same call runs in a
spawned process or on a dask worker. It never raises for a bad log: it returns a
:class:`LogResult` with the error's message, so one failing log does not stop the
others. The results written are the same bytes whichever way the logs are run (only
``summary.json``'s timings and ``manifest.json``'s time stamp and command line differ,
as between any two runs).

With dask, the workers read the logs and write the results folders themselves, so they
must see the same files at the same paths (a shared file system); relative paths are
taken from the folder the command was started in.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from softobs import interrupts
from softobs.app.pipeline import ReadOptions, run_log
from softobs.errors import SoftobsError

__all__ = ["LogResult", "Shared", "result_lines", "run_many", "run_one"]


@dataclass(frozen=True)
class Shared:
    """Everything every log of a run shares (the keywords of ``run_log``), picklable."""

    rcfg: object
    ocfg: object
    model: object
    tables: object
    read: ReadOptions = ReadOptions()
    method: str = "smo"
    tables_path: str | None = None
    force: bool = False
    command: str = ""
    configs: dict = field(default_factory=dict)
    tables_note: str = ""
    per_sample_forces: bool = False
    markers_frame: str = "root"
    force_residual: bool = False
    table_format: str = "csv"
    cwd: str = ""      #: the folder relative paths are taken from (dask workers)


@dataclass(frozen=True)
class LogResult:
    """What happened to one log: its summary's headline numbers or the error."""

    path: str
    out: str
    error: str | None = None
    messages: tuple = ()        #: 'Warning: ...' lines, in order
    summary: dict | None = None  #: the headline fields of summary.json
    seconds: float = 0.0
    lines: tuple = ()           #: what the terminal shows for the log (result_lines)

    @property
    def ok(self) -> bool:
        """Whether the results folder was written."""
        return self.error is None


def _headline(summary: dict) -> dict:
    keys = ("samples", "marker_residual_rms_after_1s_m", "contacts")
    out = {k: summary[k] for k in keys if k in summary}
    tau = summary.get("errors_vs_truth", {}).get("tau")
    if tau is not None:
        out["tau_rmse"] = tau["rmse"]
    return out


def _message(exc: Exception) -> str:
    if isinstance(exc, SoftobsError):
        return str(exc)
    if isinstance(exc, OSError):
        return f"{exc.filename or 'output'}: {exc.strerror or exc}"
    return f"{type(exc).__name__}: {exc}"      # a bug: still only this log's


def run_one(shared: Shared, path: str, out: str, progress: Callable | None = None,
            catch: bool = True) -> LogResult:
    """Run one log; errors become :attr:`LogResult.error` (unless ``catch`` is False).

    Parameters
    ----------
    shared : Shared
        The run's configs, model, tables and options.
    path, out : str
        The log and its results folder.
    progress : callable, optional
        Called with ``'read'``, ``'estimated'``, ``'written'`` and warnings as they come
        (in this process only); the warnings are also returned.
    catch : bool, optional
        Return an error result instead of raising (KeyboardInterrupt always propagates).

    Returns
    -------
    LogResult
    """
    messages = []

    def tell(msg):
        if msg.startswith("Warning: "):
            messages.append(msg)
        if progress is not None:
            progress(msg)

    here = os.getcwd()
    moved = bool(shared.cwd) and os.path.abspath(shared.cwd) != here
    tic = time.perf_counter()
    try:
        if moved:
            os.chdir(shared.cwd)
        run = run_log(path, out, rcfg=shared.rcfg, ocfg=shared.ocfg, model=shared.model,
                      tables=shared.tables, read=shared.read, method=shared.method,
                      tables_path=shared.tables_path, force=shared.force,
                      command=shared.command, configs=shared.configs,
                      tables_note=shared.tables_note,
                      per_sample_forces=shared.per_sample_forces, progress=tell,
                      markers_frame=shared.markers_frame,
                      force_residual=shared.force_residual,
                      table_format=shared.table_format)
    except Exception as exc:
        if not catch:
            raise
        return LogResult(path, out, error=_message(exc), messages=tuple(messages),
                         seconds=time.perf_counter() - tic)
    finally:
        if moved:
            os.chdir(here)
    seconds = time.perf_counter() - tic
    return LogResult(path, out, messages=tuple(messages), summary=_headline(run.summary),
                     seconds=seconds,
                     lines=tuple(result_lines(path, out, run, seconds,
                                              shared.model.coord_names)))


def result_lines(path, out, run, seconds: float, coords=None) -> list[str]:
    """Format what ``estimate`` prints for one log.

    A line with the numbers after the start-up skip (which is named), then one line per
    contact: disc, point, |f|, interval.
    """
    s = run.summary
    skip = s.get("startup_skip_s", 1.0)
    line = (f"{path} -> {out}: {s['samples']} samples, marker residual RMS "
            f"{s['marker_residual_rms_after_1s_m'] * 1e3:.3f} mm")
    tau = s.get("errors_vs_truth", {}).get("tau", {}).get(f"rmse_after_{skip:g}s")
    if tau is not None:
        line += f", tau RMSE {tau:.2e} N m"
    line += (f" (both after the first {skip:g} s), {s['contacts']} contact(s), "
             f"{seconds:.2f} s")
    if "registration" in s:
        from softobs.io.registration import describe

        line += f"; {describe(s['registration'])}"
    lines = [line]
    structured = getattr(run.contacts, "structured", None)
    if structured is not None:               # the offline contact estimator's contacts
        for k, c in enumerate(structured.contacts):
            span = f"{c.start:.2f}-{c.end:.2f} s"
            if c.kind != "point":
                lines.append(f"  contact {k + 1}: {c.kind}, peak |tau| {c.peak_tau:.3g} N m, "
                             f"{span}")
                continue
            lines.append(_point_line(k, c, span))
        return lines
    ident = list(run.contacts.identified)
    for k, iv in enumerate(run.contacts.intervals):
        span = f"{iv.start:.2f}-{iv.end:.2f} s"
        if k < len(ident):
            c = ident[k]
            lines.append(_point_line(k, c, span))
        else:
            where = coords[iv.coord] if coords else f"coordinate {iv.coord + 1}"
            lines.append(f"  contact {k + 1}: peak |tau| {iv.peak_tau:.3g} N m at {where}, "
                         f"{span}")
    return lines


def _point_line(k: int, c, span: str) -> str:
    """Format one identified point contact: disc, point, world x, y, z, |f|, interval."""
    x, y, z = (1e3 * float(v) for v in c.point_world)
    return (f"  contact {k + 1}: disc {c.disc}, {c.label} (x, y, z = {x:.1f}, {y:.1f}, "
            f"{z:.1f} mm), |f| {c.magnitude:.3g} N +/- {c.magnitude_std:.2g}, {span}")


_SHARED: list = []     # this worker process's (received, rebuilt) Shared pair


def _in_worker(shared: Shared) -> Shared:
    """Rebuild the shared values' model from its config, once per process.

    An unpickled model's arrays are writeable where the original's are read-only: a
    different type for numba, which would compile its kernels anew in every worker.
    The model built here is the original's twin (same arrays, same flags).
    """
    if _SHARED and _SHARED[0] is shared:
        return _SHARED[1]
    import dataclasses

    from softobs.model.dynamics import Model

    local = dataclasses.replace(shared, model=Model.from_config(shared.rcfg))
    _SHARED[:] = [shared, local]
    _one_thread()
    return local


def _one_thread() -> None:
    """Limit this worker process to one thread (the processes share the cores).

    One thread for the model's row-parallel batches (:mod:`softobs.parallel`) unless
    ``SOFTOBS_NUM_THREADS`` is set (blank counts as unset), and one BLAS thread unless one
    of the BLAS variables (:data:`softobs.BLAS_THREADS`) is set: the ``softobs`` command
    sets those it was not given to 1 before numpy starts, so its forked workers keep its
    BLAS threads; a dask worker started without them would use every core.
    """
    from softobs import BLAS_THREADS
    from softobs.parallel import ENV, threads_set

    if threads_set() is None:               # unless the environment says otherwise
        os.environ[ENV] = "1"
    if any(os.environ.get(name, "").strip() for name in BLAS_THREADS):
        return
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:       # pragma: no cover - a dependency
        return
    threadpool_limits(limits=1)


def _init_worker(shared: Shared) -> None:
    """Pool initializer: keep the run's shared values."""
    _as_worker()
    _in_worker(shared)


def _init_forked(shared: Shared) -> None:
    """Pool initializer of a forked worker: the parent's model and kernels are its own."""
    _as_worker()
    _SHARED[:] = [shared, shared]
    _one_thread()


#: this worker process's state: running a log now, told to stop (its stop signal's)
_WORKER = {"running": False, "stopped": False}


def _as_worker() -> None:
    interrupts.as_worker(lambda: _WORKER["running"],
                         lambda: _WORKER.__setitem__("stopped", True))


def _context():
    """Choose the processes' start method: (multiprocessing context, whether it forks).

    On Linux the workers fork from this process once :func:`softobs.app.warm.warm` has
    loaded its kernels, so they start at once; this process has no threads of its own at
    that point (the pool starts its manager thread after the workers). Elsewhere
    (macOS, where a fork of a process using system libraries is unsafe, and Windows)
    'forkserver' where available, workers forking from a fresh server that has imported
    softobs once, else 'spawn'.
    """
    import multiprocessing
    import sys

    methods = multiprocessing.get_all_start_methods()
    if sys.platform.startswith("linux") and "fork" in methods:
        return multiprocessing.get_context("fork"), True
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["softobs.app.batch"])
        return ctx, False
    return multiprocessing.get_context("spawn"), False


def _pool_one(path: str, out: str) -> LogResult:
    _WORKER["running"] = True       # before the check: a stop between them interrupts
    try:
        if _WORKER["stopped"]:      # the run was interrupted: a log queued here stays undone
            return LogResult(path, out, error="not run: the run was interrupted")
        return run_one(_SHARED[1], path, out)
    except KeyboardInterrupt as exc:
        if isinstance(exc, interrupts.Terminate):   # the log has cleaned up: end the process
            os._exit(128 + int(exc.signum))
        raise
    finally:
        _WORKER["running"] = False


def _remote_one(shared: Shared, path: str, out: str) -> LogResult:
    """:func:`run_one` on a dask worker."""
    return run_one(_in_worker(shared), path, out)


def run_many(shared: Shared, logs: Sequence[str], outs: Sequence[str], *, jobs: int = 1,
             dask: str | None = None, done: Callable[[int, LogResult], None] | None = None,
             progress: Callable[[int, str], None] | None = None) -> list[LogResult]:
    """Run every log; return their results in the order of ``logs``.

    Parameters
    ----------
    shared : Shared
    logs, outs : sequences of str, the same length
        The logs and their results folders.
    jobs : int, optional
        Processes to run them in (1: this process, one after the other; 0: one per core
        this process may use, :func:`softobs.parallel.usable_cores`).
    dask : str, optional
        Address of a dask.distributed scheduler to send the logs to instead.
    done : callable, optional
        ``done(i, result)`` as each log finishes (in the order they finish).
    progress : callable, optional
        ``progress(i, msg)`` with log i's stages, in-process runs only.

    Returns
    -------
    list of LogResult
    """
    n = len(logs)
    results: list = [None] * n

    def finish(i, res):
        results[i] = res
        if done is not None:
            done(i, res)

    if dask:
        _run_dask(shared, logs, outs, dask, finish)
        return results
    if jobs == 0:                       # the cores this process may use, not the machine's
        from softobs.parallel import usable_cores

        jobs = usable_cores()
    jobs = max(1, min(jobs, n))
    if jobs == 1:
        for i, (path, out) in enumerate(zip(logs, outs, strict=True)):
            tell = None if progress is None else (lambda msg, i=i: progress(i, msg))
            finish(i, run_one(shared, path, out, progress=tell, catch=n > 1))
        return results
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx, forked = _context()
    if forked:
        # the kernels load here, once; the forked workers inherit them, and the model
        from softobs.app.warm import load_kernels, warm

        if not load_kernels():         # numba's kernels: load them by a run
            warm(shared)
    init = _init_forked if forked else _init_worker
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=init,
                             initargs=(shared,)) as pool:
        try:
            with interrupts.held_for_children():     # the workers start with them blocked
                futures = {pool.submit(_pool_one, p, o): i
                           for i, (p, o) in enumerate(zip(logs, outs, strict=True))}
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    res = fut.result()
                except Exception as exc:      # the worker died (memory, a signal)
                    res = LogResult(logs[i], outs[i], error=f"worker failed: {_message(exc)}")
                finish(i, res)
        except KeyboardInterrupt:      # Ctrl-C, kill, hang-up (softobs.interrupts)
            _stop_workers(pool)
            raise
    return results


def _stop_workers(pool) -> None:
    """Stop a pool on an interrupt: the running logs stop, no further log starts.

    Each running log gets one stop (the workers ignore the terminal's signals, see
    :func:`softobs.interrupts.as_worker`) and cleans up its staging folder as a run in
    one process does; the waiting logs are cancelled.
    """
    interrupts.stop_workers()
    pool.shutdown(wait=True, cancel_futures=True)


def _run_dask(shared, logs, outs, address, finish) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SoftobsError("--dask needs the dask.distributed package: "
                           "pip install 'softobs[dask]'") from None
    import dataclasses

    shared = dataclasses.replace(shared, cwd=shared.cwd or os.getcwd())
    try:
        client = Client(address, timeout="20s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise SoftobsError(f"--dask {address}: cannot reach the scheduler ({exc})") from None
    with client:
        [handle] = client.scatter([shared], broadcast=True)
        futures = {client.submit(_remote_one, handle, p, o, pure=False): i
                   for i, (p, o) in enumerate(zip(logs, outs, strict=True))}
        for fut in as_completed(futures):
            i = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:      # the worker died or the task was lost
                res = LogResult(logs[i], outs[i], error=f"dask worker failed: "
                                                        f"{_message(exc)}")
            finish(i, res)
