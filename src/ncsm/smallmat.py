"""Small dense linear algebra for the compiled kernels: vectors of 3–8, matrices up to 8×8.

NumPy's ``@`` inside a Numba kernel calls BLAS, whose per-call cost (a few µs) is far more than the
arithmetic of these sizes; plain loops are exact and allocation-light. Only what the kernels use.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ncsm.jit import kernel

Array = NDArray[np.float64]


@kernel
def dot(a: Array, b: Array) -> float:
    """a·b of two vectors of one length."""
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * b[i]
    return total


@kernel
def norm(a: Array) -> float:
    """Euclidean norm |a|."""
    return math.sqrt(dot(a, a))


@kernel
def cross(a: Array, b: Array) -> Array:
    """a × b of two 3-vectors."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@kernel
def matvec(A: Array, x: Array) -> Array:
    """A x for A (m, n), x (n,)."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[i] += A[i, j] * x[j]
    return out


@kernel
def tmatvec(A: Array, x: Array) -> Array:
    """Aᵀ x for A (m, n), x (m,)."""
    out = np.zeros(A.shape[1])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[j] += A[i, j] * x[i]
    return out


@kernel
def matmul(A: Array, B: Array) -> Array:
    """A B for A (m, k), B (k, n)."""
    out = np.zeros((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            a = A[i, k]
            for j in range(B.shape[1]):
                out[i, j] += a * B[k, j]
    return out


@kernel
def gram(J: Array) -> Array:
    """Jᵀ J (n, n) for J (m, n)."""
    n = J.shape[1]
    out = np.zeros((n, n))
    for i in range(J.shape[0]):
        for a in range(n):
            for b in range(a, n):
                out[a, b] += J[i, a] * J[i, b]
    for a in range(n):
        for b in range(a):
            out[a, b] = out[b, a]
    return out


@kernel
def cholesky_upper(A: Array) -> tuple[Array, bool]:
    """U upper triangular with UᵀU = A for symmetric positive definite A; ok False when A is not."""
    n = A.shape[0]
    U = np.zeros((n, n))
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= U[k, j] * U[k, j]
        if not s > 0.0:
            return U, False
        U[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            t = A[j, i]
            for k in range(j):
                t -= U[k, j] * U[k, i]
            U[j, i] = t / U[j, j]
    return U, True


@kernel
def cholesky_solve(U: Array, b: Array) -> Array:
    """y with UᵀU y = b (U from ``cholesky_upper``)."""
    n = U.shape[0]
    z = np.empty(n)
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= U[k, i] * z[k]
        z[i] = t / U[i, i]
    y = np.empty(n)
    for i in range(n - 1, -1, -1):
        t = z[i]
        for k in range(i + 1, n):
            t -= U[i, k] * y[k]
        y[i] = t / U[i, i]
    return y


@kernel
def lstsq(A: Array, b: Array) -> Array:
    """Minimum-norm least-squares x minimising |A x − b| for A (m, n ≤ 2), as ``numpy.linalg.lstsq`` with its
    default cut-off (singular values below ε·max(m, n)·σ_max dropped). The SVD by one Jacobi rotation of
    A's two columns (a LAPACK call costs more than the solve at these sizes): the rotated columns are
    orthogonal, their norms the singular values, computed from A itself and so as accurate as LAPACK's."""
    m, n = A.shape
    eps = 2.220446049250313e-16 * max(m, n)
    if n == 1:
        s2 = dot(A[:, 0], A[:, 0])
        return np.array([dot(A[:, 0], b) / s2]) if s2 > 0 else np.zeros(1)
    alpha, beta, gamma = dot(A[:, 0], A[:, 0]), dot(A[:, 1], A[:, 1]), dot(A[:, 0], A[:, 1])
    theta = 0.5 * math.atan2(2.0 * gamma, alpha - beta)  # makes the rotated columns orthogonal
    c, s = math.cos(theta), math.sin(theta)
    u1, u2 = c * A[:, 0] + s * A[:, 1], -s * A[:, 0] + c * A[:, 1]
    s1, s2 = norm(u1), norm(u2)
    top = max(s1, s2)
    x = np.zeros(2)
    if not top > 0:
        return x
    if s1 > eps * top:
        k = dot(u1, b) / (s1 * s1)
        x[0] += k * c
        x[1] += k * s
    if s2 > eps * top:
        k = dot(u2, b) / (s2 * s2)
        x[0] -= k * s
        x[1] += k * c
    return x


@kernel
def solve_normal(A: Array, b: Array, rcond: float) -> tuple[bool, Array]:
    """Least-squares x of a tall A (m, n) of full column rank by the normal equations (Cholesky); False
    when A is rank-deficient or nearly so (a Cholesky pivot below rcond times the largest: about the
    ratio of A's smallest to largest singular value)."""
    U, ok = cholesky_upper(gram(A))
    if not ok:
        return False, np.zeros(A.shape[1])
    d_min, d_max = math.inf, 0.0
    for i in range(U.shape[0]):
        d_min, d_max = min(d_min, U[i, i]), max(d_max, U[i, i])
    if not d_min > rcond * d_max:
        return False, np.zeros(A.shape[1])
    return True, cholesky_solve(U, tmatvec(A, b))
