"""Readers for the marker logs labs export: OptiTrack Motive CSV, Vicon Nexus CSV and C3D.

:func:`read_any` reads a softobs CSV log (by :func:`softobs.io.logs.read_log`) or a
motion-capture export, and returns the same validated :class:`~softobs.io.logs.Log`:

- ``motive``: an OptiTrack Motive CSV export. Line 1 is ``Format Version,...`` with
  key/value pairs (``Length Units`` gives the unit), then a blank line, the ``Type``,
  ``Name`` and ``ID`` lines (``Parent`` too in some versions), the ``Position`` /
  ``Rotation`` line and the ``Frame,Time (Seconds),X,Y,Z,...`` line; then one line per
  frame. The time is the ``Time (Seconds)`` column.
- ``vicon``: a Vicon Nexus CSV export. Its ``Trajectories`` section (which may follow a
  ``Devices`` or other section) has the frame rate on the next line, the marker labels,
  ``Frame,Sub Frame,X,Y,Z,...``, a units line (``mm``), then one line per frame, up to a
  blank line. The time is ``(Frame - 1) / rate``.
- ``c3d``: a C3D file, read with the pure-Python ``c3d`` package. ``POINT:LABELS`` (and
  ``LABELS2``...) name the points, ``POINT:UNITS`` gives the unit (``mm`` when absent,
  as the C3D standard says), ``POINT:RATE`` the frame rate; the time is
  ``(frame - 1) / rate`` with the file's frame numbers (the first is the header's first
  frame). A point whose residual is negative is missing at that frame.

A blank cell (or ``NaN``) is a missing sample; a marker with any coordinate missing is
missing as a whole. Positions are converted to m (``marker_unit`` overrides the unit
the file declares). Exports carry no pressure: it comes from a separate softobs pressure
file (``time,pressure``), interpolated onto the marker times and never extrapolated
unless ``hold_pressure``, exactly as :func:`softobs.io.logs.read_log` does.

The robot's marker names are matched to the export's labels by a marker map,
``{markers: {m1: "Robot:Marker1", ...}}`` in a YAML file or a dict, and otherwise
case-insensitively, first against the whole label and then against the label without
its ``Subject:`` prefix.

Every failure is one :class:`~softobs.errors.DataError` naming the file, the line (or
frame, or key), what was expected and the fix.

The package holds one module per format (:mod:`~softobs.io.readers.motive`,
:mod:`~softobs.io.readers.vicon`, :mod:`~softobs.io.readers.c3d`; softobs logs are read by
:func:`softobs.io.logs.read_log`), the format detection
(:mod:`~softobs.io.readers.detect`), the marker map (:mod:`~softobs.io.readers.markermap`),
the shared parts (:mod:`~softobs.io.readers.common`) and :func:`read_any`
(:mod:`~softobs.io.readers.read`).
"""

from softobs.io.readers.detect import FORMATS, detect_format
from softobs.io.readers.markermap import load_marker_map
from softobs.io.readers.read import check_inputs, input_files, read_any

__all__ = ["FORMATS", "check_inputs", "detect_format", "input_files", "load_marker_map",
           "read_any"]
