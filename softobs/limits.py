"""Resource limits: every input's cost is checked before the work starts.

A hostile or mistaken input (a gzip bomb, ``/dev/zero`` as a file, a tiny precompute
step, a scenario lasting a year) must end with one clear error, not with the machine
running out of memory. Each limit has a default that fits a one-hour log with room to
spare and an environment variable that raises it (docs/limits.md)::

    SOFTOBS_MAX_INPUT_MB=4096 softobs estimate huge.csv.gz

Limits are read from the environment at each check (no module state).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from softobs.errors import LimitError

__all__ = ["LIMITS", "Limit", "check", "json_depth", "value"]


_STRINGS = re.compile(r'"(?:[^"\\]|\\.)*"')
_BRACKETS = re.compile(r"[\[\]{}]")


@dataclass(frozen=True)
class Limit:
    """One resource limit.

    Attributes
    ----------
    env : str
        The environment variable that overrides it.
    default : float
        Its value when the variable is not set.
    unit : str
        What it counts (for messages).
    scale : float
        Multiplier from the variable's unit to the counted unit (MiB -> bytes: 2**20).
    what : str
        One line for the documentation.
    """

    env: str
    default: float
    unit: str
    scale: float
    what: str


#: every limit softobs enforces, by short name
LIMITS: dict[str, Limit] = {
    "input_bytes": Limit("SOFTOBS_MAX_INPUT_MB", 1024, "MiB", 2.0 ** 20,
                         "bytes of one input file (log, pressure file, export, results "
                         "CSV), after gzip decompression"),
    "config_bytes": Limit("SOFTOBS_MAX_CONFIG_MB", 16, "MiB", 2.0 ** 20,
                          "bytes of one YAML or JSON file (configs, scenarios, marker maps, "
                          "manifests) or YAML text stored in a tables file"),
    "yaml_nodes": Limit("SOFTOBS_MAX_YAML_NODES", 1_000_000, "nodes", 1.0,
                        "nodes of a YAML document with its aliases expanded"),
    "json_depth": Limit("SOFTOBS_MAX_JSON_DEPTH", 64, "levels", 1.0,
                        "nesting depth of a JSON file (manifest.json, summary.json)"),
    "samples": Limit("SOFTOBS_MAX_SAMPLES", 5_000_000, "samples", 1.0,
                     "samples of a log or a simulated scenario (duration x rate)"),
    "steps": Limit("SOFTOBS_MAX_STEPS", 200_000_000, "steps", 1.0,
                   "observer integration steps of one run (samples x substeps)"),
    "grid": Limit("SOFTOBS_MAX_GRID", 10_000, "steps", 1.0,
                  "continuation steps of precompute (highest pressure / pressure_step)"),
    "table_bytes": Limit("SOFTOBS_MAX_TABLE_MB", 256, "MiB", 2.0 ** 20,
                         "bytes of one array in a tables file, uncompressed"),
}


def value(name: str) -> float:
    """Return the current value of limit `name`, in counted units (bytes, samples, ...).

    Parameters
    ----------
    name : str
        A key of :data:`LIMITS`.

    Returns
    -------
    float
        ``$ENV * scale`` if the variable is set, else ``default * scale``.

    Raises
    ------
    LimitError
        If the variable is set but is not a positive number.
    """
    lim = LIMITS[name]
    text = os.environ.get(lim.env, "").strip()
    if not text:
        return lim.default * lim.scale
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not v > 0 or v == float("inf"):
        raise LimitError(f"environment variable {lim.env}={text!r}: expected a positive "
                         f"number of {lim.unit}")
    return v * lim.scale


def message(name: str, subject: str, amount: float | None = None) -> str:
    """Return the text of a limit error: the subject, the limit, and how to raise it."""
    lim = LIMITS[name]
    cap = value(name) / lim.scale
    size = "" if amount is None else f" ({amount / lim.scale:.6g} {lim.unit})"
    return (f"{subject}{size}: exceeds the limit of {cap:.10g} {lim.unit} on {lim.what}; "
            f"set the environment variable {lim.env} higher to allow it")


def check(name: str, amount: float, subject: str) -> None:
    """Raise :class:`LimitError` if `amount` exceeds limit `name`.

    Parameters
    ----------
    name : str
        A key of :data:`LIMITS`.
    amount : float
        The cost in counted units (bytes, samples, steps ...). NaN counts as over.
    subject : str
        What costs it, for the message (``'log.csv.gz: decompressed text'``).

    Raises
    ------
    LimitError
        ``<subject> (<amount>): exceeds the limit of ...; set ... higher``.
    """
    if not amount <= value(name):
        raise LimitError(message(name, subject, amount))


def json_depth(text: str) -> int:
    """Greatest nesting depth of ``[`` and ``{`` in JSON `text` (strings skipped).

    A linear scan with no recursion, so a hostile file cannot overflow the stack.

    Parameters
    ----------
    text : str
        JSON text.

    Returns
    -------
    int
        0 for a scalar, 1 for a flat object or array, ...
    """
    depth = deepest = 0
    for ch in _BRACKETS.findall(_STRINGS.sub("", text)):
        if ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        else:
            depth -= 1
    return deepest
