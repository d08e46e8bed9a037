"""PixelPCA: the exact and the streaming (Gram, subspace) solvers, blocks, integer frames."""

import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import preprocessing
from sysid_deep.experiments import pendulum
from sysid_deep.preprocessing import PixelPCA


def _frames(N, H, W, seed=0):
    """Frames of a few moving blobs: a spectrum that decays like an image sequence's."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    t = np.arange(N)[:, None, None]
    out = np.zeros((N, H, W))
    for _ in range(4):
        cx, cy, w, s = rng.uniform(0, W), rng.uniform(0, H), rng.uniform(0.05, 0.3), rng.uniform(1.5, 4)
        out += np.exp(-((xx - cx - 3 * np.sin(w * t)) ** 2 + (yy - cy - 3 * np.cos(w * t)) ** 2) / (2 * s * s))
    return np.clip(out / out.max(), 0, 1)


@pytest.mark.parametrize("solver", ["gram", "subspace"])
@pytest.mark.parametrize("N, H, W", [(60, 6, 5), (40, 9, 9)])  # more frames than pixels, and fewer
def test_streaming_solvers_agree_with_the_exact_svd(N, H, W, solver, monkeypatch):
    # small blocks, so the Gram matrices (and the subspace products) are accumulated
    # from several blocks and pairs
    monkeypatch.setattr(preprocessing, "_BLOCK", 7 * H * W)
    Y = _frames(N, H, W).reshape(N, -1)
    k = 8
    a, b = PixelPCA(k, "full").fit(Y), PixelPCA(k, solver).fit(Y)
    assert (a.solver_, b.solver_) == ("full", solver)
    np.testing.assert_allclose(b.mean_, a.mean_, rtol=0, atol=1e-14)
    np.testing.assert_allclose(b.explained_variance_ratio_, a.explained_variance_ratio_, rtol=1e-9)
    # the same directions up to sign (the spectrum here has no repeated values)
    cos = np.abs(np.sum(a.components_ * b.components_, axis=1))
    np.testing.assert_allclose(cos, 1.0, atol=1e-8)
    np.testing.assert_allclose(b.components_ @ b.components_.T, np.eye(k), atol=1e-12)
    np.testing.assert_allclose(b.residual(Y), a.residual(Y), rtol=1e-8, atol=1e-12)
    # scores, residuals and the inverse agree with the unblocked formulas
    np.testing.assert_allclose(b.transform(Y), (Y - b.mean_) @ b.components_.T, atol=1e-13)
    R = Y - b.inverse_transform(b.transform(Y))
    np.testing.assert_allclose(b.residual(Y), np.sum(R * R, axis=1), atol=1e-13)


@pytest.mark.parametrize("solver", ["full", "gram", "subspace"])
@pytest.mark.parametrize("N, H, W", [(60, 6, 5), (40, 9, 9)])
def test_the_total_variance_is_the_mean_squared_distance_and_gives_every_truncation_residual(N, H, W, solver,
                                                                                             monkeypatch, tmp_path):
    monkeypatch.setattr(preprocessing, "_BLOCK", 7 * H * W)
    Y = _frames(N, H, W).reshape(N, -1)
    pca = PixelPCA(8, solver).fit(Y)
    C = Y - Y.mean(axis=0)
    assert pca.total_variance_ == pytest.approx(np.sum(C * C) / N, rel=1e-12)
    # the mean residual of the first k components, from the ratios and the total alone
    for k in (1, 4, 8):
        direct = PixelPCA(k, "full").fit(Y).residual(Y).mean()
        assert (1 - pca.explained_variance_ratio_[:k].sum()) * pca.total_variance_ == pytest.approx(direct, rel=1e-8)
    # a model saves it with its PCA
    data = sd.IdData(Y.reshape(N, H, W), np.random.default_rng(0).standard_normal(N), 0.1)
    model = sd.identify(data, "n4sid", order=1, pca_components=3)
    assert sd.load(model.save(tmp_path / "m.npz")).pca_.total_variance_ == model.pca_.total_variance_


def test_auto_solver_is_exact_for_small_records_and_streams_large_ones(monkeypatch):
    Y = _frames(30, 5, 5).reshape(30, -1)
    assert PixelPCA(4).fit(Y).solver_ == "full"
    monkeypatch.setattr(preprocessing, "_FULL_MAX", 100)
    assert PixelPCA(4).fit(Y).solver_ == "subspace"
    with pytest.raises(ValueError, match="svd_solver must be one of"):
        PixelPCA(4, "randomised").fit(Y)


def test_integer_frames_are_stored_as_given_and_scaled_from_the_dtype_range():
    f = _frames(20, 6, 7)
    y8 = np.round(f * 255).astype(np.uint8)
    d = sd.IdData(y8, np.arange(20.0), Ts=0.1)
    assert d.y_stored.dtype == np.uint8 and d.scale == (0, 255)
    assert not np.shares_memory(d.y_stored, y8) and not d.y_stored.flags.writeable
    assert "uint8 scaled 0..255 -> 0..1" in repr(d)
    np.testing.assert_array_equal(d.y, y8 / 255.0)
    np.testing.assert_array_equal(d.rows(3, 5), (y8[3:5] / 255.0).reshape(2, -1))
    assert d.y.dtype == np.float64 and d.y.max() <= 1.0
    # signed: 8-bit values (off [0, 255] they are refused: tests/test_first_hour.py)
    i8 = sd.IdData(np.array([[[0, 127]], [[0, 0]]], dtype=np.int8), Ts=1.0)
    np.testing.assert_array_equal(i8.y.ravel(), [0.0, 127 / 255, 0.0, 0.0])
    # slicing, splitting and saving keep the integer storage
    tr, va = d.split(0.5)
    assert tr.y_stored.dtype == np.uint8 and np.array_equal(va.y, d.y[10:])
    # integer signals (2-D) are values, not pixels: converted, not scaled
    assert sd.IdData(np.arange(6).reshape(3, 2)).scale is None


def test_integer_frames_round_trip_and_identify_like_scaled_floats(tmp_path):
    f = _frames(70, 8, 8, seed=1)
    d = sd.IdData(np.round(f * 65535).astype(np.uint16), Ts=0.5)
    e = sd.IdData.load(d.save(tmp_path / "d.npz"))
    assert e.y_stored.dtype == np.uint16 and np.array_equal(e.y, d.y)
    kw = dict(method="n4sid", order=2, pca_components=5)
    a = sd.identify(d, **kw)
    b = sd.identify(sd.IdData(d.y, Ts=0.5), **kw)
    np.testing.assert_array_equal(a.pca_.components_, b.pca_.components_)
    np.testing.assert_allclose(a.predict(d, 2), b.predict(d, 2), rtol=0, atol=1e-12, equal_nan=True)


def test_subspace_iteration_that_does_not_converge_says_so(monkeypatch):
    # two passes cannot resolve the trailing components of these frames
    monkeypatch.setattr(preprocessing, "_SUBSPACE_MAX_PASSES", 2)
    monkeypatch.setattr(preprocessing, "_OVERSAMPLE", 2)
    Y = _frames(80, 9, 9).reshape(80, -1)
    with pytest.warns(sd.DataWarning, match="did not converge in 2 passes"):
        p = PixelPCA(20, "subspace").fit(Y)
    # still the Rayleigh-Ritz pairs of the last pass: orthonormal directions whose
    # variances (Rayleigh quotients of the covariance) are the ratios reported
    V = p.components_
    np.testing.assert_allclose(V @ V.T, np.eye(20), rtol=0, atol=1e-12)
    Yc = Y - Y.mean(axis=0)
    quotients = np.einsum("ij,ij->i", V @ Yc.T, V @ Yc.T) / np.einsum("ij,ij->", Yc, Yc)
    np.testing.assert_allclose(quotients, p.explained_variance_ratio_, rtol=1e-9, atol=1e-15)


def test_subspace_iteration_on_noisy_frames_stops_quietly_within_its_backward_error():
    # 900 pendulum frames (beyond 2**21 values, where "auto" picks this solver) with
    # pixel noise: the trailing components lie in the noise, whose eigenvalues are so
    # close that their residuals shrink by only 0.82 a pass; a test relative to each
    # eigenvalue (1e-10) ran out of passes and warned
    Y = pendulum(900, seed=0).Y
    Y = Y + 0.2 * np.random.default_rng(1).standard_normal(Y.shape)
    with warnings.catch_warnings():
        warnings.simplefilter("error", sd.DataWarning)
        sub = PixelPCA(50, "subspace").fit(Y)
    assert sub.n_passes_ < preprocessing._SUBSPACE_MAX_PASSES
    exact = PixelPCA(51, "full").fit(Y)
    r = exact.explained_variance_ratio_
    # the result is exact for a covariance within tol * lam_1 of the data's (plus the
    # rounding of both solvers), so: variances within that (Weyl) ...
    err = (preprocessing._SUBSPACE_TOL + 1e-13) * r[0]
    np.testing.assert_allclose(sub.explained_variance_ratio_, r[:50], rtol=0, atol=err)
    # ... and each direction within that over its variance's gap to the others (Davis-Kahan)
    gap = np.minimum(np.r_[np.inf, -np.diff(r[:50])], -np.diff(r))
    U, V = exact.components_[:50], sub.components_
    sin = np.linalg.norm(V - np.sum(U * V, axis=1)[:, None] * U, axis=1)
    assert np.all(sin <= err / gap)


# -- pca_components="auto" ----------------------------------------------------------------

def _brute_force_components(Y, ratio):
    """The smallest k whose PCA's mean residual is <= ratio x the mean one-step change, by definition."""
    change = np.mean(np.sum(np.diff(Y, axis=0) ** 2, axis=1))
    for k in range(1, min(Y.shape) + 1):
        if PixelPCA(k, "full").fit(Y).residual(Y).mean() <= ratio * change:
            return k
    return min(Y.shape)


