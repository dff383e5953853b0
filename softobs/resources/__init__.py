"""The files softobs ships: the reference robot, observer configs, scenarios and logs.

They are package data, so that every command finds them from an installed wheel in any
folder. In a source checkout, ``configs/`` and ``data/`` at the top of the repository
are links to ``softobs/resources/configs`` and ``softobs/resources/data``.

API
---
``shipped(kind, name) -> Path``
    One shipped file: ``shipped("configs", "robot.yaml")``,
    ``shipped("scenarios", "contact.yaml")``, ``shipped("data", "contact.csv.gz")``.
``resolve(path) -> Path``
    A user's path, or the shipped file of the same name when ``path`` is one of the
    default paths (``configs/...``, ``data/...``) and the current folder has no such file.
"""

from __future__ import annotations

import importlib.resources
from os import PathLike
from pathlib import Path

__all__ = ["KINDS", "resolve", "shipped"]

#: the kinds of shipped file and their folders inside the package
KINDS = {"configs": "configs", "scenarios": "configs/scenarios", "data": "data"}


def _root() -> Path:
    # a regular (unzipped) install or a source checkout: the package folder is a path
    return Path(str(importlib.resources.files(__name__)))


def shipped(kind: str, name: str) -> Path:
    """Path of one shipped file.

    Parameters
    ----------
    kind : {'configs', 'scenarios', 'data'}
        The folder.
    name : str
        The file name in it, e.g. ``"robot.yaml"``.

    Returns
    -------
    pathlib.Path
        The file's path inside the installed package (it need not exist).
    """
    if kind not in KINDS:
        raise ValueError(f"shipped: kind must be one of {sorted(KINDS)}, got {kind!r}")
    return _root() / KINDS[kind] / name


def resolve(path: str | PathLike[str]) -> Path:
    """Resolve a user's path, falling back to the shipped copy of a default path.

    Parameters
    ----------
    path : str or os.PathLike
        As the user (or a command's default) gave it.

    Returns
    -------
    pathlib.Path
        ``path`` itself when it exists or is not a shipped name (``configs/X``,
        ``configs/scenarios/X``, ``data/X``); otherwise the shipped file of that name.
    """
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    parts = p.parts
    for kind, folder in sorted(KINDS.items(), key=lambda kv: -len(kv[1])):
        prefix = tuple(folder.split("/"))
        if parts[: len(prefix)] == prefix and len(parts) == len(prefix) + 1:
            candidate = shipped(kind, parts[-1])
            if candidate.exists():
                return candidate
    return p
