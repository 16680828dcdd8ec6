"""Weighted, flattened estimation of C (paper §3: minimise Γ*(C); Skaar et al., ref. 3).

Problem. Given samples i = 1…N of cart-frame cue positions P_i (m, from the
nominal arm model f(Θ_i)) and their camera-space images x_i (px, relative to
the principal point), find C minimising

    Γ*(C) = Σ_i ρ_i( (h*(P_i, C) − x*_i)ᵀ W_i (h*(P_i, C) − x*_i) )

with 2×2 symmetric weights W_i ⪰ 0 (or scalars w_i: W_i = w_i I), flattened
samples x*_i (below) and an optional robust loss ρ (identity by default).

Solver. h* is linear in θ = (A, C5, C6), the 2×3 matrix and the offsets, and
A(C) is quadratic in C1…C4. Hence Γ*(C) = Γ*_lin + ‖Lᵀ(θ(C) − θ̂)‖², where θ̂
is the weighted linear (affine-camera) solution, Γ*_lin its cost and LLᵀ the
normal matrix of θ (8×8; 6×6 for coplanar samples, whose out-of-plane column
is unobserved). After one O(N) pass the iteration works on an 8-residual,
6-parameter problem whatever N is: Levenberg–Marquardt on the analytic
Jacobian ∂θ/∂C, started from the affine solution converted to the
Euler-parameter form (``_candidates``; exact for coplanar samples, so no
iteration is needed there). Robust losses are handled by iteratively
reweighted least squares (IRLS): W_i ← ρ'(z_i) W_i with
z_i = r_iᵀ W_i r_i / f_scale², whose fixed point is a stationary point of the
robust Γ*.

Identifiability (docs/csm.md). Samples must include three non-collinear
points with positive weight. If all lie in one plane with unit normal n (a
1-DOF arm with cues in the cart's mid-plane: n = y_K), the data fix only the
in-plane columns of A; the out-of-plane column is then fixed by the quaternion
structure (rows of A orthogonal and of equal norm) up to a sign. The Jacobian
of q ↦ in-plane columns has determinant 16 s²(1 − (n·r3)²), so C is locally
identifiable unless the optical axis r3 is normal to the plane, but the
mirror solution (out-of-plane column negated, optical axis reflected to point
backwards) fits exactly as well. ``initial`` picks the branch: the candidate
whose optical axis is on the side of ``optical_axis(initial)`` is kept. For
coplanar samples ``initial`` is required. Degenerate or too few samples, and
a normal matrix of C whose condition exceeds 1e12 after column scaling, raise
EstimationError.

Flattening (paper §3; Skaar et al., ref. 3). Samples are replaced by
x*_i = x_i Z_i / Z_r, the image the camera would give if sample i were at the
reference depth Z_r; for exact depths the flattened samples are an exact
weak-perspective image at scale f/Z_r, which h* fits with zero residual, and
h*(P_ref, C) then equals the pinhole image of P_ref. The depths come from the
current C and an approximate focal length f0: optical axis r3 = r1 × r2 and
the fixed point Z_r = f0/s, Z_i = Z_r + r3·(P_i − P_ref). The plain update
Z_r ← f0/s has slope 1 − Z_r/Z_s at the fixed point (Z_s: the samples'
depth), so it oscillates for a reference twice as deep as the samples and
diverges beyond (the target seen from metres away). We iterate instead on the
depth Z_c of the samples' weighted centroid P_c, which the fit's scale
measures directly: a fit to samples flattened by factors F_i = Z_i/Z_r has
scale s, samples flattened to the centroid depth have scale s/F_c (the model
is homogeneous in x), so

    Z_c ← f0 F_c / s,   Z_i = Z_c + r3·(P_i − P_c),   Z_r = Z_c + r3·(P_ref − P_c),
    F_i ← Z_i / Z_r,    F_c ← Z_c / Z_r.

Its fixed point is the one above (Z_r = f0/s), it is reached in one step when
the samples share one depth, and its contraction factor is of the order of
the samples' depth spread over their depth whatever Z_r is (≈ 0.2 on the
default platform, for a 1.2 m or a 3.8 m reference; docs/csm.md). The error
rotates between depth and axis from pass to pass, so the state u = (Z_c, r3)
is advanced by Anderson mixing of the last three passes (``_next_depths``),
which halves the passes (14 → 7 to tol = 1e-10); it falls back to the plain
step whenever the fixed-point residual grew or the mixed state has a
non-positive depth. Every pass checks that the depths implied by the fit are
positive (a negative depth means the reference or the samples lie behind
the model camera, typically the mirror branch) and raises EstimationError
otherwise. The loop stops when the flattening factors and robust weights
reproduce themselves to ``tol``, i.e. the returned C is the fit to samples
flattened with the depths it implies.

Cost. The whole procedure is one compiled kernel (``ncsm.jit``). Its O(N)
work is done once per call, not once per pass: the flattening factors are
affine in the centred points, F_i = α + β·d_i, so the right-hand side of the
linear problem for any flattening is α G0 + Σ_k β_k G_k with moments
G0 = Σ (W_i x_i) ⊗ p_i and G_k = Σ d_ik (W_i x_i) ⊗ p_i accumulated in one
pass. Each pass is then O(1); convergence is tested on the bound
max_i |ΔF_i| ≤ |Δα| + ‖Δβ‖ max_i ‖d_i‖ (never looser than the exact maximum),
and depth positivity on Z_i ≥ Z_c − max_i ‖d_i‖ before any exact O(N) check.
Robust losses reweight per sample and so cost O(N) per pass.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ncsm.csm.model import _T, _C_from_rotation, matrix_derivative, srt
from ncsm.errors import EstimationError
from ncsm.jit import kernel
from ncsm.smallmat import cholesky_solve, cholesky_upper, cross, dot, gram, lstsq, matmul, matvec, norm, tmatvec

Array = NDArray[np.float64]

PLANAR_RTOL = 1e-12  # relative variance below which a principal direction of the samples counts as absent
CONDITION_LIMIT = 1e12  # scaled normal matrix of C: larger condition number = not identifiable
LM_MAX_ITERATIONS = 100
LM_XTOL = 1e-12  # Gauss–Newton step below this (relative, per parameter) = converged


# ---------------------------------------------------------------- robust losses (ρ, ρ') of z = squared residual
# Codes for the kernel, in the order of LOSSES.

@kernel
def _rho(code: int, z: float) -> tuple[float, float]:
    """ρ(z) and ρ'(z) of loss ``code`` (0 linear, 1 Huber, 2 soft-L1, 3 Cauchy) at z = squared residual."""
    if code == 1:
        if z <= 1.0:
            return z, 1.0
        r = math.sqrt(z)
        return 2.0 * r - 1.0, 1.0 / r
    if code == 2:
        t = math.sqrt(1.0 + z)
        return 2.0 * (t - 1.0), 1.0 / t
    if code == 3:
        return math.log1p(z), 1.0 / (1.0 + z)
    return z, 1.0


