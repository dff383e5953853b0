"""The CPUs this process's control groups allow it (Linux): a container's or a job's quota.

:func:`cpu_limit` finds where the control-group hierarchies are mounted
(``/proc/self/mountinfo``) and this process's group in each (``/proc/self/cgroup``), then
reads the CPU limit of that group and of every group above it that the mount shows:
cgroup v2's ``cpu.max`` (``quota period``, or ``max``), cgroup v1's ``cpu.cfs_quota_us``
and ``cpu.cfs_period_us`` (-1: none). The smallest limit holds, as whole CPUs rounded up
(1.5 CPUs: 2). A container with its own cgroup namespace sees its group as the mount's
root; one without sees the host's path, of which the mount shows the part under its
root. Nothing here raises: a file that cannot be read or parsed sets no limit.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator

__all__ = ["GROUPS", "MOUNTINFO", "cpu_limit"]

#: the mounts this process sees, and its control groups
MOUNTINFO = "/proc/self/mountinfo"
GROUPS = "/proc/self/cgroup"
#: the lines of a file read at most (a mount table has one a mount), and a line's bytes
MAX_LINES = 100_000
MAX_LINE_BYTES = 1 << 16
#: the digits of a quota or a period read at most (a 64-bit count of microseconds)
MAX_DIGITS = 19


def cpu_limit(mountinfo: str = MOUNTINFO, groups: str = GROUPS) -> int | None:
    """Return the whole CPUs the control groups allow this process, or None for no limit.

    Parameters
    ----------
    mountinfo : str, optional
        The mount table (the format of ``/proc/self/mountinfo``).
    groups : str, optional
        The process's groups (the format of ``/proc/self/cgroup``).

    Returns
    -------
    int or None
        The smallest limit of the groups from this process's up to the mount's root,
        rounded up to whole CPUs (at least 1); None when none has a limit or nothing can
        be read (not Linux, no control groups).
    """
    member = _memberships(_lines(groups))
    limits: list[int] = []
    for version, root, point in _mounts(_lines(mountinfo)):
        path = member.get(version)
        if path is None:
            continue
        for folder in _folders(point, root, path):
            cpus = _v2_cpus(folder) if version == 2 else _v1_cpus(folder)
            if cpus is not None:
                limits.append(cpus)
    return min(limits) if limits else None


def _lines(path: str) -> Iterator[str]:
    """Yield a file's lines (bytes that are not UTF-8 kept as surrogates); none if unreadable.

    A line at a time, each of at most :data:`MAX_LINE_BYTES`, at most :data:`MAX_LINES` of
    them: the memory used is bounded whatever the file (the reading stops at a longer
    line). Never one large read: one, in the command's start, was seen to raise the whole
    command's peak memory.
    """
    try:
        with open(path, "rb") as fh:
            for _ in range(MAX_LINES):
                line = fh.readline(MAX_LINE_BYTES)
                if not line:
                    return
                if len(line) == MAX_LINE_BYTES and not line.endswith(b"\n"):
                    return                              # longer than any real one
                yield line.decode("utf-8", "surrogateescape").rstrip("\n")
    except (OSError, ValueError):
        return


def _unescape(field: str) -> str:
    r"""Return a mountinfo path with its octal escapes (``\040``: a space) replaced."""
    if "\\" not in field:
        return field
    out, k = [], 0
    while k < len(field):
        code = field[k + 1:k + 4]
        if field[k] == "\\" and len(code) == 3 and all(c in "01234567" for c in code):
            out.append(chr(int(code, 8)))
            k += 4
        else:
            out.append(field[k])
            k += 1
    return "".join(out)


def _mounts(lines: Iterable[str]) -> list[tuple[int, str, str]]:
    """Return the control-group mounts: (version, root, mount point), v1 with ``cpu`` only.

    A line: ``id parent major:minor root point options [optional...] - type source
    super-options``.
    """
    out = []
    for line in lines:
        fields = line.split(" ")
        if "-" not in fields[6:]:
            continue
        dash = fields.index("-", 6)
        if len(fields) < dash + 4:
            continue
        kind, options = fields[dash + 1], fields[dash + 3].split(",")
        if kind == "cgroup2":
            out.append((2, _unescape(fields[3]), _unescape(fields[4])))
        elif kind == "cgroup" and "cpu" in options:
            out.append((1, _unescape(fields[3]), _unescape(fields[4])))
    return out


def _memberships(lines: Iterable[str]) -> dict[int, str]:
    """Return this process's group path in the v2 hierarchy (2) and in v1's ``cpu`` (1).

    A line: ``id:controllers:path``; v2's has id 0 and no controllers.
    """
    out: dict[int, str] = {}
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        ident, controllers, path = parts
        if ident == "0" and controllers == "":
            out[2] = path
        elif "cpu" in controllers.split(","):
            out[1] = path
    return out


def _parts(path: str) -> list[str] | None:
    """Return a group path's names, None for one that leaves its hierarchy (``..``)."""
    names = [p for p in path.split("/") if p and p != "."]
    return None if ".." in names else names


def _folders(point: str, root: str, path: str) -> list[str]:
    """Return the folders of the group ``path`` and of the groups above it the mount shows.

    From the group's own folder up to the mount point (the mount's root group); none when
    the group is not under the mount's root (the mount shows another part of the tree).
    """
    names, top = _parts(path), _parts(root)
    if names is None or top is None or names[:len(top)] != top:
        return []
    below = names[len(top):]
    return [os.path.join(point, *below[:k]) for k in range(len(below), -1, -1)]


def _words(path: str) -> list[str]:
    """Return the whitespace-separated words of a control file, [] if it cannot be read."""
    return [w for line in _lines(path) for w in line.split()]


def _cpus(quota: str, period: str) -> int | None:
    """Return the whole CPUs of a quota and a period in microseconds (rounded up), or None."""
    if not all(w.isascii() and w.isdigit() and len(w) <= MAX_DIGITS for w in (quota, period)):
        return None                          # 'max' (v2), -1 (v1: none), anything else
    q, p = int(quota), int(period)
    if q == 0 or p == 0:
        return None
    return max(-(-q // p), 1)                              # ceil, in integers


def _v2_cpus(folder: str) -> int | None:
    """Return the whole CPUs of a v2 group's ``cpu.max``, or None."""
    words = _words(os.path.join(folder, "cpu.max"))
    return _cpus(*words) if len(words) == 2 else None


def _v1_cpus(folder: str) -> int | None:
    """Return the whole CPUs of a v1 group's ``cpu.cfs_quota_us`` and period, or None."""
    quota = _words(os.path.join(folder, "cpu.cfs_quota_us"))
    period = _words(os.path.join(folder, "cpu.cfs_period_us"))
    return _cpus(quota[0], period[0]) if len(quota) == 1 and len(period) == 1 else None
