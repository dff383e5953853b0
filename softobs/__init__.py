"""softobs: states and contact torques of a fabric-reinforced inflatable soft robot.

The disc-thread model (MODEL.md 1-4), operating-point tables for the switched LPV
system (MODEL.md 5) and the switched third-order sliding-mode observer (MODEL.md 6)
of Bui & Schultz, with the fixes softobs documents in ``docs/``.
"""

__version__ = "0.1.0"


def _interrupt_at_start() -> None:
    """In the ``softobs`` command, Ctrl-C before the command runs exits at once, quietly.

    Until a command's own handlers are in place (softobs.interrupts.handled) nothing is
    being written, so a signal during the imports ends the process with ``Aborted!`` and
    128 + its number instead of an import traceback.
    """
    import os
    import sys

    if not sys.argv or os.path.basename(sys.argv[0]) not in ("softobs", "softobs.exe"):
        return
    from softobs.interrupts import exit_at_once

    exit_at_once()


_interrupt_at_start()