@pytest.mark.parametrize("ratio", [0.3, 0.1, 0.02])
def test_auto_pca_takes_the_fewest_components_below_the_frames_motion(ratio, monkeypatch):
    # small blocks: the one-step change is accumulated across block boundaries
    monkeypatch.setattr(preprocessing, "_BLOCK", 7 * 81)
    Y = _frames(60, 9, 9).reshape(60, -1)
    pca = preprocessing.auto_pca(Y, ratio=ratio)
    k = _brute_force_components(Y, ratio)
    assert pca.n_components == k and pca.components_.shape == (k, 81)
    # the chosen PCA is the k-component one, bit for bit (the exact SVD's directions are nested)
    direct = PixelPCA(k, "full").fit(Y)
    np.testing.assert_array_equal(pca.components_, direct.components_)
    np.testing.assert_array_equal(pca.explained_variance_ratio_, direct.explained_variance_ratio_)


def test_auto_pca_stops_at_its_limit_and_checks_its_arguments():
    Y = _frames(40, 9, 9).reshape(40, -1)
    assert preprocessing.auto_pca(Y, ratio=1e-12, max_components=3).n_components == 3
    for bad, match in (({"ratio": 0}, "ratio must be > 0 and finite"), ({"ratio": np.nan}, "ratio must be > 0"),
                       ({"max_components": 0}, "max_components must be a positive int")):
        with pytest.raises(ValueError, match=match):
            preprocessing.auto_pca(Y, **bad)
    # a bool is not a ratio (True would have been read as 1)
    with pytest.raises(TypeError, match="ratio must be a real number, got bool"):
        preprocessing.auto_pca(Y, ratio=True)
    with pytest.raises(sd.DataError, match="at least 2 frames"):
        preprocessing.auto_pca(Y[:1])


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_model_with_auto_components_uses_the_rule_on_frames_only():
    train = pendulum(n_frames=60, seed=0)
    model = sd.DeepDynamicalModel(pca_components="auto", max_iter=2, verbose=0, random_state=0).fit(train)
    rule = preprocessing.auto_pca(train)
    assert 1 < model.pca_.n_components == rule.n_components < 60
    np.testing.assert_array_equal(model.pca_.components_, rule.components_)
    # plain output channels (no frames) are used as they are
    y = np.random.default_rng(0).uniform(size=(60, 3))
    plain = sd.IdData(y, train.u, train.Ts)
    assert sd.DeepDynamicalModel(pca_components="auto", max_iter=2, verbose=0, random_state=0).fit(plain).pca_ is None
    with pytest.raises(ValueError, match="pca_components must be an int >= 1, 'auto' or None, got 'Auto'"):
        sd.DeepDynamicalModel(pca_components="Auto", verbose=0).fit(train)


