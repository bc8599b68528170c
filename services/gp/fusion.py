"""Fusion of M GP experts' predictions: PoE, generalised PoE, BCM and robust BCM."""

from __future__ import annotations

import numpy as np

METHODS = ("poe", "gpoe", "bcm", "rbcm")

# Expert variances are floored here before taking reciprocals: a variance that round-off
# drove to 0 would otherwise give an infinite precision.
_VAR_FLOOR = 1e-300


def entropy_beta(variances: np.ndarray, prior_var: float) -> np.ndarray:
    """β_k = ½ (log σ_**² − log σ_k²): the differential-entropy change from prior to expert k."""
    return 0.5 * (np.log(prior_var) - np.log(np.maximum(variances, _VAR_FLOOR)))


def fuse(
    method: str,
    means: np.ndarray,
    variances: np.ndarray,
    prior_var: float,
    beta: np.ndarray | float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Combine expert predictions (axis 0 = expert) of the latent f into one mean and variance.

    With precisions τ_k = σ_k⁻², prior variance σ_**² = k(x*, x*) and M experts:

    - ``poe``, product of experts (Hinton 2002, "Training products of experts by minimizing
      contrastive divergence"): σ⁻² = Σ τ_k, μ = σ² Σ τ_k μ_k (weights β_k = 1);
    - ``gpoe``, generalised PoE (Cao & Fleet 2014, arXiv:1410.7827): σ⁻² = Σ β_k τ_k,
      μ = σ² Σ β_k τ_k μ_k; by default β_k = 1/M, the normalised weights Deisenroth & Ng
      (2015) recommend so that the fused model falls back to the prior far from data; pass
      ``beta=entropy_beta(variances, prior_var)`` for Cao & Fleet's entropy weights;
    - ``bcm``, Bayesian committee machine (Tresp 2000, Neural Computation 12:2719):
      σ⁻² = Σ τ_k + (1 − M) σ_**⁻², μ = σ² Σ τ_k μ_k;
    - ``rbcm``, robust BCM (Deisenroth & Ng 2015, "Distributed Gaussian processes", ICML):
      β_k = ½ (log σ_**² − log σ_k²), σ⁻² = Σ β_k τ_k + (1 − Σ β_k) σ_**⁻²,
      μ = σ² Σ β_k τ_k μ_k.

    ``beta`` overrides the default weights of gpoe and rbcm (poe and bcm have none). With one
    expert, poe, gpoe (β = 1/M = 1) and bcm return that expert unchanged; rbcm does so only
    with β = 1, because its entropy weight blends the expert with the prior. A fused
    variance that is not positive (bcm far from data, where (1 − M)σ_**⁻² dominates) is
    returned as is: that is the method's known failure, and hiding it would bias a comparison.
    """
    means = np.asarray(means, dtype=np.float64)
    tau = 1.0 / np.maximum(np.asarray(variances, dtype=np.float64), _VAR_FLOOR)
    m = means.shape[0]
    if method == "poe":
        precision = tau.sum(axis=0)
        weighted = (tau * means).sum(axis=0)
    elif method == "gpoe":
        b = 1.0 / m if beta is None else np.asarray(beta, dtype=np.float64)
        bt = b * tau
        precision = bt.sum(axis=0)
        weighted = (bt * means).sum(axis=0)
    elif method == "bcm":
        precision = tau.sum(axis=0) + (1.0 - m) / prior_var
        weighted = (tau * means).sum(axis=0)
    elif method == "rbcm":
        b = entropy_beta(variances, prior_var) if beta is None else np.asarray(beta, float)
        bt = b * tau
        precision = bt.sum(axis=0) + (1.0 - np.sum(b * np.ones_like(tau), axis=0)) / prior_var
        weighted = (bt * means).sum(axis=0)
    else:
        raise ValueError(f"unknown fusion {method!r}; choose one of {', '.join(METHODS)}")
    var = 1.0 / precision
    return var * weighted, var
