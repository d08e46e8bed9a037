"""observer="scalar": the deep model's predictions start from features filtered along the record."""

import copy
import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.predictor import GAIN_GRID, filtered, fit_gain, rollout

SMALL = dict(pca_components=8, hidden=(6, 4), narx_hidden=(4,), max_iter=40, random_state=0, verbose=0)


def _deep(train, val, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        return sd.DeepDynamicalModel(**SMALL, **kw).fit(train, validation_data=val)


def _noisy(data, seed, std=0.3):
    rng = np.random.default_rng(seed)
    return sd.IdData(data.frames + std * rng.standard_normal(data.frames.shape), data.u, data.Ts, unit_range=False)


@pytest.fixture(scope="module")
def noisy_bar(bar_data):
    """The rotating bar's records with pixel noise (std 0.3 gray levels): frames the observer should not trust fully."""
    train, val = bar_data
    return _noisy(train, 1), _noisy(val, 2)


@pytest.fixture(scope="module")
def pair(noisy_bar):
    """(the model fitted without the observer, the same settings with observer="scalar"), on noisy frames."""
    train, val = noisy_bar
    return _deep(train, val), _deep(train, val, observer="scalar")


def _with_gain(model, k):
    out = copy.copy(model)
    out.observer_gain_ = k
    return out


def test_off_by_default():
    assert sd.DeepDynamicalModel().observer is None
    assert "observer" in sd.DeepDynamicalModel().get_params()


def test_a_gain_that_trusts_the_encoder_is_the_model_without_it(pair, noisy_bar):
    """k = 1: zf_t = 0 * prior + z_t, so every prediction (and the simulation) is bit for bit the plain model's."""
    plain, _ = pair
    _, test = noisy_bar
    trusting = _with_gain(plain, 1.0)
    for p in (0, 1, 2, 5, 12):
        np.testing.assert_array_equal(trusting.predict(test, p), plain.predict(test, p))
    np.testing.assert_array_equal(sd.simulate(trusting, test.u[30:], test[:30]).y,
                                  sd.simulate(plain, test.u[30:], test[:30]).y)


def test_a_gain_of_zero_is_the_free_run_from_the_first_frames(pair, noisy_bar):
    """k = 0 ignores every frame after the first ``order``: the filtered reconstruction is simulate's free run."""
    plain, _ = pair
    _, test = noisy_bar
    n = plain.n_initial_
    blind = _with_gain(plain.without_disturbance(), 0.0)
    free = sd.simulate(plain, test.u[n:], test[:n]).y
    np.testing.assert_allclose(blind.predict(test, 0)[n:], free, rtol=0, atol=1e-12)


def test_with_observer_is_the_fit_with_the_setting(pair, noisy_bar):
    """Training does not see the gain: ``with_observer(train)`` is the fit with the setting, bit for bit."""
    plain, model = pair
    train, test = noisy_bar
    np.testing.assert_array_equal(model.params_, plain.params_)
    refit = plain.with_observer(train)
    assert plain.observer is None and plain.observer_gain_ is None  # left as it was
    assert refit.observer_gain_ == model.observer_gain_
    np.testing.assert_array_equal(refit.disturbance_coef_, model.disturbance_coef_)
    for p in (0, 1, 8):
        np.testing.assert_array_equal(refit.predict(test, p), model.predict(test, p))


def test_the_gain_minimises_the_training_error(pair, noisy_bar):
    """The fitted gain is in [0, 1], no better than it on fit_gain's grid, and a local minimum.

    The error is the pixel error of the 1..10-step predictions, each horizon over the
    targets of the origins every horizon shares (the PCA residual adds a constant).
    """
    plain, model = pair
    train, _ = noisy_bar
    k = model.observer_gain_
    assert 0.0 < k < 1.0  # noisy frames: neither trusted fully nor ignored
    n, P, N = plain.n_initial_, 10, train.N
    model_plain = model.without_disturbance()

    def error(gain):
        m = _with_gain(model_plain, gain)
        return sum(float(np.sum((m.predict(train, p).reshape(N, -1) - train.Y)[n - 1 + p:N - P + p] ** 2))
                   for p in range(1, P + 1))

    best = error(k)
    others = list(GAIN_GRID) + [min(k + 0.01, 1.0), max(k - 0.01, 0.0)]
    assert all(best <= error(g) * (1 + 1e-9) for g in others)


def _ar1(a, q, r, N, seed):
    """x_{t+1} = a x_t + w_t, y_t = x_t + v_t, Var w = q, Var v = r."""
    rng = np.random.default_rng(seed)
    x = np.zeros(N)
    x[0] = rng.standard_normal() * np.sqrt(q / (1 - a * a))
    w = np.sqrt(q) * rng.standard_normal(N)
    for t in range(N - 1):
        x[t + 1] = a * x[t] + w[t]
    return x + np.sqrt(r) * rng.standard_normal(N)


def _riccati_gain(a, q, r):
    """The steady-state Kalman gain of the AR(1) plus white noise: P = a^2 P r / (P + r) + q, k = P / (P + r)."""
    # P^2 + (r - a^2 r - q) P - q r = 0, the positive root
    b = r - a * a * r - q
    P = (-b + np.sqrt(b * b + 4 * q * r)) / 2
    return P / (P + r)


# the last: no output noise, the frame is the state and the Kalman gain is 1
@pytest.mark.parametrize("a, q, r", [(0.9, 1.0, 1.0), (0.95, 0.2, 1.0), (0.5, 1.0, 0.3), (0.9, 1.0, 0.0)])
def test_the_fitted_gain_of_a_known_linear_system_is_the_kalman_gain(a, q, r):
    """AR(1) seen through white noise, the model step z -> a z: the one-step fit is the Riccati gain.

    With the gain k the one-step errors e_t = y_t - a zf_{t-1} satisfy
    y_t - a y_{t-1} = e_t - c e_{t-1}, c = a (1 - k): minimising their squares is the
    prediction error estimate of an MA(1) coefficient with the AR part known, whose
    asymptotic variance is (1 - c^2) / N (Box and Jenkins); so k has standard
    deviation sqrt((1 - c^2) / N) / a about the Kalman gain, and the test allows 4 of
    them.
    """
    N = 5000
    y = _ar1(a, q, r, N, seed=1)
    k_star = _riccati_gain(a, q, r)
    k = fit_gain(lambda Phi: a * Phi, lambda Z: Z, [(y[None, :], None, y[None, :])], 1, [1])
    c = a * (1 - k_star)
    sigma = np.sqrt((1 - c * c) / N) / a
    assert abs(k - k_star) < 4 * sigma, (k, k_star, sigma)


def test_the_filter_is_the_kalman_recursion():
    """filtered on z -> a z is zf_t = (1 - k) a zf_{t-1} + k y_t from zf_0 = y_0, with inputs entering the step."""
    rng = np.random.default_rng(0)
    y, u = rng.standard_normal(50), rng.standard_normal(50)
    got = filtered(lambda Phi: 0.7 * Phi[:1] + 0.3 * Phi[1:], y[None, :], u[None, :], 1, 0.4)[0]
    want = y.copy()
    for t in range(1, 50):
        want[t] = 0.6 * (0.7 * want[t - 1] + 0.3 * u[t - 1]) + 0.4 * y[t]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(filtered(lambda Phi: 0.7 * Phi[:1], y[None, :], None, 1, 1.0)[0], y)


@pytest.mark.parametrize("value, error, match", [
    ("Scalar", ValueError, "observer must be one of"),
    ("kalman", ValueError, "observer must be one of"),
    (1, ValueError, "observer must be one of"),
    (True, ValueError, "observer must be one of"),
])
def test_bad_settings_are_refused_before_any_work(bar_data, value, error, match):
    train, _ = bar_data
    with pytest.raises(error, match=match):
        sd.DeepDynamicalModel(observer=value).fit(train)


def test_saved_and_loaded_bit_for_bit(pair, noisy_bar, tmp_path):
    _, model = pair
    _, test = noisy_bar
    model.save(tmp_path / "m.npz")
    back = sd.load(tmp_path / "m.npz")
    assert back.get_params() == model.get_params() and back.observer == "scalar"
    assert back.observer_gain_ == model.observer_gain_
    for p in (0, 1, 8):
        np.testing.assert_array_equal(back.predict(test, p), model.predict(test, p))


def test_several_records_are_filtered_each_on_its_own(pair, noisy_bar):
    """A MultiExperiment's gain pools the records; a record too short for the longest horizon is left out."""
    train, _ = noisy_bar
    _, one = pair
    both = one.with_observer(sd.merge(train, train[:8]))  # 8 frames: shorter than order + 10
    assert both.observer_gain_ == one.observer_gain_
    twice = one.with_observer(sd.merge(train[:60], train[60:]))
    # the join is no step of the filter: one transition fewer, a slightly different gain
    assert 0.0 < twice.observer_gain_ < 1.0 and twice.observer_gain_ != one.observer_gain_


def test_a_record_too_short_for_any_prediction_is_refused(pair, noisy_bar):
    plain, _ = pair
    train, _ = noisy_bar
    for N in (2, 3):  # the first origin's lags are the encoded frames whatever the gain: it needs a second
        with pytest.raises(sd.DataError, match=rf"needs a record of more than order \+ 1 = 3 samples; data has N={N}"):
            plain.with_observer(train[:N])
    with pytest.raises(TypeError, match="data"):
        plain.with_observer(np.zeros((10, 3)))


def test_a_tie_goes_to_the_gain_that_trusts_the_encoder():
    """A cost the gain does not change (here a decoder that draws nothing) keeps the model as it is: k = 1."""
    rng = np.random.default_rng(0)
    Z, X = rng.standard_normal((2, 40)), rng.standard_normal((3, 40))
    step = lambda Phi: 0.5 * Phi[:2]  # noqa: E731 - a NARX of order 2 without inputs
    assert fit_gain(step, lambda Zh: np.zeros((3, Zh.shape[1])), [(Z, None, X)], 2, range(1, 5)) == 1.0


@pytest.mark.parametrize("extra", [2, 6, 10])
def test_a_short_record_fits_a_gain_its_error_depends_on(pair, noisy_bar, extra):
    """N = order + extra samples: horizons 1..extra - 1 from two origins, the second's lag filtered.

    (With only the first origin, whose lags are the encoded frames, every gain had the
    same error and the tie went to k = 0, a free run from the first two frames.)
    """
    plain, _ = pair
    train, _ = noisy_bar
    n = plain.n_initial_
    rec = train[: n + extra]
    P = extra - 1
    k = plain.with_observer(rec).observer_gain_
    base = plain.without_disturbance()

    def error(gain):
        m = _with_gain(base, gain)
        return sum(float(np.sum((m.predict(rec, p).reshape(rec.N, -1) - rec.Y)[n - 1 + p:rec.N - P + p] ** 2))
                   for p in range(1, P + 1))

    grid = [error(g) for g in GAIN_GRID]
    # sums of a few thousand squares, here in pixels and in the fit in PCA scores: they
    # differ by rounding, about 1e3 eps = 2e-13 relative; 1e-9 is far above that and far below
    # the grid's differences (a gain that does not show in the error ties to rounding too)
    assert max(grid) > min(grid) * (1 + 1e-9)  # the gain shows in the error
    assert all(error(k) <= e * (1 + 1e-9) for e in grid)


def test_predictions_use_no_frame_after_their_origin():
    """Order 3, two inputs, k = 0.5: a p-step prediction from t is unchanged by frames after t and inputs from t + p."""
    from sysid_deep.experiments import moving_tile

    train = moving_tile(n_frames=60, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        model = _with_gain(sd.DeepDynamicalModel(**{**SMALL, "order": 3}).fit(train), 0.5)
    rng = np.random.default_rng(1)
    for p in (0, 1, 4):
        for t in (5, 30):
            frames, u = train.frames.copy(), train.u.copy()
            frames[t + 1:] = rng.random(frames[t + 1:].shape)
            u[t + p:] = rng.standard_normal(u[t + p:].shape)
            changed = sd.IdData(frames, u, train.Ts)
            assert np.array_equal(model.predict(changed, p)[t + p], model.predict(train, p)[t + p])


@pytest.mark.parametrize("gain, match", [
    (None, r"observer='scalar' but observer_gain_=None"),
    (1.5, r"observer_gain_ must be a float in \[0, 1\], got 1.5"),
])
def test_a_file_whose_gain_does_not_fit_its_setting_is_refused(pair, tmp_path, gain, match):
    import json
    _, model = pair
    path = model.save(tmp_path / "m.npz")
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays["__meta__"]))
    items = meta["attrs"]["__dict__"]  # the file's JSON keeps a dict as its [key, value] pairs
    assert [key for key, _ in items].count("observer_gain_") == 1
    meta["attrs"]["__dict__"] = [[key, gain if key == "observer_gain_" else value] for key, value in items]
    arrays["__meta__"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(sd.ModelFormatError, match="holds an inconsistent DeepDynamicalModel: " + match):
        sd.load(tmp_path / "bad.npz")


def test_a_gain_whose_rollout_diverges_is_never_chosen():
    """An unstable NARX: the small gains' free runs overflow (cost NaN); the gain is a finite one's, near the best."""
    rng = np.random.default_rng(0)
    Z = rng.standard_normal((2, 3000))
    A = np.array([[1.5, -0.6], [0.7, 1.4]])  # eigenvalues of modulus 1.6: runs grow 1.6 times a step
    step = lambda Phi: A @ Phi[:2]  # noqa: E731 - order 1, no inputs
    k = fit_gain(step, lambda z: z, [(Z, None, Z)], 1, range(1, 5))
    costs = {}
    for g in np.linspace(0, 1, 101):
        with np.errstate(over="ignore", invalid="ignore"):
            preds = rollout(step, filtered(step, Z, None, 1, g), None, 1, 4)
            costs[g] = sum(float(np.sum((preds[p - 1][:, :2996] - Z[:, p:p + 2996]) ** 2)) for p in range(1, 5))
    finite = {g: c for g, c in costs.items() if np.isfinite(c)}
    assert len(finite) < len(costs)  # the case: some gains diverge
    best = min(finite, key=finite.get)
    assert abs(k - best) <= 0.01 + 1e-9  # the fine grid's spacing


def test_no_finite_gain_is_refused():
    Z = np.ones((1, 50))
    with pytest.raises(ValueError, match="observer='scalar': no gain gives finite predictions"):
        fit_gain(lambda Phi: np.full((1, Phi.shape[1]), np.nan), lambda z: z, [(Z, None, Z)], 1, range(1, 3))
