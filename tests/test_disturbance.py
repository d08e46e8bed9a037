"""output_disturbance="persistent": the residual of the last measured frame, fitted by least squares."""

import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import IdData
from sysid_deep.base import DISTURBANCE_HORIZONS, DynamicModel

SMALL = dict(pca_components=8, hidden=(6, 4), narx_hidden=(4,), max_iter=40, random_state=0, verbose=0)


@pytest.fixture(scope="module")
def persistent(bar_data):
    train, val = bar_data
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        return sd.DeepDynamicalModel(**SMALL, output_disturbance="persistent").fit(train, validation_data=val)


@pytest.fixture(scope="module")
def plain_deep(bar_data):
    """The same model without the correction (``output_disturbance=None``)."""
    train, val = bar_data
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        return sd.DeepDynamicalModel(**SMALL, output_disturbance=None).fit(train, validation_data=val)


def test_the_correction_is_the_default(small_deep):
    # measured better on the paper's two experiments and the suite's systems (docs/suite.md)
    assert sd.DeepDynamicalModel().output_disturbance == "persistent" == sd.N4SID().output_disturbance
    assert small_deep.disturbance_coef_ is not None


def _flat(model, data, p):
    return model.predict(data, p).reshape(data.N, -1)


def test_training_is_unchanged(persistent, plain_deep):
    # the coefficients are fitted after the networks, which are the plain model's bit for bit
    assert np.array_equal(persistent.params_, plain_deep.params_)
    assert plain_deep.disturbance_coef_ is None


def test_each_coefficient_is_the_least_squares_fit_on_the_training_record(persistent, plain_deep, bar_data):
    train, _ = bar_data
    Y, r = train.Y, train.Y - _flat(plain_deep, train, 0)
    coef = persistent.disturbance_coef_
    assert coef.shape == (DISTURBANCE_HORIZONS,) and coef[0] > 0
    # zero from the first horizon whose fit is not positive on, positive before it
    first = int(np.argmax(coef <= 0)) if np.any(coef <= 0) else coef.size
    assert np.all(coef[:first] > 0) and np.all(coef[first:] == 0)
    for p in range(1, first + 1):
        t0 = plain_deep.first_defined(p)
        e, rr = (Y - _flat(plain_deep, train, p))[t0:], r[t0 - p:train.N - p]
        # least squares: the corrected squared error is the plain one less (e.r)^2 / (r.r)
        sse_plain, sse = np.sum(e ** 2), np.sum((Y - _flat(persistent, train, p))[t0:] ** 2)
        assert sse == pytest.approx(sse_plain - np.sum(e * rr) ** 2 / np.sum(rr * rr), rel=1e-9)
        assert sse < sse_plain


def test_only_corrected_horizons_change(persistent, plain_deep, bar_data):
    _, val = bar_data
    coef = persistent.disturbance_coef_
    for p in (0, DISTURBANCE_HORIZONS + 1) + tuple(int(k) + 1 for k in np.flatnonzero(coef == 0)[:1]):
        assert np.array_equal(persistent.predict(val, p), plain_deep.predict(val, p), equal_nan=True)
    # p = 1 adds c_1 times the previous frame's residual; its first rows stay undefined
    r = val.Y - _flat(plain_deep, val, 0)
    got, plain = _flat(persistent, val, 1), _flat(plain_deep, val, 1)
    t0 = plain_deep.first_defined(1)
    np.testing.assert_allclose(got[t0:], plain[t0:] + coef[0] * r[t0 - 1:-1], rtol=0, atol=1e-12)
    assert np.all(np.isnan(got[:t0]))
    # a simulation sees no frames: nothing to correct
    u, init = val.u[10:], val[:10]
    assert np.array_equal(persistent.simulate(u, init).y, plain_deep.simulate(u, init).y)


def test_saved_and_loaded_bit_for_bit(persistent, bar_data, tmp_path):
    _, val = bar_data
    back = sd.load(persistent.save(tmp_path / "m.npz"))
    assert np.array_equal(back.disturbance_coef_, persistent.disturbance_coef_)
    assert np.array_equal(back.predict(val, 2), persistent.predict(val, 2), equal_nan=True)


def test_bad_value_is_named(bar_data):
    train, _ = bar_data
    with pytest.raises(ValueError, match="output_disturbance"):
        sd.DeepDynamicalModel(**SMALL, output_disturbance="ar").fit(train)


# -- the mechanism of DynamicModel, the same for every model with the setting --------------

