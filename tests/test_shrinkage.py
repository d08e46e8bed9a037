"""shrinkage="mean": each p-step prediction moved towards the mean training frame, weights by least squares."""

import copy
import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import IdData
from sysid_deep.base import DISTURBANCE_HORIZONS

SMALL = dict(pca_components=8, hidden=(6, 4), narx_hidden=(4,), max_iter=40, random_state=0, verbose=0)


def _deep(train, val, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        return sd.DeepDynamicalModel(**SMALL, **kw).fit(train, validation_data=val)


def _n4sid(train, **kw):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "the estimated A was unstable", RuntimeWarning)
        return sd.N4SID(order=4, **kw).fit(train)


@pytest.fixture(scope="module", params=["deep", "n4sid", "naive"])
def pair(request, bar_data):
    """(the model as fitted by default, the same settings with shrinkage="mean"), for each family."""
    train, val = bar_data
    if request.param == "deep":
        return _deep(train, val), _deep(train, val, shrinkage="mean")
    if request.param == "n4sid":
        return _n4sid(train), _n4sid(train, shrinkage="mean")
    return sd.NaivePredictor().fit(train), sd.NaivePredictor(shrinkage="mean").fit(train)


def _flat(model, data, p):
    return model.predict(data, p).reshape(data.N, -1)


def test_off_by_default():
    for cls in (sd.DeepDynamicalModel, sd.N4SID, sd.NaivePredictor):
        assert cls().shrinkage is None


def test_weights_are_the_least_squares_fit_in_the_unit_interval(pair, bar_data):
    plain, model = pair
    train, _ = bar_data
    m = train.Y.mean(axis=0)
    np.testing.assert_allclose(model.shrinkage_target_, m, rtol=0, atol=1e-15)
    a = model.shrinkage_coef_
    assert a.shape == (DISTURBANCE_HORIZONS,) and np.all((a >= 0) & (a <= 1))
    for p in range(1, DISTURBANCE_HORIZONS + 1):
        t0 = plain.first_defined(p)
        P = _flat(plain, train, p)[t0:]
        e, d = train.Y[t0:] - P, m - P
        ls = np.sum(e * d) / np.sum(d * d)
        assert a[p - 1] == pytest.approx(min(max(ls, 0.0), 1.0), abs=1e-12)
        # the weight minimises the squared error over [0, 1]: no other weight in it does better
        sse = np.sum((train.Y[t0:] - _flat(model, train, p)[t0:]) ** 2)
        for other in (0.0, 1.0, a[p - 1] * 0.9, min(a[p - 1] + 0.05, 1.0)):
            assert sse <= np.sum((e - other * d) ** 2) * (1 + 1e-12)


def test_prediction_is_the_blend_and_nothing_else_changes(pair, bar_data):
    plain, model = pair
    _, val = bar_data
    m, a = model.shrinkage_target_, model.shrinkage_coef_
    # training, the correction, the reconstruction and the simulation are the plain model's
    if hasattr(plain, "params_"):
        assert np.array_equal(model.params_, plain.params_)
    assert np.array_equal(model.predict(val, 0), plain.predict(val, 0), equal_nan=True)
    n = 10
    assert np.array_equal(model.simulate(val.u[n:], val[:n]).y, plain.simulate(val.u[n:], val[:n]).y)
    # beyond the fitted horizons the last weight holds
    for p, w in ((1, a[0]), (4, a[3]), (DISTURBANCE_HORIZONS + 3, a[-1])):
        P, got = _flat(plain, val, p), _flat(model, val, p)
        np.testing.assert_allclose(got, (1 - w) * P + w * m, rtol=0, atol=1e-12)
        assert np.array_equal(np.isnan(got), np.isnan(P))


@pytest.mark.parametrize("p", [1, 3])
def test_no_information_after_t_minus_p(pair, bar_data, p):
    _, model = pair
    _, val = bar_data
    t = 50
    rng = np.random.default_rng(p)
    y, u = val.frames.copy(), val.u.copy()
    y[t - p + 1:] = rng.uniform(0, 1, y[t - p + 1:].shape)
    u[t:] = rng.standard_normal(u[t:].shape)
    np.testing.assert_allclose(model.predict(IdData(y, u, val.Ts), p)[:t + 1], model.predict(val, p)[:t + 1],
                               rtol=0, atol=1e-12)


def test_with_shrinkage_on_the_training_data_is_the_fit_with_the_setting(pair, bar_data):
    # what validation/suite.py does to a trained model: bit for bit the fit with the setting
    plain, model = pair
    train, val = bar_data
    late = plain.with_shrinkage(train)
    assert late.shrinkage == "mean" and plain.shrinkage is None and plain.shrinkage_coef_ is None
    for name in ("shrinkage_coef_", "shrinkage_target_"):
        assert np.array_equal(getattr(late, name), getattr(model, name))
    for p in (1, 5):
        assert np.array_equal(late.predict(val, p), model.predict(val, p), equal_nan=True)
    # on another record: that record's mean frame and weights
    other = plain.with_shrinkage(val)
    np.testing.assert_allclose(other.shrinkage_target_, val.Y.mean(axis=0), rtol=0, atol=1e-15)
    assert not np.array_equal(other.shrinkage_coef_, model.shrinkage_coef_)


