"""Figures of simulation results (matplotlib, Agg backend; runtime side: no CasADi)."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["plot_result", "plot_comparison", "comparison_figure", "figure", "pyplot"]


def pyplot():
    """pyplot on the Agg backend (for multi-panel study figures).

    Returns
    -------
    module
        ``matplotlib.pyplot``, after ``matplotlib.use("Agg")`` (no display needed).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def figure(rows: int, cols: int, figsize, **kw):
    """A Figure on an Agg canvas without pyplot (cheaper to import; nothing global).

    Parameters
    ----------
    rows, cols : int
        The grid of axes.
    figsize : tuple of float
        ``(width, height)`` in inches.
    **kw
        Passed to ``Figure.subplots`` (``sharex=True``...).

    Returns
    -------
    fig : matplotlib.figure.Figure
        The figure (save it with ``fig.savefig``).
    axes : numpy.ndarray
        The axes: a 1-D array of ``rows`` for one column, else ``rows x cols``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False, **kw)[:, 0] if cols == 1 else fig.subplots(rows, cols, **kw)


def plot_result(res, path: str, title: str | None = None) -> str:
    """Motion error, force vs desired force, constraint residual and (VSC) sigma of one run."""
    return plot_comparison([res], path, title=title or f"{res.task}: {res.law} on {res.plant} plant")


_STYLES = ("-", "--", ":", "-.")

#: lines longer than twice this are drawn as their min/max envelope over this many bins
_BINS = 600


def _envelope(t, y):
    """``(t, y)`` reduced to the min and max of each of :data:`_BINS` bins (a chattering band stays a band).

    A 5000-sample line at 110 dpi has several samples per pixel; drawing the envelope looks the
    same and costs a fraction of the time.
    """
    n = len(t)
    if n <= 2 * _BINS:
        return t, y
    edges = np.linspace(0, n, _BINS + 1).astype(int)[:-1]
    lo, hi = np.minimum.reduceat(y, edges), np.maximum.reduceat(y, edges)
    mid = t[np.minimum(edges + (n // _BINS) // 2, n - 1)]
    return np.repeat(mid, 2), np.column_stack([lo, hi]).ravel()


def _labels(res, key: str, n: int):
    items = res.meta.get(key) or []
    return [(items[i]["label"], items[i]["unit"]) if i < len(items) else (str(i), "") for i in range(n)]


#: Shades of the phases of a --start free run (docs/phases.md); HYBRID is left white.
_PHASE_COLORS = {"FREE": "#e8f0ff", "APPROACH": "#d0e0ff", "ENGAGE": "#ffe0c0", "RELEASE": "#e0ffe0",
                 "RETRACT": "#f0e0ff", "DONE": "#eeeeee", "FAULT": "#ffc0c0"}


def _shade_phases(results, ax) -> None:
    """Shade the phases of a run through the phase supervisor (its ``phase`` array) on every axis."""
    from hybridgen.interface import PHASES
    names = {v: n for v, n, _ in PHASES}
    r = results[0]
    ph = r.arrays.get("phase") if hasattr(r, "arrays") else None
    if ph is None or len(ph) != len(r.t) or not np.any(np.asarray(ph) != PHASES[3][0]):
        return
    ph = np.asarray(ph)
    for value, color in ((v, _PHASE_COLORS.get(names[v])) for v in np.unique(ph)):
        if color is None:
            continue
        for key, a in ax.items():
            a.fill_between(r.t, 0, 1, where=ph == value, transform=a.get_xaxis_transform(), color=color,
                           zorder=0, lw=0, label=names[int(value)].lower() if key == "force" else None)


def _mark_flags(results, ax) -> None:
    """Shade the saturated periods on the torque axis and mark the first contact-lost step on every axis."""
    from hybridgen.interface import flag
    multi = len(results) > 1
    for r in results:
        fl = getattr(r, "flags", None)
        if fl is None or not len(fl) or len(fl) != len(r.t):
            continue
        tag = f", {r.law}" if multi else ""
        sat = (np.asarray(fl) & flag("SATURATED")) != 0
        if sat.any():
            ax["torque"].fill_between(r.t, 0, 1, where=sat, transform=ax["torque"].get_xaxis_transform(),
                                      color="0.85", zorder=0, label=f"saturated at u_max{tag}")
        lost = np.flatnonzero(np.asarray(fl) & flag("CONTACT_LOST"))
        if lost.size:
            for key, a in ax.items():
                a.axvline(r.t[lost[0]], color="r", ls=":", lw=1.0,
                          label=f"contact lost (safe output){tag}" if key == "force" else None)


def plot_comparison(results, path: str, title: str = "") -> str:
    """Write :func:`comparison_figure` of ``results`` to the PNG ``path`` (its folder is made).

    Parameters
    ----------
    results : list of SimResult
        The runs, on one task.
    path : str
        The PNG to write.
    title : str
        The figure's title.

    Returns
    -------
    str
        ``path``.
    """
    fig = comparison_figure(results, title)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def comparison_figure(results, title: str = ""):
    """Overlay several :class:`~hybridgen.runtime.SimResult` (e.g. several laws on one plant).

    Panels: the motion error of every task coordinate with its name and unit (translations
    and angles on separate axes), every force component against its desired value, the force
    error ``|lam - lamd|``, the torques of every joint (saturated periods shaded), the switching
    functions (when any law has them) and the constraint residual; a contact loss is a red
    dotted line.  Several runs: one colour per run (law, and plant where they differ), one
    line style per channel; one run: one colour per channel.  The legends stand to the right
    of the axes, clear of the data.

    Parameters
    ----------
    results : list of SimResult
        The runs, on one task.
    title : str
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure; its axes carry the panel's key as their label (``lin``, ``ang``,
        ``force``, ``ferr``, ``torque``, ``sigma``, ``F``).
    """
    r0 = results[0]
    coords = _labels(r0, "coordinates", r0.z1.shape[1])
    lin = [i for i, (_, u) in enumerate(coords) if u == "m"]
    ang = [i for i in range(len(coords)) if i not in lin]
    has_sigma = any(r.sigma.size and np.any(r.sigma) for r in results)
    panels = (["lin"] if lin else []) + (["ang"] if ang else []) + ["force", "ferr", "torque"] + \
        (["sigma"] if has_sigma else []) + ["F"]
    fig, axes = figure(len(panels), 1, (11, 2.1 * len(panels)), sharex=True)
    ax = dict(zip(panels, axes))
    multi = len(results) > 1
    plants = len({x.plant for x in results}) > 1

    def style(run: int, channel: int):
        """(colour, line style): by run when several, by channel when one."""
        if multi:
            return f"C{run % 10}", _STYLES[channel % len(_STYLES)]
        return f"C{channel % 10}", "-"
    for li, r in enumerate(results):
        tag = f"{r.law}" + (f" ({r.plant})" if plants else "")
        e = r.e
        for key, idx in (("lin", lin), ("ang", ang)):
            for c, i in enumerate(idx):
                name, unit = coords[i]
                col, ls = style(li, c)
                ax[key].semilogy(*_envelope(r.t, np.abs(e[:, i]) + 1e-16), ls=ls, color=col, lw=0.9,
                                 label=f"{name} [{unit}], {tag}")
        for i, (name, unit) in enumerate(_labels(r, "constraints", r.lam.shape[1])):
            col, ls = style(li, i)
            ax["force"].plot(*_envelope(r.t, r.lam[:, i]), ls=ls, color=col, lw=0.9,
                             label=f"lam {name} [{unit}], {tag}")
            ax["ferr"].semilogy(*_envelope(r.t, np.abs(r.lam[:, i] - r.lamd[:, i]) + 1e-16), ls=ls, color=col, lw=0.9,
                                label=f"{name} [{unit}], {tag}")
        joints = r.meta.get("joints") or [str(j) for j in range(r.u.shape[1])]
        units = r.meta.get("joint_units") or ["N m"] * r.u.shape[1]
        for j in range(r.u.shape[1]):
            col, ls = style(li, j)
            ax["torque"].plot(*_envelope(r.t, r.u[:, j]), ls=ls, color=col, lw=0.6,
                              label=f"u {joints[j]} [{_effort_unit(units[j])}], {tag}")
        if has_sigma and r.sigma.size and np.any(r.sigma):
            for j in range(r.sigma.shape[1]):
                col, ls = style(li, j)
                ax["sigma"].plot(*_envelope(r.t, r.sigma[:, j]), ls=ls, color=col, lw=0.6,
                                 label=f"sigma{j + 1}, {tag}")
        col = f"C{li % 10}" if multi else "C0"
        ax["F"].semilogy(*_envelope(r.t, np.max(np.abs(r.F), axis=1) + 1e-18), color=col, lw=0.9, label=tag)
    for i, (name, unit) in enumerate(_labels(r0, "constraints", r0.lamd.shape[1])):
        ax["force"].plot(*_envelope(r0.t, r0.lamd[:, i]), "k", ls=(0, (4, 2)), lw=1.2, label=f"lamd {name} [{unit}]")
    _shade_phases(results, ax)
    _mark_flags(results, ax)
    ylabels = {"lin": "|z1 - z1d| (m)", "ang": "|z1 - z1d| (rad, 1)", "force": "force lam (N)",
               "ferr": "|lam - lamd| (N)", "torque": "torque u (N m, N)", "sigma": "sigma (VSC)",
               "F": "|F(q)| (m)"}
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    for key, a in ax.items():
        if a.get_yscale() == "log":  # plain-text decade labels: mathtext tick labels cost most of the drawing
            a.yaxis.set_major_locator(LogLocator(numticks=6))
            a.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.0e}"))
            a.yaxis.set_minor_formatter(NullFormatter())
        a.set_ylabel(ylabels[key], fontsize=8)
        a.grid(True, alpha=0.3)
        handles, labels = a.get_legend_handles_labels()
        if handles:
            a.legend(fontsize=6, ncol=1 + len(handles) // 9, loc="upper left", bbox_to_anchor=(1.005, 1.0),
                     borderaxespad=0.0, frameon=False)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(title)
    fig.subplots_adjust(left=0.08, right=0.72, bottom=0.05, top=0.95, hspace=0.12)
    for key, a in ax.items():
        a.set_label(key)
    return fig


def _effort_unit(joint_unit: str) -> str:
    """The unit of a joint's effort from the unit of its position (rad: N m, m: N)."""
    return "N" if joint_unit == "m" else "N m"
