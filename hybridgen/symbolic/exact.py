"""Small dense arithmetic whose result is the same on every CPU.

Every number that reaches generated code (model constants, normalised axes and normals,
inertias, the consistent initial state) is computed here or by CasADi or Pinocchio's compiled
Eigen, never by numpy's matrix routines: ``@``, ``dot``, ``einsum`` and ``numpy.linalg`` go
through OpenBLAS, which picks its kernels for the CPU it runs on (``OPENBLAS_CORETYPE``), and
the kernels round differently (with or without FMA, in other orders).  One unit in the last
place of one inertia constant made ``generated/`` differ between an Intel and an AMD machine
(``tests/test_determinism.py`` generates every shipped task under several kernel sets).

The functions take array-likes and return numpy arrays (or floats), but compute with Python
floats: products rounded once each as IEEE 754 prescribes, sums by :func:`math.fsum`
(correctly rounded, so independent of the order and of the machine).  numpy's element-wise
``+ - * /`` and ``sqrt`` are correctly rounded too and may be used freely beside them.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["dot", "norm", "unit", "matmul", "solve", "gram_solve"]


def _rows(A) -> list[list[float]]:
    A = np.asarray(A, dtype=float)
    if A.ndim != 2:
        raise ValueError(f"expected a matrix, got shape {A.shape}")
    return [[float(x) for x in row] for row in A]


def dot(a, b) -> float:
    """``sum_i a_i b_i``, correctly rounded from the rounded products.

    Parameters
    ----------
    a, b : array_like
        Vectors of the same length.

    Returns
    -------
    float
    """
    a = np.asarray(a, dtype=float).reshape(-1)
    b = np.asarray(b, dtype=float).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"dot of vectors of lengths {a.size} and {b.size}")
    return math.fsum(float(x) * float(y) for x, y in zip(a, b))


def norm(a) -> float:
    """Euclidean norm ``sqrt(dot(a, a))``.

    Parameters
    ----------
    a : array_like

    Returns
    -------
    float
    """
    return math.sqrt(dot(a, a))


def unit(a) -> np.ndarray:
    """``a / norm(a)`` (``a`` must not be zero).

    Parameters
    ----------
    a : array_like

    Returns
    -------
    numpy.ndarray
    """
    a = np.asarray(a, dtype=float).reshape(-1)
    return a / norm(a)


def matmul(A, B) -> np.ndarray:
    """Matrix product ``A B`` (``B`` a matrix or a vector), every entry by :func:`dot`.

    Parameters
    ----------
    A : array_like, shape (n, k)
    B : array_like, shape (k, m) or (k,)

    Returns
    -------
    numpy.ndarray
        Shape ``(n, m)``, or ``(n,)`` for a vector ``B``.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim != 2 or B.ndim not in (1, 2) or A.shape[1] != B.shape[0]:
        raise ValueError(f"matmul of shapes {A.shape} and {B.shape}")
    if B.ndim == 1:
        return np.array([dot(row, B) for row in A])
    return np.array([[dot(row, col) for col in B.T] for row in A]).reshape(A.shape[0], B.shape[1])


def solve(A, b) -> np.ndarray:
    """Solve ``A x = b`` by Gaussian elimination with partial pivoting, in a fixed order.

    Parameters
    ----------
    A : array_like, shape (n, n)
    b : array_like, shape (n,)

    Returns
    -------
    numpy.ndarray, shape (n,)

    Raises
    ------
    numpy.linalg.LinAlgError
        When a pivot is zero or not finite (``A`` singular to working precision); the same
        exception type as ``numpy.linalg.solve``, so callers handle both alike.
    """
    M = _rows(A)
    n = len(M)
    x = [float(v) for v in np.asarray(b, dtype=float).reshape(-1)]
    if any(len(r) != n for r in M) or len(x) != n:
        raise ValueError(f"solve of shapes {np.shape(A)} and {np.shape(b)}")
    for k in range(n):
        p = max(range(k, n), key=lambda i: (abs(M[i][k]), -i))
        piv = M[p][k]
        if piv == 0.0 or not math.isfinite(piv):
            raise np.linalg.LinAlgError("Singular matrix")
        if p != k:
            M[k], M[p] = M[p], M[k]
            x[k], x[p] = x[p], x[k]
        for i in range(k + 1, n):
            f = M[i][k] / piv
            if f != 0.0:
                Mi, Mk = M[i], M[k]
                for j in range(k + 1, n):
                    Mi[j] -= f * Mk[j]
                x[i] -= f * x[k]
    for k in range(n - 1, -1, -1):
        x[k] = (x[k] - math.fsum(M[k][j] * x[j] for j in range(k + 1, n))) / M[k][k]
    return np.array(x)


def gram_solve(S, r, mu: float) -> np.ndarray:
    """Damped least-squares step ``S^T (S S^T + mu I)^-1 r`` (Levenberg-Marquardt).

    Parameters
    ----------
    S : array_like, shape (n, k)
    r : array_like, shape (n,)
    mu : float
        Damping (> 0).

    Returns
    -------
    numpy.ndarray, shape (k,)
    """
    S = np.asarray(S, dtype=float)
    G = matmul(S, S.T) + mu * np.eye(S.shape[0])
    return matmul(S.T, solve(G, r))
