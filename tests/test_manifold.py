"""The manifold-learning pre-training (``pretraining="isomap"``, issue 16)."""

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import experiments, manifold
from sysid_deep.networks import AutoencoderNARX
from sysid_deep.manifold import EMBEDDING_SCALE, manifold_embedding
from sysid_deep.pretraining import fit_to_embedding, pretrain_autoencoder
from sysid_deep.readout import feature_r2


@pytest.fixture(scope="module")
def small_square():
    """A 4-pixel square translating in a 21 x 21 frame, densely sampled (300 frames)."""
    return experiments.moving_tile(n_frames=300, size=21, side=4.0, step_std=2.0, seed=0, return_state=True)


def _pretrained_r2(data, state, pretraining):
    model = sd.identify(data, order=2, max_iter=0, verbose=0, pretraining=pretraining, pca_components=20,
                        random_state=0)
    return feature_r2(model.encode(data), state[:, :2])


def test_isomap_pretraining_unfolds_a_translated_square(small_square):
    """Frames of the square at distant positions are all equally far apart, which folds
    the principal and the slowest directions; the overlap graph keeps the order.

    A quadratic map from the PCA or slow pre-training's features explains at most 0.75
    of the position's variance (0.34 and 0.69 measured), from the Isomap pre-training's
    at least 0.95 (0.99 measured; the embedding itself is the position up to a rigid
    motion and scale, below).
    """
    data, state = small_square
    assert _pretrained_r2(data, state, "isomap") > 0.95
    for folded in ("pca", "slow"):
        assert _pretrained_r2(data, state, folded) < 0.75


def test_embedding_of_a_translated_square_is_its_position():
    """Donoho and Grimes (2005): the frames of a translated object are isometric to its
    positions. The overlap length ``1 - correlation`` grows as ``(|dx| + |dy|) / side``,
    so the graph's paths measure a city-block distance, whose classical scaling is
    close to, not exactly, the position: an affine map of the embedding explains the
    position to a residual share below 0.02 (0.005 measured), with one scale for both
    axes (singular values within 5 %; 2 % measured)."""
    rng = np.random.default_rng(0)
    P = rng.uniform(4.0, 26.0, size=(400, 2))
    frames = experiments.render_tile(P, size=31, side=5.0).reshape(len(P), -1)
    E = manifold_embedding(frames, 2)
    A = np.column_stack([E, np.ones(len(E))])
    coef = np.linalg.lstsq(A, P, rcond=None)[0]
    resid = P - A @ coef
    assert np.sum(resid**2) / np.sum((P - P.mean(axis=0)) ** 2) < 0.02
    sv = np.linalg.svd(coef[:2], compute_uv=False)
    assert sv[1] / sv[0] > 0.95
    assert np.abs(E.mean(axis=0)).max() < 1e-12
    assert np.max(np.abs(E)) == pytest.approx(EMBEDDING_SCALE, rel=1e-12)


def test_embedding_of_a_turning_arm_is_a_ring():
    """The arm's frames at uniformly spaced angles embed on a circle, once round in order."""
    th = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    frames = experiments.render_pendulum(th, size=31, length=11.0).reshape(len(th), -1)
    E = manifold_embedding(frames, 2)
    radius = np.hypot(E[:, 0], E[:, 1])
    assert radius.std() / radius.mean() < 0.02  # 0.006 measured
    turn = np.diff(np.unwrap(np.arctan2(E[:, 1], E[:, 0])))
    assert np.all(np.sign(turn) == np.sign(turn[0]))  # monotone: no fold
    assert abs(abs(turn.sum()) - 2 * np.pi * 199 / 200) < 0.05