def _loss(code: int) -> Callable[[Array], tuple[Array, Array]]:
    def rho(z: Array) -> tuple[Array, Array]:
        pairs = [_rho(code, float(v)) for v in np.ravel(z)]
        return (np.reshape([p[0] for p in pairs], np.shape(z)), np.reshape([p[1] for p in pairs], np.shape(z)))

    return rho


LOSSES: dict[str, Callable[[Array], tuple[Array, Array]]] = {
    name: _loss(code) for code, name in enumerate(("linear", "huber", "soft_l1", "cauchy"))
}
_LOSS_CODES = {name: code for code, name in enumerate(LOSSES)}


# ---------------------------------------------------------------- results


@dataclass(frozen=True)
class Flatten:
    """Request to flatten the samples toward a reference point (paper §3).

    focal_px: approximate focal length f0 (px) of the camera.
    reference: P_ref (3,), cart frame, m: the point where the prediction must
    be pinhole-exact (the terminal tip position, or the target's current
    location estimate).
    """

    focal_px: float
    reference: Array = field(repr=True)

    def __post_init__(self) -> None:
        if not self.focal_px > 0:
            raise ValueError(f"focal_px must be > 0, got {self.focal_px}")
        ref = np.asarray(self.reference, dtype=float)
        if ref.shape != (3,) or not np.all(np.isfinite(ref)):
            raise ValueError(f"reference must be a finite point of shape (3,), got {ref!r}")
        object.__setattr__(self, "reference", ref)


@dataclass(frozen=True)
class Flattening:
    """The flattening the returned C was fitted with.

    depth_ref: Z_r (m), camera depth of the reference, and depths: Z_i (N,)
    (m), as implied by the returned C and f0. factors (N,): the flattening
    the fitted samples x*_i = x_i·factor_i were made with; they equal Z_i/Z_r
    to the ``tol`` of ``estimate`` when it succeeded.
    """

    focal_px: float
    reference: Array
    depth_ref: float
    depths: Array
    factors: Array


@dataclass(frozen=True)
class CSMFit:
    """Result of ``estimate``.

    C: (6,) with C1 ≥ 0 (−C1…−C4 is the same model). cost: Γ*(C) at the
    solution (robust: Σ f_scale² ρ(z_i); note scipy's cost is half of this).
    residuals: h*(P_i, C) − x*_i (N, 2), px, in flattened coordinates (what
    was minimised). loss_weights: IRLS factors ρ'(z_i) (N,) at the solution,
    1 for inliers and small for outliers. covariance: (6, 6) estimate
    σ̂² (Σ J_iᵀ W'_i J_i)⁻¹ with W'_i = ρ'(z_i) W_i and
    σ̂² = Σ r_iᵀ W'_i r_i / (2n − 6), n = samples with positive weight; inf
    when 2n = 6. It treats W as inverse noise covariance up to a common factor
    and the flattening as exact. condition: condition number of the
    column-scaled normal matrix (centred parametrisation). iterations:
    Levenberg–Marquardt iterations summed over passes; passes:
    flattening/IRLS passes (1 when neither applies). flattening: None when not
    requested.
    """

    C: Array
    cost: float
    residuals: Array
    loss_weights: Array
    covariance: Array
    condition: float
    success: bool
    message: str
    iterations: int
    passes: int
    flattening: Flattening | None


@kernel
def _optical_axis(C: Array) -> Array:
    """Unit optical axis r3 of the model C (``ncsm.csm.model.optical_axis`` of one C)."""
    s = C[0] * C[0] + C[1] * C[1] + C[2] * C[2] + C[3] * C[3]
    return srt(C)[2] / s  # row 2 of s·Rᵀ


# ---------------------------------------------------------------- the problem's pieces (kernels)
# Status codes: why a fit is impossible (the Python wrapper turns them into EstimationError messages).
OK, TOO_FEW, COLLINEAR, COPLANAR, SINGULAR_AFFINE, SINGULAR_C, ZERO_SCALE, NO_BRANCH, NEGATIVE_DEPTH, \
    NOT_IDENTIFIABLE = range(10)


# ---------------------------------------------------------------- moments: all Γ* needs of the samples
# Γ*, its normal equations and its flattened right-hand sides are sums over the samples of products of
# W_i, W_i x_i and x_iᵀW_i x_i with the monomials μ(P_i) = (1, X, Y, Z, XX, XY, XZ, YY, YZ, ZZ) of the
# cue positions (the flattening factors are affine in P_i). So the 6×10 matrix of moments
# M = Σ_i s_i μ(P_i)ᵀ, s_i = (W_xx, W_xy, W_yy, (W x)_x, (W x)_y, xᵀW x), is a sufficient statistic:
# a fit costs O(N) once (or nothing, when the caller keeps per-sample moments) and O(1) per pass.
W_XX, W_XY, W_YY, WX_X, WX_Y, XWX = range(6)  # rows of M
N_MU = 10


@kernel
def moments(P: Array, x: Array, W: Array) -> Array:
    """M (6, 10) of points P (N, 3) (m), images x (N, 2) (px) and weights W (N, 3) = (W_xx, W_xy, W_yy)."""
    M = np.zeros((6, N_MU))
    mu = np.empty(N_MU)
    sv = np.empty(6)
    for i in range(P.shape[0]):
        X, Y, Z = P[i, 0], P[i, 1], P[i, 2]
        mu[0], mu[1], mu[2], mu[3] = 1.0, X, Y, Z
        mu[4], mu[5], mu[6], mu[7], mu[8], mu[9] = X * X, X * Y, X * Z, Y * Y, Y * Z, Z * Z
        wxx, wxy, wyy = W[i, 0], W[i, 1], W[i, 2]
        wx0 = wxx * x[i, 0] + wxy * x[i, 1]
        wx1 = wxy * x[i, 0] + wyy * x[i, 1]
        sv[0], sv[1], sv[2], sv[3], sv[4], sv[5] = wxx, wxy, wyy, wx0, wx1, x[i, 0] * wx0 + x[i, 1] * wx1
        for a in range(6):
            for j in range(N_MU):
                M[a, j] += sv[a] * mu[j]
    return M