@pytest.fixture(scope="module")
def fitted_pca():
    return PixelPCA(3).fit(np.random.default_rng(0).random((20, 6)))


_NAN_ROW = np.vstack([np.ones((1, 6)), np.full((1, 6), np.nan)])


# they were numpy's broadcast errors, or NaN scores without a word
@pytest.mark.parametrize("method, value, exc, match", [
    ("transform", np.ones((3, 5)), sd.DataError, r"Y must have shape \(N, 6\), one flattened frame per row.*\(3, 5\)"),
    ("transform", np.ones(6), sd.DataError, r"Y must have shape \(N, 6\).*got shape \(6,\)"),
    ("transform", _NAN_ROW, sd.DataError, "Y contains 6 NaN or inf values"),
    ("transform", [["a"] * 6], TypeError, "Y must be a numeric array"),
    ("residual", np.ones((2, 7)), sd.DataError, r"Y must have shape \(N, 6\)"),
    ("residual", sd.IdData(np.ones((4, 5)), Ts=1.0), sd.DataError, "Y has 5 outputs per sample, expected 6"),
    ("inverse_transform", np.ones((2, 4)), sd.DataError, r"X must have shape \(N, 3\), one row of the 3 scores"),
    ("inverse_transform", np.ones(3), sd.DataError, r"X must have shape \(N, 3\).*\(3,\)"),
])
def test_pca_refuses_outputs_of_another_shape(fitted_pca, method, value, exc, match):
    with pytest.raises(exc, match=match):
        getattr(fitted_pca, method)(value)


def test_pca_inverse_transform_keeps_nan_rows(fitted_pca):
    X = np.array([[0.1, 0.2, 0.3], [np.nan] * 3])
    out = fitted_pca.inverse_transform(X)
    assert np.isnan(out[1]).all() and np.allclose(out[0], fitted_pca.mean_ + X[0] @ fitted_pca.components_)
