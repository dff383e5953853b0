"""Which format a log file is in (:func:`detect_format`), from its name and first bytes."""

from __future__ import annotations

import gzip
import os

from softobs.io.text import read_bytes

#: The values of ``fmt`` (``--format``).
FORMATS = ("auto", "softobs", "motive", "vicon", "c3d")

#: Section titles of a Vicon Nexus CSV export (any of them may come first).
VICON_SECTIONS = ("Devices", "Joints", "Model Outputs", "Segments", "Trajectories")


def section_title(line: str) -> str | None:
    """Return the Vicon section title a line is (``'Trajectories'``...), or None.

    Parameters
    ----------
    line : str
        One line of the file.

    Returns
    -------
    str or None
    """
    cells = [c.strip().strip('"') for c in line.split(",")]
    if cells and cells[0] in VICON_SECTIONS and not any(cells[1:]):
        return cells[0]
    return None


def looks_c3d(head: bytes) -> bool:
    """Tell whether a file's first bytes are a C3D header."""
    # Byte 1 of a C3D file is 0x50 ('P'); byte 0 is the parameter block number (2 as a
    # rule), never a printable character as in a text file.
    return len(head) >= 2 and head[1] == 0x50 and 1 <= head[0] < 0x20


def detect_format(path: str | os.PathLike[str]) -> str:
    """Detect the format of a log file: ``'c3d'``, ``'motive'``, ``'vicon'`` or ``'softobs'``.

    A ``.c3d`` name or a C3D header (byte 1 is 0x50) is C3D; a first line starting with
    ``Format Version`` is a Motive export; a first line that is a Vicon section title
    (``Trajectories``, ``Devices``, ...) is a Vicon Nexus export; anything else is read as
    a softobs CSV log (gzip-compressed or not).

    Raises
    ------
    DataError
        When the file cannot be opened.
    """
    path = os.fspath(path)
    head = read_bytes(path, 4096)
    if path.lower().endswith(".c3d") or looks_c3d(head):
        return "c3d"
    if head[:2] == b"\x1f\x8b":
        try:
            with gzip.open(path, "rb") as fh:
                head = fh.read(4096)
        except (OSError, EOFError):
            return "softobs"  # read_log reports the corrupt gzip
    text = head.decode("utf-8-sig", errors="replace").replace("\r", "\n")
    first = next((ln for ln in text.split("\n") if ln.strip()), "")
    if first.lstrip().startswith("Format Version"):
        return "motive"
    if section_title(first) is not None:
        return "vicon"
    return "softobs"