def test_with_shrinkage_checks_its_data(pair, bar_data):
    plain, _ = pair
    with pytest.raises(TypeError, match="data"):
        plain.with_shrinkage(np.zeros((10, 3)))
    with pytest.raises(sd.DataError, match="data"):
        plain.with_shrinkage(IdData(np.zeros((30, 5)), np.zeros((30, 1)), Ts=1.0))
    with pytest.raises(sd.NotFittedError):
        sd.N4SID().with_shrinkage(bar_data[0])


def test_saved_and_loaded_bit_for_bit(pair, bar_data, tmp_path):
    _, model = pair
    _, val = bar_data
    back = sd.load(model.save(tmp_path / "m.npz"))
    assert back.shrinkage == "mean"
    for name in ("shrinkage_coef_", "shrinkage_target_"):
        assert np.array_equal(getattr(back, name), getattr(model, name))
    for p in (1, 8):
        assert np.array_equal(back.predict(val, p), model.predict(val, p), equal_nan=True)


def test_a_file_with_a_wrong_target_is_refused(pair, tmp_path):
    _, model = pair
    bad = copy.copy(model)
    bad.shrinkage_target_ = model.shrinkage_target_[:-1]
    with pytest.raises(ValueError, match="shrinkage_target_"):
        sd.load(bad.save(tmp_path / "bad.npz"))


def test_without_disturbance_drops_it_too(pair, bar_data):
    plain, model = pair
    _, val = bar_data
    own = model.without_disturbance()
    assert own.shrinkage is None and own.shrinkage_coef_ is None and model.shrinkage == "mean"
    expected = plain.without_disturbance()
    assert np.array_equal(own.predict(val, 3), expected.predict(val, 3), equal_nan=True)


def test_naive_weights_by_hand():
    # y_t = (-1)^t around a mean of 0: the frame p back is the truth times (-1)^p, so for odd p the
    # unconstrained weight is 2 (past the mean: a sign correction, not a shrinkage) and it is clipped
    # to 1; for even p the previous frame is exact and the weight is 0
    y = (-1.0) ** np.arange(40)
    model = sd.NaivePredictor(shrinkage="mean").fit(IdData(np.c_[y, 2 * y], Ts=1.0))
    np.testing.assert_allclose(model.shrinkage_target_, [0.0, 0.0], atol=1e-15)
    np.testing.assert_array_equal(model.shrinkage_coef_, [1.0, 0.0] * (DISTURBANCE_HORIZONS // 2))


def test_pooled_over_records_by_hand():
    # two constant-free records: target the mean of all their samples, sums pooled per record
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((30, 2)), rng.standard_normal((20, 2)) + 1.0
    model = sd.NaivePredictor(shrinkage="mean").fit([IdData(a, Ts=1.0), IdData(b, Ts=1.0)])
    m = np.vstack([a, b]).mean(axis=0)
    np.testing.assert_allclose(model.shrinkage_target_, m, rtol=0, atol=1e-14)
    num = sum(np.sum((r[1:] - r[:-1]) * (m - r[:-1])) for r in (a, b))
    den = sum(np.sum((m - r[:-1]) ** 2) for r in (a, b))
    assert model.shrinkage_coef_[0] == pytest.approx(min(max(num / den, 0), 1), rel=1e-12)


def test_too_short_for_the_longest_horizon_is_refused(pair, bar_data):
    # a horizon with no step to fit on got weight 0 and held it for every longer one (the
    # 10-step shrinkage silently off); one record long enough among short ones still fits all
    plain, _ = pair
    last = plain.first_defined(DISTURBANCE_HORIZONS)
    with pytest.raises(sd.DataError, match=rf"shrinkage='mean' fits a weight for each horizon 1..10 on data, "
                       rf"which needs a record of more than {last} samples.*N={last}$"):
        plain.with_shrinkage(bar_data[0][:last])
    y = (-1.0) ** np.arange(40)
    with pytest.raises(sd.DataError, match=r"more than 10 samples.*N=\[8, 9\]"):
        sd.NaivePredictor(shrinkage="mean").fit([IdData(y[:8, None], Ts=1.0), IdData(y[:9, None], Ts=1.0)])
    # the refused fit leaves no model that predicts with the setting silently off
    model = sd.NaivePredictor(shrinkage="mean")
    with pytest.raises(sd.DataError, match="more than 10 samples"):
        model.fit(IdData(y[:8, None], Ts=1.0))
    with pytest.raises(sd.NotFittedError):
        model.predict(IdData(y[:, None], Ts=1.0), 10)
    got = sd.NaivePredictor(shrinkage="mean").fit([IdData(y[:8, None], Ts=1.0), IdData(y[:, None], Ts=1.0)])
    np.testing.assert_array_equal(got.shrinkage_coef_, [1.0, 0.0] * (DISTURBANCE_HORIZONS // 2))


@pytest.mark.parametrize("cls", [sd.DeepDynamicalModel, sd.N4SID, sd.NaivePredictor])
def test_bad_value_is_named(cls, bar_data):
    train, _ = bar_data
    with pytest.raises(ValueError, match="shrinkage"):
        cls(shrinkage="Mean").fit(train)
