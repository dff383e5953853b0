"""Load a process's compiled kernels once, before it forks the workers of ``--jobs``.

The kernels a run calls are compiled ahead of time (:mod:`softobs.compiled`):
:func:`load_kernels` loads their libraries (building any not built yet, once, here
rather than in every worker). Where a library cannot be built (no C compiler), its
numba kernels run instead, each loaded from numba's cache at its first call in a
process (for the first kernel, numba's compiler context too). Workers forked from a
process that has made those first calls inherit the loaded code and start at once.
:func:`warm` makes them: it runs the whole pipeline of
:func:`softobs.app.pipeline.run_log` on a short synthetic log of the robot at rest, in a
temporary folder that it removes. The types of the arrays (float64, C order, read-only
log arrays) are those of every real log, whatever its length or robot, so the kernels
loaded are the ones the real logs call.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from softobs import csvfmt, csvparse
from softobs.app.pipeline import run_log
from softobs.contact import whiten
from softobs.model import kernels
from softobs.observe import measurement, smo_kernels
from softobs.units import PSI

__all__ = ["libraries", "load_kernels", "synthetic_log", "warm"]

#: the synthetic log's length (samples) and rate (Hz): long enough that every step of
#: the pipeline (the observer's start, the contact analysis) runs its kernels
SAMPLES = 480
RATE_HZ = 240.0


def libraries() -> tuple:
    """Return the compiled libraries of the kernels a run calls (:mod:`softobs.compiled`)."""
    return tuple(m.AOT for m in (kernels, csvparse, csvfmt, measurement, smo_kernels, whiten))


def load_kernels() -> bool:
    """Load (or build) every compiled library; whether all of them are there to call."""
    loaded = [lib.functions() is not None for lib in libraries()]   # each, not up to one
    return all(loaded)


def synthetic_log(path, model, tables, samples: int = SAMPLES, seed: int = 0) -> Path:
    """Write a log of the robot at rest at its first operating pressure, with marker noise.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV to write (softobs's own log format, pressure in psi, markers in m,
        ``%.9g`` cells as softobs writes them).
    model : softobs.model.dynamics.Model
    tables : softobs.model.tables.OperatingTables
        Its first operating point's pressure and equilibrium are used.
    samples : int, optional
        Number of samples T, at 240 Hz.
    seed : int, optional
        Seed of the marker noise (0.1 mm, Gaussian).

    Returns
    -------
    pathlib.Path
    """
    rng = np.random.default_rng(seed)
    q = np.repeat(np.asarray(tables.q[0], dtype=float)[None], samples, axis=0)   # (T, n)
    y = model.markers_batch(q) + 1e-4 * rng.standard_normal((samples, len(model.marker_names), 3))
    t = np.arange(samples) / RATE_HZ
    p = np.full(samples, float(tables.pressures[0]) / PSI)
    cols = [t, p] + [y[:, i, a] for i in range(y.shape[1]) for a in range(3)]
    header = ",".join(["time", "pressure"] + [f"{m}_{a}" for m in model.marker_names
                                              for a in "xyz"])
    path = Path(path)
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=header, comments="",
               fmt="%.9g")                      # as softobs writes logs: the usual reader
    return path


def warm(shared) -> bool:
    """Run the pipeline once on a synthetic log, so that this process's kernels are loaded.

    Parameters
    ----------
    shared : softobs.app.batch.Shared
        The run's configs, model, tables and options (its method, output format and
        frame are used; the synthetic log is read with the default options).

    Returns
    -------
    bool
        Whether the run went through (a failure only means slower-starting workers).
    """
    try:
        with tempfile.TemporaryDirectory(prefix="softobs-warm-") as tmp:
            log = synthetic_log(Path(tmp) / "warm.csv", shared.model, shared.tables)
            run_log(str(log), Path(tmp) / "out", rcfg=shared.rcfg, ocfg=shared.ocfg,
                    model=shared.model, tables=shared.tables, method=shared.method,
                    per_sample_forces=shared.per_sample_forces,
                    markers_frame=shared.markers_frame, force_residual=True,
                    table_format=shared.table_format)
    except Exception:        # noqa: BLE001 - best effort (a full disk, a bug): the real
        return False         # logs report any error themselves
    return True
