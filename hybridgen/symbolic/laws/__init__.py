"""Registry of control laws.

Every law is declared in :data:`hybridgen.interface.LAWS` and implemented by a subclass of
:class:`~hybridgen.symbolic.laws.base.Law` registered under the same name with
:func:`register`; adding a law is one declaration, one module here imported below, one
oracle function and its tests.  :data:`LAWS` is in the declaration's (C law-id) order.
"""

from hybridgen import interface

from .base import LAW_OUTPUTS, Law, get_law, register  # noqa: F401
from .base import LAWS as _REGISTERED
from . import ctc, vsc  # noqa: F401,E402  (registration side effect)
from . import rc, osc, imp  # noqa: F401,E402  (baseline laws, docs/baselines.md)

if set(_REGISTERED) != {d.name for d in interface.LAWS}:  # pragma: no cover - a declaration without a module
    raise ImportError(f"declared laws {[d.name for d in interface.LAWS]} but implemented {list(_REGISTERED)}")
#: The law classes by name, in C law-id order.
LAWS = {d.name: _REGISTERED[d.name] for d in interface.LAWS}

__all__ = ["Law", "LAWS", "LAW_OUTPUTS", "get_law", "register"]