@pytest.fixture(scope="module")
def n4sid_pair(bar_data):
    train, _ = bar_data
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "the estimated A was unstable", RuntimeWarning)
        plain = sd.N4SID(order=4, output_disturbance=None).fit(train)
        return plain, sd.N4SID(order=4, output_disturbance="persistent").fit(train)


@pytest.fixture(scope="module", params=["deep", "n4sid"])
def pair(request, plain_deep, persistent, n4sid_pair):
    """(plain model, the same model with output_disturbance="persistent")."""
    return (plain_deep, persistent) if request.param == "deep" else n4sid_pair


class _Zero(DynamicModel):
    """Predicts zero at every horizon, its reconstruction included: its residual is the data itself."""

    def __init__(self, output_disturbance=None):
        self.output_disturbance = output_disturbance

    def _fit_features(self, X, U, X_val, U_val, residual, residual_val):
        self.n_initial_ = 1

    def _predict_features(self, X, U, horizon, start=None):
        out = np.zeros_like(X)
        out[:horizon] = np.nan
        return out

    def _simulate_features(self, X0, U0, U, M):  # pragma: no cover - not used
        return np.zeros((M, X0.shape[1]))


def test_coefficients_of_a_geometric_sequence_by_hand():
    # residual r_t = y_t = a^t and error e_t = y_t: c_p = sum a^t a^(t-p) / sum a^(2(t-p)) = a^p exactly,
    # and the corrected p-step prediction a^p y_(t-p) is y_t itself
    a, N = 0.8, 40
    y = IdData(a ** np.arange(N), Ts=1.0)
    model = _Zero("persistent").fit(y)
    np.testing.assert_allclose(model.disturbance_coef_, a ** np.arange(1, DISTURBANCE_HORIZONS + 1), rtol=1e-12)
    for p in (1, 4, DISTURBANCE_HORIZONS):
        np.testing.assert_allclose(model.predict(y, p)[p:, 0], y.Y[p:, 0], rtol=1e-12)
    assert np.all(model.predict(y, DISTURBANCE_HORIZONS + 1)[DISTURBANCE_HORIZONS + 1:] == 0)  # beyond: none
    # alternating signs: c_1 = -a is not positive, so every coefficient is zero
    assert np.all(_Zero("persistent").fit(IdData((-a) ** np.arange(N), Ts=1.0)).disturbance_coef_ == 0)
    # without the setting: no coefficients, the model's own predictions
    plain = _Zero().fit(y)
    assert plain.disturbance_coef_ is None and np.all(plain.predict(y, 1)[1:] == 0)


class _ZeroBefore060(_Zero):
    """:class:`_Zero` written to the three-argument ``_predict_features`` of before 0.6.0."""

    def _predict_features(self, X, U, horizon):
        return super()._predict_features(X, U, horizon)


def test_a_model_of_the_old_signature_still_predicts():
    # _prediction_start is None for it, so no start is passed (it was passed as a 4th argument: a TypeError)
    a, N = 0.8, 40
    y = IdData(a ** np.arange(N), Ts=1.0)
    old, new = _ZeroBefore060("persistent").fit(y), _Zero("persistent").fit(y)
    np.testing.assert_array_equal(old.disturbance_coef_, new.disturbance_coef_)
    for p in (0, 1, 4):
        np.testing.assert_array_equal(old.predict(y, p), new.predict(y, p))


def test_a_model_of_ones_own_is_refused_by_save_as_such(tmp_path):
    # save read the model's state before its class: an AttributeError, not the documented TypeError
    model = _Zero().fit(IdData(0.8 ** np.arange(10), Ts=1.0))
    with pytest.raises(TypeError, match="one of the package's estimators"):
        model.save(tmp_path / "m.npz")


class _ZeroRecords(_Zero):
    """:class:`_Zero` trained on several records."""

    _supports_records = True

    def _fit_features(self, X, U, X_val, U_val, residual, residual_val, lengths=None, lengths_val=None):
        self.n_initial_ = 1


def test_coefficients_are_pooled_over_records_by_hand():
    # two records a^t and b^t, each predicted on its own (no pair of rows across the join):
    # c_1 = (sum a^t a^(t-1) + sum b^t b^(t-1)) / (sum a^(2(t-1)) + sum b^(2(t-1))), t = 1..N-1
    a, b, N = 0.8, 0.5, 30
    t = np.arange(1, N)
    model = _ZeroRecords("persistent").fit(sd.merge(IdData(a ** np.arange(N), Ts=1.0), IdData(b ** np.arange(N), Ts=1.0)))
    c1 = (np.sum(a ** (2 * t - 1)) + np.sum(b ** (2 * t - 1))) / (np.sum(a ** (2 * t - 2)) + np.sum(b ** (2 * t - 2)))
    assert model.disturbance_coef_[0] == pytest.approx(c1, rel=1e-12)
    assert a > c1 > b  # between the two records' own coefficients