@kernel
def _centred(row: Array, c: Array) -> tuple[float, Array, Array]:
    """A moment row about the point c: Σ s, Σ s (P − c) (3,) and Σ s (P − c)(P − c)ᵀ (3, 3)."""
    s0 = row[0]
    s1 = row[1:4]
    S2 = np.empty((3, 3))
    S2[0, 0], S2[0, 1], S2[0, 2] = row[4], row[5], row[6]
    S2[1, 0], S2[1, 1], S2[1, 2] = row[5], row[7], row[8]
    S2[2, 0], S2[2, 1], S2[2, 2] = row[6], row[8], row[9]
    f = s1 - s0 * c
    D = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            D[i, j] = S2[i, j] - c[i] * s1[j] - s1[i] * c[j] + s0 * c[i] * c[j]
    return s0, f, D


@kernel
def _geometry(M: Array, n_pos: int) -> tuple[int, float, Array, Array, int]:
    """The weighted centroid P_c (3,) of the samples (weights ω = ½ tr W), their principal axes (3, 3) by
    decreasing spread (third = first × second), and k = 2 for coplanar samples, else 3."""
    c = np.zeros(3)
    axes = np.zeros((3, 3))
    if n_pos < 3:
        return TOO_FEW, float(n_pos), c, axes, 0
    omega = 0.5 * (M[W_XX] + M[W_YY])
    c = omega[1:4] / omega[0]
    _, _, S = _centred(omega, c)
    lam, vec = np.linalg.eigh(S)  # ascending
    if lam[1] <= PLANAR_RTOL * lam[2]:
        return COLLINEAR, 0.0, c, axes, 0
    for j in range(3):
        axes[:, j] = vec[:, 2 - j]
    axes[:, 2] = cross(axes[:, 0], axes[:, 1])  # right-handed
    return OK, 0.0, c, axes, 2 if lam[0] <= PLANAR_RTOL * lam[2] else 3


@kernel
def _permutation(k: int) -> Array:
    """From the order (row x of [A·B, c], row y of [A·B, c]) to the order of θ = (A·B x, A·B y, c'x, c'y)."""
    m = k + 1
    perm = np.empty(2 * m, dtype=np.int64)
    for j in range(k):
        perm[j] = j
        perm[k + j] = m + j
    perm[2 * k], perm[2 * k + 1] = k, m + k
    return perm


@kernel
def _block(row: Array, c: Array, axes: Array, k: int) -> Array:
    """Σ s p pᵀ (k+1, k+1) of a moment row, p = (Bᵀ(P − P_c), 1): the centred points in the basis, and 1."""
    s0, f, D = _centred(row, c)
    m = k + 1
    out = np.empty((m, m))
    for a in range(k):
        for b in range(k):
            acc = 0.0
            for i in range(3):
                for j in range(3):
                    acc += axes[i, a] * D[i, j] * axes[j, b]
            out[a, b] = acc
        out[a, k] = out[k, a] = dot(axes[:, a], f)
    out[k, k] = s0
    return out


@kernel
def _normal(M: Array, c: Array, axes: Array, k: int) -> tuple[Array, bool]:
    """Upper Cholesky factor Lᵀ, in the order of θ, of the normal matrix of θ (it does not depend on the
    images): blocks Σ W_ab p pᵀ."""
    m = k + 1
    H = np.empty((2 * m, 2 * m))
    H[:m, :m] = _block(M[W_XX], c, axes, k)
    H[:m, m:] = _block(M[W_XY], c, axes, k)
    H[m:, :m] = H[:m, m:].T
    H[m:, m:] = _block(M[W_YY], c, axes, k)
    perm = _permutation(k)
    Hp = np.empty((2 * m, 2 * m))
    for a in range(2 * m):
        for b in range(2 * m):
            Hp[a, b] = H[perm[a], perm[b]]
    return cholesky_upper(Hp)


@kernel
def _right_hand_sides(M: Array, c: Array, axes: Array, k: int) -> Array:
    """G (4, 2(k+1)) in the order of θ: row 0 Σ (W_i x_i) ⊗ p_i, rows 1–3 Σ d_ij (W_i x_i) ⊗ p_i.

    The right-hand side of the affine problem for images flattened by α + β·d_i is α G[0] + β·G[1:]."""
    m = k + 1
    G = np.empty((4, 2 * m))
    for a in range(2):
        s0, f, D = _centred(M[WX_X + a], c)
        for j in range(k):
            G[0, a * m + j] = dot(axes[:, j], f)
            for r in range(3):
                G[1 + r, a * m + j] = dot(axes[:, j], D[:, r])
        G[0, a * m + k] = s0
        for r in range(3):
            G[1 + r, a * m + k] = f[r]
    perm = _permutation(k)
    out = np.empty_like(G)
    for a in range(2 * m):
        out[:, a] = G[:, perm[a]]
    return out


@kernel
def _moment_cost(M: Array, c: Array, Cc: Array, alpha: float, beta: Array) -> float:
    """Γ* = Σ z_i (linear loss) from the moments, for centred C' and images flattened by α + β·d_i.

    z = yᵀWy − 2F yᵀWx + F² xᵀWx with y = A d + c' and F = α + β·d. It is a difference of sums of the
    squared images (~1e5 px²), so it is exact to ~1e-16 of those, not of Γ* itself."""
    A = srt(Cc)
    cp = Cc[4:6]
    total = 0.0
    for a in range(2):
        for b in range(2):
            s0, f, D = _centred(M[W_XX + a + b], c)
            total += dot(A[a], matvec(D, A[b])) + cp[b] * dot(A[a], f) + cp[a] * dot(A[b], f) + cp[a] * cp[b] * s0
        s0, f, D = _centred(M[WX_X + a], c)
        total -= 2.0 * (alpha * (dot(A[a], f) + cp[a] * s0) + dot(beta, matvec(D, A[a])) + cp[a] * dot(beta, f))
    s0, f, D = _centred(M[XWX], c)
    return total + alpha * alpha * s0 + 2.0 * alpha * dot(beta, f) + dot(beta, matvec(D, beta))


