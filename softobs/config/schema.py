r"""Validation toolkit for the YAML files of softobs: parse once, at the edge, with key paths.

Every YAML file softobs reads (robot, observer, scenario) goes through this module. The
text is parsed once; every value is then read through a :class:`Section`, a mapping that
knows its file and its key path. Any problem raises :class:`~softobs.errors.ConfigError`
with one message format::

    <file>: <key.path>: <what is wrong>

    robot.yaml: robot.discs[2].radius: expected a positive number, got -0.01
    robot.yaml: robot.disc_shap: unknown key; did you mean 'disc_shape'?

and, for text that is not valid YAML::

    <file>: line L, column C: YAML syntax error: <problem>

``<file>`` is the path exactly as the caller gave it, or ``<string>`` for a text. List
indices in key paths are 0-based: ``robot.discs[0]`` is the first entry of ``discs``.

The YAML dialect is PyYAML's safe YAML 1.1 with three changes: numbers such as ``1e-10``
or ``2E3`` (YAML 1.2 style, without a dot or an exponent sign) are floats, not strings;
a key repeated in one mapping is an error (PyYAML silently keeps the last one); and a
scalar that cannot be constructed (``2001-02-30``) is reported with its line and column.

API
---
``parse_document(text, source='<string>') -> Section``
    Parse a text whose top level must be a mapping.
``load_document(path) -> (text, Section)``
    Read a file (missing, unreadable, not UTF-8 -> error naming the file) and parse it.
``parse_yaml(text, source)``, ``read_text(path)``
    The two halves of the above, for callers that need them separately.
``Loc(source, path)``
    A place in a file: ``.key(k)``, ``.index(i)`` give deeper places, ``.error(msg)``
    builds the :class:`ConfigError`.
``Section(data, loc)``
    A mapping and its place. ``check_keys(allowed)`` rejects unknown keys (with a
    did-you-mean); typed reads take the key and a default (:data:`REQUIRED` = the key
    must be present): ``get``, ``get_float``, ``get_int``, ``get_str``, ``get_bool``,
    ``get_floats`` (fixed-length list), ``get_broadcast`` (a number or a list of length
    k), ``get_list`` (items with their places), ``get_section`` (nested mapping).
``to_float``, ``to_int``, ``to_str``, ``to_bool``, ``to_floats``, ``to_broadcast``,
``to_list``, ``to_section``
    The same conversions for a bare value and its :class:`Loc` (list items, etc.).
``describe(value)``
    A short, bounded description of a value for messages (``-0.01``, ``'abc'``,
    ``a list of length 3``, ``null``).

Numbers: ``int`` and ``float`` are accepted wherever a number is expected, ``bool`` never
(``true`` is not 1); every number must be finite. Integers must be YAML integers
(``2.0`` is not an integer). A ``null`` value is an error unless the reader says
``nullable=True``; a ``null`` section (``contact:`` with nothing under it) is an empty one.

Examples
--------
>>> root = parse_document("robot:\n  radius: -0.01\n", "robot.yaml")
>>> robot = root.get_section("robot", required=True)
>>> robot.get_float("radius", positive=True)
Traceback (most recent call last):
...
softobs.errors.ConfigError: robot.yaml: robot.radius: expected a positive number, got -0.01
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import yaml

from softobs import limits
from softobs.errors import ConfigError, LimitError, device_message, file_message

__all__ = [
    "REQUIRED",
    "Loc",
    "Section",
    "describe",
    "key_text",
    "load_document",
    "parse_document",
    "parse_yaml",
    "read_text",
    "to_bool",
    "to_broadcast",
    "to_float",
    "to_floats",
    "to_int",
    "to_list",
    "to_section",
    "to_str",
]


class _Required:
    """Type of :data:`REQUIRED` (a singleton with a readable repr)."""

    def __repr__(self) -> str:
        """Return the file, key path and keys."""
        return "REQUIRED"


#: Default meaning "this key must be present".
REQUIRED: Any = _Required()

_MAX_SHOWN = 40  # characters of a string shown in a message


# ---------------------------------------------------------------------------------------
# Places and messages
# ---------------------------------------------------------------------------------------


def _error(message: str) -> ConfigError:
    """Return a ConfigError whose message is printable as UTF-8 (lone surrogates escaped)."""
    return ConfigError(message.encode("utf-8", "backslashreplace").decode("utf-8"))


def key_text(key: Any) -> str:
    """Render a mapping key for a key path.

    Parameters
    ----------
    key : object
        A YAML mapping key (usually a string; YAML also allows numbers, null, ...).

    Returns
    -------
    str
        The key as it would be written in YAML, shortened if very long.
    """
    if isinstance(key, str):
        text = key if key.isprintable() else repr(key)
        return text if len(text) <= _MAX_SHOWN else text[: _MAX_SHOWN - 3] + "..."
    return describe(key)


def describe(value: Any) -> str:
    """Describe a value briefly for an error message.

    The description is bounded in length whatever the value (huge strings, deep or
    recursive lists, integers with thousands of digits).

    Parameters
    ----------
    value : object
        Any value produced by the YAML loader.

    Returns
    -------
    str
        ``null``, ``true``, ``-0.01``, ``'abc'``, ``a list of length 3``, ``a mapping``...
    """
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        if value.bit_length() > 64:
            return f"an integer of about {int(value.bit_length() * math.log10(2))} digits"
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        if len(value) > _MAX_SHOWN:
            return repr(value[: _MAX_SHOWN - 3] + "...")
        return repr(value)
    if isinstance(value, list):
        return f"a list of length {len(value)}"
    if isinstance(value, dict):
        return "a mapping"
    return f"a value of type {type(value).__name__}"


@dataclass(frozen=True)
class Loc:
    """A place in a YAML file: the file and a key path.

    Parameters
    ----------
    source : str
        The file as the caller named it, or ``'<string>'``.
    path : str
        Key path such as ``robot.discs[2].radius``; empty for the whole document.
    """

    source: str
    path: str = ""

    def key(self, key: Any) -> Loc:
        """Return the place of ``key`` inside this mapping."""
        text = key_text(key)
        return Loc(self.source, f"{self.path}.{text}" if self.path else text)

    def index(self, i: int) -> Loc:
        """Return the place of item ``i`` (0-based) of this list."""
        return Loc(self.source, f"{self.path}[{i}]")

    def error(self, message: str) -> ConfigError:
        """Build (not raise) the error ``<source>: <path>: <message>``.

        Parameters
        ----------
        message : str
            What is wrong, e.g. ``expected a positive number, got -0.01``.

        Returns
        -------
        ConfigError
            To be raised by the caller: ``raise loc.error(...)``.
        """
        where = f"{self.source}: {self.path}" if self.path else self.source
        return _error(f"{where}: {message}")


# ---------------------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------------------

_FLOAT_12 = re.compile(
    r"""^(?:[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+
        |[-+]?\.[0-9][0-9_]*[eE][-+]?[0-9]+)$""",
    re.X,
)
_MERGE_TAG = "tag:yaml.org,2002:merge"


class _Loader(yaml.SafeLoader):
    """Safe loader: YAML 1.2 exponent floats, duplicate keys rejected, marked errors."""

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep=deep)
        except (ValueError, OverflowError, TypeError) as exc:
            raise yaml.constructor.ConstructorError(
                None, None, f"cannot interpret {node.value!r}: {exc}"
                if isinstance(node, yaml.ScalarNode) else f"invalid value: {exc}",
                node.start_mark,
            ) from exc

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: set[Any] = set()
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG or not isinstance(key_node, yaml.ScalarNode):
                    continue
                key = self.construct_object(key_node)
                try:
                    duplicate = key in seen
                except TypeError:  # unhashable: the base class reports it
                    continue
                if duplicate:
                    raise yaml.constructor.ConstructorError(
                        "while constructing a mapping", node.start_mark,
                        f"duplicate key {key_text(key)!r}", key_node.start_mark,
                    )
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))


def _line_col(text: str, position: int) -> tuple[int, int]:
    """1-based line and column of a character offset."""
    line = text.count("\n", 0, position) + 1
    column = position - (text.rfind("\n", 0, position) + 1) + 1
    return line, column


def _children(node: yaml.Node) -> list:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def check_expansion(root: yaml.Node, source: str) -> int:
    """Count the nodes of a composed YAML document with its aliases expanded.

    An alias refers to a node without copying it, so a few lines can describe a
    document of billions of nodes (a "billion laughs" bomb) that any code walking the
    loaded value expands. The count is done on the node graph, iteratively, shared
    nodes counted once per use, and stops at the limit (``SOFTOBS_MAX_YAML_NODES``).

    Parameters
    ----------
    root : yaml.Node
        The composed document.
    source : str
        Name of the file for messages.

    Returns
    -------
    int
        The expanded node count (at most the limit).

    Raises
    ------
    LimitError
        When the expanded document has more nodes than the limit.
    """
    cap = limits.value("yaml_nodes")
    size: dict[int, int] = {}
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    active: set[int] = set()           # nodes whose children are being counted
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            active.discard(key)
            size[key] = 1 + sum(size[id(c)] for c in _children(node))
            if size[key] > cap:
                raise LimitError(limits.message("yaml_nodes", f"{source}: YAML aliases"))
            continue
        if key in size:
            continue
        active.add(key)
        stack.append((node, True))
        for c in _children(node):
            if id(c) in active:
                line = c.start_mark.line + 1 if c.start_mark else "?"
                raise _error(f"{source}: line {line}: YAML syntax error: an alias refers to "
                             "a node that contains it (a recursive structure)")
            if id(c) not in size:
                stack.append((c, False))
    return size[id(root)]


def check_yaml_text(text: str, source: str) -> None:
    """Refuse a YAML text too large, or whose aliases expand too far, before loading it.

    YAML syntax errors propagate as ``yaml.YAMLError`` (for a caller with its own
    messages); see :func:`check_expansion`.

    Parameters
    ----------
    text : str
        The YAML text.
    source : str
        Name of the file for messages.
    """
    if len(text) > limits.value("config_bytes"):
        raise LimitError(limits.message("config_bytes", f"{source}: the YAML text",
                                        len(text)))
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
    finally:
        loader.dispose()
    if node is not None:
        check_expansion(node, source)


def parse_yaml(text: str, source: str = "<string>") -> Any:
    """Parse YAML text, turning every failure into a :class:`ConfigError`.

    Parameters
    ----------
    text : str
        The YAML text.
    source : str
        Name of the file for messages (``'<string>'`` for a text).

    Returns
    -------
    object
        The document (``None`` for an empty document).

    Raises
    ------
    ConfigError
        ``<source>: line L, column C: YAML syntax error: <problem>`` (1-based line and
        column of the problem).
    """
    if len(text) > limits.value("config_bytes"):
        raise LimitError(limits.message("config_bytes", f"{source}: the YAML text",
                                        len(text)))
    try:
        loader = _Loader(text)  # a SafeLoader
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            check_expansion(node, source)
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        problem = exc.problem or exc.context or "invalid YAML"
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise _error(f"{source}: {where}YAML syntax error: {problem}") from None
    except yaml.reader.ReaderError as exc:
        line, column = _line_col(text, exc.position)
        char = exc.character if isinstance(exc.character, int) else ord(exc.character[:1] or "?")
        raise _error(
            f"{source}: line {line}, column {column}: YAML syntax error: "
            f"unacceptable character #x{char:04x}: {exc.reason}"
        ) from None
    except yaml.YAMLError as exc:
        raise _error(f"{source}: YAML syntax error: {exc}") from None
    except RecursionError:
        raise _error(f"{source}: YAML syntax error: nesting too deep") from None
    except (ValueError, TypeError, OverflowError) as exc:  # a backstop
        raise _error(f"{source}: YAML syntax error: {exc}") from None


def read_text(path: str | PathLike[str]) -> str:
    """Read a UTF-8 text file, exactly (line endings kept).

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    str
        Its text.

    Raises
    ------
    ConfigError
        ``<path>: file not found ...``, ``<path>: is a folder, not a file ...``,
        ``<path>: cannot read the file: ...``, ``<path>: is a device ...`` or
        ``<path>: line L: not valid UTF-8 text``.
    """
    name = str(path)
    cap = int(limits.value("config_bytes"))
    try:
        if Path(path).is_char_device() or Path(path).is_block_device():
            raise _error(device_message(name))
        with open(path, "rb") as fh:
            data = fh.read(cap + 1)
        if len(data) > cap:
            raise LimitError(limits.message("config_bytes", f"{name}: the file"))
    except OSError as exc:                  # the readers' messages (softobs.errors)
        raise _error(file_message(name, exc)) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise _error(
            f"{name}: line {line}: not valid UTF-8 text (byte {exc.start})"
        ) from None


def parse_document(text: str, source: str = "<string>") -> Section:
    """Parse a YAML text whose top level must be a mapping.

    Parameters
    ----------
    text : str
        The YAML text.
    source : str
        Name of the file for messages.

    Returns
    -------
    Section
        The top-level mapping, with an empty key path.

    Raises
    ------
    ConfigError
        On a syntax error, an empty document or a top level that is not a mapping.
    """
    data = parse_yaml(text, source)
    if data is None:
        raise _error(f"{source}: the file is empty (or only comments); expected a mapping")
    if not isinstance(data, dict):
        raise _error(f"{source}: expected a mapping at the top level, got {describe(data)}")
    return Section(data, Loc(source))


def load_document(path: str | PathLike[str]) -> tuple[str, Section]:
    """Read and parse a YAML file whose top level must be a mapping.

    Parameters
    ----------
    path : str or path-like
        The file; messages name it as given.

    Returns
    -------
    text : str
        The exact text read.
    section : Section
        The top-level mapping.
    """
    text = read_text(path)
    return text, parse_document(text, str(path))


# ---------------------------------------------------------------------------------------
# Conversions of bare values
# ---------------------------------------------------------------------------------------


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def to_float(
    value: Any,
    loc: Loc,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    nullable: bool = False,
) -> float | None:
    """Convert a YAML value to a finite float.

    Parameters
    ----------
    value : object
        The value (``int`` or ``float``; ``bool`` is rejected).
    loc : Loc
        Its place, for messages.
    positive, nonnegative : bool
        Require ``> 0`` or ``>= 0``.
    nullable : bool
        Accept ``null`` (returned as ``None``).

    Returns
    -------
    float or None
    """
    if value is None and nullable:
        return None
    what = "a positive number" if positive else "a non-negative number" if nonnegative else (
        "a number")
    if nullable:
        what += " or null"
    if not _is_number(value):
        raise loc.error(f"expected {what}, got {describe(value)}")
    try:
        x = float(value)
    except OverflowError:
        raise loc.error(f"expected {what}, got {describe(value)} (too large)") from None
    if not math.isfinite(x):
        raise loc.error(f"expected a finite number, got {describe(value)}")
    if (positive and not x > 0.0) or (nonnegative and not x >= 0.0):
        raise loc.error(f"expected {what}, got {describe(value)}")
    return x


def to_int(value: Any, loc: Loc, *, minimum: int | None = None) -> int:
    """Convert a YAML value to an integer (``bool`` and ``2.0`` are rejected).

    Parameters
    ----------
    value : object
        The value.
    loc : Loc
        Its place.
    minimum : int, optional
        Smallest allowed value.

    Returns
    -------
    int
    """
    what = "an integer" if minimum is None else f"an integer >= {minimum}"
    if not isinstance(value, int) or isinstance(value, bool):
        raise loc.error(f"expected {what}, got {describe(value)}")
    if minimum is not None and value < minimum:
        raise loc.error(f"expected {what}, got {describe(value)}")
    return value


def to_str(
    value: Any, loc: Loc, *, choices: Iterable[str] | None = None, nonempty: bool = False
) -> str:
    """Convert a YAML value to a string, optionally one of fixed choices.

    Parameters
    ----------
    value : object
        The value.
    loc : Loc
        Its place.
    choices : iterable of str, optional
        The allowed values (case-sensitive); the message lists them and suggests the
        closest one.
    nonempty : bool
        Reject ``''`` (and strings of blanks).

    Returns
    -------
    str
    """
    if choices is not None:
        options = list(choices)
        if isinstance(value, str) and value in options:
            return value
        hint = ""
        if isinstance(value, str):
            close = difflib.get_close_matches(value[:100], options, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise loc.error(f"expected one of {', '.join(options)}, got {describe(value)}{hint}")
    if not isinstance(value, str):
        raise loc.error(f"expected a string, got {describe(value)}")
    if nonempty and not value.strip():
        raise loc.error("expected a non-empty string")
    return value


def to_bool(value: Any, loc: Loc) -> bool:
    """Convert a YAML value to a boolean (only ``true``/``false``, not 0/1)."""
    if not isinstance(value, bool):
        raise loc.error(f"expected true or false, got {describe(value)}")
    return value


def to_list(value: Any, loc: Loc, *, nullable: bool = False) -> list[tuple[Any, Loc]]:
    """Check that a value is a list; return its items with their places.

    Parameters
    ----------
    value : object
        The value.
    loc : Loc
        Its place.
    nullable : bool
        Accept ``null`` as an empty list.

    Returns
    -------
    list of (object, Loc)
    """
    if value is None and nullable:
        return []
    if not isinstance(value, list):
        raise loc.error(f"expected a list, got {describe(value)}")
    return [(item, loc.index(i)) for i, item in enumerate(value)]


def _count(n: int) -> str:
    return "1 number" if n == 1 else f"{n} numbers"


def to_floats(
    value: Any,
    loc: Loc,
    length: int | None = None,
    *,
    positive: bool = False,
    nonnegative: bool = False,
) -> tuple[float, ...]:
    """Convert a YAML list of numbers to a tuple of floats.

    Parameters
    ----------
    value : object
        The value.
    loc : Loc
        Its place; items are reported as ``path[i]``.
    length : int, optional
        Required length.
    positive, nonnegative : bool
        Checks applied to every item.

    Returns
    -------
    tuple of float
    """
    what = "a list of numbers" if length is None else f"a list of {_count(length)}"
    if not isinstance(value, list):
        raise loc.error(f"expected {what}, got {describe(value)}")
    if length is not None and len(value) != length:
        raise loc.error(f"expected {what}, got {describe(value)}")
    return tuple(
        to_float(item, loc.index(i), positive=positive, nonnegative=nonnegative)
        for i, item in enumerate(value)
    )


def to_broadcast(
    value: Any,
    loc: Loc,
    length: int,
    *,
    positive: bool = False,
    nonnegative: bool = False,
) -> tuple[float, ...]:
    """Convert a number or a list of ``length`` numbers to ``length`` floats.

    Parameters
    ----------
    value : object
        A number (repeated ``length`` times) or a list of ``length`` numbers.
    loc : Loc
        Its place.
    length : int
        Number of values wanted.
    positive, nonnegative : bool
        Checks applied to every value.

    Returns
    -------
    tuple of float
    """
    if isinstance(value, list):
        if len(value) != length:
            raise loc.error(
                f"expected a number or a list of {_count(length)}, got {describe(value)}"
            )
        return to_floats(value, loc, length, positive=positive, nonnegative=nonnegative)
    if not _is_number(value):
        raise loc.error(f"expected a number or a list of {_count(length)}, got {describe(value)}")
    x = to_float(value, loc, positive=positive, nonnegative=nonnegative)
    return (x,) * length


def to_section(value: Any, loc: Loc, *, nullable: bool = True) -> Section:
    """Wrap a mapping value in a :class:`Section` (``null`` -> empty, by default)."""
    if value is None and nullable:
        return Section({}, loc)
    return Section(value, loc)


# ---------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------


class Section:
    """A YAML mapping together with its place, for typed reads with precise messages.

    Parameters
    ----------
    data : dict
        The mapping (anything else raises ``expected a mapping``).
    loc : Loc
        Its place.

    Notes
    -----
    Each ``get_*`` reader takes the key and a default. With ``default=REQUIRED`` a
    missing key raises ``<path>.<key>: required key is missing``; otherwise a missing key
    returns the default as is (it is not validated). A key that is present is always
    validated, including a ``null`` value (an error unless ``nullable=True``).
    """

    def __init__(self, data: Any, loc: Loc) -> None:
        if not isinstance(data, dict):
            raise loc.error(f"expected a mapping, got {describe(data)}")
        self.data: dict[Any, Any] = data
        self.loc = loc

    def __repr__(self) -> str:
        """Return the file, key path and keys."""
        return f"Section({self.loc.source!r}, {self.loc.path!r}, keys={list(self.data)!r})"

    def __contains__(self, key: object) -> bool:
        """Tell whether ``key`` is present."""
        return key in self.data

    def __iter__(self) -> Iterator[Any]:
        """Iterate over the keys."""
        return iter(self.data)

    def at(self, key: Any) -> Loc:
        """Return the place of ``key`` in this mapping (present or not)."""
        return self.loc.key(key)

    def check_keys(self, allowed: Iterable[str]) -> None:
        """Reject keys that are not in ``allowed``.

        Parameters
        ----------
        allowed : iterable of str
            The keys this mapping may have.

        Raises
        ------
        ConfigError
            ``<path>.<key>: unknown key; did you mean '<close>'?`` (a key differing only in
            case, else the closest by :func:`difflib.get_close_matches`) or, with nothing close,
            ``<path>.<key>: unknown key; allowed keys: a, b, c``. The first unknown key
            (in file order) is reported.
        """
        options = list(allowed)
        for key in self.data:
            if isinstance(key, str) and key in options:
                continue
            text = key_text(key)[:100]
            close = [o for o in options if o.lower() == text.lower()]
            close = close or difflib.get_close_matches(text, options, n=1)
            if close:
                hint = f"did you mean {close[0]!r}?"
            elif options:
                hint = "allowed keys: " + ", ".join(options)
            else:
                hint = "this mapping takes no keys"
            raise self.at(key).error(f"unknown key; {hint}")

    def get(self, key: str, default: Any = REQUIRED) -> Any:
        """Return the raw value of ``key``, or ``default`` if absent.

        Raises
        ------
        ConfigError
            If the key is absent and ``default`` is :data:`REQUIRED`.
        """
        if key in self.data:
            return self.data[key]
        if default is REQUIRED:
            raise self.at(key).error("required key is missing")
        return default

    def get_float(
        self,
        key: str,
        default: Any = REQUIRED,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        nullable: bool = False,
    ) -> Any:
        """Read a finite number (see :func:`to_float`)."""
        if key not in self.data:
            return self.get(key, default)
        return to_float(
            self.data[key], self.at(key), positive=positive, nonnegative=nonnegative,
            nullable=nullable,
        )

    def get_int(self, key: str, default: Any = REQUIRED, *, minimum: int | None = None) -> Any:
        """Read an integer (see :func:`to_int`)."""
        if key not in self.data:
            return self.get(key, default)
        return to_int(self.data[key], self.at(key), minimum=minimum)

    def get_str(
        self,
        key: str,
        default: Any = REQUIRED,
        *,
        choices: Iterable[str] | None = None,
        nonempty: bool = False,
    ) -> Any:
        """Read a string, optionally one of ``choices`` (see :func:`to_str`)."""
        if key not in self.data:
            return self.get(key, default)
        return to_str(self.data[key], self.at(key), choices=choices, nonempty=nonempty)

    def get_bool(self, key: str, default: Any = REQUIRED) -> Any:
        """Read ``true`` or ``false``."""
        if key not in self.data:
            return self.get(key, default)
        return to_bool(self.data[key], self.at(key))

    def get_floats(
        self,
        key: str,
        length: int | None = None,
        default: Any = REQUIRED,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        nullable: bool = False,
    ) -> Any:
        """Read a list of numbers, of a fixed ``length`` if given (see :func:`to_floats`).

        With ``nullable=True`` a ``null`` value returns ``None``.
        """
        if key not in self.data:
            return self.get(key, default)
        value = self.data[key]
        if value is None and nullable:
            return None
        return to_floats(value, self.at(key), length, positive=positive, nonnegative=nonnegative)

    def get_broadcast(
        self,
        key: str,
        length: int,
        default: Any = REQUIRED,
        *,
        positive: bool = False,
        nonnegative: bool = False,
    ) -> Any:
        """Read a number or a list of ``length`` numbers as ``length`` floats.

        A missing key with a numeric default gives that default repeated ``length`` times.
        """
        if key not in self.data:
            value = self.get(key, default)
            return (float(value),) * length if _is_number(value) else value
        return to_broadcast(
            self.data[key], self.at(key), length, positive=positive, nonnegative=nonnegative
        )

    def get_list(self, key: str, default: Any = REQUIRED) -> Any:
        """Read a list; return its items with their places (``null`` -> empty list)."""
        if key not in self.data:
            return self.get(key, default)
        return to_list(self.data[key], self.at(key), nullable=True)

    def get_section(self, key: str, *, required: bool = False) -> Section:
        """Read a nested mapping.

        Parameters
        ----------
        key : str
            The key.
        required : bool
            If true a missing key is an error; otherwise it gives an empty section.
            A ``null`` value is an empty section either way.

        Returns
        -------
        Section
        """
        if key not in self.data:
            if required:
                raise self.at(key).error("required key is missing")
            return Section({}, self.at(key))
        return to_section(self.data[key], self.at(key))
