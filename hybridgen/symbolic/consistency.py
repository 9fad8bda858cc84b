"""Consistent initial states and the checks along the desired trajectory (one import for all of them).

The implementation is split by concern; every public name is re-exported here:

* :mod:`hybridgen.symbolic.manifold` -- the numeric task (:class:`NumericTask`), the Newton
  projection onto the manifold (:func:`project`), the consistent initial state
  (:func:`initial_state`), the start configuration without a hand-found guess
  (:func:`start_configuration`, the limit-aware inverse kinematics :func:`ik`);
* :mod:`hybridgen.symbolic.trajectory_check` -- :func:`check_references` (finite references at
  every control instant) and :func:`check_task` (rank and conditioning of ``J``, ``A`` and ``S``
  along the desired trajectory, ``hybridgen check TASK``);
* :mod:`hybridgen.symbolic.limit_check` -- :func:`check_limits`, the control-period pass against
  the URDF's position, velocity and effort limits (:class:`LimitError`), and
  :func:`desired_motion` (``q'``, ``q''`` and the nominal torque along the trajectory).
"""

from __future__ import annotations

from hybridgen.errors import ConstraintError, ConvergenceError, HybridgenError, LimitError, SingularityError, TaskError
from hybridgen.symbolic.limit_check import LIMIT_SAMPLES, LimitReport, check_limits, desired_motion
from hybridgen.symbolic.manifold import (BRACKET_STEPS, COND_LIMIT, LIMIT_MARGIN, NumericTask, bracket_sign_change,
                                         det_sign, ik, initial_state, limit_box, project, start_configuration,
                                         start_offset, within_limits)
from hybridgen.symbolic.trajectory_check import REFERENCE_SAMPLES, CheckReport, check_references, check_task

__all__ = ["NumericTask", "project", "initial_state", "start_offset", "check_task", "check_references",
           "check_limits", "desired_motion", "start_configuration", "ik", "limit_box", "within_limits", "det_sign",
           "bracket_sign_change", "CheckReport", "LimitReport", "LimitError", "REFERENCE_SAMPLES", "LIMIT_MARGIN",
           "LIMIT_SAMPLES", "COND_LIMIT", "BRACKET_STEPS",
           # the errors the checks raise, importable from here as before the split
           "ConstraintError", "ConvergenceError", "HybridgenError", "SingularityError", "TaskError"]