@kernel
def _extremes(v: Array, lo: Array, hi: Array, c: Array) -> tuple[float, float]:
    """min and max of v·(P − c) over the box [lo, hi] that holds every sample (at its corners)."""
    low = high = 0.0
    for j in range(3):
        a, b = v[j] * (lo[j] - c[j]), v[j] * (hi[j] - c[j])
        low += min(a, b)
        high += max(a, b)
    return low, high


@kernel
def _derivative_operator(axes: Array, k: int) -> Array:
    """DB (4, 4, 2, k): ∂(A·B)[i, b]/∂q_kk = Σ_l q_l DB[l, kk, i, b] for the basis B = axes[:, :k]."""
    DB = np.zeros((4, 4, 2, k))
    for m in range(4):
        for kk in range(4):
            for i in range(2):
                for b in range(k):
                    for j in range(3):
                        DB[m, kk, i, b] += 2.0 * _T[m, kk, i, j] * axes[j, b]
    return DB


@kernel
def _residual(Cc: Array, DB: Array, Lt: Array, Lt_theta_hat: Array, k: int) -> tuple[Array, Array]:
    """e = Lᵀθ(C') − Lᵀθ̂ (2k+2,) and ∂e/∂C' (2k+2, 6) for centred C' = (q, c')."""
    k2 = 2 * k
    n = k2 + 2
    dA = np.zeros((4, k2))  # ∂(rows of A·B)/∂q
    for kk in range(4):
        for i in range(2):
            for b in range(k):
                acc = 0.0
                for m in range(4):
                    acc += Cc[m] * DB[m, kk, i, b]
                dA[kk, i * k + b] = acc
    theta = np.empty(n)
    for j in range(k2):  # A is quadratic in q: A = ½ Σ q_k ∂A/∂q_k
        acc = 0.0
        for kk in range(4):
            acc += Cc[kk] * dA[kk, j]
        theta[j] = 0.5 * acc
    theta[k2], theta[k2 + 1] = Cc[4], Cc[5]
    e = matvec(Lt, theta) - Lt_theta_hat
    J = np.zeros((n, 6))
    for r in range(n):
        for kk in range(4):
            acc = 0.0
            for j in range(k2):
                acc += Lt[r, j] * dA[kk, j]
            J[r, kk] = acc
        J[r, 4], J[r, 5] = Lt[r, k2], Lt[r, k2 + 1]
    return e, J


@kernel
def _refine(C0: Array, DB: Array, Lt: Array, Lt_theta_hat: Array, k: int) -> tuple[Array, float, Array, int, bool, bool]:
    """Levenberg–Marquardt on ‖Lᵀθ(C') − Lᵀθ̂‖² from C'.

    Returns C', that excess cost, the normal matrix (6, 6) of C' at the
    solution, the iterations, whether the Gauss–Newton step vanished
    (|step_i| ≤ LM_XTOL (|C'_i| + 1)), and ok False if the normal matrix was singular.
    """
    Cc = C0.copy()
    e, J = _residual(Cc, DB, Lt, Lt_theta_hat, k)
    cost = dot(e, e)
    lam = 1e-3
    for it in range(LM_MAX_ITERATIONS + 1):
        g = tmatvec(J, e)
        N = gram(J)
        U, ok = cholesky_upper(N)
        if not ok:
            return Cc, cost, N, it, False, False
        step = cholesky_solve(U, g)
        small = True
        for i in range(6):
            if abs(step[i]) > LM_XTOL * (abs(Cc[i]) + 1.0):
                small = False
        if small:
            return Cc, cost, N, it, True, True
        if it == LM_MAX_ITERATIONS:
            break
        while True:
            damped = N.copy()
            for i in range(6):
                damped[i, i] *= 1.0 + lam
            U, ok = cholesky_upper(damped)
            if not ok:
                return Cc, cost, N, it, False, False
            C_try = Cc - cholesky_solve(U, g)
            e_try, J_try = _residual(C_try, DB, Lt, Lt_theta_hat, k)
            cost_try = dot(e_try, e_try)
            if cost_try < cost:
                Cc, e, J, cost = C_try, e_try, J_try, cost_try
                lam = max(lam / 10.0, 1e-12)
                break
            lam *= 10.0
            if lam > 1e16:  # no decrease along any damped step: numerically at the minimum
                return Cc, cost, N, it, True, True
    return Cc, cost, gram(J), LM_MAX_ITERATIONS, False, True


@kernel
def _candidates(theta_hat: Array, axes: Array, k: int, axis: Array, has_axis: bool) -> tuple[int, Array]:
    """Euler-parameter starts (centred C', one per row) from the affine solution θ̂, on the branch of
    ``axis`` if ``has_axis``; the status is ZERO_SCALE when the images do not vary with the points.

    The mirror completions of the two dominant in-plane columns (a_in, b_in)
    along the third principal axis n: a = a_in ± αn, b = b_in ± βn with a·b = 0
    and |a| = |b|, i.e. (α + iβ)² = |b_in|² − |a_in|² − 2i a_in·b_in; exact
    for coplanar samples. Their optical axes are r3 and −r3 + 2(r3·n)n (the
    mirror image, pointing backwards). For non-planar samples also the
    nearest Euler-parameter form s[r1; r2] of the full affine matrix (SVD).
    """
    out = np.empty((3, 6))
    n_out = 0
    normal = axes[:, 2]
    offset = theta_hat[2 * k:2 * k + 2].copy()
    a_in = axes[:, 0] * theta_hat[0] + axes[:, 1] * theta_hat[1]
    b_in = axes[:, 0] * theta_hat[k] + axes[:, 1] * theta_hat[k + 1]
    z = cmath.sqrt(complex(dot(b_in, b_in) - dot(a_in, a_in), -2.0 * dot(a_in, b_in)))
    a = a_in + z.real * normal
    b = b_in + z.imag * normal
    s = norm(a)
    if not s > 0:
        return ZERO_SCALE, out
    r3 = cross(a, b) / (s * s)
    r3_mirror = 2.0 * dot(r3, normal) * normal - r3
    R = np.empty((3, 3))
    for sgn in (1.0, -1.0):
        axis_ = r3 if sgn > 0 else r3_mirror
        if has_axis and not dot(axis_, axis) > 0:
            continue
        R[:, 0] = (a_in + sgn * z.real * normal) / s
        R[:, 1] = (b_in + sgn * z.imag * normal) / s
        R[:, 2] = axis_
        out[n_out] = _C_from_rotation(R, s, offset)
        n_out += 1
    if k == 3:
        M = np.empty((2, 3))
        for i in range(2):
            for j in range(3):
                M[i, j] = theta_hat[i * 3] * axes[j, 0] + theta_hat[i * 3 + 1] * axes[j, 1] + theta_hat[i * 3 + 2] * axes[j, 2]
        U, sv, Vt = np.linalg.svd(M, full_matrices=False)
        rows = matmul(U, Vt)
        r3_full = cross(rows[0], rows[1])
        if not has_axis or dot(r3_full, axis) > 0:
            R[:, 0], R[:, 1], R[:, 2] = rows[0], rows[1], r3_full
            out[n_out] = _C_from_rotation(R, 0.5 * (sv[0] + sv[1]), offset)
            n_out += 1
    return OK, out[:n_out]


