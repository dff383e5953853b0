"""The one exception module of softobs.

Every error a user can cause derives from :class:`SoftobsError`; the command-line
layer (``softobs.cli``) alone turns them into a single ``Error: ...`` line and an
exit status of 1. The numerical core raises them with a message that names the
object, the place and, where there is one, the fix.
"""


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
