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
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from itertools import pairwise

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from ncsm.csm.model import (
    C_from_rotation,
    _derivative_operator,
    _matrix_derivative,
    optical_axis,
    project,
)
from ncsm.errors import EstimationError

Array = NDArray[np.float64]

PLANAR_RTOL = 1e-12  # relative variance below which a principal direction of the samples counts as absent
CONDITION_LIMIT = 1e12  # scaled normal matrix of C: larger condition number = not identifiable
LM_MAX_ITERATIONS = 100
LM_XTOL = 1e-12  # Gauss–Newton step below this (relative, per parameter) = converged


# ---------------------------------------------------------------- robust losses (ρ, ρ') of z = squared residual

def _rho_linear(z: Array) -> tuple[Array, Array]:
    return z, np.ones_like(z)


def _rho_huber(z: Array) -> tuple[Array, Array]:
    r = np.sqrt(z)
    inlier = z <= 1.0
    return np.where(inlier, z, 2.0 * r - 1.0), np.where(inlier, 1.0, 1.0 / np.maximum(r, 1.0))


def _rho_soft_l1(z: Array) -> tuple[Array, Array]:
    t = np.sqrt(1.0 + z)
    return 2.0 * (t - 1.0), 1.0 / t


def _rho_cauchy(z: Array) -> tuple[Array, Array]:
    return np.log1p(z), 1.0 / (1.0 + z)


LOSSES: dict[str, Callable[[Array], tuple[Array, Array]]] = {
    "linear": _rho_linear,
    "huber": _rho_huber,
    "soft_l1": _rho_soft_l1,
    "cauchy": _rho_cauchy,
}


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


# ---------------------------------------------------------------- sample geometry and the linear problem
# Small dense systems go through the LAPACK wrappers directly: numpy.linalg's
# per-call overhead would dominate these 3×3 … 8×8 problems.


def _spd_solve(N: Array, rhs: Array, what: str) -> Array:
    """Solve N y = rhs for symmetric positive definite N; EstimationError when N is not."""
    _, y, info = lapack.dposv(N, rhs)
    if info != 0:
        raise EstimationError(f"C is not identifiable from these samples: singular normal matrix of {what}")
    return y


@dataclass(frozen=True)
class _Geometry:
    """Centred samples d = P − P_c (N, 3), weighted centroid P_c (3,) and the basis (3, k) they span."""

    d: Array
    centroid: Array
    basis: Array  # principal axes by decreasing spread; k = 2 for coplanar samples, else 3
    normal: Array  # third principal axis (the plane normal for coplanar samples), basis-completing

    @property
    def planar(self) -> bool:
        return self.basis.shape[1] == 2


def _geometry(P: Array, omega: Array) -> _Geometry:
    n = int(np.count_nonzero(omega > 0))
    if n < 3:
        raise EstimationError(f"need at least 3 samples with positive weight to estimate C, got {n}")
    centroid = omega @ P / omega.sum()
    d = P - centroid
    lam, vec, _ = lapack.dsyevd((omega[:, None] * d).T @ d)  # ascending
    if lam[1] <= PLANAR_RTOL * lam[2]:
        raise EstimationError(
            "samples are collinear in the cart frame (e.g. cues on the link axis at one θ3): C is not identifiable"
        )
    axes = vec[:, ::-1].copy()
    axes[:, 2] = _cross(axes[:, 0], axes[:, 1])  # right-handed
    return _Geometry(d=d, centroid=centroid, basis=axes[:, :2] if lam[0] <= PLANAR_RTOL * lam[2] else axes,
                     normal=axes[:, 2])


