"""Property-based tests (hypothesis): the data class, the metrics, and the shapes and
definition rows of every model's predictions for random sizes, orders and horizons."""

import os
import tempfile
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import sysid_deep as sd

FEW = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
VERY_FEW = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])

finite = st.floats(-100, 100, allow_nan=False, allow_infinity=False, width=64)
# values on a grid of 1/8 (exact in binary): a channel is either exactly constant or
# varies by at least 1/8, so the metric identities are not at the mercy of rounding
grid = st.integers(-800, 800).map(lambda k: k / 8)


@st.composite
def iddata(draw, min_n=1, max_n=30):
    """Random IdData: signals or frames, with or without inputs, names and a label."""
    N = draw(st.integers(min_n, max_n))
    if draw(st.booleans()):
        shape = (N, draw(st.integers(1, 4)), draw(st.integers(1, 4)))
    else:
        shape = (N, draw(st.integers(1, 3)))
    # frames are gray values in [0, 1]; signals any finite values
    y = draw(arrays(np.float64, shape, elements=finite if len(shape) == 2 else st.floats(0.0, 1.0)))
    nu = draw(st.integers(0, 2))
    u = draw(arrays(np.float64, (N, nu), elements=finite)) if nu else None
    Ts = draw(st.floats(1e-3, 10.0))
    u_names = [f"in{k}" for k in range(nu)] if nu and draw(st.booleans()) else None
    y_names = [f"out{k}" for k in range(shape[1])] if len(shape) == 2 and draw(st.booleans()) else None
    name = draw(st.one_of(st.none(), st.text("abc xyz", max_size=8)))
    return sd.IdData(y, u, Ts, y_names=y_names, u_names=u_names, name=name)


def _same(a, b, step=1):
    """``b`` keeps everything of ``a`` but the samples; its Ts is ``step`` times longer."""
    assert a.y.dtype == b.y.dtype == np.float64
    assert (a.frame_shape, a.y_names, a.u_names, a.name) == (b.frame_shape, b.y_names, b.u_names, b.name)
    assert b.Ts == a.Ts * step


# -- the data class ----------------------------------------------------------------------------
@FEW
@given(d=iddata(), data=st.data())
def test_slicing_keeps_everything(d, data):
    start = data.draw(st.integers(0, d.N - 1))
    stop = data.draw(st.integers(start + 1, d.N))
    step = data.draw(st.integers(1, 4))
    s = d[start:stop:step]
    assert np.array_equal(s.y, d.y[start:stop:step])
    assert (s.u is None) == (d.u is None)
    if d.u is not None:
        assert np.array_equal(s.u, d.u[start:stop:step])
    _same(d, s, step)
    assert not s.y.flags.writeable


@FEW
@given(d=iddata(min_n=2), data=st.data())
def test_split_partitions_in_time(d, data):
    n = data.draw(st.integers(1, d.N - 1))
    a, b = d.split(n)
    assert (a.N, b.N) == (n, d.N - n)
    assert np.array_equal(np.concatenate([a.y, b.y]), d.y)
    if d.u is not None:
        assert np.array_equal(np.concatenate([a.u, b.u]), d.u)
    _same(d, a)
    _same(d, b)
    frac = data.draw(st.floats(0.01, 0.99))
    k = int(round(frac * d.N))
    assume(0 < k < d.N)
    a, b = d.split(frac)
    assert a.N == k and a.N + b.N == d.N


@FEW
@given(d=iddata())
def test_save_load_round_trip_is_exact(d):
    with tempfile.TemporaryDirectory() as folder:
        e = sd.IdData.load(d.save(os.path.join(folder, "d.npz")))
        assert os.listdir(folder) == ["d.npz"]
    assert np.array_equal(e.y, d.y) and e.y.shape == d.y.shape
    assert (e.u is None and d.u is None) or np.array_equal(e.u, d.u)
    _same(d, e)


