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

import functools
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
        if isinstance(path, io.BytesIO):          # an in-memory PNG
            fig.savefig(path, dpi=DPI, format="png", metadata={"Software": "softobs"})
            continue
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


#: y limits come from these percentiles of the data after the start-up skip
ROBUST_PERCENTILES = (0.1, 99.9)


def _shade_startup(ax, time, skip) -> None:
    """Mark the start-up transient [t0, t0 + skip] (left out of every headline number)."""
    if not skip:
        return
    t = np.asarray(time, dtype=float)
    ax.axvspan(t[0], min(t[0] + skip, t[-1]), facecolor="none", edgecolor="0.55",
               hatch="..", lw=0, zorder=0.6)


def robust_limits(time, arrays, skip: float, pad: float = 0.08) -> tuple[float, float] | None:
    """Compute y limits from the 0.1-99.9 percentiles of the data after ``skip`` s.

    Parameters
    ----------
    time : (T,) s
    arrays : sequence of (T,) or (T, k) arrays (None entries are ignored)
    skip : s, the start-up transient left out
    pad : fraction of the range added on both sides

    Returns
    -------
    (low, high) or None when there is no finite data after the skip.
    """
    t = np.asarray(time, dtype=float)
    late = t >= t[0] + (skip or 0.0)
    if late.sum() < 2:
        late = np.ones_like(t, dtype=bool)
    vals = [np.asarray(a, dtype=float).reshape(t.size, -1)[late].ravel()
            for a in arrays if a is not None]
    v = np.concatenate(vals) if vals else np.empty(0)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    lo, hi = np.percentile(v, ROBUST_PERCENTILES)
    span = hi - lo
    if not span > 0:
        span = max(abs(hi), 1e-9)
    return float(lo - pad * span), float(hi + pad * span)


def _startup_handle(skip):
    from matplotlib.patches import Patch

    return Patch(facecolor="none", edgecolor="0.55", hatch="..", lw=0.5,
                 label=f"start-up (first {skip:g} s, left out of the numbers)")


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
                n_sub: int = 0, op_psi=None, contacts=None, title: str = "",
                skip: float = 0.0) -> None:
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
    skip : s, the start-up transient: dotted, and left out of the y limits (percentiles
        of the rest, :func:`robust_limits`)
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
            _shade_startup(ax, time, skip)
            tr = None if true is None else np.asarray(true)[:, i]
            if tr is not None:
                ax.plot(time, tr, color=_TRUE, ls="--", lw=1.0, zorder=3)
            ax.plot(time, est[:, i], color=_EST, zorder=2)
            ax.set_title(f"{coords[i]}", pad=3)
            ax.set_ylabel(f"{symbol} [{unit}]")
            ax.set_xlim(time[0], time[-1])
            lim = robust_limits(time, [est[:, i], tr], skip) if skip else None
            if lim is not None:
                if tr is not None:         # the truth after the skip is never clipped
                    late = tr[time >= time[0] + skip]
                    late = late[np.isfinite(late)]
                    if late.size:
                        pad = 0.05 * (lim[1] - lim[0])
                        lim = (min(lim[0], late.min() - pad), max(lim[1], late.max() + pad))
                ax.set_ylim(*lim)
            if i >= k - cols:
                ax.set_xlabel("time [s]")
                ax.tick_params(labelbottom=True)
        _figure_legend(fig, _legend_handles(truth=true is not None, n_sub=n_sub,
                                            op_psi=_op_psi(op_psi), contacts=bool(contacts),
                                            subsystem=subsystem,
                                            extra=[_startup_handle(skip)] if skip else ()))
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
                 op_psi=None, title: str = "", skip: float = 0.0) -> None:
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
                _shade_startup(ax, time, skip)
                ax.plot(time, measured[:, i, a], color=_TRUE, lw=0.6, zorder=2)
                ax.plot(time, estimated[:, i, a], color=_EST, lw=1.2, zorder=3)
                ax.set_ylabel(f"{names[i]} {ax_name} [m]")
                ax.set_xlim(time[0], time[-1])
                lim = robust_limits(time, [measured[:, i, a], estimated[:, i, a]], skip) \
                    if skip else None
                if lim is not None:
                    ax.set_ylim(*lim)
                if i == k - 1:
                    ax.set_xlabel("time [s]")
        handles = _legend_handles(truth=False, n_sub=n_sub, op_psi=_op_psi(op_psi),
                                  contacts=False, est_label="reconstructed (estimate)",
                                  subsystem=subsystem)
        handles.insert(1, Line2D([], [], color=_TRUE, lw=0.6, label="measured"))
        if skip:
            handles.append(_startup_handle(skip))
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
def plot_residuals(time, err_mm, missing, names, paths, *, title: str = "",
                   skip: float = 0.0) -> None:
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
    lim = robust_limits(time, [err_mm], skip) if skip else None
    top = lim[1] if lim is not None else (np.nanmax(err_mm) if np.isfinite(err_mm).any()
                                          else 1.0)
    top = float(top) * 1.08 if top > 0 else 1.0
    with _rc():
        fig = new_figure(figure_size("residuals", k))
        axes = fig.subplots(k, 1, sharex=True, sharey=True, squeeze=False)[:, 0]
        for i, ax in enumerate(axes):
            for a, b, v in value_runs(missing[:, i].astype(int)):
                if v:
                    t1 = time[b] if b < time.size else time[-1]
                    ax.axvspan(time[a], t1, color="tab:orange", alpha=0.35, lw=0, zorder=0)
            _shade_startup(ax, time, skip)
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
                             Patch(color="tab:orange", alpha=0.35, label="marker missing"),
                             *([_startup_handle(skip)] if skip else [])])
        if title:
            fig.suptitle(title, x=0.01, ha="left", fontsize=9)
        save_figure(fig, paths)


