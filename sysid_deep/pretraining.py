"""Initialisation by layer-wise PCA pre-training (the paper's Initialization section).

The auto-encoder is unfolded into pairs (encoder layer ``k``, mirrored decoder layer)
and each pair is solved by PCA, the projections of one pair being the data of the
next. With linear activations one pair *is* PCA (Bourlard and Kamp, 1988); with
``tanh`` we keep that solution in the activation's near-linear range:

- encoder layer ``k``: ``a = s V^T (h - mean)``, ``V`` the top principal directions
  of the layer's input ``h``, and ``s`` scales the largest projection of the
  training data to 1, so ``tanh(a)`` stays close to ``a``;
- decoder layer: the least-squares affine map from ``tanh(a)`` back to the pair's
  target: the PCA scores for the output layer (linear), and the encoder's
  pre-activation of the level above for a hidden layer (whose ``tanh`` then gives
  back that level's activation). For linear activations this is PCA's own inverse.

``pretraining="isomap"`` starts from that solution and then regresses the encoder
onto a ``latent_dim``-dimensional manifold embedding of the training frames
(:func:`~sysid_deep.manifold.manifold_embedding`), and the decoder from the
embedding back to the PCA scores (:func:`fit_to_embedding`): an embedding built from the overlaps of near frames
alone unfolds what the principal (or slowest) directions fold.

The NARX network starts with random hidden weights (from ``random_state``) and an
output layer fitted by least squares to the pre-trained features, a one-step
predictor that is already sensible before the prediction-error training.
"""

import casadi as ca
import numpy as np

from .optimizers import Problem, minimize
from .predictor import regressor

__all__ = ["pretrain_autoencoder", "init_narx", "narx_hidden_layers", "narx_output_layer", "pca_directions",
           "fit_to_embedding", "MANIFOLDS"]

#: Manifold-learning values of ``pretraining`` (:func:`~sysid_deep.manifold.manifold_embedding`).
MANIFOLDS = ("isomap",)


def pca_directions(H, k):
    """Find the mean and the top-``k`` principal directions of the rows of ``H``.

    Parameters
    ----------
    H : ndarray, shape (N, d)
        Samples in rows.
    k : int
        Number of directions; beyond ``d`` the extra ones are normalised sums of
        pairs of directions, beyond ``N`` an orthonormal completion.

    Returns
    -------
    mean : ndarray, shape (d,)
        The mean row.
    V : ndarray, shape (d, k)
        The directions (columns), each signed so that its largest entry is positive.
    """
    mean = H.mean(axis=0)
    _, _, Vt = np.linalg.svd(H - mean, full_matrices=False)
    d = H.shape[1]
    V = Vt[: min(k, d)].T
    if V.shape[1] < min(k, d):  # fewer samples than the layer width: orthonormal filler
        Q, _ = np.linalg.qr(np.hstack([V, np.eye(d)[:, : min(k, d) - V.shape[1]]]))
        V = np.hstack([V, Q[:, V.shape[1] : min(k, d)]])
    if k > d:
        # a layer wider than its input: the extra units see normalised sums of pairs of
        # directions, so no unit starts dead (zero in, zero out) and none is a copy
        extra = [V[:, j % d] + V[:, (j + 1) % d] for j in range(k - d)]
        V = np.hstack([V, np.array(extra).T / np.sqrt(2.0)])
    # fix the sign so that the result does not depend on the LAPACK build
    signs = np.sign(V[np.argmax(np.abs(V), axis=0), np.arange(V.shape[1])])
    return mean, V * np.where(signs == 0, 1.0, signs)


def _splits(lengths):
    """The row positions where each record after the first begins."""
    return np.cumsum(lengths)[:-1]


def slow_directions(H, k, lengths=None):
    """Find the mean and the ``k`` slowest directions of the time series in the rows of ``H``.

    Slow feature analysis: in whitened coordinates, the directions whose first
    differences have the least variance.

    Parameters
    ----------
    H : ndarray, shape (N, d)
        A time series, time along the rows.
    k : int
        Number of directions.
    lengths : sequence of int, optional
        Several records end to end in the rows, of these lengths: the differences are
        taken within each (None: one record).

    Returns
    -------
    mean : ndarray, shape (d,)
        The mean row.
    V : ndarray, shape (d, k)
        Directions such that ``(H - mean) @ V`` has unit-variance, uncorrelated
        columns, slowest first.
    """
    mean = H.mean(axis=0)
    Hc = H - mean
    lam, E = np.linalg.eigh(Hc.T @ Hc / Hc.shape[0])
    keep = lam > 1e-10 * lam.max()
    W = E[:, keep] / np.sqrt(lam[keep])
    D = np.diff(Hc @ W, axis=0) if lengths is None else \
        np.concatenate([np.diff(part, axis=0) for part in np.split(Hc @ W, _splits(lengths))])
    _, Q = np.linalg.eigh(D.T @ D / D.shape[0])
    V = W @ Q[:, :k]
    signs = np.sign(V[np.argmax(np.abs(V), axis=0), np.arange(V.shape[1])])
    return mean, V * np.where(signs == 0, 1.0, signs)


