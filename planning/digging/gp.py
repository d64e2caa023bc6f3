"""The Gaussian-process posterior of the digging planner's search, grown one call at a time.

scikit-learn fits the kernel's hyperparameters (log-marginal-likelihood, L-BFGS) and
evaluates the kernel; between two such fits the kernel is fixed, and then a new call only
adds a row to the Cholesky factor of the kernel matrix. ``GaussianProcessRegressor``
has no incremental update (every ``fit`` validates, copies and factorises from scratch,
~10x the update here), so the posterior mean and standard deviation are computed here:
the same formulas as its ``predict`` (``normalize_y=True``, ``alpha`` on the diagonal).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from sklearn.gaussian_process.kernels import Kernel

JITTER = 1e-10  # scikit-learn's default ``alpha``: added to the kernel matrix's diagonal


class GrowingPosterior:
    """GP posterior for a fixed ``kernel`` on points ``X`` (n, d) with values ``y`` (n,)."""

    def __init__(self, kernel: Kernel, X: np.ndarray, y: np.ndarray) -> None:
        self.kernel = kernel
        self.X = np.array(X, dtype=np.float64)
        self.y = np.array(y, dtype=np.float64)
        K = kernel(self.X)
        K[np.diag_indices_from(K)] += JITTER
        self.L = np.linalg.cholesky(K)

    def add(self, x: np.ndarray, y: float) -> None:
        """Append one point: the Cholesky factor grows by one row (O(n^2), no refactorisation)."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        k = self.kernel(self.X, x)[:, 0]
        kxx = float(self.kernel.diag(x)[0]) + JITTER
        row = solve_triangular(self.L, k, lower=True)
        d = np.sqrt(max(kxx - float(row @ row), 1e-12))
        n = self.L.shape[0]
        L = np.zeros((n + 1, n + 1))
        L[:n, :n] = self.L
        L[n, :n] = row
        L[n, n] = d
        self.L = L
        self.X = np.vstack([self.X, x])
        self.y = np.append(self.y, float(y))

    def predict(self, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean and standard deviation at the points ``C`` (m, d), in the units of ``y``."""
        mean = float(self.y.mean())
        std = float(self.y.std())
        std = std if std > 0 else 1.0
        alpha = cho_solve((self.L, True), (self.y - mean) / std)
        Ks = self.kernel(C, self.X)
        mu = Ks @ alpha
        V = solve_triangular(self.L, Ks.T, lower=True)
        var = self.kernel.diag(C) - np.einsum("ij,ij->j", V, V)
        return mu * std + mean, np.sqrt(np.maximum(var, 0.0)) * std
