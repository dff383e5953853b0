"""Paper-style figures of softobs (Figs. 2-6 of Bui & Schultz and the report's extras).

Every function takes plain arrays (SI units unless the argument name says otherwise),
draws one figure with matplotlib's Agg canvas (no display, no pyplot, so the caller's
backend is never changed) and saves it to every path given: ``.png`` at :data:`DPI`,
``.pdf`` as vectors. Figure sizes are fixed by :func:`figure_size` (no tight bounding
box), so a PNG's pixel size is known in advance: ``round(inches * DPI)``.

Conventions shared by the time plots:

- the estimate is a solid coloured line, the truth a dashed black line;
- the background is shaded by the active subsystem, light (lowest operating pressure)
  to dark (highest), the legend naming each subsystem's operating pressure;
- detected contact intervals are red hatched spans;
- one legend for the whole figure, above the panels, so it never hides data.

Functions
---------
``plot_states``       (wrapped by ``plot_angles``, ``plot_momenta``, ``plot_torques``)
``plot_markers``      Fig. 6: measured vs reconstructed marker coordinates
``plot_timeline``     pressure and active subsystem over time
``plot_residuals``    marker residuals per marker, missing-marker gaps shaded
``plot_errors``       |error| against the truth per quantity, log scale
``plot_pose3d``       3-D poses of the robot at a few times
``animate_poses``     GIF of the pose over time (needs Pillow)
``plot_poses``        Fig. 2: rest pose and the pose at every operating point
"""

from __future__ import annotations

import importlib.util
import io
import math
import os
import warnings
from collections.abc import Sequence

import numpy as np

from softobs.series import value_runs
from softobs.units import PSI

__all__ = [
    "DPI",
    "PAGE_WIDTH",
    "animate_poses",
    "figure_size",
    "grid_shape",
    "new_figure",
    "pillow_available",
    "plot_angles",
    "plot_errors",
    "plot_markers",
    "plot_momenta",
    "plot_pose3d",
    "plot_poses",
    "plot_residuals",
    "plot_states",
    "plot_timeline",
    "plot_torques",
    "save_figure",
]

#: Resolution of every PNG, dots per inch.
DPI = 150
#: Width of the time-series figures, inches (a two-column page).
PAGE_WIDTH = 7.0
#: Resolution and size of the animation frames.
GIF_DPI = 72
GIF_SIZE = (4.0, 4.0)
_RC = {
    "font.size": 8.0,
    "axes.titlesize": 8.5,
    "axes.labelsize": 8.0,
    "xtick.labelsize": 7.5,
    "ytick.labelsize": 7.5,
    "legend.fontsize": 7.5,
    "lines.linewidth": 1.1,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "pdf.fonttype": 42,
    "svg.hashsalt": "softobs",
}

_EST = "tab:blue"
_TRUE = "black"
_CONTACT = "tab:red"

_PANEL_H = 1.6  # inches per row of time-series panels
_HEAD_H = 0.8  # inches for the legend and the x label


# --------------------------------------------------------------------------- layout
def grid_shape(n_panels: int) -> tuple[int, int]:
    """Rows and columns of a grid of ``n_panels`` time-series panels.

    Up to 4 panels: 2 columns (1 for a single panel); more: 3 columns.
    """
    n = max(int(n_panels), 1)
    cols = 1 if n == 1 else 2 if n <= 4 else 3
    return math.ceil(n / cols), cols


def figure_size(name: str, n_panels: int = 4) -> tuple[float, float]:
    """Size in inches (width, height) of the figure ``name`` with ``n_panels`` panels.

    ``name`` is one of ``'states'`` (Figs. 3-5, one panel per coordinate), ``'markers'``
    (Fig. 6, one row per marker), ``'timeline'``, ``'residuals'`` (one row per marker),
    ``'errors'`` (one panel per quantity), ``'pose3d'``, ``'poses'`` (Fig. 2), ``'forces'``
    (one row per contact). The PNG is
    ``round(width * DPI)`` by ``round(height * DPI)`` pixels.
    """
    n = max(int(n_panels), 1)
    if name == "states":
        rows, _ = grid_shape(n)
        return PAGE_WIDTH, round(rows * _PANEL_H + _HEAD_H, 2)
    if name == "markers":
        return PAGE_WIDTH, round(n * 1.4 + _HEAD_H, 2)
    if name == "timeline":
        return PAGE_WIDTH, 3.6
    if name == "residuals":
        return PAGE_WIDTH, round(n * 0.6 + _HEAD_H + 0.2, 2)
    if name == "errors":
        rows, _ = grid_shape(n)
        return PAGE_WIDTH, round(rows * 1.8 + _HEAD_H, 2)
    if name in ("pose3d", "poses"):
        return PAGE_WIDTH, 5.0
    if name == "forces":
        return PAGE_WIDTH, round(n * 1.6 + _HEAD_H, 2)
    raise ValueError(f"figure_size: unknown figure {name!r}")


