"""The manifold-learning pre-training (``pretraining="isomap"`` / ``"spectral"``, issue 16)."""

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import experiments
from sysid_deep.networks import AutoencoderNARX
from sysid_deep.pretraining import EMBEDDING_SCALE, fit_to_embedding, manifold_embedding, pretrain_autoencoder
from sysid_deep.readout import feature_r2


@pytest.fixture(scope="module")
def small_square():
    """A 4-pixel square translating in a 21 x 21 frame, densely sampled (300 frames)."""
    return experiments.moving_tile(n_frames=300, size=21, side=4.0, step_std=2.0, seed=0, return_state=True)


def _pretrained_r2(data, state, pretraining):
    model = sd.identify(data, order=2, max_iter=0, verbose=0, pretraining=pretraining, pca_components=20,
                        random_state=0)
    return feature_r2(model.encode(data), state[:, :2])


@pytest.mark.parametrize("method", ["isomap", "spectral"])
def test_manifold_pretraining_unfolds_a_translated_square(small_square, method):
    """The square's frames, as far apart whatever two distant positions are, fold the
    principal and the slowest directions; a graph of near neighbours keeps the order.

    The position explains at most 0.75 of the variance of a quadratic map from the
    PCA or slow pre-training's features (0.34 and 0.69 measured), at least 0.8 from the
    manifold ones (0.87 and 0.94 measured).
    """
    data, state = small_square
    assert _pretrained_r2(data, state, method) > 0.8
    for folded in ("pca", "slow"):
        assert _pretrained_r2(data, state, folded) < 0.75


def test_isomap_recovers_a_flat_sheet_and_is_scaled():
    """A flat 2-D sheet linearly placed in 10-D is its own geodesic embedding (up to a
    rigid motion and a scale): the coordinates are an affine map of the sheet's, up to
    the graph's zig-zag paths, which lengthen the geodesics of 400 random points by a
    few per cent (a residual share of 0.003 measured)."""
    rng = np.random.default_rng(0)
    S = rng.uniform(0.0, [3.0, 1.0], size=(400, 2))
    Q, _ = np.linalg.qr(rng.standard_normal((10, 2)))
    E = manifold_embedding(S @ Q.T, "isomap", 2)
    A = np.column_stack([E, np.ones(len(E))])
    coef = np.linalg.lstsq(A, S, rcond=None)[0]
    resid = S - A @ coef
    assert np.sum(resid**2) / np.sum((S - S.mean(axis=0)) ** 2) < 0.01
    assert np.abs(E.mean(axis=0)).max() < 1e-12
    assert np.max(np.abs(E)) == pytest.approx(EMBEDDING_SCALE, rel=1e-12)
    # one scale for both coordinates: the map back to the sheet is a rotation times a scale
    sv = np.linalg.svd(coef[:2], compute_uv=False)
    assert sv[1] / sv[0] > 0.95  # 0.967 measured: the zig-zags lengthen the two axes unequally


def test_spectral_embedding_of_a_ring_is_a_circle():
    """Laplacian eigenmaps of a uniformly sampled ring are its cosine and sine."""
    th = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    rng = np.random.default_rng(1)
    X = np.column_stack([np.cos(th), np.sin(th)]) @ rng.standard_normal((2, 6))
    E = manifold_embedding(X, "spectral", 2)
    radius = np.hypot(E[:, 0], E[:, 1])
    assert radius.std() / radius.mean() < 0.02
    # and the angle around it advances with th, one turn
    turn = np.unwrap(np.arctan2(E[:, 1], E[:, 0]))
    assert abs(abs(turn[-1] - turn[0]) - 2 * np.pi * 299 / 300) < 0.1


def test_embedding_refuses_an_unknown_method():
    with pytest.raises(ValueError, match="method must be one of"):
        manifold_embedding(np.zeros((10, 3)), "umap", 2)


def test_fit_to_embedding_regresses_both_networks(small_square):
    data, state = small_square
    X = sd.PixelPCA(20).fit(data.Y).transform(data.Y)
    net = AutoencoderNARX(20, 2, (25, 12, 6), (4,), 2, 2)
    start = pretrain_autoencoder(net, X)
    kept = {k: v.copy() for k, v in start.items()}
    E = manifold_embedding(X, "spectral", 2)
    fitted = fit_to_embedding(net, start, X, E, max_iter=200)
    assert all(np.array_equal(start[k], kept[k]) for k in kept)  # the blocks given are not modified

    def errors(P):
        enc = np.sum((net.encoder(P, X.T).T - E) ** 2) / np.sum((E - E.mean(axis=0)) ** 2)
        dec = np.sum((net.decoder(P, E.T).T - X) ** 2) / np.sum((X - X.mean(axis=0)) ** 2)
        return enc, dec

    (e0, d0), (e1, d1) = errors(start), errors(fitted)
    assert e1 < 0.1 and e1 < 0.2 * e0  # the encoder now draws the embedding
    assert d1 < d0


def test_manifold_pretraining_is_deterministic_and_ignores_joins(small_square):
    """The same fit twice is bit-identical; on two records the embedding is over all their
    frames, no window involved, so the pre-trained features are those of the joined record."""
    data, _ = small_square
    kw = dict(order=2, max_iter=0, verbose=0, pretraining="spectral", pca_components=20, random_state=3)
    a, b = sd.identify(data, **kw), sd.identify(data, **kw)
    assert np.array_equal(a.params_, b.params_)
    two = sd.merge(data[:150], data[150:])
    c = sd.identify(two, **kw)
    assert np.allclose(c.encode(data), a.encode(data), rtol=0, atol=1e-8)