def _max_n_locator(n):
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(nbins=n, min_n_ticks=2)


# --------------------------------------------------------------------------- errors
def plot_errors(time, errors: dict, units: dict, paths, *, contacts=None, subsystem=None,
                n_sub: int = 0, op_psi=None, title: str = "", skip: float = 0.0) -> None:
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
            _shade_startup(ax, time, skip)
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
        if skip:
            handles.append(_startup_handle(skip))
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
            ax.set_title(lab, fontsize=8, pad=3)
            ax.set_ylabel("force [N]")
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("time [s]")
        h, lab = axes[0].get_legend_handles_labels()
        fig.legend(h, lab, loc="outside lower center", ncols=4, frameon=False)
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


# --------------------------------------------------------------------------- 2-D views
def view_basis(model, q=None, force=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Choose the unit vectors (h, v, w) of a side view: v up, h horizontal.

    h is the horizontal part of `force` when it has one, else the direction from the
    root to the tip at `q` (else the rest pose), else any horizontal; w = v x h (the
    second, perpendicular, view).
    """
    g = np.asarray(getattr(model, "gravity", (0.0, 0.0, -9.81)), dtype=float)
    v = -g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else np.array([0.0, 0.0, 1.0])

    def horizontal(d):
        d = np.asarray(d, dtype=float)
        d = d - (d @ v) * v
        n = np.linalg.norm(d)
        return d / n if n > 1e-9 else None

    h = None
    if force is not None and np.all(np.isfinite(force)) and np.linalg.norm(force) > 0:
        f = np.asarray(force, dtype=float)
        hf = horizontal(f)
        if hf is not None and np.linalg.norm(f - (f @ v) * v) > 0.2 * np.linalg.norm(f):
            h = hf
    if h is None:
        _, o = model.frames(np.asarray(model.rest if q is None else q, dtype=float))
        h = horizontal(o[-1] - o[0])
    if h is None:
        h = horizontal(np.array([1.0, 0.0, 0.0])) or horizontal(np.array([0.0, 1.0, 0.0]))
    return h, v, np.cross(v, h)


def _draw_side(ax, model, q, h, v, *, color, lw=1.2, ls="-", alpha=1.0, label=None,
               markers=True):
    """Draw the robot at q projected on the plane (h, v); return the 2-D points drawn."""
    circles, o, mk = _pose_geometry(model, q, n_circle=36)
    P = np.stack([h, v])
    for i, c in enumerate(circles):
        xy = c @ P.T
        ax.plot(xy[:, 0], xy[:, 1], color=color, lw=lw * 0.8, ls=ls, alpha=alpha,
                label=label if i == 0 else None)
    oo = o @ P.T
    ax.plot(oo[:, 0], oo[:, 1], color=color, lw=lw * 1.4, ls=ls, alpha=alpha)
    pts = [circles.reshape(-1, 3) @ P.T, oo]
    if markers:
        mm = mk @ P.T
        ax.plot(mm[:, 0], mm[:, 1], "o", color=color, ms=2.2, alpha=alpha)
        pts.append(mm)
    return np.concatenate(pts)


def _arrow(ax, point2, vec2, color="crimson"):
    ax.annotate("", xy=(point2[0] + vec2[0], point2[1] + vec2[1]), xytext=tuple(point2),
                arrowprops={"arrowstyle": "-|>", "color": color, "lw": 1.6,
                            "shrinkA": 0, "shrinkB": 0, "mutation_scale": 9}, zorder=6)
    return np.stack([point2, point2 + vec2])


def _fit_box(ax, pts, margin=0.08):
    pts = np.asarray(pts, dtype=float)
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = max(float(np.max(hi - lo)), 1e-3)
    mid = (lo + hi) / 2
    ext = (hi - lo) / 2 + margin * span
    ax.set_xlim(mid[0] - ext[0], mid[0] + ext[0])
    ax.set_ylim(mid[1] - ext[1], mid[1] + ext[1])
    ax.set_aspect("equal", adjustable="box")


def plot_summary(model, q, t_rep, time, pressure, subsystem, paths, *, n_sub: int,
                 op_psi=None, contacts=(), skip: float = 0.0, pressure_label="pressure [psi]",
                 title: str = "") -> None:
    """Draw the report's first figure: the robot at one moment and the run's timeline.

    Left: the estimated pose at ``t_rep`` seen from the side, each contact's force as an
    arrow to scale (:data:`FORCE_ARROW_M_PER_N`). Right: the pressure, the active
    subsystem and each contact as a bar labelled with its disc and force.

    Parameters
    ----------
    model : softobs.model.dynamics.Model
    q : (n,) the pose drawn; t_rep : its time, s
    time : (T,) s; pressure : (T,) in the unit of `pressure_label`; subsystem : (T,) 1-based
    n_sub : number of subsystems; op_psi : their pressures (dotted), same unit as pressure
    contacts : sequence of dicts with ``start``, ``end`` (s), ``label`` (str), and, for an
        identified contact, ``point`` (3,) m and ``force`` (3,) N in the world frame
    skip : s, the start-up transient (hatched)
    """
    from matplotlib.lines import Line2D

    time = np.asarray(time, dtype=float)
    contacts = list(contacts)
    big = max((c for c in contacts if c.get("force") is not None),
              key=lambda c: float(np.linalg.norm(c["force"])), default=None)
    h, v, _ = view_basis(model, q, None if big is None else big["force"])
    with _rc():
        fig = new_figure((PAGE_WIDTH, 3.4))
        outer = fig.add_gridspec(1, 2, width_ratios=[1.0, 1.9])
        axr = fig.add_subplot(outer[0])
        right = outer[1].subgridspec(3, 1, height_ratios=[1.3, 0.7, 1.0])
        ax1 = fig.add_subplot(right[0])
        ax2 = fig.add_subplot(right[1], sharex=ax1)
        ax3 = fig.add_subplot(right[2], sharex=ax1)
        # the robot
        pts = [_draw_side(axr, model, q, h, v, color=_EST)]
        P = np.stack([h, v])
        for c in contacts:
            if c.get("force") is None or c.get("point") is None:
                continue
            if not (c["start"] <= t_rep <= c["end"]):
                continue
            pts.append(_arrow(axr, np.asarray(c["point"]) @ P.T,
                              FORCE_ARROW_M_PER_N * (np.asarray(c["force"]) @ P.T)))
        _fit_box(axr, np.concatenate(pts))
        axr.set_title(f"pose at t = {t_rep:.2f} s", pad=3)
        axr.set_xlabel("horizontal [m]")
        axr.set_ylabel("up [m]")
        if any(c.get("force") is not None for c in contacts):
            axr.text(0.02, 0.02, f"arrow: force, {FORCE_ARROW_M_PER_N * 1e3:g} mm per N",
                     transform=axr.transAxes, fontsize=6.5, color="crimson")
        # the timeline
        for ax in (ax1, ax2, ax3):
            _shade_subsystems(ax, time, subsystem, n_sub)
            _shade_startup(ax, time, skip)
            ax.axvline(t_rep, color="0.3", lw=0.8, ls="--", zorder=5)
            ax.set_xlim(time[0], time[-1])
        ax1.plot(time, pressure, color=_EST, zorder=3)
        for p in op_psi or ():
            ax1.axhline(p, color="0.45", ls=":", lw=0.8, zorder=1)
        lim = robust_limits(time, [pressure], 0.0)
        if lim is not None:
            ax1.set_ylim(*lim)
        ax1.set_ylabel(pressure_label)
        ax1.tick_params(labelbottom=False)
        ax2.step(time, subsystem, where="post", color=_EST, zorder=3)
        ax2.set_ylim(0.4, max(n_sub, 1) + 0.6)
        ax2.set_yticks(range(1, max(n_sub, 1) + 1))
        ax2.set_ylabel("subsystem")
        ax2.grid(axis="y", visible=False)
        ax2.tick_params(labelbottom=False)
        span = float(time[-1] - time[0]) or 1.0
        for k, c in enumerate(contacts):
            ax3.broken_barh([(c["start"], max(c["end"] - c["start"], span * 0.004))],
                            (k + 0.6, 0.8), facecolors=_CONTACT, alpha=0.85, zorder=3)
            # the label inside a wide bar, else beside it where there is room
            if c["end"] - c["start"] > 0.22 * span:
                x, ha, color = (c["start"] + c["end"]) / 2, "center", "white"
            elif c["end"] < time[-1] - 0.3 * span:
                x, ha, color = c["end"] + 0.01 * span, "left", "black"
            else:
                x, ha, color = c["start"] - 0.01 * span, "right", "black"
            ax3.text(x, k + 1.0, c["label"], ha=ha, va="center", fontsize=7, color=color,
                     zorder=4)
        ax3.set_ylim(0.4, max(len(contacts), 1) + 0.6)
        ax3.set_yticks(range(1, len(contacts) + 1))
        ax3.set_ylabel("contact")
        ax3.grid(axis="y", visible=False)
        if not contacts:
            ax3.text(0.5, 0.5, "no contact detected", transform=ax3.transAxes, ha="center",
                     va="center", fontsize=8, color="0.3")
        ax3.set_xlabel("time [s]")
        handles = [Line2D([], [], color="0.3", lw=0.8, ls="--", label="moment drawn")]
        if skip:
            handles.append(_startup_handle(skip))
        fig.legend(handles=handles, loc="outside lower right", ncols=2, frameon=False)
        if title:
            fig.suptitle(title, x=0.01, ha="left", fontsize=9)
        save_figure(fig, paths)


def plot_deflection(model, q_before, q_contact, paths, *, point=None, force=None,
                    disc: int | None = None, labels=("before the contact", "in contact"),
                    title: str = "") -> None:
    """Close-up of the deflection a contact causes, seen from two sides.

    The pose before the contact is drawn as a grey ghost, the pose in contact in colour,
    the force as an arrow to scale (:data:`FORCE_ARROW_M_PER_N`) at its point. The view
    is cropped to the discs from the one before the contact disc to the tip.

    Parameters
    ----------
    model : softobs.model.dynamics.Model
    q_before, q_contact : (n,) poses
    point, force : (3,) m and (3,) N in the world frame, or None
    disc : 1-based contact disc (the crop), or None for the whole robot
    labels : legend labels of the two poses
    """
    from matplotlib.lines import Line2D

    h, v, w = view_basis(model, q_contact, force)
    first = 0 if disc is None else max(int(disc) - 2, 0)
    d_before = _pose_geometry(model, q_before)[1]
    d_after = _pose_geometry(model, q_contact)[1]
    moved = 1e3 * float(np.linalg.norm(d_after[-1] - d_before[-1]))
    with _rc():
        fig = new_figure((PAGE_WIDTH, 3.6))
        axes = fig.subplots(1, 2)
        for ax, (a, b, name) in zip(axes, ((h, v, "side view (force in the plane)"),
                                           (w, v, "perpendicular view")), strict=True):
            P = np.stack([a, b])
            _draw_side(ax, model, q_before, a, b, color="0.55", ls="--", alpha=0.8,
                       label=labels[0], markers=False)
            _draw_side(ax, model, q_contact, a, b, color=_EST, label=labels[1])
            crop = []
            for q in (q_before, q_contact):
                circles, o, _ = _pose_geometry(model, q)
                crop.append(circles[first:].reshape(-1, 3) @ P.T)
            if point is not None and force is not None:
                p2 = np.asarray(point, dtype=float) @ P.T
                crop.append(_arrow(ax, p2, FORCE_ARROW_M_PER_N *
                                   (np.asarray(force, dtype=float) @ P.T)))
            _fit_box(ax, np.concatenate(crop), margin=0.15)
            ax.set_title(name, pad=3)
            ax.set_xlabel("horizontal [m]")
            ax.set_ylabel("up [m]")
        handles = [Line2D([], [], color="0.55", ls="--", label=labels[0]),
                   Line2D([], [], color=_EST, label=labels[1])]
        if force is not None:
            handles.append(Line2D([], [], color="crimson", lw=1.6, label=(
                f"contact force ({FORCE_ARROW_M_PER_N * 1e3:g} mm per N)")))
        fig.legend(handles=handles, loc="outside lower center", ncols=3, frameon=False)
        fig.suptitle(title or f"deflection under contact: the tip moves {moved:.1f} mm",
                     x=0.01, ha="left", fontsize=9)
        save_figure(fig, paths)


def _rot(axis, angle):
    """Rotation matrix about a unit axis (Rodrigues)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@functools.lru_cache(maxsize=1)
def coordinates_png() -> bytes:
    """Return the PNG bytes of :func:`plot_coordinates` (the same every time: drawn once)."""
    buf = io.BytesIO()
    plot_coordinates([buf])
    return buf.getvalue()


def plot_coordinates(paths, *, angles=(0.9, 0.6, 0.8, -0.5, 0.45)) -> None:
    """Draw a labelled diagram of one thread's five angles (alpha, beta, gamma, psi, phi).

    ``T_i->i+1 = Rz(alpha) Rx(beta) Tz(l) Rz(gamma) Rx(psi) Ry(phi)`` (rotations about the
    moving axes): each angle is drawn as an arc about the axis it turns around, at the
    place where it acts, with disc i (the frame at the thread's attachment O_i) below and
    disc i+1 above.

    Parameters
    ----------
    paths : output files (.png, .pdf)
    angles : (5,) rad, the angles drawn (alpha, beta, gamma, psi, phi)
    """
    al, be, ga, ps, ph = angles
    L, r = 1.0, 0.45
    ex, ey, ez = np.eye(3)
    R1 = _rot(ez, al)                  # after Rz(alpha): x -> n
    R2 = R1 @ _rot(ex, be)             # after Rx(beta) about n
    E = L * (R2 @ ez)                  # Tz(l): the thread's end, O_{i+1}
    R3 = R2 @ _rot(ez, ga)             # Rz(gamma): twist about the thread
    R4 = R3 @ _rot(ex, ps)             # Rx(psi)
    R5 = R4 @ _rot(ey, ph)             # Ry(phi): the frame of disc i+1
    th = np.linspace(0, 2 * np.pi, 60)

    def disc(o, R):
        c = o + R @ np.array([0.0, r, 0.0])
        return c + r * (np.cos(th)[:, None] * R[:, 0] + np.sin(th)[:, None] * R[:, 1])

    def arc(o, u, axis, angle, rad):
        s = np.linspace(0, 1, 20)
        return np.array([o + rad * (_rot(axis, a * angle) @ u) for a in s])

    with _rc():
        fig = new_figure((5.2, 4.4), layout=None)
        ax = fig.add_axes((0.25, 0.12, 0.75, 0.82), projection="3d")
        ax.view_init(elev=16, azim=10)
        ax.set_axis_off()
        for o, R, name in ((np.zeros(3), np.eye(3), "disc i"), (E, R5, "disc i+1")):
            d = disc(o, R)
            ax.plot(*d.T, color="0.35", lw=1.2)
            ax.text(*(d[15] + 0.05 * R[:, 2]), name, fontsize=8, color="0.25")
        ax.plot(*np.stack([np.zeros(3), E]).T, color="tab:blue", lw=2.2)
        ax.text(*(0.55 * E + 0.06 * (R2 @ ex)), "thread i (length l)", fontsize=7.5,
                color="tab:blue")

        def axis_line(o, d, name, color, length=0.35):
            ax.plot(*np.stack([o, o + length * d]).T, color=color, lw=0.9)
            ax.text(*(o + 1.1 * length * d), name, fontsize=7.5, color=color)

        axis_line(np.zeros(3), ex, "x_i", "0.4")
        axis_line(np.zeros(3), ey, "y_i", "0.4")
        axis_line(np.zeros(3), ez, "z_i", "0.4", 0.6)
        axis_line(np.zeros(3), R1 @ ex, "n", "tab:purple", 0.45)
        axis_line(E, R5 @ ez, "z_i+1", "0.4", 0.4)
        spec = [(arc(np.zeros(3), ex, ez, al, 0.3), "α: turns x_i onto n (about z_i)",
                 "tab:purple"),
                (arc(np.zeros(3), ez, R1 @ ex, be, 0.5), "β: tilts the thread (about n)",
                 "tab:red"),
                (arc(0.75 * E, R2 @ ex, R2 @ ez, ga, 0.15), "γ: twist about the thread",
                 "tab:green"),
                (arc(E, R3 @ ez, R3 @ ex, ps, 0.25), "ψ: tilts disc i+1 (about x)",
                 "tab:orange"),
                (arc(E, R4 @ ez, R4 @ ey, ph, 0.32), "φ: tilts disc i+1 (about y)",
                 "tab:brown")]
        for pts, text, color in spec:
            ax.plot(*pts.T, color=color, lw=1.8)
            ax.text(*pts[-1], " " + text.split(":")[0], fontsize=10, color=color)
        allp = np.concatenate([disc(np.zeros(3), np.eye(3)), disc(E, R5), [E]])
        _equal_limits(ax, allp)
        ax.set_box_aspect((1.0, 1.0, 1.0), zoom=1.45)
        from matplotlib.lines import Line2D

        fig.legend(handles=[Line2D([], [], color=c, lw=1.8, label=t) for _, t, c in spec],
                   loc="lower left", fontsize=7, frameon=False)
        fig.suptitle("The five angles of thread i: T = Rz(α) Rx(β) Tz(l) Rz(γ) Rx(ψ) Ry(φ)",
                     x=0.02, ha="left", fontsize=8.5)
        save_figure(fig, paths)
