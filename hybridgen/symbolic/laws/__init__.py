"""Registry of control laws.

Every law is a subclass of :class:`~hybridgen.laws.base.Law` registered under a
short name with :func:`register`; adding a law is adding one module here and
importing it below.  All laws share one kernel signature (see
:data:`~hybridgen.laws.base.LAW_INPUTS`), so the generated C API, the simulation
loop and the runtime handle any of them.
"""

from .base import LAW_INPUTS, LAW_OUTPUTS, Law, LAWS, get_law, register  # noqa: F401
from . import ctc, vsc  # noqa: F401,E402  (registration side effect)
from . import rc, osc, imp  # noqa: F401,E402  (baseline laws, docs/baselines.md)

__all__ = ["Law", "LAWS", "LAW_INPUTS", "LAW_OUTPUTS", "get_law", "register"]