def test_fit_to_embedding_regresses_both_networks(small_square):
    data, _ = small_square
    X = sd.PixelPCA(20).fit(data.Y).transform(data.Y)
    net = AutoencoderNARX(20, 2, (25, 12, 6), (4,), 2, 2)
    start = pretrain_autoencoder(net, X)
    kept = {k: v.copy() for k, v in start.items()}
    E = manifold_embedding(data.Y, 2)
    fitted = fit_to_embedding(net, start, X, E, max_iter=200)
    assert all(np.array_equal(start[k], kept[k]) for k in kept)  # the blocks given are not modified

    def errors(P):
        enc = np.sum((net.encoder(P, X.T).T - E) ** 2) / np.sum((E - E.mean(axis=0)) ** 2)
        dec = np.sum((net.decoder(P, E.T).T - X) ** 2) / np.sum((X - X.mean(axis=0)) ** 2)
        return enc, dec

    (e0, d0), (e1, d1) = errors(start), errors(fitted)
    assert e1 < 0.05 and e1 < 0.1 * e0  # the encoder now draws the embedding
    assert d1 < d0


def test_isomap_pretraining_is_deterministic_and_ignores_joins(small_square):
    """The same fit twice is bit-identical; on two records the embedding is over all their
    frames, no window involved, so the pre-trained features are those of the joined record."""
    data, _ = small_square
    kw = dict(order=2, max_iter=0, verbose=0, pretraining="isomap", pca_components=20, random_state=3)
    a, b = sd.identify(data, **kw), sd.identify(data, **kw)
    assert np.array_equal(a.params_, b.params_)
    c = sd.identify(sd.merge(data[:150], data[150:]), **kw)
    assert np.allclose(c.encode(data), a.encode(data), rtol=0, atol=1e-8)


def test_unknown_pretraining_is_refused(small_square):
    data, _ = small_square
    with pytest.raises(ValueError, match="pretraining must be one of.*isomap"):
        sd.identify(data, order=2, max_iter=0, verbose=0, pretraining="spectral")


@pytest.mark.parametrize("method", ["exact", "landmark"])
def test_tracks_that_never_overlap_are_named_as_pieces(method):
    """Two tracks of a small square far apart share no pixel: the overlap graph has two
    pieces, which Isomap can only place against each other arbitrarily, so it is said."""
    track = np.linspace(4, 8, 60)
    positions = np.vstack([np.column_stack([track, np.full(60, 10.0)]),
                           np.column_stack([track + 18, np.full(60, 20.0)])])
    frames = experiments.render_tile(positions, size=31, side=3.0).reshape(120, -1)
    with pytest.warns(sd.DataWarning, match=r"overlap graph \(correlation > 0.1(, each frame.s 64 most correlated)?\) has 2 pieces, of 60, 60 frames"):
        E = manifold_embedding(frames, 2, method=method, n_landmarks=20)
    assert np.all(np.isfinite(E))
    # within each track, its own overlaps still order the frames along it
    for piece in (slice(0, 60), slice(60, 120)):
        e = E[piece] - E[piece].mean(axis=0)
        along = e @ np.linalg.svd(e, full_matrices=False)[2][0]  # the piece's own direction in the plane
        assert abs(np.corrcoef(along, track)[0, 1]) > 0.99


@pytest.mark.parametrize("method", ["exact", "landmark"])
def test_a_blank_frame_overlaps_nothing(method):
    """A blank frame has no direction (0 / 0 before): it is its own piece, the others
    embed as without it, and nothing is NaN."""
    positions = np.column_stack([np.linspace(5, 15, 80), np.full(80, 10.0)])
    frames = experiments.render_tile(positions, size=21, side=4.0).reshape(80, -1)
    with_blank = np.vstack([frames, np.zeros((1, frames.shape[1]))])
    with np.errstate(all="raise"), pytest.warns(sd.DataWarning, match="2 pieces, of 80, 1 frames"):
        E = manifold_embedding(with_blank, 1, method=method, n_landmarks=20)
    assert np.all(np.isfinite(E))
    # along the track the embedding keeps the order of the positions
    assert abs(np.corrcoef(E[:80, 0], positions[:, 0])[0, 1]) > 0.99


