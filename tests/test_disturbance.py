"""output_disturbance="persistent": the residual of the last measured frame, fitted by least squares."""

import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.deep import DISTURBANCE_HORIZONS

SMALL = dict(pca_components=8, hidden=(6, 4), narx_hidden=(4,), max_iter=40, random_state=0, verbose=0)


@pytest.fixture(scope="module")
def persistent(bar_data):
    train, val = bar_data
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        return sd.DeepDynamicalModel(**SMALL, output_disturbance="persistent").fit(train, validation_data=val)


def _flat(model, data, p):
    return model.predict(data, p).reshape(data.N, -1)


def test_training_is_unchanged(persistent, small_deep):
    # the coefficients are fitted after the networks, which are the plain model's bit for bit
    assert np.array_equal(persistent.params_, small_deep.params_)
    assert small_deep.disturbance_coef_ is None


def test_each_coefficient_is_the_least_squares_fit_on_the_training_record(persistent, small_deep, bar_data):
    train, _ = bar_data
    Y, r = train.Y, train.Y - _flat(small_deep, train, 0)
    coef = persistent.disturbance_coef_
    assert coef.shape == (DISTURBANCE_HORIZONS,) and coef[0] > 0
    # zero from the first horizon whose fit is not positive on, positive before it
    first = int(np.argmax(coef <= 0)) if np.any(coef <= 0) else coef.size
    assert np.all(coef[:first] > 0) and np.all(coef[first:] == 0)
    for p in range(1, first + 1):
        t0 = small_deep.first_defined(p)
        e, rr = (Y - _flat(small_deep, train, p))[t0:], r[t0 - p:train.N - p]
        # least squares: the corrected squared error is the plain one less (e.r)^2 / (r.r)
        sse_plain, sse = np.sum(e ** 2), np.sum((Y - _flat(persistent, train, p))[t0:] ** 2)
        assert sse == pytest.approx(sse_plain - np.sum(e * rr) ** 2 / np.sum(rr * rr), rel=1e-9)
        assert sse < sse_plain


def test_only_corrected_horizons_change(persistent, small_deep, bar_data):
    _, val = bar_data
    coef = persistent.disturbance_coef_
    for p in (0, DISTURBANCE_HORIZONS + 1) + tuple(int(k) + 1 for k in np.flatnonzero(coef == 0)[:1]):
        assert np.array_equal(persistent.predict(val, p), small_deep.predict(val, p), equal_nan=True)
    # p = 1 adds c_1 times the previous frame's residual; its first rows stay undefined
    r = val.Y - _flat(small_deep, val, 0)
    got, plain = _flat(persistent, val, 1), _flat(small_deep, val, 1)
    t0 = small_deep.first_defined(1)
    np.testing.assert_allclose(got[t0:], plain[t0:] + coef[0] * r[t0 - 1:-1], rtol=0, atol=1e-12)
    assert np.all(np.isnan(got[:t0]))
    # a simulation sees no frames: nothing to correct
    u, init = val.u[10:], val[:10]
    assert np.array_equal(persistent.simulate(u, init).y, small_deep.simulate(u, init).y)


def test_saved_and_loaded_bit_for_bit(persistent, bar_data, tmp_path):
    _, val = bar_data
    back = sd.load(persistent.save(tmp_path / "m.npz"))
    assert np.array_equal(back.disturbance_coef_, persistent.disturbance_coef_)
    assert np.array_equal(back.predict(val, 2), persistent.predict(val, 2), equal_nan=True)


def test_bad_value_is_named(bar_data):
    train, _ = bar_data
    with pytest.raises(ValueError, match="output_disturbance"):
        sd.DeepDynamicalModel(**SMALL, output_disturbance="ar").fit(train)