@dataclass(frozen=True)
class _Linear:
    """The weighted linear problem in θ = (row x of A·B, row y of A·B, c'x, c'y) for centred points.

    B is the basis (3, k) of the samples and c' = c + A P_c. Then
    Γ*(θ) = Γ*(θ̂) + ‖Lᵀθ − Lᵀθ̂‖², LLᵀ the normal matrix of θ.
    """

    basis: Array  # (3, k)
    D: Array  # (4, 4·2k) ∂(A·B)/∂q operator (model._derivative_operator)
    Lt: Array  # (2k+2, 2k+2) upper Cholesky factor Lᵀ
    theta_hat: Array  # (2k+2,) the affine-camera solution
    Lt_theta_hat: Array

    def residual(self, Cc: Array) -> tuple[Array, Array]:
        """e = Lᵀθ(C') − Lᵀθ̂ (2k+2,) and ∂e/∂C' (2k+2, 6) for centred C' = (q, c')."""
        k2 = 2 * self.basis.shape[1]
        dA = (Cc[:4] @ self.D).reshape(4, k2)  # ∂(rows of A·B)/∂q
        theta = np.concatenate([0.5 * (Cc[:4] @ dA), Cc[4:]])  # A is quadratic in q: A = ½ Σ q_k ∂A/∂q_k
        return self.Lt @ theta - self.Lt_theta_hat, np.concatenate([self.Lt[:, :k2] @ dA.T, self.Lt[:, k2:]], axis=1)


@dataclass(frozen=True)
class _Normal:
    """The normal matrix LLᵀ of θ for given points and weights; it does not depend on the images."""

    basis: Array  # (3, k)
    D: Array  # (4, 4·2k) ∂(A·B)/∂q operator
    p: Array  # (N, k+1): centred points in the basis, and 1
    W: Array  # (N, 2, 2)
    perm: Array  # from the order (row x of [A·B, c], row y of [A·B, c]) to the order of θ
    Lt: Array  # upper Cholesky factor Lᵀ, in the order of θ

    def affine(self, x: Array) -> _Linear:
        """The affine-camera solution θ̂ for images x (N, 2)."""
        g = (np.einsum("nij,nj->ni", self.W, x).T @ self.p).reshape(-1)[self.perm]
        theta_hat = lapack.dpotrs(self.Lt, g, lower=0)[0]
        return _Linear(basis=self.basis, D=self.D, Lt=self.Lt, theta_hat=theta_hat, Lt_theta_hat=self.Lt @ theta_hat)


def _normal(d: Array, W: Array, basis: Array) -> _Normal:
    N, k = len(d), basis.shape[1]
    m = k + 1
    p = np.ones((N, m))
    p[:, :k] = d @ basis
    # Blocks Σ W_ab p pᵀ in the order (row x of [A·B, c], row y of [A·B, c]).
    S = W.reshape(N, 4).T @ (p[:, :, None] * p[:, None, :]).reshape(N, m * m)
    H = S.reshape(2, 2, m, m).transpose(0, 2, 1, 3).reshape(2 * m, 2 * m)
    perm = np.array([*range(k), *range(m, m + k), k, m + k])
    Lt, info = lapack.dpotrf(H[perm][:, perm], lower=0)
    if info != 0:
        raise EstimationError("the weighted samples do not constrain an affine camera (singular normal matrix)")
    return _Normal(basis=basis, D=_derivative_operator(basis), p=p, W=W, perm=perm, Lt=np.triu(Lt))


def _refine(Cc: Array, lin: _Linear) -> tuple[Array, float, Array, int, bool]:
    """Levenberg–Marquardt on ‖Lᵀθ(C') − Lᵀθ̂‖² from C'.

    Returns C', that excess cost, the normal matrix (6, 6) of C' at the
    solution, the iterations and whether the Gauss–Newton step vanished
    (|step_i| ≤ LM_XTOL (|C'_i| + 1)).
    """
    e, J = lin.residual(Cc)
    cost = float(e @ e)
    lam = 1e-3
    for it in range(LM_MAX_ITERATIONS + 1):
        g = J.T @ e
        N = J.T @ J
        if (np.abs(_spd_solve(N, g, "C")) <= LM_XTOL * (np.abs(Cc) + 1.0)).all():
            return Cc, cost, N, it, True
        if it == LM_MAX_ITERATIONS:
            break
        while True:
            damped = N.copy()
            damped.flat[::7] *= 1.0 + lam
            C_try = Cc - _spd_solve(damped, g, "C")
            e_try, J_try = lin.residual(C_try)
            cost_try = float(e_try @ e_try)
            if cost_try < cost:
                Cc, e, J, cost = C_try, e_try, J_try, cost_try
                lam = max(lam / 10.0, 1e-12)
                break
            lam *= 10.0
            if lam > 1e16:  # no decrease along any damped step: numerically at the minimum
                return Cc, cost, N, it, True
    return Cc, cost, N, LM_MAX_ITERATIONS, False