def test_more_copies_of_a_frame_than_neighbours_do_not_cut_the_graph():
    """A bar at 30 positions over 600 frames: 20 copies of each, more than the 16 kept
    neighbours. Each copy kept only its twins, the capped graph fell into pieces, and the
    pieces were joined by arbitrary shortcuts (R^2 0.84 where the exact embedding gives
    1.0). Copies are now one point: one piece, the embedding along the positions."""
    x = np.repeat(np.arange(30) * 0.5 + 5.0, 20)
    positions = np.column_stack([x, np.full_like(x, 10.0)])
    frames = experiments.render_tile(positions, size=31, side=4.0).reshape(len(x), -1)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error", sd.DataWarning)  # one piece: no warning
        E = manifold_embedding(frames, 1, method="landmark", n_landmarks=20, max_neighbors=16)
    assert abs(np.corrcoef(E[:, 0], x)[0, 1]) > 0.99
    assert np.array_equal(E[::20], E[19::20])  # the copies of a frame, one point


def test_copies_of_one_frame_are_named_not_blamed_on_the_landmarks():
    # they were refused as "the 1 landmarks' ... use more landmarks"
    frame = experiments.render_tile(np.array([[10.0, 10.0]]), size=21, side=4.0).reshape(1, -1)
    with pytest.raises(ValueError, match="the frames are 30 copies of one frame: there is nothing to embed"):
        manifold_embedding(np.repeat(frame, 30, axis=0), 1, method="landmark", n_landmarks=10)


def test_pieces_are_joined_by_a_spanning_tree_not_every_pair():
    """Zero-mean noise frames overlap almost nothing: about one piece a frame. Joining
    every pair of P pieces added P^2 edges (and held P x P arrays); a spanning tree of
    the pieces' best links adds at most 2 (P - 1) and leaves one piece."""
    from scipy.sparse.csgraph import connected_components

    Y = np.random.default_rng(0).standard_normal((200, 4000))  # correlations ~ 0.016 apart: none above 0.1
    G = manifold.overlap_graph(Y)
    P, label = connected_components(G, directed=False)
    assert P == 200
    joined = manifold._join_pieces(G, Y, label)
    assert connected_components(joined, directed=False)[0] == 1
    assert (joined.nnz - G.nnz) // 2 <= 2 * (P - 1)
    assert (joined != joined.T).nnz == 0


def test_isomap_on_signals_is_refused():
    y = np.random.default_rng(0).random((100, 2))
    data = sd.IdData(y, np.random.default_rng(1).standard_normal(100), Ts=0.1)
    with pytest.raises(sd.DataError, match=r"pretraining='isomap' embeds frames by their overlaps, and data are "
                                           r"signals \(ny=2\)"):
        sd.identify(data, order=2, max_iter=0, verbose=0, pretraining="isomap")


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_isomap_model_saves_and_loads_bit_for_bit(small_square, tmp_path):
    data, _ = small_square
    model = sd.identify(data, order=2, max_iter=3, verbose=0, pretraining="isomap", pca_components=20,
                        random_state=0)
    back = sd.io.load(model.save(tmp_path / "iso.npz"))
    assert back.get_params() == model.get_params()
    assert np.array_equal(back.params_, model.params_)
    assert np.array_equal(back.predict(data, 2), model.predict(data, 2), equal_nan=True)  # NaN before t = 2 + order


# --- the landmark embedding (long videos) -------------------------------------------------------------


@pytest.fixture(scope="module")
def square_frames():
    """400 frames of a 5-pixel square at uniform random positions in a 31 x 31 frame."""
    P = np.random.default_rng(0).uniform(4.0, 26.0, size=(400, 2))
    return experiments.render_tile(P, size=31, side=5.0).reshape(len(P), -1)