@kernel
def _fit(G: Array, alpha: float, beta: Array, Lt: Array, DB: Array, axes: Array, k: int, axis: Array,
         has_axis: bool) -> tuple[int, Array, Array, int, bool]:
    """Best centred C' on the branch of ``axis`` for images flattened by α + β·d_i (moments G).

    Returns the status, C', its normal matrix (6, 6), the LM iterations over all candidates and convergence.
    """
    g = alpha * G[0] + beta[0] * G[1] + beta[1] * G[2] + beta[2] * G[3]
    theta_hat = cholesky_solve(Lt, g)
    Lt_theta_hat = matvec(Lt, theta_hat)
    status, cands = _candidates(theta_hat, axes, k, axis, has_axis)
    best_C = np.zeros(6)
    best_N = np.zeros((6, 6))
    if status != OK:
        return status, best_C, best_N, 0, False
    best_cost = math.inf
    found = False
    converged = False
    total = 0
    for c in range(cands.shape[0]):
        Cc, cost, N, iters, conv, ok = _refine(cands[c], DB, Lt, Lt_theta_hat, k)
        total += iters
        if not ok:
            return SINGULAR_C, best_C, best_N, total, False
        if has_axis and iters > 0 and dot(_optical_axis(Cc), axis) <= 0:
            continue
        if not found or cost < best_cost:
            best_C, best_N, best_cost, converged, found = Cc, N, cost, conv, True
    if not found:
        return NO_BRANCH, best_C, best_N, total, False
    return OK, best_C, best_N, total, converged


@kernel
def _depth_state(u: Array, centroid: Array, reference: Array) -> tuple[float, Array, float]:
    """A flattening state u = (Z_c, r3) (4,): the centroid depth Z_c (m), the unit axis, and Z_r (m)."""
    r3 = u[1:] / norm(u[1:])
    return u[0], r3, u[0] + dot(reference - centroid, r3)


@kernel
def _positive(u0: float, r3: Array, Z_r: float, lo: Array, hi: Array, c: Array) -> bool:
    """Whether the reference and the whole box of samples are in front of the model camera (depth > 0)."""
    return Z_r > 0 and u0 + _extremes(r3, lo, hi, c)[0] > 0


@kernel
def _next_state(hu: Array, hg: Array, n: int, implied: Array, centroid: Array, reference: Array, lo: Array,
                hi: Array) -> tuple[Array, int]:
    """Next flattening state: Anderson mixing (type II, memory 2) of the last n states u_j (rows of hu) and
    their images g_j = G(u_j) (rows of hg); returns the state and how many history rows to keep.

    The plain fixed-point step (``implied``, from g of the last pass) contracts
    but rotates (the error alternates between depth and axis); mixing the last
    three passes removes that and halves the passes. Safeguards: the plain step
    is taken when fewer than two passes are known, when the fixed-point
    residual |g − u| grew (history restarted), or when the mixed state gives a
    non-positive depth.
    """
    f = hg[:n] - hu[:n]
    if n < 2 or norm(f[n - 1]) > norm(f[n - 2]):
        return implied, 1
    dF = np.empty((4, n - 1))
    dG = np.empty((4, n - 1))
    for j in range(n - 1):
        dF[:, j] = f[j + 1] - f[j]
        dG[:, j] = hg[j + 1] - hg[j]
    gamma = lstsq(dF, f[n - 1])
    mixed = hg[n - 1] - matvec(dG, gamma)
    u0, r3, Z_r = _depth_state(mixed, centroid, reference)
    if _positive(u0, r3, Z_r, lo, hi, centroid):
        return mixed, n
    return implied, n