# -- metrics ---------------------------------------------------------------------------------
@st.composite
def pairs(draw):
    shape = (draw(st.integers(1, 12)), draw(st.integers(1, 4)))
    y = draw(arrays(np.float64, shape, elements=grid))
    e = draw(arrays(np.float64, shape, elements=st.integers(-64, 64).map(lambda k: k / 64)))
    return y, e


@FEW
@given(p=pairs(), data=st.data())
def test_fit_is_100_iff_exact(p, data):
    y, _ = p
    assert sd.fit_percent(y, y.copy()) == 100.0
    i = data.draw(st.integers(0, y.shape[0] - 1))
    j = data.draw(st.integers(0, y.shape[1] - 1))
    delta = data.draw(st.floats(1e-3, 10.0)) * data.draw(st.sampled_from([-1, 1]))
    yhat = y.copy()
    yhat[i, j] += delta
    assert sd.fit_percent(y, yhat) < 100.0


@FEW
@given(p=pairs(), a=st.floats(0.01, 10.0), b=st.floats(0.01, 10.0))
def test_fit_decreases_as_the_error_grows(p, a, b):
    y, e = p
    assume(np.any(e != 0) and abs(a - b) > 1e-6 * max(a, b))
    lo, hi = min(a, b), max(a, b)
    assert sd.fit_percent(y, y + hi * e) < sd.fit_percent(y, y + lo * e)
    assert sd.log_mse(y, y + hi * e) > sd.log_mse(y, y + lo * e)


@FEW
@given(p=pairs(), c=st.floats(0.01, 100.0), shift=finite)
def test_scale_relations(p, c, shift):
    y, e = p
    yhat = y + e
    rmse = np.sqrt(np.mean(e**2))
    fit = sd.fit_percent(y, yhat)
    assert fit == pytest.approx(100.0 * (1.0 - rmse), abs=1e-9)
    # the paper's FIT is absolute: scaling both by c scales the RMS error by c
    assert 100.0 - sd.fit_percent(c * y, c * yhat) == pytest.approx(c * (100.0 - fit), rel=1e-9, abs=1e-9)
    # a common offset changes nothing; V = log(mse / 2) ties V_P to FIT_1
    assert sd.fit_percent(y + shift, yhat + shift) == pytest.approx(fit, abs=1e-7)
    if rmse > 0:
        assert 100.0 * (1.0 - np.sqrt(2.0 * np.exp(sd.log_mse(y, yhat)))) == pytest.approx(fit, abs=1e-9)
    # MATLAB's NRMSE fit is invariant to scale and offset, channel by channel
    n1, n2 = sd.nrmse_fit(y, yhat), sd.nrmse_fit(c * y + shift, c * yhat + shift)
    finite_ = np.isfinite(n1)
    assert np.array_equal(finite_, np.isfinite(n2))
    np.testing.assert_allclose(n2[finite_], n1[finite_], rtol=1e-6, atol=1e-6)


@FEW
@given(p=pairs())
def test_nrmse_is_per_channel(p):
    y, e = p
    yhat = y + e
    fit = sd.nrmse_fit(y, yhat)
    assert fit.shape == (y.shape[1],)
    for k in range(y.shape[1]):
        # equal up to rounding: numpy reduces a column alone and inside a matrix in other orders
        alone = sd.nrmse_fit(y[:, [k]], yhat[:, [k]])
        assert alone == pytest.approx(fit[[k]], rel=1e-12, abs=1e-12) or (np.isinf(alone) and alone == fit[[k]])
        if np.ptp(y[:, k]) > 0:
            ref = 100.0 * (1.0 - np.linalg.norm(e[:, k]) / np.linalg.norm(y[:, k] - y[:, k].mean()))
        else:  # a constant channel: exact or nothing
            ref = 100.0 if not np.any(e[:, k]) else -np.inf
        assert fit[k] == pytest.approx(ref, rel=1e-9, abs=1e-9)
    assert np.all(sd.nrmse_fit(y, y) == 100.0)