def pillow_available() -> bool:
    """Whether Pillow is importable (needed only for the GIF animation)."""
    return importlib.util.find_spec("PIL") is not None


def new_figure(size: tuple[float, float], *, layout: str | None = "constrained"):
    """Create a matplotlib Figure on an Agg canvas (no pyplot, no display).

    Parameters
    ----------
    size : (float, float)
        Width and height, inches.
    layout : str or None, optional
        The figure's layout engine (``'constrained'``, ``'tight'`` or None).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=DPI, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, paths: Sequence[str | os.PathLike[str]] | str | os.PathLike[str], *,
                dpi: float = DPI) -> None:
    """Save a figure to every path (format from the extension), atomically and reproducibly.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    paths : path or sequence of paths
        ``.png``, ``.pdf`` or ``.svg`` files; each is written whole or not at all.
    dpi : float, optional
        Resolution, dots per inch.
    """
    from softobs.atomic import atomic_write_bytes

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    for path in paths:
        path = os.fspath(path)
        ext = os.path.splitext(path)[1].lower().lstrip(".") or "png"
        meta = {"pdf": {"CreationDate": None, "Producer": None, "Creator": "softobs"},
                "png": {"Software": "softobs"}}.get(ext, {})
        buf = io.BytesIO()
        fig.savefig(buf, dpi=dpi, format=ext, metadata=meta)
        atomic_write_bytes(path, buf.getvalue())



def _rc():
    import matplotlib

    return matplotlib.rc_context(_RC)


# --------------------------------------------------------------------------- shading
def _subsystem_colors(n_sub: int) -> list[tuple[float, float, float]]:
    """Greys from light (subsystem 1) to dark (subsystem n_sub)."""
    n = max(int(n_sub), 1)
    levels = np.linspace(0.96, 0.80, n) if n > 1 else np.array([0.92])
    return [(float(g), float(g), float(g)) for g in levels]


def _shade_subsystems(ax, time, subsystem, n_sub) -> None:
    if subsystem is None:
        return
    colors = _subsystem_colors(n_sub)
    t = np.asarray(time, dtype=float)
    for a, b, j in value_runs(np.asarray(subsystem, dtype=int)):
        t1 = t[b] if b < t.size else t[-1]
        if 1 <= j <= len(colors):
            ax.axvspan(t[a], t1, color=colors[j - 1], lw=0, zorder=0)


def _shade_contacts(ax, contacts) -> None:
    for start, end in contacts or ():
        ax.axvspan(start, end, facecolor=(1, 0, 0, 0.05), edgecolor=(0.84, 0.15, 0.16, 0.35),
                   hatch="//", lw=0, zorder=0.5)


def _legend_handles(*, truth: bool, n_sub: int, op_psi, contacts: bool, est_label="estimate",
                    extra=(), subsystem=None):
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    h = [Line2D([], [], color=_EST, label=est_label)]
    if truth:
        h.append(Line2D([], [], color=_TRUE, ls="--", label="truth"))
    h.extend(extra)
    present = None if subsystem is None else set(np.unique(np.asarray(subsystem, dtype=int)))
    if n_sub and subsystem is not None:
        for j, c in enumerate(_subsystem_colors(n_sub)):
            if present is not None and j + 1 not in present:
                continue
            p = f" ({op_psi[j]:g} psi)" if op_psi is not None and j < len(op_psi) else ""
            h.append(Patch(facecolor=c, edgecolor="0.6", lw=0.5, label=f"subsystem {j + 1}{p}"))
    if contacts:
        h.append(Patch(facecolor=(1, 0, 0, 0.05), edgecolor=(0.84, 0.15, 0.16, 0.6),
                       hatch="//", lw=0.5, label="detected contact"))
    return h


def _figure_legend(fig, handles) -> None:
    """One legend for the figure, below the panels (never over the data)."""
    ncol = min(len(handles), 4)
    fig.legend(handles=handles, loc="outside lower center", ncols=ncol, frameon=False,
               handlelength=1.8, columnspacing=1.5)


def _op_psi(op_psi):
    return None if op_psi is None else [float(x) for x in op_psi]


# --------------------------------------------------------------------------- Figs. 3-5
def plot_states(time, est, true, coords, paths, *, symbol: str, unit: str, subsystem=None,
                n_sub: int = 0, op_psi=None, contacts=None, title: str = "") -> None:
    """Estimated vs true trajectories, one panel per coordinate (Figs. 3, 4, 5).

    Parameters
    ----------
    time : (T,) s
    est : (T, k) estimates of the k coordinates in `coords`
    true : (T, k) or None, the truth (dashed); None draws the estimate only
    coords : k coordinate names (panel titles)
    paths : output files (.png, .pdf)
    symbol : quantity symbol for the y labels, e.g. ``'q'``
    unit : its unit, e.g. ``'rad'``
    subsystem : (T,) 1-based active subsystem (background shading) or None
    n_sub : number of subsystems; op_psi : their operating pressures, psi
    contacts : list of (start, end) s, shaded
    title : figure title
    """
    time = np.asarray(time, dtype=float)
    est = np.asarray(est, dtype=float).reshape(time.size, -1)
    k = est.shape[1]
    rows, cols = grid_shape(k)
    with _rc():
        fig = new_figure(figure_size("states", k))
        axes = fig.subplots(rows, cols, sharex=True, squeeze=False)
        for i in range(rows * cols):
            ax = axes.flat[i]
            if i >= k:
                ax.set_visible(False)
                continue
            _shade_subsystems(ax, time, subsystem, n_sub)
            _shade_contacts(ax, contacts)
            if true is not None:
                ax.plot(time, np.asarray(true)[:, i], color=_TRUE, ls="--", lw=1.0, zorder=3)
            ax.plot(time, est[:, i], color=_EST, zorder=2)
            ax.set_title(f"{coords[i]}", loc="left", pad=2)
            ax.set_ylabel(f"{symbol} [{unit}]")
            ax.set_xlim(time[0], time[-1])
            if i >= k - cols:
                ax.set_xlabel("time [s]")
                ax.tick_params(labelbottom=True)
        _figure_legend(fig, _legend_handles(truth=true is not None, n_sub=n_sub,
                                            op_psi=_op_psi(op_psi), contacts=bool(contacts),
                                            subsystem=subsystem))
        if title:
            fig.suptitle(title, x=0.01, ha="left", fontsize=9)
        save_figure(fig, paths)


def plot_angles(time, q, q_true, coords, paths, **kw) -> None:
    """Fig. 3: estimated vs true angles q [rad]; see :func:`plot_states`."""
    plot_states(time, q, q_true, coords, paths, symbol="q", unit="rad", **kw)


def plot_momenta(time, p, p_true, coords, paths, **kw) -> None:
    """Fig. 4: estimated vs true generalized momenta p [kg m^2/s]."""
    plot_states(time, p, p_true, coords, paths, symbol="p", unit="kg m²/s", **kw)


def plot_torques(time, tau, tau_true, coords, paths, **kw) -> None:
    """Fig. 5: estimated vs true generalized contact torques tau [N m]."""
    plot_states(time, tau, tau_true, coords, paths, symbol="τ", unit="N m", **kw)


# --------------------------------------------------------------------------- Fig. 6
def plot_markers(time, measured, estimated, names, paths, *, subsystem=None, n_sub: int = 0,
                 op_psi=None, title: str = "") -> None:
    """Fig. 6: measured vs reconstructed marker coordinates, one row per marker.

    Parameters
    ----------
    time : (T,) s
    measured : (T, k, 3) m, NaN where missing; estimated : (T, k, 3) m
    names : k marker names
    """
    from matplotlib.lines import Line2D

    time = np.asarray(time, dtype=float)
    measured = np.asarray(measured, dtype=float)
    estimated = np.asarray(estimated, dtype=float)
    k = measured.shape[1]
    with _rc():
        fig = new_figure(figure_size("markers", k))
        axes = fig.subplots(k, 3, sharex=True, squeeze=False)
        for i in range(k):
            for a, ax_name in enumerate("xyz"):
                ax = axes[i, a]
                _shade_subsystems(ax, time, subsystem, n_sub)
                ax.plot(time, measured[:, i, a], color=_TRUE, lw=0.6, zorder=2)
                ax.plot(time, estimated[:, i, a], color=_EST, lw=1.2, zorder=3)
                ax.set_ylabel(f"{names[i]} {ax_name} [m]")
                ax.set_xlim(time[0], time[-1])
                if i == k - 1:
                    ax.set_xlabel("time [s]")
        handles = _legend_handles(truth=False, n_sub=n_sub, op_psi=_op_psi(op_psi),
                                  contacts=False, est_label="reconstructed (estimate)",
                                  subsystem=subsystem)
        handles.insert(1, Line2D([], [], color=_TRUE, lw=0.6, label="measured"))
        _figure_legend(fig, handles)
        if title:
            fig.suptitle(title, x=0.01, ha="left", fontsize=9)
        save_figure(fig, paths)


# --------------------------------------------------------------------------- timeline
def plot_timeline(time, pressure_psi, subsystem, paths, *, n_sub: int, op_psi=None,
                  contacts=None, true_subsystem=None, unmeasured=None, title: str = "") -> None:
    """Pressure [psi] and the active subsystem over time, contact intervals marked.

    Parameters
    ----------
    time : (T,) s; pressure_psi : (T,) psi; subsystem : (T,) 1-based
    op_psi : operating pressures, psi (dotted lines in the pressure panel)
    contacts : list of (start, end) s
    true_subsystem : (T,) 1-based or None (the truth's subsystem, dashed)
    unmeasured : (T,) bool or None, samples where the markers did not determine q
    """
    from matplotlib.lines import Line2D

    time = np.asarray(time, dtype=float)
    with _rc():
        fig = new_figure(figure_size("timeline"))
        ax1, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=[1.6, 1.0])
        for ax in (ax1, ax2):
            _shade_subsystems(ax, time, subsystem, n_sub)
            _shade_contacts(ax, contacts)
            ax.set_xlim(time[0], time[-1])
        ax1.plot(time, pressure_psi, color=_EST, zorder=3)
        for p in op_psi or ():
            ax1.axhline(p, color="0.45", ls=":", lw=0.8, zorder=1)
        ax1.set_ylabel("pressure [psi]")
        ax2.step(time, subsystem, where="post", color=_EST, zorder=3)
        extra = [Line2D([], [], color="0.45", ls=":", label="operating points")]
        if true_subsystem is not None:
            ax2.step(time, true_subsystem, where="post", color=_TRUE, ls="--", lw=1.0,
                     zorder=4)
            extra.insert(0, Line2D([], [], color=_TRUE, ls="--", label="true subsystem"))
        if unmeasured is not None and np.any(unmeasured):
            um = np.asarray(unmeasured, dtype=bool)
            ax2.plot(time[um], np.full(um.sum(), 0.6), "|", color="tab:orange", ms=5,
                     zorder=4)
            extra.append(Line2D([], [], color="tab:orange", marker="|", ls="none",
                                label="q not measured"))
        ax2.set_ylim(0.4, max(n_sub, 1) + 0.6)
        ax2.set_yticks(range(1, max(n_sub, 1) + 1))
        ax2.set_ylabel("subsystem")
        ax2.set_xlabel("time [s]")
        ax2.grid(axis="y", visible=False)
        handles = _legend_handles(truth=False, n_sub=n_sub, op_psi=_op_psi(op_psi),
                                  contacts=bool(contacts), est_label="pressure; active subsystem",
                                  extra=extra, subsystem=subsystem)
        _figure_legend(fig, handles)
        if title:
            fig.suptitle(title, x=0.01, ha="left", fontsize=9)
        save_figure(fig, paths)


# --------------------------------------------------------------------------- residuals
def plot_residuals(time, err_mm, missing, names, paths, *, title: str = "") -> None:
    """Marker residuals |y - y_est| per marker [mm], missing-marker gaps shaded.

    Parameters
    ----------
    time : (T,) s; err_mm : (T, k) mm (NaN where missing); missing : (T, k) bool
    names : k marker names
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    time = np.asarray(time, dtype=float)
    err_mm = np.asarray(err_mm, dtype=float)
    missing = np.asarray(missing, dtype=bool)
    k = err_mm.shape[1]
    top = np.nanmax(err_mm) if np.isfinite(err_mm).any() else 1.0
    top = float(top) * 1.08 if top > 0 else 1.0
    with _rc():
        fig = new_figure(figure_size("residuals", k))
        axes = fig.subplots(k, 1, sharex=True, sharey=True, squeeze=False)[:, 0]
        for i, ax in enumerate(axes):
            for a, b, v in value_runs(missing[:, i].astype(int)):
                if v:
                    t1 = time[b] if b < time.size else time[-1]
                    ax.axvspan(time[a], t1, color="tab:orange", alpha=0.35, lw=0, zorder=0)
            ax.plot(time, err_mm[:, i], color=_EST, lw=0.9)
            ax.text(0.005, 0.92, names[i], transform=ax.transAxes, ha="left", va="top",
                    fontsize=7.5, bbox={"facecolor": "white", "edgecolor": "none",
                                        "alpha": 0.8, "pad": 1.0})
            ax.set_xlim(time[0], time[-1])
            ax.set_ylim(0, top)
            ax.yaxis.set_major_locator(_max_n_locator(2))
        axes[-1].set_xlabel("time [s]")
        fig.supylabel("marker residual [mm]", fontsize=8)
        _figure_legend(fig, [Line2D([], [], color=_EST, label="|measured - reconstructed|"),
                             Patch(color="tab:orange", alpha=0.35, label="marker missing")])
        if title:
            fig.suptitle(title, x=0.01, ha="left", fontsize=9)
        save_figure(fig, paths)


def _max_n_locator(n):
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(nbins=n, min_n_ticks=2)


# --------------------------------------------------------------------------- errors
def plot_errors(time, errors: dict, units: dict, paths, *, contacts=None, subsystem=None,
                n_sub: int = 0, op_psi=None, title: str = "") -> None:
    """|estimate - truth| over time, one log-scale panel per quantity.

    Parameters
    ----------
    time : (T,) s
    errors : quantity -> (T, n) absolute errors of every coordinate
    units : quantity -> unit label
    Each panel shows the RMS over the coordinates (solid) and the largest coordinate
    error (thin); zero errors are clipped to the panel's floor.
    """
    from matplotlib.lines import Line2D

    time = np.asarray(time, dtype=float)
    keys = list(errors)
    rows, cols = grid_shape(len(keys))
    sym = {"q": "q", "qd": "q\u0307", "p": "p", "tau": "τ"}
    with _rc():
        fig = new_figure(figure_size("errors", len(keys)))
        axes = fig.subplots(rows, cols, sharex=True, squeeze=False)
        for i in range(rows * cols):
            ax = axes.flat[i]
            if i >= len(keys):
                ax.set_visible(False)
                continue
            key = keys[i]
            e = np.abs(np.asarray(errors[key], dtype=float))
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                rms = np.sqrt(np.nanmean(e * e, axis=1))
                mx = np.nanmax(np.where(np.isnan(e), -np.inf, e), axis=1)
            pos = np.concatenate([rms[rms > 0], mx[mx > 0]])
            # the floor: the 1st percentile of the positive errors (a zero or an isolated
            # tiny initial error would otherwise stretch the log axis)
            floor = float(np.percentile(pos, 1.0)) if pos.size else 1e-12
            _shade_subsystems(ax, time, subsystem, n_sub)
            _shade_contacts(ax, contacts)
            ax.semilogy(time, np.maximum(mx, floor), color="tab:orange", lw=0.8)
            ax.semilogy(time, np.maximum(rms, floor), color=_EST)
            ax.set_ylabel(f"|{sym.get(key, key)} error| [{units.get(key, '')}]")
            ax.set_xlim(time[0], time[-1])
            ax.grid(True, which="major", alpha=0.3)
            if i >= len(keys) - cols:
                ax.set_xlabel("time [s]")
                ax.tick_params(labelbottom=True)
        handles = _legend_handles(truth=False, n_sub=n_sub, op_psi=_op_psi(op_psi),
                                  contacts=bool(contacts), est_label="RMS over coordinates",
                                  subsystem=subsystem)
        handles.insert(1, Line2D([], [], color="tab:orange", lw=0.8,
                                 label="largest coordinate"))
        _figure_legend(fig, handles)
        if title:
            fig.suptitle(title, x=0.01, ha="left", fontsize=9)
        save_figure(fig, paths)


# --------------------------------------------------------------------------- 3-D poses
def _pose_geometry(model, q, n_circle: int = 40):
    """Disc circles (N, n_circle, 3), thread polyline (N, 3), markers (m, 3) at q."""
    R, o = model.frames(np.asarray(q, dtype=float))
    th = np.linspace(0.0, 2.0 * np.pi, n_circle)
    circles = []
    for i in range(model.n_discs):
        r = float(model.radius[i])
        c = o[i] + R[i] @ np.array([0.0, r, 0.0])
        circles.append(c + r * (np.cos(th)[:, None] * R[i][:, 0] +
                                np.sin(th)[:, None] * R[i][:, 1]))
    return np.array(circles), np.asarray(o), model.markers(q).reshape(-1, 3)


def _vertical_axis(model) -> str:
    g = np.asarray(getattr(model, "gravity", (0.0, 0.0, -9.81)), dtype=float)
    return "xyz"[int(np.argmax(np.abs(g)))] if np.any(g) else "z"


def _equal_limits(ax, pts: np.ndarray) -> None:
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2 * 1.08, 1e-3)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def _axes3d(fig, model, rect=None):
    ax = fig.add_subplot(111, projection="3d") if rect is None else \
        fig.add_axes(rect, projection="3d")
    vert = _vertical_axis(model)
    ax.view_init(elev=18, azim=-60, vertical_axis=vert)
    for a in "xyz":
        getattr(ax, f"set_{a}label")(f"{a} [m]", labelpad=16 if a == vert else 1)
    ax.tick_params(labelsize=6.5, pad=0)
    return ax


