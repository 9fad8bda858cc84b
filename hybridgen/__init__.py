"""hybridgen: CasADi code generation for hybrid position/force control of manipulators.

Implements Cheng Mian, *On hybrid position/force control of manipulators*: the
task-specification projection operators, the decoupled constrained dynamics, the
computed-torque hybrid law and the dynamic-compensator variable-structure law, and
exports them as allocation-free C.

Layers (folders): :mod:`hybridgen.spec` (task files, the expression grammar),
:mod:`hybridgen.symbolic` (CasADi + Pinocchio: robot, dynamics, constraints, laws),
:mod:`hybridgen.codegen` (validate -> generate -> build -> load),
:mod:`hybridgen.runtime` (numpy + ctypes only), :mod:`hybridgen.study` (sweeps, plots),
:mod:`hybridgen.oracle` (an independent numpy + Pinocchio implementation).
:mod:`hybridgen.interface` declares the generated interface once.

The names below are re-exported lazily: ``import hybridgen`` imports neither CasADi
nor Pinocchio nor numpy, and ``hybridgen.load`` needs only numpy.
"""

from hybridgen.interface import ABI_VERSION

__version__ = "0.2.0"

#: public name -> module that defines it (imported on first access)
_EXPORTS = {
    "load": "hybridgen.runtime.package", "Package": "hybridgen.runtime.package",
    "Controller": "hybridgen.runtime.package", "SimResult": "hybridgen.runtime.package",
    "build": "hybridgen.runtime.package",
    "load_task": "hybridgen.symbolic.task", "Task": "hybridgen.symbolic.task",
    "task_names": "hybridgen.symbolic.task", "check_task": "hybridgen.symbolic.consistency",
    "generate": "hybridgen.codegen.pipeline", "validate": "hybridgen.codegen.pipeline",
    "TaskModel": "hybridgen.symbolic.projection", "Robot": "hybridgen.symbolic.robot",
    "Gains": "hybridgen.spec.gains", "HybridgenError": "hybridgen.errors",
}

__all__ = ["ABI_VERSION", "__version__", *_EXPORTS]


def __getattr__(name):
    """Import a re-exported name on first use (PEP 562)."""
    if name in _EXPORTS:
        import importlib
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'hybridgen' has no attribute {name!r}")


def __dir__():
    """Names of the public API (for tab completion)."""
    return sorted(__all__)
