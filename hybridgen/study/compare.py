"""Side-by-side comparison of every law of a package on the same scenarios (numpy + runtime).

:func:`compare` runs each law of each package on each scenario and collects the figures
of merit of :attr:`hybridgen.runtime.package.SimResult.metrics`:

* ``nominal``, ``standard-mismatch`` and ``compliant-friction`` -- the project's plant
  (plant scenarios of :data:`hybridgen.interface.SCENARIOS`; a compliant contact is
  integrated with :data:`SUBSTEPS` RK4 steps per period);
* ``monte-carlo`` -- random plants from the standard uncertainty box
  (:data:`hybridgen.interface.UNCERTAINTY_BOX`): the median of each metric over the
  runs, and the number of failed runs;
* ``mujoco`` -- MuJoCo with compliant frictional contact, when the caller passes the
  MJCF of each task (it is built from the task's robot model, on the symbolic side).

The C cost per call of each law can be passed in (``costs``, ns, measured by the C
timing harness ``bench/harness.py`` of the source checkout), so the table has it beside the metrics.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from hybridgen.runtime import load
from hybridgen.study.plots import figure, plot_comparison
from hybridgen.study.sweep import sweep
from hybridgen.study.verdict import judge

__all__ = ["SCENARIOS", "METRICS", "compare", "Comparison"]

#: Scenarios of a comparison, in table order.
SCENARIOS = ("nominal", "standard-mismatch", "monte-carlo", "compliant-friction", "mujoco")

#: RK4 substeps per control period of the project's plant, per scenario (stiff contacts need more).
SUBSTEPS = {"compliant-friction": 4}

#: Metrics shown in the comparison table: (key, heading, format).
METRICS = (("rms_motion", "rms e (m, rad)", "{:.2e}"), ("peak_motion", "peak e (m, rad)", "{:.2e}"),
           ("settling_motion", "settle (s)", "{:.2f}"), ("rms_force", "rms f (N)", "{:.2e}"),
           ("peak_force", "peak f (N)", "{:.2e}"), ("rms_torque_rate", "du/dt rms (N m/s)", "{:.2e}"),
           ("peak_torque", "peak u (N m)", "{:.1f}"))


@dataclass
class Comparison:
    """Rows of a comparison (one per task, scenario and law) and the runs to plot.

    Attributes
    ----------
    rows : list of dict
        ``task``, ``scenario``, ``law``, ``status`` (PASS, FAIL and the criteria, or where the run
        stopped; verdict failures for Monte-Carlo), ``passed``, ``verdict`` (the verdict line),
        ``completed``, the metrics of :data:`METRICS` and ``cost_ns`` (None when not measured).
    runs : dict
        ``(task, scenario) -> [SimResult, ...]`` of the single-run scenarios.
    """

    rows: list = field(default_factory=list)
    runs: dict = field(default_factory=dict)

    def table(self, markdown: bool = False) -> str:
        """The rows as a text table (or a Markdown table)."""
        heads = ["task", "scenario", "law"] + [h for _, h, _ in METRICS] + ["C (ns)", "verdict"]
        lines = []
        for r in self.rows:
            cells = [r["task"], r["scenario"], r["law"]]
            for key, _, fmt in METRICS:
                v = r.get(key)
                cells.append("-" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v))
            cells.append("-" if r.get("cost_ns") is None else f"{r['cost_ns']:.0f}")
            cells.append(r["status"])
            lines.append(cells)
        if markdown:
            out = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
            out += ["| " + " | ".join(c) + " |" for c in lines]
            return "\n".join(out)
        widths = [max(len(h), *(len(c[k]) for c in lines)) if lines else len(h) for k, h in enumerate(heads)]
        fmt = "  ".join(f"{{:{'<' if k < 3 else '>'}{w}s}}" for k, w in enumerate(widths))
        out = [fmt.format(*heads), "-" * (sum(widths) + 2 * (len(widths) - 1))]
        out += [fmt.format(*c) for c in lines]
        return "\n".join(out)

    @property
    def passed(self) -> bool:
        """True when every row passes its verdict."""
        return all(r.get("passed", True) for r in self.rows)

    def verdict_lines(self) -> list:
        """``task scenario law: PASS`` or ``...: FAIL: <criterion> = <value> > <bound>`` per row."""
        return [f"{r['task']} {r['scenario']} {r['law']}: {r['verdict']}" for r in self.rows]

    def pivot(self, keys=("rms_motion", "rms_force", "rms_torque_rate")) -> str:
        """Compact Markdown table: one row per task and scenario, one column per law, cells ``a / b / c``.

        The cells hold ``keys`` (default RMS motion error, RMS force error, RMS torque
        rate); the best value of the first two keys in a row is in bold.
        """
        laws = list(dict.fromkeys(r["law"] for r in self.rows))
        groups = list(dict.fromkeys((r["task"], r["scenario"]) for r in self.rows))
        out = ["| task | scenario | " + " | ".join(laws) + " |", "|---|---|" + "---|" * len(laws)]
        for task, scenario in groups:
            rows = {r["law"]: r for r in self.rows if r["task"] == task and r["scenario"] == scenario}
            best = {k: self.best(task, scenario, k) for k in keys[:2]}
            cells = []
            for law in laws:
                r = rows.get(law)
                if r is None:
                    cells.append("")
                    continue
                parts = []
                for k in keys:
                    v = r.get(k)
                    s = "-" if v is None or not np.isfinite(v) else f"{v:.1e}"
                    parts.append(f"**{s}**" if best.get(k) == law else s)
                cells.append(" / ".join(parts) + ("" if r["status"] in ("PASS", "0 failed") else f" ({r['status']})"))
            out.append(f"| {task} | {scenario} | " + " | ".join(cells) + " |")
        return "\n".join(out)

    def best(self, task: str, scenario: str, key: str) -> str:
        """The law with the smallest ``key`` on a task and scenario (among runs that completed)."""
        rows = [r for r in self.rows if r["task"] == task and r["scenario"] == scenario
                and r.get("completed", r["status"] in ("ok", "0 failed")) and r.get(key) is not None
                and not math.isnan(r[key])]
        return min(rows, key=lambda r: r[key])["law"] if rows else ""

    def plot(self, folder: str) -> list:
        """One overlay figure per task and single-run scenario, and one summary figure per task.

        Returns the paths written.
        """
        os.makedirs(folder, exist_ok=True)
        paths = []
        for (task, scenario), runs in self.runs.items():
            path = os.path.join(folder, f"{task}_{scenario}_laws.png")
            paths.append(plot_comparison(runs, path, title=f"{task}: every law on the {scenario} plant"))
        for task in dict.fromkeys(r["task"] for r in self.rows):
            paths.append(self._summary(task, os.path.join(folder, f"{task}_laws_summary.png")))
        return paths

    def _summary(self, task: str, path: str) -> str:
        rows = [r for r in self.rows if r["task"] == task]
        laws = list(dict.fromkeys(r["law"] for r in rows))
        scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
        fig, ax = figure(1, 3, (13, 3.6))
        width = 0.8 / max(len(laws), 1)
        for k, (key, label) in enumerate((("rms_motion", "RMS motion error after 1 s (m, rad)"),
                                          ("rms_force", "RMS force error after 1 s (N)"),
                                          ("rms_torque_rate", "RMS torque rate (N m/s)"))):
            for j, law in enumerate(laws):
                vals = []
                for s in scenarios:
                    r = next((r for r in rows if r["law"] == law and r["scenario"] == s), None)
                    v = r.get(key) if r else None
                    vals.append(v if v is not None and np.isfinite(v) and v > 0 else np.nan)
                ax[k].bar(np.arange(len(scenarios)) + (j - (len(laws) - 1) / 2) * width, vals, width,
                          label=law, hatch=("", "//", "..", "xx", "\\\\", "++")[j % 6])
            ax[k].set_yscale("log")
            ax[k].set_xticks(np.arange(len(scenarios)), scenarios, fontsize=7, rotation=20, ha="right")
            ax[k].set_title(label, fontsize=9)
            ax[k].grid(True, axis="y", alpha=0.3)
        ax[0].legend(fontsize=7)
        fig.suptitle(f"{task}: laws compared")
        fig.subplots_adjust(left=0.05, right=0.99, bottom=0.22, top=0.85, wspace=0.25)
        fig.savefig(path, dpi=110)
        return path


def compare(folders: dict, *, laws=None, scenarios=SCENARIOS, duration: float = 3.0, mc_runs: int = 20,
            seed: int = 0, mujoco_models: dict | None = None, friction: float = 0.3, costs: dict | None = None,
            workers: int | None = None, requirements: dict | None = None, progress=None) -> Comparison:
    """Run every law of every package on every scenario.

    Parameters
    ----------
    folders : dict
        ``task name -> generated package folder``.
    laws : sequence of str, optional
        Laws to compare (default: every law of each package).
    scenarios : sequence of str
        Subset of :data:`SCENARIOS`.
    duration : float
        Seconds per run.
    mc_runs : int
        Random plants of the ``monte-carlo`` scenario.
    seed : int
        Seed of the random plants.
    mujoco_models : dict, optional
        ``task name -> MJCF text`` for the ``mujoco`` scenario (skipped for a task without one).
    friction : float
        Surface friction of the ``mujoco`` scenario.
    costs : dict, optional
        ``(task, law) -> ns per call`` of the C law.
    workers : int, optional
        Processes of the Monte-Carlo sweep (default all cores).
    requirements : dict, optional
        Bounds of every run's verdict over each package's (:func:`hybridgen.study.verdict.judge`).
    progress : callable, optional
        Where a progress line with an ETA goes after every (task, scenario) cell (the CLI's stderr).

    Returns
    -------
    Comparison
    """
    unknown = set(scenarios) - set(SCENARIOS)
    if unknown:
        raise ValueError(f"unknown scenario(s) {sorted(unknown)}; known: {', '.join(SCENARIOS)}")
    out = Comparison()
    costs = costs or {}
    from hybridgen.study.progress import Progress
    tick = Progress("compare", len(folders) * len(scenarios), progress, unit="task x scenario cells")
    cells = 0
    for task, folder in folders.items():
        pkg = load(folder)
        names = [law for law in (laws or pkg.laws) if law in pkg.laws]
        for scenario in scenarios:
            if scenario == "monte-carlo":
                res = sweep(folder, mc_runs, laws=tuple(names), duration=duration, seed=seed, workers=workers,
                            requirements=requirements)
                for law in names:
                    ms = res.metrics[law]
                    failed = res.failed(law)
                    crit = res.failed_criteria(law)
                    row = {"task": task, "scenario": scenario, "law": law,
                           "status": "PASS" if not failed else f"FAIL: {failed} of {mc_runs} runs",
                           "cost_ns": costs.get((task, law)), "completed": not np.any(np.asarray(ms["status"])),
                           "passed": failed == 0,
                           "verdict": "PASS" if not failed else f"FAIL: {failed} of {mc_runs} runs fail ("
                           + ", ".join(f"{k} in {v}" for k, v in crit.items()) + ")"}
                    row.update({key: float(np.median(ms[key])) if key in ms else None for key, _, _ in METRICS})
                    out.rows.append(row)
                cells += 1
                tick(cells)
                continue
            if scenario == "mujoco":
                model = (mujoco_models or {}).get(task)
                if model is None:
                    cells += 1
                    tick(cells)
                    continue
                from hybridgen.mujoco.plant import simulate_mujoco
                run = lambda law: simulate_mujoco(pkg, model, law, duration, friction=friction)  # noqa: E731
            else:
                run = lambda law: pkg.simulate(law, duration, plant=scenario,  # noqa: E731
                                               substeps=SUBSTEPS.get(scenario))
            results = []
            for law in names:
                r = run(law)
                v = judge(r, requirements)
                r.verdict = v.as_dict()
                results.append(r)
                row = {"task": task, "scenario": scenario, "law": law, "status": ("PASS" if v.passed else
                       "FAIL: " + ", ".join(v.failed_criteria)) if r.success else
                       f"stopped at {r.t[-1] if r.t.size else 0:.2f} s", "cost_ns": costs.get((task, law)),
                       "completed": r.success, "passed": v.passed, "verdict": v.line(),
                       "checks": v.as_dict()["checks"], "provenance": r.provenance,
                       "integrator": r.integrator, "substeps": r.substeps}
                row.update({key: r.metrics[key] for key, _, _ in METRICS})
                out.rows.append(row)
            out.runs[(task, scenario)] = results
            cells += 1
            tick(cells)
    return out