def _draw_pose(ax, model, q, color, label, *, ls="-", measured=None):
    circles, o, mk = _pose_geometry(model, q)
    for i, c in enumerate(circles):
        ax.plot(c[:, 0], c[:, 1], c[:, 2], color=color, lw=1.0, ls=ls,
                label=label if i == 0 else None)
    ax.plot(o[:, 0], o[:, 1], o[:, 2], color=color, lw=1.6, ls=ls)
    ax.plot(mk[:, 0], mk[:, 1], mk[:, 2], "o", color=color, ms=2.5)
    pts = [circles.reshape(-1, 3), o, mk]
    if measured is not None:
        m = np.asarray(measured, dtype=float).reshape(-1, 3)
        ok = np.isfinite(m).all(axis=1)
        if ok.any():
            ax.plot(m[ok, 0], m[ok, 1], m[ok, 2], "x", color=color, ms=4, mew=0.9)
            pts.append(m[ok])
    return np.concatenate(pts)


def plot_pose3d(model, qs, labels, paths, *, kinds=None, measured=None,
                title: str = "", forces=None) -> None:
    """3-D view of the estimated robot pose at a few times, overlaid.

    Each disc is a circle of its radius about its centroid in the disc plane, the thread
    a polyline through the disc origins, the markers (forward kinematics) dots; measured
    markers, when given, crosses. Equal aspect.

    Parameters
    ----------
    model : softobs.model.dynamics.Model
    qs : (P, n) poses; labels : P legend labels
    kinds : P strings, ``'time'`` (sequential colours) or ``'contact'`` (red, dashed)
    measured : (P, m, 3) or None, measured markers at those times (NaN = missing)
    forces : list of (point (3,) m, force (3,) N) arrows in the world frame, drawn at
        the identified contact points (0.05 m per N), or None
    """
    import matplotlib as mpl
    from matplotlib.lines import Line2D

    qs = np.atleast_2d(np.asarray(qs, dtype=float))
    kinds = list(kinds) if kinds is not None else ["time"] * len(qs)
    n_time = sum(k == "time" for k in kinds)
    cmap = mpl.colormaps["viridis"]
    reds = mpl.colormaps["autumn"]
    n_contact = len(qs) - n_time
    with _rc():
        fig = new_figure(figure_size("pose3d"), layout=None)
        ax = _axes3d(fig, model, rect=(0.0, 0.0, 0.6, 0.95))
        pts = []
        it = ic = 0
        for j, q in enumerate(qs):
            if kinds[j] == "contact":
                color = reds(0.6 * ic / max(n_contact - 1, 1))
                ls = "--"
                ic += 1
            else:
                color = cmap(0.85 * it / max(n_time - 1, 1))
                ls = "-"
                it += 1
            meas = None if measured is None else measured[j]
            pts.append(_draw_pose(ax, model, q, color, labels[j], ls=ls, measured=meas))
        for point, force in forces or ():
            point, force = np.asarray(point, float), np.asarray(force, float)
            tip = point + FORCE_ARROW_M_PER_N * force
            ax.quiver(*point, *(tip - point), color="crimson", lw=1.8, arrow_length_ratio=0.25)
            pts.append(np.stack([point, tip]))
        _equal_limits(ax, np.concatenate(pts))
        handles, labs = ax.get_legend_handles_labels()
        if forces:
            handles.append(Line2D([], [], color="crimson", lw=1.8,
                                  label=f"contact force ({FORCE_ARROW_M_PER_N * 1e3:g} mm/N)"))
        handles += [Line2D([], [], color="0.3", marker="o", ls="none", ms=3,
                           label="markers (estimate)")]
        if measured is not None:
            handles.append(Line2D([], [], color="0.3", marker="x", ls="none", ms=4,
                                  label="markers (measured)"))
        fig.legend(handles=handles, loc="center left", bbox_to_anchor=(0.70, 0.5),
                   frameon=False)
        if title:
            fig.suptitle(title, x=0.02, y=0.98, ha="left", fontsize=9)
        save_figure(fig, paths)


