"""Defaults of the phase supervisor's parameters, derived from the task (docs/phases.md).

The task file's ``[approach]`` and ``[release]`` tables (:class:`hybridgen.spec.task.Settings`
attributes ``approach_*``, ``release_*``) give the parameters of :data:`hybridgen.interface.PHASE_PARAMS`;
what they leave out is derived here at the start configuration ``q0``:

* ``approach_speed = min(0.05 m/s, impact |lamd(0)| / sqrt(k m_eff))``: the expected impact force of a
  tool meeting a surface of stiffness ``k`` at speed ``v`` with the effective mass ``m_eff`` along the
  normal is about ``v sqrt(k m_eff)``; ``m_eff = 1 / (J D^-1 J^T)_ii``, the largest over the contact rows;
* ``contact_threshold = 0.1 |lamd(0)|`` (the smallest over the contact rows);
* ``search_distance`` and ``retract_distance``: the clearance; ``retract_speed = min(0.05, 4 approach_speed)``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hybridgen import interface
from hybridgen.symbolic.plant import CONTACT_TYPES

__all__ = ["effective_mass", "phase_defaults"]


def _contact_rows(task) -> list:
    return [part.type in CONTACT_TYPES for part in task.constraint.parts for _ in range(part.m)]


def effective_mass(model, q0) -> np.ndarray:
    """Effective mass ``1 / (J D^-1 J^T)_ii`` of every constraint row at ``q0`` (kg, or kg m^2)."""
    A = ca.Function("A", [model.q], [model.A])(np.asarray(q0, dtype=float))
    return 1.0 / np.diag(np.asarray(A, dtype=float))


def phase_defaults(task, model, q0) -> dict:
    """Values of every :data:`hybridgen.interface.PHASE_PARAMS` entry for ``task`` (name -> float).

    Parameters
    ----------
    task : hybridgen.symbolic.task.Task
    model : hybridgen.symbolic.projection.TaskModel
    q0 : array
        The start configuration (on the surface).

    Returns
    -------
    dict
        ``clearance``, ``approach_speed``, ... (module docstring for the derived ones).
    """
    s = task.settings
    rows = _contact_rows(task)
    t = ca.SX.sym("t")
    lamd0 = np.asarray(ca.Function("l", [t], [task.references(t)[3]])(0.0), dtype=float).reshape(-1)
    lam_c = [abs(lamd0[i]) for i in range(len(rows)) if rows[i]] or [float(np.max(np.abs(lamd0)))]
    lam0 = max(min(lam_c), 1e-3)
    m_eff = effective_mass(model, q0)
    m_c = max([m_eff[i] for i in range(len(rows)) if rows[i]] or [float(np.max(m_eff))])
    speed = s.approach_speed
    if speed is None:
        speed = min(0.05, s.approach_impact * lam0 / np.sqrt(s.approach_stiffness * m_c))
    values = {
        "approach_clearance": s.approach_clearance,
        "approach_speed": float(speed),
        "approach_threshold": 0.1 * lam0 if s.approach_threshold is None else s.approach_threshold,
        "approach_search": s.approach_clearance if s.approach_search is None else s.approach_search,
        "approach_engage_time": s.approach_engage_time,
        "release_time": s.release_time,
        "release_retract": s.approach_clearance if s.release_retract is None else s.release_retract,
        "release_retract_speed": (min(0.05, 4 * float(speed)) if s.release_retract_speed is None
                                  else s.release_retract_speed),
    }
    return {f.name: float(values[f.setting]) if f.setting else float(f.default) for f in interface.PHASE_PARAMS}
