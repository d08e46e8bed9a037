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
from scipy.linalg import eigh, qr
from scipy.linalg.blas import dsyrk
from sklearn.decomposition import PCA

from .checks import check_positive, check_real_array
from .data import IdData, as_float_array
from .exceptions import DataError, DataWarning, NotFittedError, warn_external

__all__ = ["PixelPCA", "SVD_SOLVERS", "auto_pca", "AUTO_RESIDUAL_RATIO", "AUTO_MAX_COMPONENTS"]

#: Accepted values of ``svd_solver``.
SVD_SOLVERS = ("auto", "full", "gram", "subspace")
# float64 values of a block of frames read at a time (8 MB)
_BLOCK = 1 << 20
# "auto" runs the exact SVD up to this many float64 values of frames (400 frames of
# 51 x 51 are 1.04e6); beyond it the streaming subspace solver
_FULL_MAX = 1 << 21
# subspace iteration: directions beyond the components, the backward error at which
# it stops (relative to the largest eigenvalue, the norm of the covariance: sqrt(eps),
# so the Ritz values, accurate to its square over the gaps, are exact to rounding), and
# the pass limit
_OVERSAMPLE, _SUBSPACE_TOL, _SUBSPACE_MAX_PASSES = 50, float(np.sqrt(np.finfo(float).eps)), 100
#: ``pca_components="auto"``: the training frames' mean squared PCA residual must be at
#: most this fraction of their mean squared change from one frame to the next (the
#: naive predictor's one-step error), so that the projection's FIT is well above the
#: previous frame's (docs/suite.md, "The p = 1 floor", measures it)
AUTO_RESIDUAL_RATIO = 0.1
#: ... with at most this many components
AUTO_MAX_COMPONENTS = 200