def animate_poses(model, time, q, path, *, frames: int = 48, measured=None,
                  title: str = "") -> bool:
    """GIF of the estimated pose over time (at most `frames` <= 60 frames, small dpi).

    Returns False, writing nothing, when Pillow is not importable.

    Parameters
    ----------
    model : softobs.model.dynamics.Model
    time : (T,) s; q : (T, n) estimated poses
    path : the .gif file
    measured : (T, m, 3) or None, measured markers (crosses)
    """
    if not pillow_available():
        return False
    from matplotlib.animation import FuncAnimation, PillowWriter

    time = np.asarray(time, dtype=float)
    q = np.asarray(q, dtype=float)
    nf = int(min(max(frames, 1), 60, len(time)))
    idx = np.unique(np.round(np.linspace(0, len(time) - 1, nf)).astype(int))
    geo = [_pose_geometry(model, q[i], n_circle=20) for i in idx]
    allpts = np.concatenate([np.concatenate([c.reshape(-1, 3), o, m]) for c, o, m in geo])
    with _rc():
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=GIF_SIZE, dpi=GIF_DPI)
        FigureCanvasAgg(fig)
        ax = _axes3d(fig, model)
        _equal_limits(ax, allpts)
        circles, o, mk = geo[0]
        disc_lines = [ax.plot(c[:, 0], c[:, 1], c[:, 2], color=_EST, lw=1.0)[0]
                      for c in circles]
        (thread,) = ax.plot(o[:, 0], o[:, 1], o[:, 2], color=_EST, lw=1.6)
        (dots,) = ax.plot(mk[:, 0], mk[:, 1], mk[:, 2], "o", color=_EST, ms=2.5)
        (meas,) = ax.plot([], [], [], "x", color=_TRUE, ms=3.5)
        label = ax.text2D(0.02, 0.95, "", transform=ax.transAxes, fontsize=8)
        if title:
            fig.suptitle(title, fontsize=8)

        def update(k):
            circles, o, mk = geo[k]
            for line, c in zip(disc_lines, circles, strict=True):
                line.set_data_3d(c[:, 0], c[:, 1], c[:, 2])
            thread.set_data_3d(o[:, 0], o[:, 1], o[:, 2])
            dots.set_data_3d(mk[:, 0], mk[:, 1], mk[:, 2])
            if measured is not None:
                m = np.asarray(measured[idx[k]], dtype=float).reshape(-1, 3)
                m = m[np.isfinite(m).all(axis=1)]
                meas.set_data_3d(m[:, 0], m[:, 1], m[:, 2])
            label.set_text(f"t = {time[idx[k]]:.2f} s")
            return [*disc_lines, thread, dots, meas, label]

        span = float(time[idx[-1]] - time[idx[0]]) if len(idx) > 1 else 1.0
        fps = float(np.clip(len(idx) / max(span, 1e-9), 2.0, 20.0))
        anim = FuncAnimation(fig, update, frames=len(idx), blit=False)
        anim.save(os.fspath(path), writer=PillowWriter(fps=fps), dpi=GIF_DPI)
    return True