def _lstsq_affine(H, T):
    """``W, b`` minimising ``||H W^T + b - T||`` (rows are samples)."""
    A = np.hstack([H, np.ones((H.shape[0], 1))])
    coef, *_ = np.linalg.lstsq(A, T, rcond=None)
    return coef[:-1].T, coef[-1][:, None]


def pretrain_autoencoder(net, X, slow=False, lengths=None):
    """Layer-wise PCA initialisation of the encoder and decoder blocks.

    Parameters
    ----------
    net : AutoencoderNARX
        The architecture.
    X : ndarray, shape (N, d)
        Training encoder inputs (PCA scores), time first.
    slow : bool, default False
        Use the slowest directions (:func:`slow_directions`) for the feature layer.
    lengths : sequence of int, optional
        Several records end to end in the rows, of these lengths (None: one record);
        only the slow directions depend on the order of the rows.

    Returns
    -------
    dict
        Parameter blocks ``enc.W*``, ``enc.b*``, ``dec.W*``, ``dec.b*``.
    """
    blocks = {}
    L = net.encoder.n_layers
    H, target = np.asarray(X, dtype=float), np.asarray(X, dtype=float)
    for k in range(L):
        width = net.encoder.sizes[k + 1]
        last = k == L - 1
        mean, V = slow_directions(H, width, lengths) if (slow and last) else pca_directions(H, width)
        proj = (H - mean) @ V
        s = 1.0 / max(np.max(np.abs(proj)), 1e-12)
        A = s * proj
        blocks[f"enc.W{k}"] = s * V.T
        blocks[f"enc.b{k}"] = (-s * V.T @ mean)[:, None]
        Hn = np.tanh(A)
        W, b = _lstsq_affine(Hn, target)
        j = L - 1 - k  # the mirrored decoder layer maps level k+1 back to level k
        blocks[f"dec.W{j}"], blocks[f"dec.b{j}"] = W, b
        H, target = Hn, A
    return blocks


def init_narx(net, Z, U, rng, linear_first=False, lengths=None):
    """Initialise the NARX blocks: random hidden layers, least-squares output layer.

    Parameters
    ----------
    net : AutoencoderNARX
        The architecture.
    Z : ndarray, shape (m, N)
        Pre-trained features of the training record (time along columns).
    U : ndarray, shape (nu, N) or None
        The (scaled) inputs of the record; None without inputs.
    rng : numpy.random.Generator
        Draws the hidden weights.
    linear_first : bool, default False
        See :func:`narx_output_layer`.
    lengths : sequence of int, optional
        See :func:`narx_output_layer`.

    Returns
    -------
    dict
        Parameter blocks ``narx.*``.
    """
    hidden = narx_hidden_layers(net, rng)
    return {**hidden, **narx_output_layer(net, hidden, Z, U, linear_first, lengths)}


def narx_hidden_layers(net, rng):
    """Draw random hidden NARX layers (Glorot-scaled weights, zero biases).

    Parameters
    ----------
    net : AutoencoderNARX
        The architecture.
    rng : numpy.random.Generator
        Draws the weights.

    Returns
    -------
    dict
        Blocks ``narx.W{k}``, ``narx.b{k}`` of every hidden layer.
    """
    blocks = {}
    sizes = net.narx.sizes
    for k in range(net.narx.n_layers - 1):
        # Glorot-style scale keeps tanh out of saturation for inputs of unit size
        W = rng.standard_normal((sizes[k + 1], sizes[k])) * np.sqrt(1.0 / sizes[k])
        blocks[f"narx.W{k}"], blocks[f"narx.b{k}"] = W, np.zeros((sizes[k + 1], 1))
    return blocks


def narx_output_layer(net, hidden, Z, U, linear_first=False, lengths=None):
    """Fit the NARX output layer (and linear term) by least squares.

    The output layer maps the hidden features of the regressors of ``Z`` (and ``U``)
    to the next features, ``Z[:, n:]``.

    With ``linear_first`` the structured terms are fitted first: ``L`` (with
    ``narx_linear``) and ``B`` (with ``narx_bilinear``) are the least-squares fit
    of the next features on the regressors ``Phi`` and their products ``u (x) z``
    (with an intercept, left to the output layer's bias), and the output layer is
    then fitted to what they leave. Fitted together (the default), the output layer
    and ``L`` share the linear part arbitrarily, since a tanh layer of small
    weights is nearly linear in ``Phi``, and ``B`` starts at zero.

    Parameters
    ----------
    net : AutoencoderNARX
        The architecture.
    hidden : dict
        The hidden-layer blocks ``narx.W{k}``, ``narx.b{k}`` (from
        :func:`narx_hidden_layers`, or a network's own).
    Z : ndarray, shape (m, N)
        Features of the training record (time along columns).
    U : ndarray, shape (nu, N) or None
        The (scaled) inputs; None without inputs.
    linear_first : bool, default False
        Fit ``L`` and ``B`` first, the output layer to their residual (above).
    lengths : sequence of int, optional
        Several records end to end along the columns, of these lengths: the
        regressors and their targets are taken within each record (None: one record).

    Returns
    -------
    dict
        The blocks it fitted, and only those (a refit replaces exactly these): the
        output layer ``narx.W{last}``, ``narx.b{last}`` and, with ``narx_linear``,
        ``narx.L``; with ``linear_first`` and ``narx_bilinear``, ``narx.B``.
    """
    Phi, target = _one_step_pairs(Z, U, net.order, lengths)
    H = Phi
    for k in range(net.narx.n_layers - 1):
        H = np.tanh(hidden[f"narx.W{k}"] @ H + hidden[f"narx.b{k}"])
    last = net.narx.n_layers - 1
    terms = ([("narx.L", Phi)] if net.narx_linear else []) + (
        [("narx.B", net.bilinear_regressors(Phi))] if net.narx_bilinear and linear_first else [])
    blocks = {}
    if linear_first and terms:
        blocks = _lstsq_blocks(terms, target)
        for name, R in terms:
            target = target - blocks[name] @ R
        terms = []
    # the output layer, with the linear term when it is not fitted first: one problem
    output = _lstsq_blocks([(f"narx.W{last}", H)] + terms, target, bias=f"narx.b{last}")
    return {**blocks, **output}


