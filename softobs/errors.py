"""The one exception module of softobs.

Every error a user can cause derives from :class:`SoftobsError`; the command-line
layer (``softobs.cli``) alone turns them into a single ``Error: ...`` line and an
exit status of 1. The numerical core raises them with a message that names the
object, the place and, where there is one, the fix; :func:`not_found` is the one message
of a missing file.
"""

import os


class SoftobsError(Exception):
    """Base class of every error softobs reports to a user."""


class ConfigError(SoftobsError):
    """A YAML config (robot, observer or scenario) is malformed or invalid."""


class DataError(SoftobsError):
    """An input log, pressure file or tables file is malformed or inconsistent."""


class ComputationError(SoftobsError):
    """A computation failed: an unconverged solve, a singular matrix, a divergence."""


class LimitError(DataError):
    """An input would cost more than a resource limit allows (softobs.limits)."""


def not_found(path) -> str:
    """Return the message of a missing file: where it was looked for, and the fix."""
    return f"{path}: file not found (looked for {os.path.abspath(path)}); check the path"