@kernel
def _solve(M: Array, n_pos: int, lo: Array, hi: Array, axis: Array, has_axis: bool, flatten: bool, f0: float,
           reference: Array, tol: float, max_passes: int, P: Array, x: Array, W: Array, loss: int, f_scale: float,
           u_start: Array, warm: bool):
    """The pass loop of ``estimate`` (module docstring) on the moments M of the samples.

    P, x, W (per sample) are read only for a robust loss (``loss`` ≠ 0), whose weights change per sample
    and pass. With ``warm`` the first pass is flattened by the state ``u_start`` (the state a previous fit
    of nearly the same samples implied) instead of starting from the raw images: a refit after one more
    sample then takes two or three passes instead of seven. Returns (status, payload (2,), C' (centred),
    its normal matrix (6, 6), the centroid, LM iterations, passes, success, the last pass's flattening
    α, β, the implied state u (4,) and the robust weights (N,)). On failure only status and payload count.
    """
    payload = np.zeros(2)
    loss_w = np.ones(P.shape[0])
    status, count, c, axes, k = _geometry(M, n_pos)
    empty = (np.zeros(6), np.zeros((6, 6)), c, 0, 0, False, 1.0, np.zeros(3), np.zeros(4), loss_w)
    if status != OK:
        payload[0] = count
        return (status, payload, *empty)
    if k == 2 and not has_axis:
        return (COPLANAR, payload, *empty)
    DB = _derivative_operator(axes, k)
    Lt, ok = _normal(M, c, axes, k)
    if not ok:
        return (SINGULAR_AFFINE, payload, *empty)
    G = _right_hand_sides(M, c, axes, k)
    axis = axis.copy()
    # Flattening of the current pass: F_i = alpha + beta·d_i (1 for the raw first pass), from the state u.
    alpha, beta = 1.0, np.zeros(3)
    alpha_pass, beta_pass = alpha, beta
    used = False
    u_used, implied_u = np.zeros(4), np.zeros(4)
    hu, hg = np.zeros((3, 4)), np.zeros((3, 4))
    n_hist = 0
    lm_total = passes = 0
    change = math.inf
    Cc, N6, converged = np.zeros(6), np.zeros((6, 6)), False
    Wl = W.copy()
    if flatten and warm:
        u_used = u_start.copy()
        u0, r3, Z_r = _depth_state(u_used, c, reference)
        if _positive(u0, r3, Z_r, lo, hi, c):
            alpha, beta = u0 / Z_r, r3 / Z_r
            used = True
    while passes < max_passes:
        passes += 1
        alpha_pass, beta_pass = alpha, beta  # this pass's flattening (alpha, beta move on to the next one)
        status, Cc, N6, iters, converged = _fit(G, alpha, beta, Lt, DB, axes, k, axis, has_axis)
        lm_total += iters
        if status != OK:
            return (status, payload, *empty)
        change = 0.0
        if flatten or loss != 0:  # another pass may follow: keep its branch
            axis = _optical_axis(Cc)
            has_axis = True
        if flatten:
            F_c = alpha if used else 1.0  # Z_c/Z_r of the current flattening
            implied_u = np.empty(4)
            implied_u[0] = f0 * F_c / dot(Cc[:4], Cc[:4])  # Z_c = f0 F_c / s
            implied_u[1:] = axis
            u0, r3, Z_r = _depth_state(implied_u, c, reference)
            if not _positive(u0, r3, Z_r, lo, hi, c):
                payload[0], payload[1] = Z_r, u0 + _extremes(r3, lo, hi, c)[0]
                return (NEGATIVE_DEPTH, payload, *empty)
            d_alpha = u0 / Z_r - alpha
            low, high = _extremes(r3 / Z_r - beta, lo, hi, c)
            change = max(abs(d_alpha + low), abs(d_alpha + high))  # ≥ max_i |ΔF_i|
        if loss != 0:
            A = srt(Cc)
            new_max = 0.0
            for i in range(P.shape[0]):
                d = P[i] - c
                F = alpha + dot(beta, d) if flatten else 1.0
                r0 = dot(A[0], d) + Cc[4] - F * x[i, 0]
                r1 = dot(A[1], d) + Cc[5] - F * x[i, 1]
                z = (r0 * (W[i, 0] * r0 + W[i, 1] * r1) + r1 * (W[i, 1] * r0 + W[i, 2] * r1)) / (f_scale * f_scale)
                w_new = _rho(loss, z)[1]
                new_max = max(new_max, abs(w_new - loss_w[i]))
                loss_w[i] = w_new
            change = max(change, new_max)
        if change <= tol:
            break
        if loss != 0:
            for i in range(P.shape[0]):
                for j in range(3):
                    Wl[i, j] = W[i, j] * loss_w[i]
            Mw = moments(P, x, Wl)
            Lt, ok = _normal(Mw, c, axes, k)
            if not ok:
                return (SINGULAR_AFFINE, payload, *empty)
            G = _right_hand_sides(Mw, c, axes, k)
        if flatten:
            nxt = implied_u
            if used:  # the raw first pass has no state u
                if n_hist == 3:
                    hu[:2], hg[:2] = hu[1:].copy(), hg[1:].copy()
                    n_hist = 2
                hu[n_hist], hg[n_hist] = u_used, implied_u
                n_hist += 1
                nxt, keep = _next_state(hu, hg, n_hist, implied_u, c, reference, lo, hi)
                if keep < n_hist:
                    hu[0], hg[0] = hu[n_hist - 1].copy(), hg[n_hist - 1].copy()
                    n_hist = 1
            u_used = nxt.copy()
            u0, r3, Z_r = _depth_state(u_used, c, reference)
            alpha, beta = u0 / Z_r, r3 / Z_r
            used = True
    success = change <= tol and converged
    return (OK, payload, Cc, N6, c, lm_total, passes, success, alpha_pass, beta_pass, implied_u, loss_w)


@kernel
def _uncentre(Cc: Array, N6: Array, c: Array, origin: Array) -> tuple[Array, float, Array]:
    """C (6,) with C1 ≥ 0 from the centred C' (c = c' − A P_c, P_c = origin + c); the condition of the
    column-scaled normal matrix; and (Σ J_iᵀ W_i J_i)⁻¹ of C (6, 6), to be scaled by σ̂²."""
    sign = -1.0 if Cc[0] < 0 else 1.0
    dA = matrix_derivative(Cc)
    A = srt(Cc)
    P_c = origin + c
    C = np.empty(6)
    C[:4] = sign * Cc[:4]
    C[4] = Cc[4] - dot(A[0], P_c)
    C[5] = Cc[5] - dot(A[1], P_c)
    dsc = 1.0 / np.sqrt(np.diag(N6))
    lam, V = np.linalg.eigh(N6 * np.outer(dsc, dsc))
    condition = lam[-1] / lam[0] if lam[0] > 0 else math.inf
    # C = T(C'): ∂(C5, C6)/∂q = −(∂A/∂q) P_c; the sign flip of q is diag(sign).
    T = np.eye(6)
    for kk in range(4):
        T[kk, kk] = sign
        for i in range(2):
            T[4 + i, kk] = -dot(dA[kk, i], P_c)
    Gm = matmul(T * dsc, V)
    return C, condition, matmul(Gm / lam, Gm.T.copy())


@kernel
def _per_sample(P: Array, x: Array, W: Array, C: Array, c: Array, origin: Array, flatten: bool, alpha: float,
                beta: Array, u: Array, reference: Array, loss: int, f_scale: float, loss_w: Array):
    """Per-sample results of a fit: residuals (N, 2), flattening factors and implied depths (N,), and
    Γ* and Σ ρ'(z_i) z_i evaluated sample by sample (exact to rounding)."""
    N = P.shape[0]
    A = srt(C)
    r = np.empty((N, 2))
    factors = np.ones(N)
    depths = np.zeros(N)
    u0, r3, _ = _depth_state(u, c, reference) if flatten else (0.0, np.zeros(3), 0.0)
    cost = weighted = 0.0
    for i in range(N):
        d = P[i] - origin - c
        if flatten:
            factors[i] = alpha + dot(beta, d)
            depths[i] = u0 + dot(r3, d)
        for j in range(2):
            r[i, j] = dot(A[j], P[i]) + C[4 + j] - factors[i] * x[i, j]
        z = r[i, 0] * (W[i, 0] * r[i, 0] + W[i, 1] * r[i, 1]) + r[i, 1] * (W[i, 1] * r[i, 0] + W[i, 2] * r[i, 1])
        cost += f_scale * f_scale * _rho(loss, z / (f_scale * f_scale))[0]
        weighted += loss_w[i] * z
    return r, factors, depths, cost, weighted