# --------------------------------------------------------------------------- Fig. 2
#: length of a force arrow in the pose figure, m per N
FORCE_ARROW_M_PER_N = 0.05


def plot_forces(forces, windows, labels, paths, *, title: str = "") -> None:
    """Contact force against time, one panel per contact: fx, fy, fz and |f| [N].

    forces : list of (m_k, 3) per-sample forces; windows : list of (m_k,) times;
    labels : list of panel titles (disc, point).
    """
    n = len(forces)
    with _rc():
        fig = new_figure(figure_size("forces", n))
        axes = fig.subplots(n, 1, squeeze=False)[:, 0]
        for ax, f, tw, lab in zip(axes, forces, windows, labels, strict=True):
            for i, (name, color) in enumerate(zip(("fx", "fy", "fz"),
                                                  ("tab:blue", "tab:orange", "tab:green"),
                                                  strict=True)):
                ax.plot(tw, f[:, i], color=color, lw=1.0, label=name)
            ax.plot(tw, np.linalg.norm(f, axis=1), color="k", lw=1.2, ls=":", label="|f|")
            ax.set_title(lab, loc="left", fontsize=8)
            ax.set_ylabel("force [N]")
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("time [s]")
        axes[0].legend(loc="upper right", fontsize=7, ncol=4)
        if title:
            fig.suptitle(title, x=0.02, ha="left", fontsize=9)
        save_figure(fig, paths)