def _blocks(Y, size=_BLOCK):
    """``(start, stop, float64 block)`` of the rows of an array or an IdData."""
    N, M = (Y.N, Y.ny) if isinstance(Y, IdData) else Y.shape
    step = max(1, size // max(M, 1))
    for i in range(0, N, step):
        j = min(i + step, N)
        yield i, j, (Y.rows(i, j) if isinstance(Y, IdData) else np.asarray(Y[i:j], dtype=float))


def _sign_fix(V):
    """Columns of ``V`` with their largest-magnitude entry positive (LAPACK-independent)."""
    signs = np.sign(V[np.argmax(np.abs(V), axis=0), np.arange(V.shape[1])])
    return V * np.where(signs == 0, 1.0, signs)


class PixelPCA:
    """Principal component analysis of flattened outputs, with the inverse to pixels.

    Parameters
    ----------
    n_components : int
        Number of principal components kept (the paper uses 50).
    svd_solver : {"auto", "full", "gram", "subspace"}, default "auto"
        ``"full"``: the exact SVD of the centred frames (LAPACK, via scikit-learn),
        which needs them as one float64 matrix. ``"gram"``: the eigendecomposition of
        the smaller Gram matrix of the centred frames (pixels x pixels when there are
        more frames than pixels, else frames x frames), accumulated a block of frames
        at a time, so integer frames are never converted whole; it agrees with the
        exact PCA to rounding amplified by the conditioning of the Gram matrix
        (docs/performance.md states the measured agreement). ``"subspace"``:
        subspace iteration on the covariance (Halko, Martinsson and Tropp 2011,
        Algorithm 4.4, with 50 directions beyond ``n_components`` from a fixed
        seed), one pass over the frames a block at a time per iteration, until the
        components and their variances are the exact ones of a covariance within
        ``sqrt(eps) ~ 1.5e-8`` of the largest variance of the given one (backward
        error): the variances then agree with the exact PCA's to within that (in
        practice to rounding, the error being quadratic) and each component to
        within that over its variance's distance to the others (Davis-Kahan), as the
        exact SVD's own do at rounding level (docs/performance.md has the measured
        agreement on clean and noisy frames); it keeps only a few pixels x
        (components + 50) matrices, so its memory does not grow with the frames or
        with the pixels squared. ``"auto"``: full while the frames are
        at most 2**21 float64 values, else subspace.

    Attributes
    ----------
    mean_ : ndarray, shape (M,)
        Mean training output.
    components_ : ndarray, shape (n_components, M)
        Orthonormal principal directions (rows).
    explained_variance_ratio_ : ndarray, shape (n_components,)
    total_variance_ : float
        The training outputs' mean squared distance from ``mean_`` (the trace of their
        covariance, normalised by ``N``): the mean squared truncation residual of the
        first ``k`` components is ``(1 - explained_variance_ratio_[:k].sum()) *
        total_variance_``. NaN when rebuilt by :meth:`from_arrays`.
    solver_ : str
        The solver used (``"full"``, ``"gram"`` or ``"subspace"``; ``"auto"`` resolved).
    n_passes_ : int or None
        Iterations of the subspace solver (passes over the frames); None for the
        direct solvers ``"full"`` and ``"gram"``.
    """

    def __init__(self, n_components=50, svd_solver="auto"):
        self.n_components = n_components
        self.svd_solver = svd_solver

    def fit(self, Y):
        """Fit the principal directions to training outputs.

        Parameters
        ----------
        Y : array_like, shape (N, M), or IdData
            Training outputs, one flattened frame per row; an IdData is read in blocks.

        Returns
        -------
        self
            The fitted PCA.

        Raises
        ------
        ValueError
            ``svd_solver`` is unknown.
        TypeError
            ``Y`` is not a numeric array.
        DataError
            ``Y`` is not 2-D and finite, ``n_components`` is not a positive int, or it
            exceeds ``min(N, M)``.
        """
        if self.svd_solver not in SVD_SOLVERS:
            raise ValueError(f"svd_solver must be one of {SVD_SOLVERS}, got {self.svd_solver!r}")
        if not isinstance(Y, IdData):
            Y = as_float_array(Y, "Y", ndim=2)
        shape = (Y.N, Y.ny) if isinstance(Y, IdData) else Y.shape
        n = self.n_components
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise DataError(f"pca_components must be a positive int, got {n!r}")
        if n > min(shape):
            raise DataError(
                f"pca_components={n} exceeds min(N, ny)={min(shape)} of the training data "
                f"(shape {shape}); use fewer components or more samples"
            )
        solver = self.svd_solver
        if solver == "auto":
            solver = "full" if shape[0] * shape[1] <= _FULL_MAX else "subspace"
        self.n_passes_ = None  # set by the subspace iteration
        if solver == "full":
            # deterministic (no random_state needed) and exact
            pca = PCA(n_components=int(n), svd_solver="full").fit(Y.Y if isinstance(Y, IdData) else Y)
            self.mean_ = pca.mean_.copy()
            self.components_ = pca.components_.copy()
            self.explained_variance_ratio_ = pca.explained_variance_ratio_.copy()
            # scikit-learn keeps its total to itself
            self.total_variance_ = sum(float(np.einsum("ij,ij->", B - self.mean_, B - self.mean_))
                                       for _, _, B in _blocks(Y)) / shape[0]
        elif solver == "gram":
            self._fit_gram(Y, shape, int(n))
        else:
            self._fit_subspace(Y, shape, int(n))
        self.solver_ = solver
        return self

    def _fit_subspace(self, Y, shape, k):
        N, M = shape
        mean, total = np.zeros(M), 0.0
        for _, _, B in _blocks(Y):
            mean += B.sum(axis=0)
        mean /= N
        width = min(k + _OVERSAMPLE, N, M)
        Q = qr(np.random.default_rng(0).standard_normal((M, width)), mode="economic")[0]
        for passes in range(1, _SUBSPACE_MAX_PASSES + 1):
            # Z = C Q for the covariance C of the centred frames, one block at a time
            Z = np.zeros((M, width))
            for _, _, B in _blocks(Y):
                B = B - mean
                Z += B.T @ (B @ Q)
                if passes == 1:
                    total += np.einsum("ij,ij->", B, B)
            # Rayleigh-Ritz in span(Q): C V = Z W for the Ritz vectors V = Q W, so the
            # residuals come without another pass
            lam, W = np.linalg.eigh(Q.T @ Z)
            lam, W = lam[::-1][:k], W[:, ::-1][:, :k]
            # the Ritz vectors of this pass: Q is replaced below, and after the last
            # pass V (not the new Q times this W) is the answer
            V = Q @ W
            R = Z @ W - V * lam
            # Rayleigh-Ritz makes V^T R = 0, so the pairs (V, lam) are exact for C + E,
            # E = -(R V^T + V R^T), ||E||_2 = ||R||_2 <= ||R||_F: stop on that backward
            # error against ||C||_2 ~ lam[0], as a dense solver's is against rounding. A
            # test relative to each eigenvalue would ask the trailing, noise-level
            # directions for far more than their gaps can determine (Davis-Kahan: a
            # direction moves by ||E|| / its gap, for any solver)
            if np.linalg.norm(R) <= _SUBSPACE_TOL * max(lam[0], np.finfo(float).tiny):
                break
            Q = qr(Z, mode="economic")[0]
        else:
            warn_external(DataWarning(
                f"PixelPCA(svd_solver='subspace'): the components did not converge in {_SUBSPACE_MAX_PASSES} "
                "passes (eigenvalues too close); use svd_solver='gram' for this record"))
        self.mean_ = mean
        self.components_ = np.ascontiguousarray(_sign_fix(V).T)
        self.explained_variance_ratio_ = lam / total
        self.total_variance_ = float(total) / N
        self.n_passes_ = passes

    def _fit_gram(self, Y, shape, k):
        N, M = shape
        mean = np.zeros(M)
        for _, _, B in _blocks(Y):
            mean += B.sum(axis=0)
        mean /= N
        if M <= N:
            # pixels x pixels covariance: its top eigenvectors are the components. It is
            # accumulated in place by BLAS rank-k updates of its upper triangle (column
            # major, as LAPACK reads it), so no second M x M product is ever allocated
            # and eigh works on it without a copy
            C = np.zeros((M, M), order="F")
            for _, _, B in _blocks(Y):
                # (B - mean).T is column-major: dsyrk reads it without a copy
                C = dsyrk(1.0, (B - mean).T, beta=1.0, c=C, overwrite_c=True)
            total = np.trace(C)
            lam, V = eigh(C, lower=False, subset_by_index=[M - k, M - 1], overwrite_a=True, check_finite=False)
            lam, V = lam[::-1], V[:, ::-1]
        else:
            # frames x frames Gram matrix, built from pairs of blocks; the components
            # are then Yc^T U / sigma, one more pass
            spans = [(i, j) for i, j, _ in _blocks(Y)]
            G = np.zeros((N, N))
            for a, (i, j) in enumerate(spans):
                Bi = (Y.rows(i, j) if isinstance(Y, IdData) else Y[i:j]) - mean
                for i2, j2 in spans[: a + 1]:
                    Bj = Bi if i2 == i else (Y.rows(i2, j2) if isinstance(Y, IdData) else Y[i2:j2]) - mean
                    G[i:j, i2:j2] = Bi @ Bj.T
                    G[i2:j2, i:j] = G[i:j, i2:j2].T
            total = np.trace(G)
            lam, U = eigh(G.T, subset_by_index=[N - k, N - 1], overwrite_a=True, check_finite=False)
            lam, U = lam[::-1], U[:, ::-1]
            V = np.zeros((M, k))
            for i, j, B in _blocks(Y):
                V += (B - mean).T @ U[i:j]
            V /= np.sqrt(np.maximum(lam, np.finfo(float).tiny))
        V = _sign_fix(V)
        self.mean_ = mean
        self.components_ = np.ascontiguousarray(V.T)
        self.explained_variance_ratio_ = lam / total
        self.total_variance_ = float(total) / N

    @classmethod
    def from_arrays(cls, mean, components):
        """Rebuild a fitted PCA from its arrays (used when loading a saved model).

        Parameters
        ----------
        mean : array_like, shape (M,)
            The mean output.
        components : ndarray, shape (n_components, M)
            The orthonormal principal directions (rows).

        Returns
        -------
        PixelPCA
            A fitted PCA; its ``explained_variance_ratio_`` and ``total_variance_``
            are unknown (NaN).
        """
        obj = cls(n_components=int(components.shape[0]))
        obj.mean_ = np.array(mean, dtype=float)
        obj.components_ = np.array(components, dtype=float)
        obj.explained_variance_ratio_ = np.full(obj.n_components, np.nan)
        obj.total_variance_ = np.nan
        return obj

    def _check_fitted(self):
        if not hasattr(self, "components_"):
            raise NotFittedError("this PixelPCA is not fitted yet; call fit(Y) first")

    def _rows(self, Y):
        M = self.components_.shape[1]
        if isinstance(Y, IdData):
            if Y.ny != M:
                raise DataError(f"Y has {Y.ny} outputs per sample, expected {M} (the training outputs')")
            return Y.N, Y
        # not as_float_array's copy: the frames may be a long video, and only their rows are read
        Y = check_real_array(Y, "Y")
        if Y.ndim != 2 or Y.shape[1] != M:
            raise DataError(f"Y must have shape (N, {M}), one flattened frame per row as in training, "
                            f"got shape {Y.shape}")
        if not np.isfinite(Y).all():
            raise DataError(f"Y contains {np.count_nonzero(~np.isfinite(Y))} NaN or inf values; all values "
                            "must be finite")
        return Y.shape[0], Y

    def transform(self, Y):
        """Project outputs onto the principal directions.

        Parameters
        ----------
        Y : array_like, shape (N, M), or IdData
            Outputs, one flattened frame per row (an IdData is read in blocks).

        Returns
        -------
        ndarray, shape (N, n_components)
            The scores.

        Raises
        ------
        NotFittedError
            The PCA is not fitted.
        TypeError
            ``Y`` is not numeric.
        DataError
            ``Y`` is not of shape ``(N, M)`` with the training outputs' ``M``, or not finite.
        """
        self._check_fitted()
        N, Y = self._rows(Y)
        out = np.empty((N, self.components_.shape[0]))
        for i, j, B in _blocks(Y):
            out[i:j] = (B - self.mean_) @ self.components_.T
        return out

    def inverse_transform(self, X):
        """Map scores back to outputs.

        Parameters
        ----------
        X : array_like, shape (N, n_components)
            Scores; NaN rows stay NaN.

        Returns
        -------
        ndarray, shape (N, M)
            ``mean_ + X @ components_``.

        Raises
        ------
        NotFittedError
            The PCA is not fitted.
        TypeError
            ``X`` is not numeric.
        DataError
            ``X`` is not of shape ``(N, n_components)``.
        """
        self._check_fitted()
        X = check_real_array(X, "X")
        k = self.components_.shape[0]
        if X.ndim != 2 or X.shape[1] != k:
            raise DataError(f"X must have shape (N, {k}), one row of the {k} scores per frame, got shape {X.shape}")
        return X @ self.components_ + self.mean_

    def residual(self, Y):
        """Compute the squared truncation residual ``r(y_t)`` of every row.

        Parameters
        ----------
        Y : array_like, shape (N, M), or IdData
            Outputs, one flattened frame per row (an IdData is read in blocks).

        Returns
        -------
        ndarray, shape (N,)
            ``||y_t - inverse_transform(transform(y_t))||^2``.

        Raises
        ------
        NotFittedError
            The PCA is not fitted.
        TypeError
            ``Y`` is not numeric.
        DataError
            ``Y`` is not of shape ``(N, M)`` with the training outputs' ``M``, or not finite.
        """
        self._check_fitted()
        N, Y = self._rows(Y)
        out = np.empty(N)
        for i, j, B in _blocks(Y):
            R = B - self.inverse_transform((B - self.mean_) @ self.components_.T)
            out[i:j] = np.einsum("ij,ij->i", R, R)
        return out


def auto_pca(Y, ratio=AUTO_RESIDUAL_RATIO, max_components=AUTO_MAX_COMPONENTS, svd_solver="auto", lengths=None):
    """Fit a :class:`PixelPCA` with as few components as keep its residual below the frames' motion.

    The number of components is the smallest ``k`` for which the mean squared
    truncation residual of the frames, ``mean_t r(y_t)``, is at most ``ratio`` times
    their mean squared change from one frame to the next,
    ``mean_t ||y_t - y_{t-1}||^2`` (the naive previous-frame predictor's one-step
    error). Below that, a model whose predictions lie in the PCA subspace could not
    beat the previous frame at one step however good its dynamics: every prediction
    pays the residual. The criterion is scale-free and needs no validation data.

    Parameters
    ----------
    Y : array_like, shape (N, M), or IdData
        Training outputs, one flattened frame per row, in time order.
    ratio : float, default AUTO_RESIDUAL_RATIO (0.1)
        The residual's largest fraction of the one-step change.
    max_components : int, default AUTO_MAX_COMPONENTS (200)
        Upper limit of ``k`` (and at most ``min(N, M)``); reached when the frames'
        variance is spread over more directions.
    svd_solver : str, default "auto"
        As in :class:`PixelPCA`.
    lengths : sequence of int, optional
        Several records end to end in the rows, of these lengths: the frame-to-frame
        change is measured within each (None: one record).

    Returns
    -------
    PixelPCA
        Fitted with ``n_components = k``; the same components as ``PixelPCA(k)``
        fitted directly (bit for bit with the exact solver: its directions are
        nested).

    Raises
    ------
    TypeError
        ``ratio`` is not a real number (a bool is not one).
    ValueError
        ``ratio`` is not positive and finite or ``max_components`` not a positive int.
    DataError
        ``Y`` has fewer than two frames.
    """
    ratio = check_positive(ratio, "ratio")
    if isinstance(max_components, bool) or not isinstance(max_components, (int, np.integer)) or max_components < 1:
        raise ValueError(f"max_components must be a positive int, got {max_components!r}")
    if not isinstance(Y, IdData):
        Y = as_float_array(Y, "Y", ndim=2)
    N, M = (Y.N, Y.ny) if isinstance(Y, IdData) else Y.shape
    if N < 2:
        raise DataError(f"pca_components='auto' needs at least 2 frames to measure their motion, got N={N}")
    pca = PixelPCA(min(int(max_components), N, M), svd_solver=svd_solver).fit(Y)
    # the steps across the joins of several records are no motion of the system: left out
    # (not subtracted afterwards, which cancels badly when the records barely move)
    joins = np.cumsum(lengths)[:-1] if lengths is not None else np.zeros(0, int)
    change, last = 0.0, None
    for _, j, B in _blocks(Y):
        D = np.diff(B, axis=0) if last is None else np.diff(np.vstack([last, B]), axis=0)
        if joins.size:  # row r of D is the step into frame j - len(D) + r
            D = D[~np.isin(np.arange(j - len(D), j), joins)]
        change += float(np.einsum("ij,ij->", D, D))
        last = B[-1:]
    pairs = N - 1 - joins.size
    # explained_variance_ratio_ is each direction's share of the total variance, so the
    # mean residual of k components is (1 - its cumulative sum) * total_variance_
    residual = np.maximum(1.0 - np.cumsum(pca.explained_variance_ratio_), 0.0) * pca.total_variance_
    ok = np.flatnonzero(residual <= ratio * change / pairs)
    k = int(ok[0]) + 1 if ok.size else pca.n_components
    pca.n_components = k
    pca.components_ = np.ascontiguousarray(pca.components_[:k])
    pca.explained_variance_ratio_ = pca.explained_variance_ratio_[:k].copy()
    return pca
