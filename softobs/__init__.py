"""softobs: states and contact torques of a fabric-reinforced inflatable soft robot.

The disc-thread model (MODEL.md 1-4), operating-point tables for the switched LPV
system (MODEL.md 5) and the switched third-order sliding-mode observer (MODEL.md 6)
of Bui & Schultz, with the fixes softobs documents in ``docs/``.
"""

__version__ = "0.1.0"


#: the thread counts of the BLAS libraries numpy may use, set to 1 for the command
BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """Run BLAS on one thread unless the environment says otherwise.

    Sets each variable of :data:`BLAS_THREADS` that is not set to ``1``; numpy reads them
    when it is imported, so this must come first.
    """
    import os

    for name in BLAS_THREADS:
        os.environ.setdefault(name, "1")


def _command_start() -> None:
    """Settle two things at the start of the ``softobs`` command (not of an import).

    - Ctrl-C before the command runs exits at once, quietly: until a command's own
      handlers are in place (softobs.interrupts.handled) nothing is being written, so a
      signal during the imports ends the process with ``Aborted!`` and 128 + its number
      instead of an import traceback.
    - BLAS runs on one thread unless the environment says otherwise (the variables of
      :data:`BLAS_THREADS`, read when numpy is imported, which is later): softobs's
      matrices are 15 x 15, too small to share, and an idle BLAS thread that spins
      takes the second core from the command (0.2 s of a 2-s run, measured).
    """
    import os
    import sys

    if not sys.argv or os.path.basename(sys.argv[0]) not in ("softobs", "softobs.exe"):
        return
    one_blas_thread()
    from softobs.interrupts import exit_at_once

    exit_at_once()


_command_start()