def _aligned_error(A, X):
    """``||c A Q - X|| / ||X||`` for the best orthogonal ``Q`` and scale ``c > 0`` (both centred)."""
    A, X = A - A.mean(axis=0), X - X.mean(axis=0)
    U, s, Vt = np.linalg.svd(A.T @ X)
    c = s.sum() / np.sum(A**2)
    return np.linalg.norm(c * A @ (U @ Vt) - X) / np.linalg.norm(X)


def _classical_scaling(D2, k):
    """The top-``k`` classical scaling of squared distances (the reference)."""
    H = np.eye(len(D2)) - 1.0 / len(D2)
    lam, V = np.linalg.eigh(-0.5 * H @ D2 @ H)
    return V[:, ::-1][:, :k] * np.sqrt(lam[::-1][:k]), lam[::-1]


def test_landmark_mds_is_exact_on_euclidean_distances():
    """de Silva and Tenenbaum (2003): for squared distances of points in k dimensions, the
    landmarks' scaling and the triangulation give the points up to a rigid motion, so the
    only error is round-off (1e-10 of the spread allows for the eigendecomposition's)."""
    X = np.random.default_rng(1).normal(size=(300, 2)) * [3.0, 1.0]
    paths = np.linalg.norm(X[:15, None, :] - X[None, :, :], axis=2)
    Y = manifold.landmark_mds(paths, np.arange(15), 2)
    assert _aligned_error(Y, X) < 1e-10
    assert np.linalg.norm(Y - Y.mean(axis=0)) == pytest.approx(np.linalg.norm(X - X.mean(axis=0)), rel=1e-10)


def test_landmark_embedding_with_every_frame_a_landmark_is_the_exact_one(square_frames):
    """A landmark's triangulation is its own classical-scaling coordinate, so with every
    frame a landmark (and every overlap kept) the two methods differ by round-off only; the
    signs and the scale are fixed the same way, so they agree entry by entry."""
    exact = manifold_embedding(square_frames, 2, method="exact")
    landmark = manifold_embedding(square_frames, 2, method="landmark", n_landmarks=400, max_neighbors=None)
    assert np.max(np.abs(landmark - exact)) < 1e-9


def test_landmark_embedding_agrees_with_the_exact_one_within_the_first_order_bound(square_frames):
    """With L < N landmarks. The squared paths are D = D_X + R, D_X those of the exact
    classical scaling X, R what no 2-D picture draws; on R = 0 the landmark method is exact
    (above). To first order a point's triangulation moves by -1/2 L# times its row of R at
    the landmarks, and ``||L#|| = 1 / sqrt(lambda_2)`` (the landmarks' second eigenvalue),
    so over every point the error is at most ``||R[landmarks]||_F / (2 sqrt(lambda_2))``
    (0.118 of ||X|| here; 0.011 measured, an orthogonal map and a scale allowed, as the
    embedding is scaled by design)."""
    from scipy.sparse.csgraph import shortest_path


    D2 = shortest_path(manifold.overlap_graph(square_frames, max_neighbors=None), directed=False) ** 2
    X, _ = _classical_scaling(D2, 2)
    assert _aligned_error(manifold_embedding(square_frames, 2, method="exact"), X) < 1e-10  # the reference
    L = 50
    landmarks, _ = manifold._landmarks(manifold.overlap_graph(square_frames, max_neighbors=None), L)
    R = D2 - np.sum((X[:, None, :] - X[None, :, :]) ** 2, axis=2)
    _, lam_L = _classical_scaling(D2[np.ix_(landmarks, landmarks)], 2)
    bound = np.linalg.norm(R[landmarks]) / (2 * np.sqrt(lam_L[1])) / np.linalg.norm(X)
    E = manifold_embedding(square_frames, 2, method="landmark", n_landmarks=L, max_neighbors=None)
    assert _aligned_error(E, X) < bound
    assert bound < 0.2  # the bound says something: the paths are nearly a 2-D picture