def _cross(a: Array, b: Array) -> Array:
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


@dataclass(frozen=True)
class _Candidate:
    """A start s[r1; r2], (C5', C6') for the iteration, with its optical axis r3 = r1 × r2."""

    rows: Array  # (2, 3) orthonormal
    s: float
    offset: Array
    r3: Array

    @property
    def C(self) -> Array:
        return C_from_rotation(np.array([self.rows[0], self.rows[1], self.r3]).T, self.s, self.offset)


def _candidates(lin: _Linear, normal: Array, axis: Array | None) -> list[_Candidate]:
    """Euler-parameter starts (centred C') from the affine solution θ̂, on the branch of ``axis`` if given.

    The mirror completions of the two dominant in-plane columns (a_in, b_in)
    along the third principal axis n: a = a_in ± αn, b = b_in ± βn with a·b = 0
    and |a| = |b|, i.e. (α + iβ)² = |b_in|² − |a_in|² − 2i a_in·b_in; exact
    for coplanar samples. Their optical axes are r3 and −r3 + 2(r3·n)n (the
    mirror image, pointing backwards). For non-planar samples also the
    nearest Euler-parameter form s[r1; r2] of the full affine matrix (SVD).
    """
    B = lin.basis
    k = B.shape[1]
    t = lin.theta_hat
    offset = t[2 * k :]
    a_in, b_in = B[:, :2] @ t[:2], B[:, :2] @ t[k : k + 2]
    z = np.sqrt(complex(b_in @ b_in - a_in @ a_in, -2.0 * (a_in @ b_in)))
    a, b = a_in + z.real * normal, b_in + z.imag * normal
    s = float(np.sqrt(a @ a))
    if not s > 0:
        raise EstimationError("the images do not vary with the points: the model's scale is zero")
    r3 = _cross(a, b) / (s * s)
    r3_mirror = 2.0 * (r3 @ normal) * normal - r3
    out = [
        _Candidate(np.array([a_in + sgn * z.real * normal, b_in + sgn * z.imag * normal]) / s, s, offset, axis_)
        for sgn, axis_ in ((1.0, r3), (-1.0, r3_mirror))
        if axis is None or axis_ @ axis > 0
    ]
    if k == 3:
        U, sv, Vt = np.linalg.svd(t[: 2 * k].reshape(2, k) @ B.T, full_matrices=False)
        rows = U @ Vt
        full = _Candidate(rows, float(sv.mean()), offset, _cross(rows[0], rows[1]))
        if axis is None or full.r3 @ axis > 0:
            out.append(full)
    return out


@dataclass(frozen=True)
class _Solution:
    Cc: Array  # centred C' = (q, c + A P_c)
    normal: Array  # (6, 6) normal matrix of C' (Σ J_iᵀ W_i J_i in centred coordinates)
    iterations: int
    converged: bool


def _fit(normal: _Normal, x: Array, geo: _Geometry, axis: Array | None) -> _Solution:
    """Best centred C' for samples x at the centred points, on the branch of ``axis`` (if given)."""
    lin = normal.affine(x)
    best: tuple[float, _Solution] | None = None
    total = 0
    for cand in _candidates(lin, geo.normal, axis):
        Cc, cost, N, iters, ok = _refine(cand.C, lin)
        total += iters
        if axis is not None and iters > 0 and optical_axis(Cc) @ axis <= 0:
            continue
        if best is None or cost < best[0]:
            best = (cost, _Solution(Cc, N, iters, ok))
    if best is None:
        raise EstimationError("no solution on the branch of `initial`: the samples put the optical axis the other way")
    return replace(best[1], iterations=total)


# ---------------------------------------------------------------- public


