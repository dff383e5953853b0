"""The marker map: which label of an export (or column prefix of a log) is which marker.

:func:`load_marker_map` reads ``{markers: {m1: "Robot:Marker1", ...}}`` from a YAML file
or a dict; :func:`resolve_markers` matches the robot's markers to an export's labels,
through the map and otherwise case-insensitively by name (with or without the
``Subject:`` prefix).
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Mapping, Sequence

import yaml

from softobs import limits
from softobs.config.schema import check_yaml_text
from softobs.errors import DataError, LimitError
from softobs.io.readers.common import Export, list_items, strip_subject
from softobs.io.text import read_bytes


def load_marker_map(
    marker_map: str | os.PathLike[str] | Mapping[str, object],
    marker_names: Sequence[str] | None = None,
) -> dict[str, str]:
    """Load the marker map: softobs marker name -> the export's marker label.

    Parameters
    ----------
    marker_map : str, os.PathLike or mapping
        A YAML file ``{markers: {m1: "Robot:Marker1", ...}}``, or the same as a dict
        (with or without the ``markers`` level).
    marker_names : sequence of str, optional
        The robot's marker names; an entry for any other name is an error.

    Returns
    -------
    dict of str to str
        Possibly a subset of the robot's markers: the others are matched by name.

    Raises
    ------
    DataError
        Naming the file and the key: an unreadable or malformed file, unknown keys, a
        label that is not a non-empty string, a marker the robot does not have, two
        markers mapped to one label.
    """
    if isinstance(marker_map, Mapping):
        src = "marker_map"
        doc: object = dict(marker_map)
        if isinstance(doc, dict) and set(doc) == {"markers"} and isinstance(
            doc["markers"], Mapping
        ):
            doc = dict(doc["markers"])
        entries = doc
        prefix = ""
    else:
        src = os.fspath(marker_map)
        raw = read_bytes(src, int(limits.value("config_bytes")) + 1)
        if len(raw) > limits.value("config_bytes"):
            raise LimitError(limits.message("config_bytes", f"{src}: the marker map"))
        try:
            text = raw.decode("utf-8-sig")
            check_yaml_text(text, src)            # bounded: no alias bombs
            doc = yaml.safe_load(text)
        except UnicodeDecodeError:
            raise DataError(f"{src}: is not UTF-8 text; save the marker map as UTF-8 YAML"
                            ) from None
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise DataError(
                f"{src}: {where}not valid YAML ({problem}); expected a marker map like "
                "'markers: {m1: \"Robot:Marker1\", m2: \"Robot:Marker2\"}'"
            ) from None
        if not isinstance(doc, dict) or "markers" not in doc:
            raise DataError(
                f"{src}: expected a mapping with the key 'markers' (e.g. 'markers: "
                "{m1: \"Robot:Marker1\"}'), got "
                + (f"the keys {', '.join(map(str, doc))}" if isinstance(doc, dict)
                   else type(doc).__name__)
            )
        extra = [str(k) for k in doc if k != "markers"]
        if extra:
            raise DataError(
                f"{src}: unknown key(s) {', '.join(extra)}; a marker map has only 'markers'. "
                "Remove them"
            )
        entries = doc["markers"]
        prefix = "markers."
        if not isinstance(entries, dict):
            raise DataError(
                f"{src}: markers: expected a mapping of softobs marker names to the "
                f"export's labels (e.g. m1: \"Robot:Marker1\"), got {type(entries).__name__}"
            )
    if not isinstance(entries, dict):
        raise DataError(f"{src}: expected a mapping of marker names to labels")

    names = None if marker_names is None else tuple(marker_names)
    out: dict[str, str] = {}
    for key, label in entries.items():
        where = f"{src}: {prefix}{key}"
        if not isinstance(key, str) or not key.strip():
            raise DataError(f"{where}: marker names must be non-empty strings")
        if not isinstance(label, str) or not label.strip():
            raise DataError(
                f"{where}: expected the export's marker label as a non-empty string, got "
                f"{label!r}; quote it (e.g. {key}: \"Robot:Marker1\")"
            )
        if names is not None and key not in names:
            close = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
            raise DataError(
                f"{where}: the robot has no marker {key!r} (its markers: "
                f"{', '.join(names) or '(none)'})"
                + (f"; did you mean {close[0]!r}?" if close else "")
                + " Fix the name or remove the entry"
            )
        out[key] = label.strip()
    seen: dict[str, str] = {}
    for key, label in out.items():
        if label in seen:
            raise DataError(
                f"{src}: {prefix}{seen[label]} and {prefix}{key} both map to {label!r}; "
                "each marker needs its own label"
            )
        seen[label] = key
    return out


def resolve_markers(
    exp: Export, names: Sequence[str], mapping: Mapping[str, str], map_src: str | None
) -> dict[str, str]:
    """Match the robot's markers to the export's labels.

    Parameters
    ----------
    exp : Export
        The export.
    names : sequence of str
        The robot's marker names.
    mapping : mapping of str to str
        The marker map (possibly partial); the other markers are matched by name,
        case-insensitively, with or without the ``Subject:`` prefix.
    map_src : str or None
        Where the map came from, for messages.

    Returns
    -------
    dict of str to str
        Marker name -> label, one label each.

    Raises
    ------
    DataError
        For a map label the export lacks, a marker matching no label or several, or
        two markers reading one label.
    """
    labels = exp.labels
    found = f"Labels found ({exp.label_place}): {list_items(labels)}"
    out: dict[str, str] = {}
    for m in names:
        if m in mapping:
            want = mapping[m]
            hit = [lb for lb in labels if lb == want] or [
                lb for lb in labels if lb.lower() == want.lower()
            ]
            if len(hit) != 1:
                close = difflib.get_close_matches(want, labels, n=1, cutoff=0.6)
                raise DataError(
                    f"{exp.path}: the marker map {map_src} gives {want!r} for the marker "
                    f"{m!r}, but the {exp.kind} has no such label. {found}."
                    + (f" Did you mean {close[0]!r}?" if close else "")
                    + f" Correct markers.{m} in the map"
                )
            out[m] = hit[0]
            continue
        hit = [lb for lb in labels if lb.lower() == m.lower()] or [
            lb for lb in labels if strip_subject(lb).lower() == m.lower()
        ]
        if len(hit) > 1:
            raise DataError(
                f"{exp.path}: the robot's marker {m!r} matches several labels of the "
                f"{exp.kind}: {list_items(hit)}. Say which with a marker map "
                f"(--marker-map MAP.yaml with 'markers: {{{m}: \"{hit[0]}\"}}')"
            )
        if not hit:
            close = difflib.get_close_matches(
                m.lower(), [strip_subject(lb).lower() for lb in labels], n=1, cutoff=0.6
            )
            raise DataError(
                f"{exp.path}: no label of the {exp.kind} matches the robot's marker {m!r} "
                f"(expected {m!r} or '<Subject>:{m}', any case). {found}."
                + (f" Close: {close[0]!r}." if close else "")
                + " Map the robot's markers to these labels with --marker-map MAP.yaml "
                f"('markers: {{{m}: \"<label>\"}}')"
                + (f", or add {m} to {map_src}" if map_src else "")
            )
        out[m] = hit[0]
    by_label: dict[str, str] = {}
    for m, lb in out.items():
        if lb in by_label:
            raise DataError(
                f"{exp.path}: the robot's markers {by_label[lb]!r} and {m!r} both read the "
                f"label {lb!r}; give each its own label with a marker map"
            )
        by_label[lb] = m
    return out