# ---------------------------------------------------------------- public

_MESSAGES = {
    TOO_FEW: "need at least 3 samples with positive weight to estimate C, got {0:.0f}",
    COLLINEAR: "samples are collinear in the cart frame (e.g. cues on the link axis at one θ3): C is not identifiable",
    COPLANAR: "samples are coplanar: C is determined only up to its mirror branch (optical axis reflected); "
              "pass `initial` (e.g. initial_from_camera of the nominal camera) to choose it",
    SINGULAR_AFFINE: "the weighted samples do not constrain an affine camera (singular normal matrix)",
    SINGULAR_C: "C is not identifiable from these samples: singular normal matrix of C",
    ZERO_SCALE: "the images do not vary with the points: the model's scale is zero",
    NO_BRANCH: "no solution on the branch of `initial`: the samples put the optical axis the other way",
    NEGATIVE_DEPTH: "flattening gives a non-positive depth (Z_r = {0:.3g} m, nearest sample depth ≥ {1:.3g} m): the "
                    "reference or the samples lie behind the model camera (mirror branch of C?)",
    NOT_IDENTIFIABLE: "C is not identifiable from these samples: condition number {0:.3g} of the normal matrix "
                      "(e.g. optical axis normal to the plane of coplanar samples)",
}


@dataclass(frozen=True)
class Moments:
    """The sufficient statistics of a set of weighted samples for Γ* (see ``moments``).

    M: (6, 10) moments of the positions relative to ``origin`` (3,), m; n_positive: samples with
    positive weight; lo, hi: (3,) a box relative to ``origin`` that holds every sample (depth and
    convergence bounds). Moments of disjoint sample sets with the same origin add.
    """

    M: Array
    n_positive: int
    lo: Array
    hi: Array
    origin: Array

    @property
    def rounding(self) -> float:
        """How exact a cost from these moments is (px²): a margin of ~50 ε over Σ xᵀWx, the size of the
        sums whose difference it is."""
        return 1e-14 * float(abs(self.M[XWX, 0]))

    @classmethod
    def of(cls, P: ArrayLike, x: ArrayLike, weights: ArrayLike | None = None,
           origin: ArrayLike | None = None) -> Moments:
        """The moments of samples P (N, 3), x (N, 2) with weights as ``estimate`` takes them.

        origin (3,): the point the positions are taken relative to (default: their mean); any point near
        the samples keeps the sums well conditioned."""
        P, x, W = _check_inputs(P, x, weights)
        o = P.mean(axis=0) if origin is None else np.asarray(origin, dtype=float)
        return cls._of(P, x, W, o)

    @classmethod
    def _of(cls, P: Array, x: Array, W: Array, origin: Array) -> Moments:
        Po = P - origin
        return cls(M=moments(Po, x, W), n_positive=int(np.count_nonzero(W[:, 0] + W[:, 2] > 0)),
                   lo=Po.min(axis=0), hi=Po.max(axis=0), origin=origin)


def _check_inputs(P: ArrayLike, x: ArrayLike, weights: ArrayLike | None) -> tuple[Array, Array, Array]:
    """P (N, 3), x (N, 2) and the weights as (N, 3) rows (W_xx, W_xy, W_yy); ValueError if malformed."""
    P = np.ascontiguousarray(P, dtype=float)
    x = np.ascontiguousarray(x, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or x.shape != (len(P), 2):
        raise ValueError(f"need P of shape (N, 3) and x of shape (N, 2), got {P.shape} and {x.shape}")
    if not (np.isfinite(P).all() and np.isfinite(x).all()):
        raise ValueError("P and x must be finite (drop undetected samples before estimating)")
    W = np.zeros((len(P), 3))
    if weights is None:
        W[:, 0] = W[:, 2] = 1.0
        return P, x, W
    w = np.asarray(weights, dtype=float)
    if w.shape == (len(P),):
        if not (np.isfinite(w).all() and (w >= 0).all()):
            raise ValueError("scalar weights must be finite and >= 0")
        W[:, 0] = W[:, 2] = w
        return P, x, W
    if w.shape == (len(P), 2, 2):
        if not (np.isfinite(w).all() and np.allclose(w, np.swapaxes(w, 1, 2))) or np.any(
            np.linalg.eigvalsh(w) < -1e-12 * np.abs(w).max()
        ):
            raise ValueError("2×2 weights must be finite, symmetric and positive semidefinite")
        W[:, 0], W[:, 1], W[:, 2] = w[:, 0, 0], 0.5 * (w[:, 0, 1] + w[:, 1, 0]), w[:, 1, 1]
        return P, x, W
    raise ValueError(f"weights must have shape (N,) or (N, 2, 2), got {w.shape}")


_NO_SAMPLES = (np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 3)))
TOL, MAX_PASSES = 1e-10, 100  # ``estimate``'s defaults: convergence of the flattening factors, passes


@kernel
def _checked_solve(M: Array, n_pos: int, lo: Array, hi: Array, axis: Array, has_axis: bool, flatten: bool,
                   f0: float, reference: Array, tol: float, max_passes: int, P: Array, x: Array, W: Array, loss: int,
                   f_scale: float, origin: Array):
    """``_solve`` (cold) and its C uncentred from ``origin`` (``_uncentre``), judged identifiable: (status,
    payload, C, condition, (Σ J_iᵀ W_i J_i)⁻¹, ``_solve``'s outputs); NOT_IDENTIFIABLE with the condition in
    the payload beyond CONDITION_LIMIT. On failure only status and payload count."""
    out = _solve(M, n_pos, lo, hi, axis, has_axis, flatten, f0, reference, tol, max_passes, P, x, W, loss, f_scale,
                 np.zeros(4), False)
    status, payload = out[0], out[1]
    if status != OK:
        return status, payload, np.zeros(6), math.inf, np.zeros((6, 6)), out
    C, condition, inverse = _uncentre(out[2], out[3], out[4], origin)
    if not condition <= CONDITION_LIMIT:
        payload[0] = condition
        return NOT_IDENTIFIABLE, payload, C, condition, inverse, out
    return OK, payload, C, condition, inverse, out


