import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


def relerr(a, b):
    """Max relative error with a floor of 1 on the scale (absolute for small values)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b))))) if b.size else 0.0


def bare(pkg, **gains):
    """``pkg.params`` with the C wrapper's stages off (``interface.WRAPPER_OFF``): the laws exactly
    as derived (no force filter, supervision, saturation or friction compensation), then ``gains``."""
    from hybridgen.interface import WRAPPER_OFF
    return pkg.params(**{**WRAPPER_OFF, **gains})