def test_landmark_memory_does_not_grow_as_n_squared(monkeypatch):
    """The landmark path holds a block of correlations, the graph (at most 2 N k edges) and
    the L x N paths: doubling N at most doubles its largest arrays (peak traced by
    tracemalloc, which sees numpy's buffers), and at 3000 frames the peak is below one
    dense N x N float matrix (the exact path holds several)."""
    import tracemalloc


    monkeypatch.setattr(manifold, "_BLOCK_ENTRIES", 50_000)
    rng = np.random.default_rng(2)
    peaks = {}
    for N in (1500, 3000):
        frames = experiments.render_tile(rng.uniform(3.0, 12.0, size=(N, 2)), size=15, side=3.0).reshape(N, -1)
        k = 16
        G = manifold.overlap_graph(frames, max_neighbors=k)
        assert G.nnz <= 2 * N * k
        tracemalloc.start()
        E = manifold_embedding(frames, 2, method="landmark", n_landmarks=40, max_neighbors=k)
        peaks[N] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert E.shape == (N, 2) and np.all(np.isfinite(E))
    assert peaks[3000] < 8 * 3000**2
    assert peaks[3000] / peaks[1500] < 2.5  # quadratic would be 4


@pytest.mark.parametrize("kw, error, match", [
    ({"method": "fast"}, ValueError, r"method must be one of \('auto', 'exact', 'landmark'\), got 'fast'"),
    ({"n_landmarks": 2}, ValueError, "n_landmarks must be at least n_components \\+ 1 = 3"),
    ({"n_landmarks": 10.5}, TypeError, "n_landmarks"),
    ({"max_neighbors": 0}, ValueError, "max_neighbors"),
    ({"max_neighbors": "all"}, TypeError, "max_neighbors"),
    ({"overlap": 1.0}, ValueError, r"overlap must be in \[0, 1\)"),
    ({"overlap": -0.1}, ValueError, "overlap"),
    ({"verbose": -1}, ValueError, "verbose"),
])
def test_bad_embedding_settings_are_refused(square_frames, kw, error, match):
    with pytest.raises(error, match=match):
        manifold_embedding(square_frames[:50], 2, **kw)


def test_landmarks_in_one_place_are_refused_and_a_line_is_a_zero_coordinate():
    """Paths all zero: no direction to embed in, refused. Points on a line: the second
    coordinate is zero (classical scaling's), not a division by a round-off eigenvalue."""
    with pytest.raises(ValueError, match="n_landmarks: the 5 landmarks' scaled squared distances have no positive"):
        manifold.landmark_mds(np.zeros((5, 20)), np.arange(5), 2)
    x = np.linspace(0.0, 3.0, 20)
    Y = manifold.landmark_mds(np.abs(x[:5, None] - x[None, :]), np.arange(5), 2)
    assert np.allclose(np.abs(Y[:, 0] - Y[:, 0].mean()), np.abs(x - x.mean()), atol=1e-12)
    assert np.all(Y[:, 1] == 0)


@pytest.mark.parametrize("method, steps", [("exact", ("overlap graph", "all shortest paths")),
                                           ("landmark", ("overlap graph", "shortest paths from 30 landmarks",
                                                         "landmark scaling"))])
def test_embedding_reports_its_steps_unless_quiet(square_frames, capsys, method, steps):
    manifold_embedding(square_frames[:100], 2, method=method, n_landmarks=30, verbose=1)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(steps) and all(line.startswith("[isomap] " + s) for line, s in zip(lines, steps))
    manifold_embedding(square_frames[:100], 2, method=method, n_landmarks=30, verbose=0)
    assert capsys.readouterr().out == ""


def test_auto_is_exact_up_to_the_threshold(square_frames, monkeypatch):

    exact = manifold_embedding(square_frames, 2, method="exact")
    assert np.array_equal(manifold_embedding(square_frames, 2), exact)  # 400 frames: exact
    monkeypatch.setattr(manifold, "EXACT_MAX_FRAMES", 399)
    landmark = manifold_embedding(square_frames, 2, method="landmark")
    assert np.array_equal(manifold_embedding(square_frames, 2), landmark)