@kernel
def flattened_cost(M: Array, n_pos: int, lo: Array, hi: Array, axis: Array, f0: float, reference: Array,
                   origin: Array) -> tuple[int, Array, float]:
    """Γ* of ``estimate_moments`` of the moments M (``Moments`` fields) on the branch of ``axis``, flattened
    for the focal length f0 (px) toward ``reference`` (m, relative to ``origin``), at the default TOL and
    MAX_PASSES: (status, payload, cost; NaN unless OK). ``estimate_focal``'s objective in one call (its
    Brent search evaluates it a dozen times per camera)."""
    empty3, empty2 = np.zeros((0, 3)), np.zeros((0, 2))
    status, payload, _, _, _, out = _checked_solve(M, n_pos, lo, hi, axis, True, True, f0, reference, TOL,
                                                   MAX_PASSES, empty3, empty2, empty3, 0, 1.0, origin)
    if status != OK:
        return status, payload, math.nan
    return OK, payload, _moment_cost(M, out[4], out[2], out[8], out[9])


def raise_for(status: int, payload: Array) -> None:
    """Raise EstimationError with the reason a kernel's status gives (nothing when OK)."""
    if status != OK:
        raise EstimationError(_MESSAGES[status].format(*payload))


def _run(mo: Moments, initial: ArrayLike | None, flatten: Flatten | None, tol: float, max_passes: int,
         samples: tuple[Array, Array, Array] = _NO_SAMPLES, loss: str = "linear", f_scale: float = 1.0):
    """Solve from the moments; raise EstimationError with the kernel's reason."""
    axis = np.zeros(3) if initial is None else _optical_axis(np.ascontiguousarray(initial, dtype=float))
    ref = np.zeros(3) if flatten is None else flatten.reference - mo.origin
    f0 = 1.0 if flatten is None else float(flatten.focal_px)
    status, payload, C, condition, inverse, out = _checked_solve(
        mo.M, mo.n_positive, mo.lo, mo.hi, axis, initial is not None, flatten is not None, f0, ref, float(tol),
        int(max_passes), *samples, _LOSS_CODES[loss], float(f_scale), mo.origin)
    raise_for(status, payload)
    return C, condition, inverse, ref, out


def _fit_result(C: Array, cost: float, weighted: float, condition: float, inverse: Array, n_positive: int,
                out: tuple, flattening: Flattening | None, residuals: Array | None,
                loss_weights: Array | None) -> CSMFit:
    dof = 2 * n_positive - 6
    covariance = inverse * (weighted / dof) if dof > 0 else np.full((6, 6), np.inf)
    success = bool(out[7])
    return CSMFit(C=C, cost=float(cost), residuals=residuals, loss_weights=loss_weights, covariance=covariance,
                  condition=float(condition), success=success,
                  message="converged" if success else "not converged: raise max_passes or check the samples",
                  iterations=int(out[5]), passes=int(out[6]), flattening=flattening)


def estimate(
    P: ArrayLike,
    x: ArrayLike,
    weights: ArrayLike | None = None,
    initial: ArrayLike | None = None,
    flatten: Flatten | None = None,
    loss: str = "linear",
    f_scale: float = 1.0,
    tol: float = TOL,
    max_passes: int = MAX_PASSES,
) -> CSMFit:
    """Estimate C from samples (paper §3, Γ*; module docstring for the method).

    P: cart-frame cue positions (N, 3), m. x: their camera-space images
    (N, 2), px relative to the principal point. weights: None (all 1),
    scalars (N,) or symmetric 2×2 matrices (N, 2, 2), e.g. from
    ``weights_by_proximity`` × ``weights_by_recency``. initial: a C (6,) on
    the wanted branch, e.g. ``initial_from_camera`` of the nominal camera;
    only its optical axis is used, to select the branch; required when the
    samples are coplanar. flatten: a ``Flatten`` request, or None for the
    plain (unflattened) fit. loss: "linear", "huber", "soft_l1" or "cauchy",
    applied per sample to z = rᵀWr/f_scale² (f_scale in px). tol: convergence
    of the flattening factors and IRLS weights. max_passes: limit on those
    passes; when reached the result has success False.

    Raises EstimationError for too few, collinear or unidentifiable samples,
    a missing branch choice for coplanar samples, or a non-positive
    flattening depth; ValueError for malformed input.
    """
    P, x, W = _check_inputs(P, x, weights)
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    if not f_scale > 0:
        raise ValueError(f"f_scale must be > 0, got {f_scale}")
    mo = Moments._of(P, x, W, P.mean(axis=0))
    C, condition, inverse, ref, out = _run(mo, initial, flatten, tol, max_passes, (P - mo.origin, x, W), loss, f_scale)
    c, alpha, beta, u, loss_w = out[4], out[8], out[9], out[10], out[11]
    r, factors, depths, cost, weighted = _per_sample(P, x, W, C, c, mo.origin, flatten is not None, alpha, beta, u,
                                                     ref, _LOSS_CODES[loss], float(f_scale), loss_w)
    flattening = None
    if flatten is not None:
        Z_r = _depth_state(u, c, ref)[2]
        flattening = Flattening(float(flatten.focal_px), flatten.reference, float(Z_r), depths, factors)
    return _fit_result(C, cost, weighted, condition, inverse, mo.n_positive, out, flattening, r, loss_w)


def estimate_moments(mo: Moments, initial: ArrayLike | None = None, flatten: Flatten | None = None,
                     tol: float = TOL, max_passes: int = MAX_PASSES) -> CSMFit:
    """``estimate`` (linear loss) from the samples' moments alone: O(1) in the number of samples.

    The controller's estimator keeps per-sample moments and calls this on their weighted sum. The
    result has no per-sample arrays (``residuals``, ``loss_weights`` and the flattening's ``depths`` and
    ``factors`` are None), and its ``cost`` is computed from the moments, exact to ~1e-16 of Σ xᵀWx
    rather than of Γ* (ample for noisy images; ``estimate`` sums it sample by sample).
    """
    C, condition, inverse, ref, out = _run(mo, initial, flatten, tol, max_passes)
    c, alpha, beta, u = out[4], out[8], out[9], out[10]
    Cc = out[2]
    cost = _moment_cost(mo.M, c, Cc, alpha, beta)
    flattening = None
    if flatten is not None:
        Z_r = _depth_state(u, c, ref)[2]
        flattening = Flattening(float(flatten.focal_px), flatten.reference, float(Z_r), None, None)
    return _fit_result(C, cost, cost, condition, inverse, mo.n_positive, out, flattening, None, None)
