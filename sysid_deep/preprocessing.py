"""PCA of outputs (frames flattened to pixels), fitted on training data only.

Every model that works on images learns in the space of PCA scores. Because the PCA
basis is orthonormal, for a frame ``y`` with scores ``x`` and any prediction ``x_hat``
in score space,

    ||y - (mean + V x_hat)||^2 = ||x - x_hat||^2 + r(y),   r(y) = ||y - (mean + V x)||^2,

so pixel-space errors are score-space errors plus the frame's constant truncation
residual ``r(y)``. :class:`PixelPCA` returns that residual so models can train on
scores and still report the paper's pixel-space costs exactly.
"""

import numpy as np
from sklearn.decomposition import PCA

from .data import as_float_array
from .exceptions import DataError, NotFittedError

__all__ = ["PixelPCA"]


class PixelPCA:
    """Principal component analysis of flattened outputs, with the inverse to pixels.

    Parameters
    ----------
    n_components : int
        Number of principal components kept (the paper uses 50).

    Attributes
    ----------
    mean_ : ndarray, shape (M,)
        Mean training output.
    components_ : ndarray, shape (n_components, M)
        Orthonormal principal directions (rows).
    explained_variance_ratio_ : ndarray, shape (n_components,)
    """

    def __init__(self, n_components=50):
        self.n_components = n_components

    def fit(self, Y):
        """Fit on training outputs ``Y`` of shape ``(N, M)``."""
        Y = as_float_array(Y, "Y", ndim=2)
        n = self.n_components
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise DataError(f"pca_components must be a positive int, got {n!r}")
        if n > min(Y.shape):
            raise DataError(
                f"pca_components={n} exceeds min(N, ny)={min(Y.shape)} of the training data "
                f"(shape {Y.shape}); use fewer components or more samples"
            )
        # The full SVD solver is deterministic (no random_state needed) and exact.
        pca = PCA(n_components=int(n), svd_solver="full").fit(Y)
        self.mean_ = pca.mean_.copy()
        self.components_ = pca.components_.copy()
        self.explained_variance_ratio_ = pca.explained_variance_ratio_.copy()
        return self

    @classmethod
    def from_arrays(cls, mean, components):
        """Rebuild a fitted PCA from its arrays (used when loading a saved model)."""
        obj = cls(n_components=int(components.shape[0]))
        obj.mean_ = np.array(mean, dtype=float)
        obj.components_ = np.array(components, dtype=float)
        obj.explained_variance_ratio_ = np.full(obj.n_components, np.nan)
        return obj

    def _check_fitted(self):
        if not hasattr(self, "components_"):
            raise NotFittedError("this PixelPCA is not fitted yet; call fit(Y) first")

    def transform(self, Y):
        """Scores ``(N, n_components)`` of outputs ``Y`` ``(N, M)``."""
        self._check_fitted()
        return (np.asarray(Y, dtype=float) - self.mean_) @ self.components_.T

    def inverse_transform(self, X):
        """Outputs ``(N, M)`` from scores ``X`` ``(N, n_components)``; NaN rows stay NaN."""
        self._check_fitted()
        return np.asarray(X, dtype=float) @ self.components_ + self.mean_

    def residual(self, Y):
        """Squared truncation residual ``r(y_t)`` of every row, shape ``(N,)``."""
        Y = np.asarray(Y, dtype=float)
        R = Y - self.inverse_transform(self.transform(Y))
        return np.einsum("ij,ij->i", R, R)
