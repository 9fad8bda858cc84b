"""Small dense symbolic factorisations on CasADi SX.

Never form a symbolic inverse: these return solves, with expression size
``O(n^3)`` in scalar operations and no pivoting logic.

* :func:`spd_solve` -- LDL^T of a symmetric positive-definite matrix (``D``, ``A``).
* :func:`qr_solve` -- Householder QR of a general non-singular square matrix (``S``),
  backward stable without pivoting.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hybridgen.symbolic import exact

__all__ = ["ldl", "ldl_solve", "spd_solve", "qr_solve", "snap", "snap_rotation", "tree_sum"]


def ldl(A):
    """``A = L diag(d) L^T`` with unit lower-triangular ``L``; returns ``(L, d)`` as lists."""
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        dj = A[j, j]
        for k in range(j):
            dj = dj - L[j][k] * L[j][k] * d[k]
        d[j] = dj
        for i in range(j + 1, n):
            lij = A[i, j]
            for k in range(j):
                lij = lij - L[i][k] * L[j][k] * d[k]
            L[i][j] = lij / dj
    return L, d


def ldl_solve(L, d, B):
    """Solve ``L diag(d) L^T X = B`` for a factorisation from :func:`ldl`."""
    n = len(d)
    cols = []
    for c in range(B.shape[1]):
        y = [None] * n
        for i in range(n):
            yi = B[i, c]
            for k in range(i):
                yi = yi - L[i][k] * y[k]
            y[i] = yi
        z = [y[i] / d[i] for i in range(n)]
        x = [None] * n
        for i in range(n - 1, -1, -1):
            xi = z[i]
            for k in range(i + 1, n):
                xi = xi - L[k][i] * x[k]
            x[i] = xi
        cols.append(ca.vertcat(*x))
    return ca.horzcat(*cols)


def spd_solve(A, B):
    """``A^-1 B`` for symmetric positive-definite ``A`` (LDL^T, no square roots)."""
    L, d = ldl(A)
    return ldl_solve(L, d, B)


def _constant_rows(S):
    """``(row, column, value)`` of the rows of ``S`` with one non-zero entry, a constant.

    Joint-type task coordinates give such rows (``d q_j / dq = e_j^T``).
    """
    out, used = [], set()
    for i in range(S.shape[0]):
        nz = [j for j in range(S.shape[1]) if not S[i, j].is_zero()]
        if len(nz) == 1 and S[i, nz[0]].is_constant() and nz[0] not in used:
            out.append((i, nz[0], float(S[i, nz[0]])))
            used.add(nz[0])
    return out


def qr_solve(S, B, return_rcond=False):
    """``S^-1 B`` by Householder QR (reflector sign chosen to avoid cancellation).

    With ``return_rcond``, also returns ``min |R_ii| / max |R_ii|``, a cheap estimate
    of the reciprocal condition number used by the generated code's singularity check.

    A row of ``S`` with a single non-zero entry, a constant ``c`` in column ``j`` (a
    joint-type task coordinate), fixes ``x_j = b / c`` exactly; it is eliminated first
    and the QR runs on the remaining ``(n - 1) x (n - 1)`` block.  This is the QR of ``S``
    with those columns moved last (block triangular, ``|R_jj| = |c|``), so ``rcond`` is
    then ``min |R_ii| / max |R_ii|`` of that column order: the same singular values.
    """
    X, lo, hi = _solve(S, B)
    return (X, lo / hi) if return_rcond else X


def _single_columns(S):
    """``(row, column)`` of the columns of ``S`` with one structural non-zero entry (distinct rows)."""
    out, used = [], set()
    for j in range(S.shape[1]):
        nz = [i for i in range(S.shape[0]) if not S[i, j].is_zero()]
        if len(nz) == 1 and nz[0] not in used:
            out.append((nz[0], j))
            used.add(nz[0])
    return out


def _solve(S, B):
    """``(S^-1 B, min |R_ii|, max |R_ii|)``: constant rows and single-entry columns eliminated,
    then Householder QR."""
    rows = _constant_rows(S)
    if not rows and S.shape[0] > 1:
        cols = _single_columns(S)
        if cols and len(cols) < S.shape[0]:
            return _solve_single_columns(S, B, cols)
    if not rows or len(rows) == S.shape[0]:
        return _householder_solve(S, B)
    n, nb = S.shape[0], B.shape[1]
    ri, cj = {r for r, _, _ in rows}, {c for _, c, _ in rows}
    keep_r = [i for i in range(n) if i not in ri]
    keep_c = [j for j in range(n) if j not in cj]
    X = [None] * n
    for r, c, val in rows:
        X[c] = B[r, :] / val
    Bk = ca.vertcat(*[B[i, :] - sum((S[i, c] * X[c] for _, c, _ in rows if not S[i, c].is_zero()),
                                    ca.SX.zeros(1, nb)) for i in keep_r])
    Xk, lo, hi = _solve(S[keep_r, keep_c], Bk)
    for k, j in enumerate(keep_c):
        X[j] = Xk[k, :]
    for _, _, val in rows:
        lo, hi = ca.fmin(lo, abs(val)), ca.fmax(hi, abs(val))
    return ca.vertcat(*X), lo, hi


def _solve_single_columns(S, B, cols):
    """Columns ``j`` of ``S`` with a single non-zero ``S_ij``: ``x_j`` appears in equation ``i``
    only.  The other equations are solved for the other unknowns first, then
    ``x_j = (b_i - sum_k S_ik x_k) / S_ij``.  This is the QR of ``S`` with those columns
    moved first: the reflector of such a column swaps row ``i`` to the top
    (``|R_jj| = |S_ij|``), and the R factor of the rest is that of ``S`` without row ``i``
    and column ``j`` (R does not depend on the order of the rows), so ``rcond`` is
    ``min |R_ii| / max |R_ii|`` of that column order.
    """
    n = S.shape[0]
    ri, cj = {i for i, _ in cols}, {j for _, j in cols}
    keep_r = [i for i in range(n) if i not in ri]
    keep_c = [j for j in range(n) if j not in cj]
    Xk, lo, hi = _solve(S[keep_r, keep_c], B[keep_r, :])
    X = [None] * n
    for k, j in enumerate(keep_c):
        X[j] = Xk[k, :]
    for i, j in cols:
        acc = B[i, :]
        for k in keep_c:
            if not S[i, k].is_zero():
                acc = acc - S[i, k] * X[k]
        X[j] = acc / S[i, j]
        d = ca.fabs(S[i, j])
        lo, hi = ca.fmin(lo, d), ca.fmax(hi, d)
    return ca.vertcat(*X), lo, hi


def _householder_solve(S, B):
    """``(S^-1 B, min |R_ii|, max |R_ii|)`` by Householder QR.

    The columns keep their order: sorting them by sparsity saved about 40 flops on the UR5
    but made ``min |R_ii| / max |R_ii|`` a much looser estimate of the reciprocal condition
    (up to 4100x above the true one at random states, against 250x), which weakens the
    singularity check.  The rows are ordered so that each pivot entry is structurally
    non-zero (a row permutation leaves ``|R_ii|``, hence ``rcond``, unchanged).
    """
    n = S.shape[0]
    order = list(range(n))
    # rows: the k-th reflector's pivot row is the first remaining row with a non-zero in the
    # k-th column (R does not depend on the order of the rows, up to signs)
    rows, left = [], list(range(n))
    for j in order:
        i = next((i for i in left if not S[i, j].is_zero()), left[0])
        rows.append(i)
        left.remove(i)
    if order != list(range(n)) or rows != list(range(n)):
        X, lo, hi = _householder_solve_ordered(S[rows, order], B[rows, :])
        Xr = [None] * n
        for k, j in enumerate(order):
            Xr[j] = X[k, :]
        return ca.vertcat(*Xr), lo, hi
    return _householder_solve_ordered(S, B)


def tree_sum(terms):
    """Pairwise sum of SX terms (structural zeros dropped): depth ``log2 n`` instead of ``n``.

    GCC may not reassociate floating-point sums (no ``-ffast-math``), so a left-to-right
    sum is a chain of ``n - 1`` dependent additions; in the serial steps of a factorisation
    that latency, not the number of operations, sets the time.
    """
    terms = [t for t in terms if not (isinstance(t, ca.SX) and t.is_zero())]
    if not terms:
        return ca.SX(0)
    while len(terms) > 1:
        terms = [terms[i] + terms[i + 1] if i + 1 < len(terms) else terms[i] for i in range(0, len(terms), 2)]
    return terms[0]


def _householder_solve_ordered(S, B):
    """``(S^-1 B, min |R_ii|, max |R_ii|)`` by Householder QR, columns in the given order.

    Written for a short critical path (the steps of a QR are serial, and their latency,
    not their operation count, sets the time; ``bench/README.md``): sums are pairwise
    (:func:`tree_sum`); the terms that wait for the square root of a step come last in
    its sums; ``beta`` comes from ``norm^2 + norm |x0|`` (no sign on the path); the back
    substitution subtracts the unknowns in the order they become known and multiplies by
    reciprocals of the diagonal formed during the factorisation, not divides.
    """
    n = S.shape[0]
    R = [[S[i, j] for j in range(n)] for i in range(n)]
    Y = [[B[i, c] for c in range(B.shape[1])] for i in range(n)]
    inv = [None] * n
    for k in range(n - 1):
        x = [R[i][k] for i in range(k, n)]
        n2 = tree_sum([xi * xi for xi in x])
        norm = ca.sqrt(n2)
        sgn = 2 * (x[0] >= 0) - 1
        snorm = sgn * norm
        v0 = x[0] + snorm
        # H = I - beta v v^T, v = x + snorm e_0, maps column k to (-snorm) e_k: its entries
        # are known.  v^T v = 2 snorm v0 = 2 n2 + norm (2 |x0|), so beta = 2 / v^T v with
        # 2 n2 and 2 |x0| formed before the square root (and 2 / y, not 1 / y: CasADi turns
        # (1 / y) * x into x / y, a division per column)
        beta = 2 / (2 * n2 + norm * (2 * ca.fabs(x[0])))
        R[k][k] = -snorm
        inv[k] = -1 / snorm
        for i in range(k + 1, n):
            R[i][k] = 0

        def reflect(col):
            # w = beta v^T col: the terms of x first (known before the square root), v0 last
            w = beta * (tree_sum([x[i - k] * col[i] for i in range(k + 1, n)]) + v0 * col[k])
            return [col[i] if i < k else col[i] - w * (v0 if i == k else x[i - k]) for i in range(n)]
        for j in range(k + 1, n):
            col = reflect([R[i][j] for i in range(n)])
            for i in range(k, n):
                R[i][j] = col[i]
        for c in range(len(Y[0])):
            col = reflect([Y[i][c] for i in range(n)])
            for i in range(k, n):
                Y[i][c] = col[i]
    cols = []
    for c in range(len(Y[0])):
        x = [None] * n
        for i in range(n - 1, -1, -1):
            # the unknowns in the order they were found: the newest, x_{i+1}, last
            acc = tree_sum([R[i][k] * x[k] for k in range(n - 1, i + 1, -1)])
            if i + 1 < n:
                acc = acc + R[i][i + 1] * x[i + 1]
            # the last diagonal entry ends the factorisation: divide by it (one operation)
            x[i] = Y[i][c] / R[i][i] if i == n - 1 else (Y[i][c] - acc) * inv[i]
        cols.append(ca.vertcat(*x))
    X = ca.horzcat(*cols) if cols else ca.SX.zeros(n, 0)
    diag = [ca.fabs(R[i][i]) for i in range(n)]
    lo, hi = diag[0], diag[0]
    for dgi in diag[1:]:
        lo, hi = ca.fmin(lo, dgi), ca.fmax(hi, dgi)
    return X, lo, hi


def snap(a: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """Snap entries within ``tol`` of 0 or +-1 (rounding noise of URDF rpy) to exact values.

    This keeps exact zeros exact in the symbolic expressions, which shrinks them;
    the change is below 1e-12 and far below any tolerance used anywhere.
    """
    a = np.array(a, dtype=float, copy=True)
    for target in (0.0, 1.0, -1.0):
        a[np.abs(a - target) < tol] = target
    return a


def snap_rotation(R: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """A rotation matrix with its entries within ``tol`` of 0 or +-1 made exact, if it stays a rotation.

    URDFs write pi/2 with 6 to 11 digits: the UR5 of example-robot-data has
    ``1.57079632679``, whose cosine is 4.9e-12, so :func:`snap` at 1e-12 left a tool z axis
    that depends on the last joint through 4.9e-12 terms: a dense column of ``S``, a denser
    kinematic chain and 165 more flops in the UR5's CTC (``bench/README.md``).  Entries are
    snapped at ``tol`` only when the result is orthogonal to rounding (a rotation within
    ``tol`` of a signed permutation, or of a rotation about one axis): a genuine small
    tilt, whose sine is above ``tol`` while its cosine is within ``tol`` of 1, keeps its
    entries (and :func:`snap` applies).  1e-9 rad is a nanometre at a metre.
    """
    R = np.asarray(R, dtype=float)
    out = snap(R, tol)
    if np.abs(exact.matmul(out.T, out) - np.eye(R.shape[0])).max() <= 4e-16 * R.shape[0]:
        return out
    return snap(R)
