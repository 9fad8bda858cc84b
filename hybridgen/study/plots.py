"""Figures of simulation results (matplotlib, Agg backend; runtime side: no CasADi)."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["plot_result", "plot_comparison"]


def _plt():
    """pyplot on the Agg backend (for multi-panel study figures)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _figure(rows: int, cols: int, figsize, **kw):
    """A Figure on an Agg canvas without pyplot (cheaper to import; nothing global)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(rows, cols, squeeze=False, **kw)[:, 0] if cols == 1 else fig.subplots(rows, cols, **kw)


def plot_result(res, path: str, title: str | None = None) -> str:
    """Motion error, force vs desired force, constraint residual and (VSC) sigma of one run."""
    return plot_comparison([res], path, title=title or f"{res.task}: {res.law} on {res.plant} plant")


def plot_comparison(results, path: str, title: str = "") -> str:
    """Overlay several :class:`~hybridgen.runtime.SimResult` (e.g. CTC vs VSC on one plant)."""
    has_sigma = any(r.sigma.size and np.any(r.sigma) for r in results)
    rows = 4 if has_sigma else 3
    fig, ax = _figure(rows, 1, (8, 2.3 * rows), sharex=True)
    for r in results:
        label = f"{r.law} ({r.plant})"
        ax[0].semilogy(r.t, np.linalg.norm(r.e, axis=1) + 1e-16, label=label)
        line, = ax[1].plot(r.t, r.lam[:, 0], label=f"lam {label}")
        ax[2].semilogy(r.t, np.max(np.abs(r.F), axis=1) + 1e-18, label=label)
        if has_sigma and r.sigma.size and np.any(r.sigma):
            for j in range(r.sigma.shape[1]):
                ax[3].plot(r.t, r.sigma[:, j], lw=0.6, color=line.get_color(), ls=("-", "--", ":", "-.")[j % 4],
                           label=f"sigma{j + 1} {r.law}")
    ax[1].plot(results[0].t, results[0].lamd[:, 0], "k--", lw=1, label="lamd")
    ax[0].set_ylabel("|z1 - z1d|")
    ax[1].set_ylabel("force lam[0] (N)")
    ax[2].set_ylabel("|F(q)|")
    if has_sigma:
        ax[3].set_ylabel("sigma (VSC)")
    ax[-1].set_xlabel("t (s)")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].legend(fontsize=7)
    ax[1].legend(fontsize=7)
    fig.suptitle(title)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.07, top=0.94, hspace=0.12)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
