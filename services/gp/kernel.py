"""ARD squared-exponential kernel (EIMC paper eq. 7) and its hyper-parameters in log space."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Hyper:
    """θ = {Λ, α², σ_n²}: length-scales ℓ (Λ = diag ℓ²), signal variance α², noise variance.

    The optimiser works on the log vector ``[log ℓ_1 … log ℓ_D, log α², log σ_n²]`` so every
    parameter stays positive without constraints.
    """

    lengthscales: np.ndarray
    signal_var: float
    noise_var: float

    def __post_init__(self) -> None:
        ell = np.array(self.lengthscales, dtype=np.float64).ravel()
        ell.flags.writeable = False
        object.__setattr__(self, "lengthscales", ell)
        object.__setattr__(self, "signal_var", float(self.signal_var))
        object.__setattr__(self, "noise_var", float(self.noise_var))
        values = np.r_[ell, self.signal_var, self.noise_var]
        if ell.size == 0 or not np.all(np.isfinite(values)) or np.any(values <= 0.0):
            raise ValueError(f"hyper-parameters must be finite and > 0, got {values.tolist()}")

    @property
    def dim(self) -> int:
        return self.lengthscales.size

    def to_log(self) -> np.ndarray:
        return np.log(np.r_[self.lengthscales, self.signal_var, self.noise_var])

    @classmethod
    def from_log(cls, theta: np.ndarray) -> Hyper:
        values = np.exp(np.asarray(theta, dtype=np.float64))
        return cls(values[:-2], values[-2], values[-1])

    @classmethod
    def initial(cls, X: np.ndarray, y: np.ndarray) -> Hyper:
        """A data-scaled start: ℓ_d = std of input d, α² = var y, σ_n² = var y / 100."""
        ell = np.std(X, axis=0)
        ell = np.where(ell > 0.0, ell, 1.0)
        var = float(np.var(y)) if np.var(y) > 0.0 else 1.0
        return cls(ell, var, var / 100.0)

    def to_json(self) -> dict[str, object]:
        return {"lengthscales": self.lengthscales.tolist(), "signal_var": self.signal_var,
                "noise_var": self.noise_var}


@dataclass(frozen=True)
class HyperBounds:
    """Box bounds for L-BFGS-B in natural units (targets of O(1): standardise them first).

    The noise floor of 1e-6 keeps K_y well conditioned on noise-free simulated data, where
    the evidence would otherwise drive σ_n² towards 0 and amplify round-off in α.
    """

    lengthscale: tuple[float, float] = (1e-3, 1e4)
    signal_var: tuple[float, float] = (1e-8, 1e8)
    noise_var: tuple[float, float] = (1e-6, 1e4)

    def log_bounds(self, dim: int) -> list[tuple[float, float]]:
        pairs = [self.lengthscale] * dim + [self.signal_var, self.noise_var]
        return [(float(np.log(lo)), float(np.log(hi))) for lo, hi in pairs]


def sq_dist_scaled(A: np.ndarray, B: np.ndarray, lengthscales: np.ndarray) -> np.ndarray:
    """(a−b)ᵀ Λ⁻¹ (a−b) for every pair of rows, clipped at 0 against round-off."""
    As = A / lengthscales
    Bs = B / lengthscales
    d2 = np.einsum("ij,ij->i", As, As)[:, None] + np.einsum("ij,ij->i", Bs, Bs)[None, :]
    d2 -= 2.0 * (As @ Bs.T)
    np.maximum(d2, 0.0, out=d2)
    return d2


def ard_se(A: np.ndarray, B: np.ndarray, hyper: Hyper) -> np.ndarray:
    """k(a, b) = α² exp(−½ (a−b)ᵀ Λ⁻¹ (a−b)), eq. 7 of the EIMC paper; no noise term."""
    d2 = sq_dist_scaled(A, B, hyper.lengthscales)
    d2 *= -0.5
    np.exp(d2, out=d2)
    d2 *= hyper.signal_var
    return d2
