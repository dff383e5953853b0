"""A command's start-up: the objects that live until the process ends, out of the collector's way.

The start-up of ``softobs estimate`` (numba's import and its compiler context, the
kernels loaded from the cache, the configs, model and tables) creates some 170,000 Python
objects, nearly all of them kept until the process ends. CPython's cyclic garbage
collector runs every few hundred allocations, and each run of its oldest generation
examines every one of those objects again; during the start-up they find almost nothing
to free (about a thousand objects). :func:`long_lived` turns the collector off while such
objects are made and then moves every object tracked so far into the permanent generation
(:func:`gc.freeze`), which later collections skip. Workers forked by ``--jobs`` inherit
that: their collections do not visit, and so do not copy, the parent's pages (the use of
``gc.freeze`` before a fork that the gc module's documentation describes).

Only the process's owner may do this: the console script (:func:`softobs.cli.run`), not a
library call or a test's ``CliRunner``, whose process goes on after the command.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["long_lived"]


@contextmanager
def long_lived(enabled: bool = True) -> Iterator[None]:
    """Make long-lived objects without collecting garbage, then freeze them.

    Parameters
    ----------
    enabled : bool, optional
        False: nothing changes (the process is not the command's own). Nothing changes
        either when the collector is already off: whoever turned it off decides.

    Examples
    --------
    >>> import gc
    >>> with long_lived(enabled=False):
    ...     gc.isenabled()
    True
    """
    if not enabled or not gc.isenabled():
        yield
        return
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()      # every object tracked so far: the permanent generation
        gc.enable()