def _check_inputs(P: ArrayLike, x: ArrayLike, weights: ArrayLike | None) -> tuple[Array, Array, Array]:
    P = np.asarray(P, dtype=float)
    x = np.asarray(x, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or x.shape != (len(P), 2):
        raise ValueError(f"need P of shape (N, 3) and x of shape (N, 2), got {P.shape} and {x.shape}")
    if not (np.isfinite(P).all() and np.isfinite(x).all()):
        raise ValueError("P and x must be finite (drop undetected samples before estimating)")
    if weights is None:
        return P, x, np.broadcast_to(np.eye(2), (len(P), 2, 2))
    w = np.asarray(weights, dtype=float)
    if w.shape == (len(P),):
        if not (np.isfinite(w).all() and (w >= 0).all()):
            raise ValueError("scalar weights must be finite and >= 0")
        return P, x, w[:, None, None] * np.eye(2)
    if w.shape == (len(P), 2, 2):
        if not (np.isfinite(w).all() and np.allclose(w, np.swapaxes(w, 1, 2))) or np.any(
            np.linalg.eigvalsh(w) < -1e-12 * np.abs(w).max()
        ):
            raise ValueError("2×2 weights must be finite, symmetric and positive semidefinite")
        return P, x, w
    raise ValueError(f"weights must have shape (N,) or (N, 2, 2), got {w.shape}")


def estimate(
    P: ArrayLike,
    x: ArrayLike,
    weights: ArrayLike | None = None,
    initial: ArrayLike | None = None,
    flatten: Flatten | None = None,
    loss: str = "linear",
    f_scale: float = 1.0,
    tol: float = 1e-10,
    max_passes: int = 100,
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
    rho = LOSSES[loss]
    omega = 0.5 * (W[:, 0, 0] + W[:, 1, 1])
    geo = _geometry(P, omega)
    axis = None if initial is None else optical_axis(np.asarray(initial, dtype=float))
    if geo.planar and axis is None:
        raise EstimationError(
            "samples are coplanar: C is determined only up to its mirror branch (optical axis reflected); "
            "pass `initial` (e.g. initial_from_camera of the nominal camera) to choose it"
        )
    N = len(P)
    loss_w = np.ones(N)
    normal = _normal(geo.d, W, geo.basis)
    used: _Depths | None = None  # the flattening of the current pass (None: the raw samples)
    history: list[tuple[Array, Array]] = []  # (state, its fixed-point image) of recent passes
    lm_total = passes = 0
    while passes < max_passes:
        passes += 1
        factors = np.ones(N) if used is None else used.factors
        xs = x * factors[:, None] if flatten is not None else x
        sol = _fit(normal, xs, geo, axis)
        lm_total += sol.iterations
        change = 0.0
        if flatten is not None or loss != "linear":  # another pass may follow: keep its branch
            axis = optical_axis(sol.Cc)
        if flatten is not None:
            F_c = 1.0 if used is None else used.F_c
            g = np.concatenate([[flatten.focal_px * F_c / float(sol.Cc[:4] @ sol.Cc[:4])], axis])  # (f0 F_c / s, r3)
            implied = _depths(g, geo, flatten.reference)
            if not implied.positive:
                raise EstimationError(
                    f"flattening gives a non-positive depth (Z_r = {implied.Z_r:.3g} m, min Z_i = "
                    f"{implied.Z.min():.3g} m): the reference or the samples lie behind the model camera "
                    "(mirror branch of C?)"
                )
            change = float(np.abs(implied.factors - factors).max())
        if loss != "linear":
            r = project(sol.Cc, geo.d) - xs
            new_w = rho(np.einsum("ni,nij,nj->n", r, W, r) / f_scale**2)[1]
            change = max(change, float(np.abs(new_w - loss_w).max()))
            loss_w = new_w
        if change <= tol:
            break
        if loss != "linear":
            normal = _normal(geo.d, W * loss_w[:, None, None], geo.basis)
        if flatten is not None:
            if used is not None:  # the raw first pass has no state u
                history = [*history[-2:], (used.u, g)]
            used = _next_depths(history, implied, geo, flatten.reference)
    converged = change <= tol and sol.converged
    return _result(sol, geo, P, xs, W, loss_w, rho, f_scale, omega, lm_total, passes, converged,
                   None if flatten is None else Flattening(flatten.focal_px, flatten.reference, float(implied.Z_r),
                                                           implied.Z, factors))


@dataclass(frozen=True)
class _Depths:
    """A flattening state u = (Z_c, r3): centroid depth (m) and optical axis, and the depths it implies (m)."""

    u: Array  # (4,)
    Z: Array  # (N,) sample depths Z_i
    Z_r: float  # reference depth

    @property
    def positive(self) -> bool:
        return self.Z_r > 0 and self.Z.min() > 0

    @property
    def factors(self) -> Array:
        return self.Z / self.Z_r

    @property
    def F_c(self) -> float:
        return float(self.u[0] / self.Z_r)


def _depths(u: Array, geo: _Geometry, reference: Array) -> _Depths:
    r3 = u[1:] / np.sqrt(u[1:] @ u[1:])
    return _Depths(u=u, Z=u[0] + geo.d @ r3, Z_r=float(u[0] + (reference - geo.centroid) @ r3))


def _next_depths(history: list[tuple[Array, Array]], implied: _Depths, geo: _Geometry, reference: Array) -> _Depths:
    """Next flattening state: Anderson mixing (type II, memory 2) of the last states u_j and images g_j = G(u_j).

    The plain fixed-point step (``implied``, from g of the last pass) contracts
    but rotates (the error alternates between depth and axis); mixing the last
    three passes removes that and halves the passes. Safeguards: the plain step
    is taken when fewer than two passes are known, when the fixed-point
    residual |g − u| grew (history restarted), or when the mixed state gives a
    non-positive depth.
    """
    f = [g - u for u, g in history]
    if len(history) < 2 or np.linalg.norm(f[-1]) > np.linalg.norm(f[-2]):
        del history[:-1]
        return implied
    dF = np.stack([b - a for a, b in pairwise(f)], axis=1)
    dG = np.stack([b[1] - a[1] for a, b in pairwise(history)], axis=1)
    gamma = np.linalg.lstsq(dF, f[-1], rcond=None)[0]
    mixed = _depths(history[-1][1] - dG @ gamma, geo, reference)
    return mixed if mixed.positive else implied


def _result(sol: _Solution, geo: _Geometry, P: Array, xs: Array, W: Array, loss_w: Array, rho, f_scale: float,
            omega: Array, iterations: int, passes: int, success: bool, flattening: Flattening | None) -> CSMFit:
    """Un-centre C' (c = c' − A P_c, sign C1 ≥ 0), and the cost, residuals, covariance and condition."""
    Cc = sol.Cc
    sign = -1.0 if Cc[0] < 0 else 1.0
    dA = _matrix_derivative(Cc)
    A = (0.5 * Cc[:4] @ dA.reshape(4, 6)).reshape(2, 3)
    C = np.concatenate([sign * Cc[:4], Cc[4:] - A @ geo.centroid])
    r = P @ A.T + C[4:] - xs
    z = np.einsum("ni,nij,nj->n", r, W, r)
    dsc = 1.0 / np.sqrt(np.diag(sol.normal))
    lam, V, _ = lapack.dsyevd(dsc[:, None] * sol.normal * dsc[None, :])
    condition = float(lam[-1] / lam[0]) if lam[0] > 0 else np.inf
    if not condition <= CONDITION_LIMIT:
        raise EstimationError(
            f"C is not identifiable from these samples: condition number {condition:.3g} of the normal matrix "
            "(e.g. optical axis normal to the plane of coplanar samples)"
        )
    dof = 2 * int(np.count_nonzero(omega > 0)) - 6
    if dof > 0:
        # C = T(C'): ∂(C5, C6)/∂q = −(∂A/∂q) P_c; the sign flip of q is diag(sign).
        T = np.eye(6)
        T[:4, :4] *= sign
        T[4:, :4] = -(dA @ geo.centroid).T
        G = T * dsc[None, :] @ V
        covariance = (G / lam) @ G.T * (float(loss_w @ z) / dof)
    else:
        covariance = np.full((6, 6), np.inf)
    message = "converged" if success else "not converged: raise max_passes or check the samples"
    return CSMFit(C=C, cost=float(f_scale**2 * rho(z / f_scale**2)[0].sum()), residuals=r, loss_weights=loss_w,
                  covariance=covariance, condition=condition, success=success, message=message,
                  iterations=iterations, passes=passes, flattening=flattening)
