"""Cholesky factorisation with escalating jitter, and O(P²) append / delete / rank-one updates."""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import blas, solve_triangular

# Jitter ladder, relative to the mean diagonal: the first try adds nothing because the noise
# variance already regularises K_y; only a matrix that fails gets jitter, and it is recorded.
_JITTER_STEPS = (0.0, 1e-12, 1e-10, 1e-8, 1e-6)


class NotPositiveDefiniteError(np.linalg.LinAlgError):
    """K_y stayed indefinite even with the largest jitter on the ladder."""


def cholesky_jittered(K: np.ndarray) -> tuple[np.ndarray, float]:
    """Lower factor L of K + jitter·I and the jitter used (the smallest rung that works)."""
    scale = float(np.mean(np.diag(K))) if K.size else 1.0
    if not math.isfinite(scale):
        raise NotPositiveDefiniteError("covariance matrix has non-finite entries")
    for step in _JITTER_STEPS:
        jitter = step * scale
        try:
            L = np.linalg.cholesky(K + jitter * np.eye(K.shape[0]) if jitter else K)
        except np.linalg.LinAlgError:
            continue
        return L, jitter
    raise NotPositiveDefiniteError(
        f"covariance matrix ({K.shape[0]}×{K.shape[0]}) is not positive definite even with "
        f"jitter {_JITTER_STEPS[-1]:g}·mean(diag); raise the noise variance floor"
    )


def rank_one_update(S: np.ndarray, x: np.ndarray) -> None:
    """In place: S ← chol(S Sᵀ + x xᵀ) for lower-triangular S. O(m²), no per-column loop.

    S Sᵀ + x xᵀ = S (I + p pᵀ) Sᵀ with p = S⁻¹x, and chol(I + p pᵀ) = M is known in closed
    form (Gill, Golub, Murray & Saunders 1974): with t_j = 1 + Σ_{i≤j} p_i², t_{−1} = 1,
    M_jj = √(t_j/t_{j−1}) and M_ij = p_i p_j / √(t_j t_{j−1}) for i > j. So column j of
    S M is S_j M_jj + p_j/√(t_j t_{j−1}) · Σ_{i>j} p_i S_i: suffix sums of p-scaled columns.
    All t_j ≥ 1 for an update (never a downdate), so no cancellation arises.
    """
    m = S.shape[0]
    if m == 0:
        return
    # S is a fresh contiguous copy in chol_delete, so BLAS solves it without another copy
    p = blas.dtrsv(S.T, x, lower=0, trans=1) if S.flags.c_contiguous else solve_triangular(
        S, x, lower=True, check_finite=False)
    t = 1.0 + np.cumsum(p * p)
    t_prev = np.empty_like(t)
    t_prev[0] = 1.0
    t_prev[1:] = t[:-1]
    W = S * p
    tail = np.zeros_like(S)
    # tail[:, j] = Σ_{i>j} p_i S[:, i]: reversed cumulative sum, shifted by one column
    tail[:, :-1] = np.cumsum(W[:, :0:-1], axis=1)[:, ::-1]
    S *= np.sqrt(t / t_prev)
    S += tail * (p / np.sqrt(t * t_prev))


def chol_append(L: np.ndarray, n: int, k: np.ndarray, kss: float,
                l_vec: np.ndarray | None = None) -> np.ndarray:
    """Extend the n×n factor in L[:n, :n] by one point in place; returns l = L⁻¹k. O(n²).

    ``l_vec`` = L⁻¹k may be passed when the caller already solved for it.

    Block formula: chol([[K, k], [kᵀ, kss]]) = [[L, 0], [lᵀ, d]], l = L⁻¹k, d² = kss − lᵀl.
    A d² that round-off pushed to ≤ 0 (a duplicate input with tiny noise) is floored at
    1e-12·kss so the factor stays valid; the caller sees it as a point of no information.
    """
    if l_vec is None:
        l_vec = solve_triangular(L[:n, :n], k, lower=True, check_finite=False) if n else k[:0]
    d2 = kss - float(l_vec @ l_vec)
    L[n, :n] = l_vec
    L[n, n] = math.sqrt(max(d2, 1e-12 * kss))
    return l_vec


def chol_delete(L: np.ndarray, n: int, j: int) -> None:
    """Remove row and column j from the n×n factor in L[:n, :n] in place. O(n²).

    With L = [[L11, 0, 0], [l21ᵀ, l22, 0], [L31, l32, L33]] the factor of K without point j
    is [[L11, 0], [L31, L33']] where L33' L33'ᵀ = L33 L33ᵀ + l32 l32ᵀ (a rank-one update).
    Row/column n−1 is left zero.
    """
    if not 0 <= j < n:
        raise IndexError(f"point {j} out of range for {n} points")
    x = L[j + 1:n, j].copy()
    S = L[j + 1:n, j + 1:n].copy()
    rank_one_update(S, x)
    L[j:n - 1, :j] = L[j + 1:n, :j]
    L[j:n - 1, j:n - 1] = S
    L[n - 1, :n] = 0.0
    L[:n, n - 1] = 0.0
