"""Where the jinja2 templates of the generated C package live.

The templates are kept in the repository's top-level ``templates/`` folder.  The
packaging (``pyproject.toml``) maps that folder onto the data package
``hybridgen.templates``, so an installed hybridgen (wheel or ``pip install .``)
carries them as ``<site-packages>/hybridgen/templates/*.j2``.  An editable install
and plain source use (``PYTHONPATH=<repository>``) have no such folder inside the
package and read the repository's ``templates/`` directly.
"""

from __future__ import annotations

import os

__all__ = ["template_dir"]

_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # .../hybridgen
_INSTALLED = os.path.join(_PACKAGE_DIR, "templates")
_REPOSITORY = os.path.join(os.path.dirname(_PACKAGE_DIR), "templates")


def template_dir() -> str:
    """Return the folder that holds the jinja2 templates (``*.j2``).

    Returns
    -------
    str
        Absolute path of the installed package data ``hybridgen/templates/`` when
        it exists (wheel or non-editable install), else the repository's top-level
        ``templates/`` next to the ``hybridgen`` package (editable install or
        source tree on ``PYTHONPATH``).  When neither exists the repository path
        is returned, and loading a template then fails with jinja2's
        ``TemplateNotFound`` naming it.

    Notes
    -----
    The installed copy wins, so an installed hybridgen never reads templates
    from a source tree that happens to lie next to it.

    Examples
    --------
    >>> import os
    >>> os.path.isfile(os.path.join(template_dir(), "api.h.j2"))
    True
    """
    if os.path.isdir(_INSTALLED):
        return _INSTALLED
    return _REPOSITORY