@pytest.mark.parametrize("p", [1, 2, 5])
def test_no_information_after_t_minus_p(pair, bar_data, p):
    # the p-step prediction of rows <= t may read frames up to t - p and inputs up to t - 1 only:
    # replacing every later frame and input moves none of them
    _, model = pair
    _, val = bar_data
    t = 50
    rng = np.random.default_rng(p)
    y = val.frames.copy()
    y[t - p + 1:] = rng.uniform(0, 1, y[t - p + 1:].shape)
    u = val.u.copy()
    u[t:] = rng.standard_normal(u[t:].shape)
    changed = IdData(y, u, val.Ts)
    got, ref = model.predict(changed, p)[:t + 1], model.predict(val, p)[:t + 1]
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    assert not np.allclose(model.predict(changed, p)[t + 1:], model.predict(val, p)[t + 1:], equal_nan=True)


def test_least_squares_and_untouched_parts_for_every_model(pair, bar_data, tmp_path):
    plain, model = pair
    train, val = bar_data
    Y, r = train.Y, train.Y - _flat(plain, train, 0)
    coef = model.disturbance_coef_
    assert coef.shape == (DISTURBANCE_HORIZONS,) and coef[0] > 0
    t0 = plain.first_defined(1)
    e, rr = (Y - _flat(plain, train, 1))[t0:], r[t0 - 1:train.N - 1]
    assert coef[0] == pytest.approx(np.sum(e * rr) / np.sum(rr * rr), rel=1e-12)
    # the model itself is the plain one; its reconstruction and simulation are unchanged
    for p in (0, DISTURBANCE_HORIZONS + 1):
        assert np.array_equal(model.predict(val, p), plain.predict(val, p), equal_nan=True)
    n = 10
    assert np.array_equal(model.simulate(val.u[n:], val[:n]).y, plain.simulate(val.u[n:], val[:n]).y)
    back = sd.load(model.save(tmp_path / "m.npz"))
    assert back.output_disturbance == "persistent" and np.array_equal(back.disturbance_coef_, coef)
    for p in (1, 3):
        assert np.array_equal(back.predict(val, p), model.predict(val, p), equal_nan=True)


def test_compare_computes_the_residual_once_and_agrees_with_predict(pair, bar_data, monkeypatch):
    _, model = pair
    _, val = bar_data
    expected = {p: model.predict(val, p) for p in range(9)}
    calls, starts = [], []
    original, original_start = type(model)._predict_features, type(model)._prediction_start

    def spy(self, X, U, horizon, start=None):
        calls.append((horizon, start is not None))
        return original(self, X, U, horizon, start)

    def spy_start(self, X, U):
        starts.append(X.shape)
        return original_start(self, X, U)

    monkeypatch.setattr(type(model), "_predict_features", spy)
    monkeypatch.setattr(type(model), "_prediction_start", spy_start)
    res = sd.compare(val, model, horizons=range(9))
    assert sorted(calls) == [(p, True) for p in range(9)]  # the reconstruction (horizon 0) once, not once per horizon
    assert len(starts) == 1  # the Kalman filter (N4SID) or the encoding (deep) once for the nine horizons
    t0 = res.t0
    for p in range(9):
        assert res.fit["n4sid" if isinstance(model, sd.N4SID) else "joint"][p] == pytest.approx(
            sd.metrics.fit_percent(val.Y[t0:], expected[p].reshape(val.N, -1)[t0:]), rel=1e-12)


def test_n4sid_bad_value_is_named(bar_data):
    with pytest.raises(ValueError, match="output_disturbance"):
        sd.N4SID(order=2, output_disturbance=True).fit(bar_data[0])


# -- without_disturbance: the model's own predictions, through the public API --------------

def _hack(model):
    """How tests and scripts reached the uncorrected predictions before: the coefficients removed by hand."""
    import copy

    plain = copy.copy(model)
    plain.disturbance_coef_ = None
    return plain


