"""Writes the small motion-capture samples that tests/test_readers.py reads.

    python tests/data/make_samples.py

Every sample holds the same three markers over 12 frames; marker i (1, 2, 3) at frame
k (0-based) is at x = 10 i + k, y = 100 + 10 i, z = 5 + 0.5 k, in mm. The pressure file
covers 0..0.2 s with p = 1 + 10 t psi.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
N = 12


def pos(i: int, k: int) -> tuple[float, float, float]:
    """Marker i (1-based) at frame k (0-based), mm."""
    return (10.0 * i + k, 100.0 + 10.0 * i, 5.0 + 0.5 * k)


def fmt(v: float) -> str:
    return f"{v:.6f}"


def motive() -> None:
    """Motive 2.x CSV (format 1.23): a rigid body, its solved markers, three labelled
    markers and an unlabelled one; Millimeters; M2 occluded at frames 3 and 4."""
    types, names, ids, comps, axes = ["", "Type"], ["", "Name"], ["", "ID"], ["", ""], [
        "Frame", "Time (Seconds)"]

    def add(typ, name, ident, comp_axes):
        for comp, ax in comp_axes:
            types.append(typ)
            names.append(name)
            ids.append(ident)
            comps.append(comp)
            axes.append(ax)

    add("Rigid Body", "Robot", "1", [("Rotation", a) for a in "XYZW"]
        + [("Position", a) for a in "XYZ"] + [("Mean Marker Error", "")])
    for i in (1, 2, 3):
        add("Rigid Body Marker", f"Robot:M{i}", f"1:{i}",
            [("Position", a) for a in "XYZ"] + [("Marker Quality", "")])
    for i in (1, 2, 3):
        add("Marker", f"Robot:M{i}", f"1:{i}", [("Position", a) for a in "XYZ"])
    add("Marker", "Unlabeled 1000", "1000", [("Position", a) for a in "XYZ"])

    lines = [
        "Format Version,1.23,Take Name,softobs sample,Take Notes,,Capture Frame Rate,"
        "120.000000,Export Frame Rate,120.000000,Capture Start Time,2026-01-15 02.03.04.567 PM,"
        f"Total Frames in Take,{N},Total Exported Frames,{N},Rotation Type,Quaternion,"
        "Length Units,Millimeters,Coordinate Space,Global",
        "",
        ",".join(types), ",".join(names), ",".join(ids), ",".join(comps), ",".join(axes),
    ]
    for k in range(N):
        cells = [str(k), fmt(k / 120.0)]
        cells += ["0.000000", "0.000000", "0.000000", "1.000000"]  # rotation
        cells += [fmt(v) for v in pos(2, k)] + ["0.000120"]  # body position, error
        for i in (1, 2, 3):  # the solver's ideal marker positions: 0.25 mm off
            x, y, z = pos(i, k)
            cells += [fmt(x + 0.25), fmt(y), fmt(z), "1.000000"]
        for i in (1, 2, 3):
            cells += ["", "", ""] if (i == 2 and k in (3, 4)) else [fmt(v) for v in pos(i, k)]
        cells += ["250.000000", "1.000000", "2.000000"] if k < 6 else ["", "", ""]
        lines.append(",".join(cells))
    (HERE / "motive_sample.csv").write_text("\n".join(lines) + "\n", newline="\r\n")


def vicon() -> None:
    """Vicon Nexus CSV: Trajectories at 100 Hz, mm; 'Robot:tip' missing at frame 5 and
    'Robot:mid' missing its Z at frame 7."""
    labels = {"Robot:base": 1, "Robot:mid": 2, "Robot:tip": 3}
    lines = ["Trajectories", "100",
             ",," + ",".join(f"{lb},," for lb in labels),
             "Frame,Sub Frame," + ",".join(["X,Y,Z"] * 3),
             ",," + ",".join(["mm"] * 9)]
    for k in range(N):
        frame = k + 1
        cells = [str(frame), "0"]
        for lb, i in labels.items():
            xyz = [f"{v:.5f}" for v in pos(i, k)]
            if lb == "Robot:tip" and frame == 5:
                xyz = ["", "", ""]
            if lb == "Robot:mid" and frame == 7:
                xyz[2] = ""
            cells += xyz
        lines.append(",".join(cells))
    lines.append("")
    (HERE / "vicon_sample.csv").write_text("\n".join(lines) + "\n", newline="\r\n")


def c3d_file(path: Path, units: str = "mm", scale: float = 1.0, rate: float = 100.0,
             gap: bool = True, labels=("Robot:M1", "Robot:M2", "Robot:M3", "Robot:Extra"),
             n: int = N, first_frame: int = 1) -> None:
    """A float C3D written by the c3d package's writer; 'Robot:M1' invalid (residual -1)
    at frame index 6."""
    import c3d

    w = c3d.Writer(point_rate=rate, point_units=units.ljust(4))
    w.set_point_labels(list(labels))
    w.set_start_frame(first_frame)
    for k in range(n):
        pts = np.zeros((len(labels), 5), dtype=np.float32)
        for j in range(len(labels)):
            pts[j, :3] = np.array(pos(min(j + 1, 3), k)) * scale
            pts[j, 3] = 0.5  # residual
        if gap and k == 6:
            pts[0, 3] = -1.0
        w.add_frames([(pts, np.zeros((0, 0)))])
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with open(path, "wb") as fh:
            w.write(fh)


def pressure() -> None:
    t = np.round(np.arange(0.0, 0.2001, 0.01), 10)
    lines = ["time,pressure"] + [f"{ti:.2f},{1.0 + 10.0 * ti:.4f}" for ti in t]
    (HERE / "pressure_sample.csv").write_text("\n".join(lines) + "\n")


def marker_map() -> None:
    (HERE / "vicon_map.yaml").write_text(
        "# softobs marker name: the export's marker label\n"
        "markers:\n"
        "  m1: \"Robot:base\"\n"
        "  m2: \"Robot:mid\"\n"
        "  m3: \"Robot:tip\"\n"
    )


if __name__ == "__main__":
    motive()
    vicon()
    c3d_file(HERE / "c3d_sample.c3d")
    pressure()
    marker_map()
