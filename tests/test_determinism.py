"""Generation does not depend on the CPU: every shipped task under several BLAS kernel sets.

numpy's matrix routines go through OpenBLAS, which picks its kernels for the CPU at run time
(``OPENBLAS_CORETYPE`` overrides the choice); the kernels round differently.  One unit in the
last place of an inertia constant once made ``generated/`` differ between an Intel and an AMD
machine.  Here every shipped task is generated in a subprocess per kernel set, and the output
must be byte-identical to ``generated/``.  ``Prescott`` (SSE3, no FMA) and ``Haswell`` (AVX2 +
FMA) exist on every x86-64 with AVX2; the ``Prescott`` run also switches off numpy's own
dispatched SIMD loops (``NPY_DISABLE_CPU_FEATURES``), so element-wise routines run their
baseline code.  Each subprocess reports the kernel set OpenBLAS actually loaded, so the test
cannot pass by testing one set twice.
"""

import filecmp
import json
import os
import platform
import subprocess
import sys

import pytest

from hybridgen.spec.task import task_names
from conftest import ROOT

GENERATED = os.path.join(ROOT, "generated")
CORETYPES = ("Prescott", "Haswell")

_CHILD = r"""
import ctypes, json, sys
import numpy
from hybridgen import cli
lib = [l.split()[-1] for l in open('/proc/self/maps') if 'openblas' in l.lower() and l.split()[-1].startswith('/')]
core = None
for path in sorted(set(lib)):
    for name in ('scipy_openblas_get_corename64_', 'scipy_openblas_get_corename', 'openblas_get_corename64_',
                 'openblas_get_corename'):
        fn = getattr(ctypes.CDLL(path), name, None)
        if fn is not None:
            fn.restype = ctypes.c_char_p
            core = fn().decode()
            break
out, tasks = sys.argv[1], sys.argv[2:]
codes = [cli.main(['generate', t, '--out', out + '/' + t]) for t in tasks]
print(json.dumps({'core': core, 'codes': codes}))
"""


def _numpy_simd():
    """numpy's dispatched SIMD targets found on this CPU (empty when numpy does not tell)."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # pragma: no cover - other numpy layouts
        return []
    return [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]


def _sources(folder):
    return sorted(f for f in os.listdir(folder) if os.path.isfile(os.path.join(folder, f)))


@pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"),
                    reason=f"OPENBLAS_CORETYPE names x86-64 kernel sets; this machine is {platform.machine()}")
def test_generation_is_byte_identical_under_every_blas_kernel_set(tmp_path):
    tasks = task_names()
    seen = {}
    for core in CORETYPES:
        env = dict(os.environ, OPENBLAS_CORETYPE=core, PYTHONPATH=ROOT)
        if core == "Prescott" and _numpy_simd():
            env["NPY_DISABLE_CPU_FEATURES"] = " ".join(_numpy_simd())
        out = tmp_path / core
        proc = subprocess.run([sys.executable, "-c", _CHILD, str(out), *tasks], env=env, cwd=ROOT,
                              capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, proc.stderr[-2000:]
        report = json.loads(proc.stdout.strip().splitlines()[-1])
        assert report["codes"] == [0] * len(tasks), proc.stderr[-2000:]
        seen[core] = report["core"]
        for name in tasks:
            ref = os.path.join(GENERATED, name)
            assert _sources(out / name) == _sources(ref)
            for f in _sources(ref):
                assert filecmp.cmp(out / name / f, os.path.join(ref, f), shallow=False), \
                    f"generated/{name}/{f} differs under OPENBLAS_CORETYPE={core}: a number that reaches " \
                    f"generated code went through numpy's BLAS (use hybridgen.symbolic.exact)"
    assert None not in seen.values(), f"OpenBLAS did not report its kernel set: {seen}"
    assert len(set(seen.values())) == len(CORETYPES), f"the kernel sets were not switched: {seen}"


def test_exact_arithmetic_is_correctly_rounded():
    """hybridgen.symbolic.exact against exact rational arithmetic (independent of the machine)."""
    from fractions import Fraction

    import numpy as np

    from hybridgen.symbolic import exact

    rng = np.random.default_rng(3)
    for _ in range(200):
        a, b = rng.normal(size=7) * 10.0 ** rng.integers(-3, 4, size=7), rng.normal(size=7)
        ref = sum(Fraction(float(x) * float(y)) for x, y in zip(a, b))  # the products rounded once, as in C
        assert exact.dot(a, b) == float(ref)
    A = rng.normal(size=(6, 6)) + 4 * np.eye(6)
    x = rng.normal(size=6)
    b = exact.matmul(A, x)
    assert np.max(np.abs(exact.solve(A, b) - x)) < 1e-13
    S = rng.normal(size=(3, 5))
    lm = exact.gram_solve(S, b[:3], 1e-3)
    assert np.max(np.abs(exact.matmul(S, lm) + 1e-3 * exact.solve(exact.matmul(S, S.T) + 1e-3 * np.eye(3),
                                                                   b[:3]) - b[:3])) < 1e-12
    with pytest.raises(np.linalg.LinAlgError):
        exact.solve(np.ones((3, 3)), np.ones(3))
