"""Typed exceptions of hybridgen.

Every error subclasses a builtin exception so that callers can catch either the
precise hybridgen type or the builtin one (python-control style).  Messages name
what is wrong and how to fix it.
"""

from __future__ import annotations


class HybridgenError(Exception):
    """Base class of every error raised by hybridgen."""


class RobotError(HybridgenError, ValueError):
    """A robot description cannot be loaded or used (unknown name, bad joint...)."""


class UnsupportedJointError(RobotError):
    """The model contains a joint type hybridgen cannot represent symbolically."""


class UnknownNameError(HybridgenError, KeyError):
    """A name (law, gain, scenario, sampling mode...) is not one of the known ones; the message lists them.

    Catchable as :class:`KeyError`, as a failed lookup of a registry is.
    """

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class FrameError(UnknownNameError):
    """A frame name does not exist in the robot model."""


class ArgumentError(HybridgenError, ValueError):
    """An argument of a call is out of range or malformed (a period, duration, friction, file name...)."""


class PackageError(HybridgenError, RuntimeError):
    """A folder is not a loadable generated package, or its library does not match its spec.json (ABI, sizes)."""


class StateError(HybridgenError, RuntimeError):
    """An object is used out of order (a controller stepped before ``reset``)."""


class MujocoModelError(HybridgenError, RuntimeError):
    """A MuJoCo model cannot be compiled, or it does not match the package (joints, constraint surfaces)."""


class UserMjcfError(MujocoModelError, ValueError):
    """A user's MJCF (``--mjcf``) does not fit the task: missing or unreadable, joints without a match, or
    kinematics that differ from the controller's model (bad input: exit status 2)."""


class DimensionError(HybridgenError, ValueError):
    """An array or expression has the wrong shape."""


class ExpressionError(HybridgenError, ValueError):
    """A user expression is malformed or uses something outside the safe subset.

    Attributes
    ----------
    position : tuple of int or None
        ``(line, column)`` of the offending token, 1-based, when known.
    """

    def __init__(self, message: str, position: tuple[int, int] | None = None):
        self.position = position
        if position is not None:
            message = f"{message} (line {position[0]}, column {position[1]})"
        super().__init__(message)


class TaskError(HybridgenError, ValueError):
    """A task file is invalid; the message names the key path."""

    def __init__(self, message: str, key: str | None = None):
        self.key = key
        if key:
            message = f"{key}: {message}"
        super().__init__(message)


class ConstraintError(HybridgenError, ValueError):
    """A constraint is ill-posed (rank-deficient J, bad parameters...)."""


class SingularityError(HybridgenError, ArithmeticError):
    """A matrix that must be invertible (J J^T, A, S) is singular or ill-conditioned."""


class ConvergenceError(HybridgenError, ArithmeticError):
    """An iterative solve (Newton projection) did not converge; carries the residual."""

    def __init__(self, message: str, residual: float | None = None):
        self.residual = residual
        super().__init__(message)


class LimitError(HybridgenError, ValueError):
    """The start or the desired trajectory violates a joint position, velocity or effort limit."""


class GainError(HybridgenError, ValueError):
    """Controller gains violate positivity or stability conditions; ``key`` names the gain."""

    def __init__(self, message: str, key: str | None = None):
        self.key = key
        super().__init__(f"{key}: {message}" if key else message)


class BuildError(HybridgenError, RuntimeError):
    """Compiling a generated package failed."""


class RuntimeStatusError(HybridgenError, RuntimeError):
    """A generated C function returned a non-zero status code."""

    def __init__(self, function: str, code: int, text: str):
        self.function = function
        self.code = code
        super().__init__(f"{function} returned status {code}: {text}")


class UnknownLawError(UnknownNameError):
    """A law name that is not declared in :data:`hybridgen.interface.LAWS` (or not in a package)."""


# --- issue 21b: time budgets of the long commands ----------------------------------------------
class BudgetError(HybridgenError, TimeoutError):
    """A command's time budget (``tune --time-budget``) is spent before it finished."""