def plot_poses(model, tables, path) -> None:
    """Fig. 2: the rest pose and the equilibrium at every operating point, one 3-D view.

    Parameters
    ----------
    model : softobs.model.dynamics.Model
    tables : softobs.model.tables.OperatingTables; ``tables.q`` (K, n) equilibria,
        ``tables.pressures`` (K,) Pa
    path : PNG (or PDF) file, written atomically
    """
    import matplotlib as mpl

    qs = [np.asarray(model.rest, dtype=float)] + [np.asarray(q) for q in tables.q]
    press = np.asarray(tables.pressures, dtype=float) / PSI
    labels = ["rest (0 psi)"] + [f"subsystem {j + 1}: {p:g} psi" for j, p in enumerate(press)]
    cmap = mpl.colormaps["Blues"]
    with _rc():
        fig = new_figure(figure_size("poses"), layout=None)
        ax = _axes3d(fig, model, rect=(0.0, 0.0, 0.62, 0.95))
        pts = []
        for j, q in enumerate(qs):
            color = "0.55" if j == 0 else cmap(0.4 + 0.6 * j / max(len(qs) - 1, 1))
            pts.append(_draw_pose(ax, model, q, color, labels[j], ls=":" if j == 0 else "-"))
        _equal_limits(ax, np.concatenate(pts))
        fig.legend(*ax.get_legend_handles_labels(), loc="center left",
                   bbox_to_anchor=(0.72, 0.5), frameon=False)
        fig.suptitle(f"{getattr(model, 'name', 'robot')}: rest pose and the equilibrium at "
                     "each operating point", x=0.02, y=0.98, ha="left", fontsize=9)
        save_figure(fig, path)