def _one_step_pairs(Z, U, n, lengths=None):
    """``(Phi, target)``: the order-``n`` regressors of ``Z`` (and ``U``) and the next features.

    Time along columns; with ``lengths``, within each record only (no regressor takes
    lags of one record and a target of the next).
    """
    if lengths is not None:
        cuts = _splits(lengths)
        pairs = [_one_step_pairs(Zk, Uk, n) for Zk, Uk in
                 zip(np.split(Z, cuts, axis=1), [None] * len(lengths) if U is None else np.split(U, cuts, axis=1))]
        return np.hstack([p for p, _ in pairs]), np.hstack([t for _, t in pairs])
    N = Z.shape[1]
    z_lags = [Z[:, n - 1 - k : N - 1 - k] for k in range(n)]
    u_lags = None if U is None else [U[:, n - 1 - k : N - 1 - k] for k in range(n)]
    return regressor(z_lags, u_lags), Z[:, n:]


def _lstsq_blocks(terms, target, bias=None):
    """The least-squares fit of ``target`` on the stacked regressors of ``terms``, by block.

    ``terms``: ``(name, R)`` pairs, ``R`` of shape ``(k, N)``; returns ``{name: W}`` with
    ``W`` of shape ``(m, k)``, and with ``bias`` the intercept under that name (an
    intercept is fitted either way).
    """
    W, b = _lstsq_affine(np.vstack([R for _, R in terms]).T, target.T)
    blocks, start = {}, 0
    for name, R in terms:
        blocks[name] = W[:, start : start + R.shape[0]]
        start += R.shape[0]
    if bias is not None:
        blocks[bias] = b
    return blocks


def fit_to_embedding(net, blocks, X, E, max_iter=1000):
    """Regress the encoder onto an embedding and the decoder from it back to the inputs.

    Both least-squares fits run by L-BFGS (:func:`~sysid_deep.optimizers.minimize`)
    from the blocks given, each network alone: ``enc(X) ~ E`` and ``dec(E) ~ X``.

    Parameters
    ----------
    net : AutoencoderNARX
        The architecture.
    blocks : dict
        Starting encoder and decoder blocks (:func:`pretrain_autoencoder`'s); not
        modified.
    X : ndarray, shape (N, d)
        Encoder inputs, one sample a row.
    E : ndarray, shape (N, latent_dim)
        Target features (:func:`~sysid_deep.manifold.manifold_embedding`), in the range of the feature
        layer's ``tanh``.
    max_iter : int, default 1000
        Iterations of each fit.

    Returns
    -------
    dict
        The fitted ``enc.*`` and ``dec.*`` blocks.

    Raises
    ------
    KeyboardInterrupt
        Ctrl-C during either fit: :func:`~sysid_deep.optimizers.minimize` catches it,
        and a half-done pre-training is not worth keeping, so it is passed on.
    """
    X, E = np.asarray(X, dtype=float), np.asarray(E, dtype=float)
    out = dict(blocks)
    for mlp, H, T in ((net.encoder, X, E), (net.decoder, E, X)):
        lay = mlp.layout
        w = ca.MX.sym("w", lay.size)
        residual = mlp(lay.unpack(w), ca.DM(H.T)) - ca.DM(T.T)
        # the mean squared error over the target's variance: one scale for either fit
        J = ca.sumsqr(residual) / float(np.sum((T - T.mean(axis=0)) ** 2))
        cost = ca.Function("cost", [w], [J])
        problem = Problem(cost, ca.Function("cost_grad", [w], [J, ca.gradient(J, w)]))
        result = minimize(problem, lay.pack(blocks), "bfgs", max_iter=max_iter, verbose=0, warn=False)
        if result.interrupted:  # minimize caught the Ctrl-C: the user's, not this stage's to swallow
            raise KeyboardInterrupt
        out.update(lay.unpack(result.x))
    return out
