"""The figures an engineer reads: a force-error panel, one colour per law, legends clear of the data, names and
units on every curve (the simulation plant and MuJoCo alike)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from conftest import ROOT
from hybridgen.runtime import load
from hybridgen.study.plots import comparison_figure


@pytest.fixture(scope="module")
def runs():
    pkg = load(os.path.join(ROOT, "generated", "planar2_wall"))
    return pkg, [pkg.simulate(law, 0.3, plant="standard-mismatch") for law in ("ctc", "vsc")]


def _legend_texts(ax):
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg else []


def test_the_comparison_figure_has_a_force_error_panel_one_colour_per_law_and_legends_beside_the_axes(runs):
    pkg, results = runs
    fig = comparison_figure(results, "t")
    ax = {a.get_label(): a for a in fig.axes if a.get_label()}
    assert {"lin", "force", "ferr", "torque", "F"} <= set(ax)
    # the force-error panel is |lam - lamd| of each run
    for line, r in zip(ax["ferr"].get_lines(), results):
        assert np.allclose(line.get_ydata(), np.abs(r.lam[:, 0] - r.lamd[:, 0]) + 1e-16)
    # one colour per law on every panel (the torque panel: every joint of a law in the law's colour)
    for key in ("lin", "force", "ferr", "torque"):
        colours = {}
        for line in ax[key].get_lines():
            label = line.get_label()
            if label.startswith("lamd"):
                continue
            colours.setdefault(label.rsplit(", ", 1)[-1], set()).add(line.get_color())
        assert set(colours) == {"ctc", "vsc"}, (key, colours)
        assert all(len(c) == 1 for c in colours.values()) and colours["ctc"] != colours["vsc"], (key, colours)
    # legends clear of the data: every legend box starts right of its axes
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for key, a in ax.items():
        leg = a.get_legend()
        assert leg is not None, key
        assert leg.get_window_extent(renderer).x0 >= a.get_window_extent(renderer).x1, key
    # names and units: coordinates, constraints and joints as the package labels them
    coord = pkg.spec["coordinates"][0]
    assert any(f"{coord['label']} [{coord['unit']}]" in t for t in _legend_texts(ax["lin"]))
    assert any(f"u {pkg.spec['joints'][0]} [N m]" in t for t in _legend_texts(ax["torque"]))


def test_mujoco_runs_carry_the_names_and_units_of_the_package():
    pytest.importorskip("mujoco")
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.mujoco.plant import simulate_mujoco
    from hybridgen.symbolic.task import load_task
    pkg = load(os.path.join(ROOT, "generated", "planar2_wall"))
    r = simulate_mujoco(pkg, build_mjcf(load_task("planar2_wall")), "vsc", 0.05)
    assert r.meta["joints"] == pkg.spec["joints"] and r.meta["coordinates"] == pkg.spec["coordinates"]
    names = [c[0] for c in r.columns()]
    assert any(pkg.spec["joints"][0] in n for n in names)