# -- predictions: shapes and definition rows ---------------------------------------------------
def _check_prediction(model, data, horizon):
    yhat = sd.predict(model, data, horizon)
    assert yhat.shape == data.y.shape
    t0 = model.first_defined(horizon)
    assert 0 <= t0 < data.N
    assert np.all(np.isnan(yhat[:t0])) and np.all(np.isfinite(yhat[t0:]))
    return yhat, t0


@st.composite
def system_data(draw, min_n=60, max_n=140):
    """Output of a random stable system (1-2 outputs, 0-2 inputs) plus a little noise."""
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    N, ny, nu, n = draw(st.integers(min_n, max_n)), draw(st.integers(1, 2)), draw(st.integers(0, 2)), draw(st.integers(1, 3))
    A = np.diag(rng.uniform(-0.8, 0.9, n))
    B, C = rng.standard_normal((n, max(nu, 1))), rng.standard_normal((ny, n))
    u = rng.standard_normal((N, nu)) if nu else None
    w = rng.standard_normal((N, max(nu, 1))) if not nu else u
    x, Y = np.zeros(n), np.empty((N, ny))
    for t in range(N):
        Y[t] = C @ x
        x = A @ x + B @ w[t]
    return sd.IdData(Y + 0.05 * rng.standard_normal(Y.shape), u, Ts=0.1)


@FEW
@given(d=iddata(min_n=2, max_n=25), data=st.data())
def test_naive_prediction_is_the_frame_p_steps_back(d, data):
    m = sd.identify(d, "naive")
    p = data.draw(st.integers(0, d.N - 1))
    yhat, t0 = _check_prediction(m, d, p)
    assert t0 == p and np.array_equal(yhat[p:], d.y[: d.N - p])
    with pytest.raises(sd.DataError, match="too short"):
        sd.predict(m, d, d.N)


@VERY_FEW
@given(d=system_data(), order=st.one_of(st.none(), st.integers(1, 3)), horizons=st.lists(st.integers(0, 6), min_size=1, max_size=3))
def test_n4sid_prediction_shapes_and_definition(d, order, horizons):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        m = sd.identify(d, "n4sid", order=order)
    if order is not None:
        assert m.order_ == order
    for p in horizons:
        _, t0 = _check_prediction(m, d, p)
        assert t0 == m.block_rows_ - 1 + p
    res = sd.compare(d, m, horizons=horizons)
    assert res.fit["n4sid"].shape == (len(horizons),) and np.all(np.isfinite(res.fit["n4sid"]))
    M = 7
    sim = sd.simulate(m, d.u[:M] if d.nu else M, initial=d[:10])
    assert sim.y.shape == (M,) + d.y.shape[1:] and np.all(np.isfinite(sim.y))


@VERY_FEW
@given(seed=st.integers(0, 2**16), N=st.integers(20, 40), frames=st.booleans(), nu=st.integers(0, 1),
       order=st.integers(1, 3), horizon=st.integers(0, 5))
def test_deep_prediction_shapes_and_definition(seed, N, frames, nu, order, horizon):
    rng = np.random.default_rng(seed)
    y = rng.random((N, 3, 3) if frames else (N, 4))
    u = rng.standard_normal((N, nu)) if nu else None
    d = sd.IdData(y, u, Ts=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        m = sd.identify(d, "joint", order=order, pca_components=4 if frames else None, hidden=(3,),
                        narx_hidden=(3,), max_iter=3, verbose=0, random_state=seed)
    assume(N >= m.first_defined(horizon) + 1)
    _, t0 = _check_prediction(m, d, horizon)
    assert t0 == (0 if horizon == 0 else horizon + order - 1)
    assert m.encode(d).shape == (N, m.latent_dim)
    sim = sd.simulate(m, d.u[order:order + 4] if nu else 4, initial=d[:order])
    assert sim.y.shape == (4,) + d.y.shape[1:]