def test_without_disturbance_is_the_model_fitted_without_it(pair, bar_data, tmp_path):
    # training does not see the setting, so the copy is the plain fit bit for bit: its
    # settings, every fitted array and every prediction, compare and costs included
    plain, model = pair
    train, val = bar_data
    coef = model.disturbance_coef_.copy()
    got, hack = model.without_disturbance(), _hack(model)
    assert got.get_params() == plain.get_params() and got.disturbance_coef_ is None
    arrays, plain_arrays = got._get_state()[0], plain._get_state()[0]
    assert arrays.keys() == plain_arrays.keys()
    assert all(np.array_equal(arrays[k], plain_arrays[k]) for k in arrays)
    for p in range(DISTURBANCE_HORIZONS + 2):
        P = got.predict(val, p)
        assert np.array_equal(P, hack.predict(val, p), equal_nan=True)
        assert np.array_equal(P, plain.predict(val, p), equal_nan=True)
    assert sd.costs(got, train) == sd.costs(hack, train) == sd.costs(plain, train)
    res = sd.compare(val, model, got, hack, names=["corrected", "plain", "hack"])
    assert np.array_equal(res.fit["plain"], res.fit["hack"])
    assert res.fit["plain"][0] == res.fit["corrected"][0] and res.fit["plain"][1] != res.fit["corrected"][1]
    # the model it came from keeps its correction; the copy saves as a model without one
    assert model.output_disturbance == "persistent" and np.array_equal(model.disturbance_coef_, coef)
    back = sd.load(got.save(tmp_path / "plain.npz"))
    assert back.output_disturbance is None and back.disturbance_coef_ is None
    assert np.array_equal(back.predict(val, 1), plain.predict(val, 1), equal_nan=True)


def test_without_disturbance_leaves_models_without_the_correction_as_they_are(pair, bar_data):
    plain, _ = pair
    train, val = bar_data
    naive = sd.identify(train, "naive")
    for model in (plain, naive):
        got = model.without_disturbance()
        assert got is not model and got.get_params() == model.get_params()
        assert np.array_equal(got.predict(val, 1), model.predict(val, 1), equal_nan=True)
    assert "output_disturbance" not in naive.without_disturbance().get_params()


def test_without_disturbance_before_fit():
    with pytest.raises(sd.NotFittedError):
        sd.N4SID().without_disturbance()


def test_compare_labels_a_model_and_its_plain_copy_apart(pair, bar_data):
    # they were "n4sid#1" and "n4sid#2" (or "joint#..."): which was corrected was not said
    _, model = pair
    train, val = bar_data
    method = sd.api.model_label(model)
    plain = model.without_disturbance()
    res = sd.compare(val, model, plain, horizons=[0, 1])
    assert res.names == [method, f"{method} (plain)"]
    assert np.array_equal(res.fit[f"{method} (plain)"], sd.compare(val, plain, horizons=[0, 1]).fit[method])
    # in either order, beside another method; the labels of models that do not clash are the method's
    naive = sd.identify(train, "naive")
    assert sd.compare(val, plain, naive, model, horizons=[1]).names == [f"{method} (plain)", "naive", method]
    assert sd.compare(val, plain, naive, horizons=[1]).names == [method, "naive"]
    # still repeated: numbered as before; names= overrides
    assert sd.api.model_labels([model, model, plain]) == [f"{method}#1", f"{method}#2", f"{method} (plain)"]
    assert sd.api.model_labels([naive, naive]) == ["naive#1", "naive#2"]
    assert sd.compare(val, model, plain, horizons=[1], names=["a", "b"]).names == ["a", "b"]
    # the figures label them alike
    from sysid_deep.plot import _as_named_models

    assert list(_as_named_models([model, plain])) == [method, f"{method} (plain)"]


class _Labelled:
    def __init__(self, method, output_disturbance):
        self.method_name, self.output_disturbance = method, output_disturbance


_C, _P = _Labelled("n4sid", "persistent"), _Labelled("n4sid", None)


@pytest.mark.parametrize("models, sources, expected", [
    ([_C, _C, _P], ["a", "b", "c"], ["n4sid (a)", "n4sid (b)", "n4sid (plain)"]),
    # a source spelling another model's label: numbered ("n4sid (plain)#1" and "#2" were a corrected
    # model from plain.npz and the plain model)
    ([_C, _C, _P], ["a", "plain", "c"], ["n4sid#1", "n4sid#2", "n4sid (plain)"]),
    # the plain ones told apart inside the one pair of brackets ("n4sid (plain) (b)" was the label)
    ([_C, _P, _P], ["a", "b", "c"], ["n4sid", "n4sid (plain, b)", "n4sid (plain, c)"]),
    ([_P, _P], ["a", "a"], ["n4sid#1", "n4sid#2"]),
])
def test_model_labels_are_distinct_and_say_what_differs(models, sources, expected):
    labels = sd.api.model_labels(models, sources)
    assert labels == expected and len(set(labels)) == len(labels)
