"""The one exception module of softobs.

Every error a user can cause derives from :class:`SoftobsError`; the command-line
layer (``softobs.cli``) alone turns them into a single ``Error: ...`` line and an
exit status of 1. The numerical core raises them with a message that names the
object, the place and, where there is one, the fix; :func:`file_message` is the one
message of each way a file cannot be read (:func:`not_found`: a missing one), for the
readers of logs and of configs alike.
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


def file_message(path, exc: OSError) -> str:
    """Return the message of a file that cannot be read, for the error ``exc``."""
    if isinstance(exc, FileNotFoundError):
        return not_found(path)
    if isinstance(exc, IsADirectoryError):
        return f"{path}: is a folder, not a file; give the file's path"
    return f"{path}: cannot read the file: {exc.strerror or exc}"


def device_message(path) -> str:
    """Return the message of a device given for a file (``/dev/zero``: it may never end)."""
    return f"{path}: is a device, not a file; give a file"
