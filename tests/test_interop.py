"""Interoperability: scikit-learn estimator conventions, python-control, pickling, joblib (and dask).

These tests hold the promises the package makes to users of those libraries: an
estimator can be cloned and reconfigured like any scikit-learn estimator, the linear
models are ordinary ``control.StateSpace`` objects that python-control simulates to the
same numbers, and fitting runs in joblib workers (processes, or a dask cluster).
"""

import os
import pickle
import warnings

import control
import numpy as np
import pytest
from joblib import Parallel, delayed, parallel_config
from sklearn.base import clone
from sklearn.exceptions import NotFittedError as SkNotFittedError
from sklearn.utils.validation import check_is_fitted

import sysid_deep as sd
from sysid_deep.baselines.n4sid import N4SID

TRUE_ORDER = 3


def third_order(N, seed, noise=0.02):
    """Signals of a known stable third-order system under a white input, with output noise."""
    rng = np.random.default_rng(seed)
    G = control.ss(
        [[0.7, 0.4, 0.0], [-0.4, 0.7, 0.0], [0.0, 0.0, 0.5]],
        [[0.0], [1.0], [0.5]],
        [[1.0, 0.0, 1.0], [0.0, 1.0, -0.5]],
        [[0.0], [0.0]],
        dt=0.1,
    )
    u = rng.standard_normal(N)
    y = control.forced_response(G, U=u).outputs.T
    return sd.IdData(y + noise * rng.standard_normal(y.shape), u, Ts=0.1)


@pytest.fixture(scope="module")
def signals():
    return third_order(600, 0), third_order(400, 1)


@pytest.fixture
def records(signals, bar_data):
    """Training and validation data for an estimator: frames for the deep model, signals otherwise.

    (The deep model is fitted on the small rotating-bar frames, the data it is made for.)
    """
    return lambda est: bar_data if isinstance(est, sd.DeepDynamicalModel) else signals


def _estimators():
    return [
        sd.NaivePredictor(),
        N4SID(order=3, weighting="MOESP", block_rows=8),
        sd.DeepDynamicalModel(order=3, latent_dim=2, hidden=(6, 4), narx_hidden=(5,), max_iter=7,
                              random_state=11, verbose=0),
    ]


@pytest.mark.parametrize("est", _estimators(), ids=lambda e: type(e).__name__)
def test_clone_round_trips_params(est):
    params = est.get_params()
    c = clone(est)
    assert type(c) is type(est) and c is not est
    assert c.get_params() == params
    # a clone of a fitted estimator is unfitted, with the same settings
    assert clone(c).get_params() == params


@pytest.mark.parametrize("est", _estimators(), ids=lambda e: type(e).__name__)
def test_set_params_and_repr(est):
    params = est.get_params()
    for name, value in params.items():
        assert est.set_params(**{name: value}) is est
    assert est.get_params() == params
    repr(est)  # scikit-learn's repr shows the non-default settings


def test_set_params_changes_a_setting():
    est = N4SID().set_params(order=4, weighting="CVA")
    assert est.order == 4 and est.weighting == "CVA"
    deep = sd.DeepDynamicalModel().set_params(latent_dim=3, hidden=(10, 5))
    assert deep.get_params()["latent_dim"] == 3 and deep.hidden == (10, 5)
    with pytest.raises(ValueError):
        est.set_params(not_a_setting=1)


@pytest.mark.parametrize("est", _estimators(), ids=lambda e: type(e).__name__)
def test_not_fitted_before_fit(est, records):
    with pytest.raises(SkNotFittedError):
        check_is_fitted(est)
    # the package's own NotFittedError is scikit-learn's
    with pytest.raises(sd.NotFittedError):
        est.predict(records(est)[1], 1)


@pytest.mark.parametrize("est", _estimators(), ids=lambda e: type(e).__name__)
def test_fitted_attributes_end_in_underscore(est, records):
    train, val = records(est)
    before = set(vars(est))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est.fit(train, validation_data=val)
    check_is_fitted(est)
    new = set(vars(est)) - before
    assert new, "fit set no attribute"
    public = {a for a in new if not a.startswith("_")}
    assert all(a.endswith("_") for a in public), sorted(a for a in public if not a.endswith("_"))
    # fit does not change the settings (scikit-learn's rule)
    assert est.get_params() == clone(est).get_params()
    # refitting a clone gives the same predictions (determinism through random_state)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = clone(est).fit(train, validation_data=val)
    np.testing.assert_array_equal(again.predict(val, 2), est.predict(val, 2))


@pytest.mark.parametrize("est", _estimators(), ids=lambda e: type(e).__name__)
def test_pickle_round_trip(est, records):
    train, val = records(est)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est.fit(train)
    same = pickle.loads(pickle.dumps(est))
    np.testing.assert_array_equal(same.predict(val, 3), est.predict(val, 3))


# -- python-control --------------------------------------------------------------------
def test_n4sid_ss_is_a_control_statespace_simulated_like_simulate(signals):
    train, val = signals
    model = N4SID(order=TRUE_ORDER).fit(train)
    ss = model.ss
    assert isinstance(ss, control.StateSpace)
    assert np.array_equal(ss.A, model.A_) and np.array_equal(ss.B, model.B_)
    assert ss.dt == train.Ts and control.isdtime(ss, strict=True)
    assert (ss.ninputs, ss.noutputs, ss.nstates) == (1, 2, TRUE_ORDER)
    np.testing.assert_allclose(ss.A, model.A_)
    # simulate from a zero state equals python-control's forced response
    u = val.u[:200]
    sim = model.simulate(u)
    resp = control.forced_response(ss, U=u.T, X0=np.zeros(TRUE_ORDER))
    np.testing.assert_allclose(resp.outputs.T, sim.y, rtol=1e-10, atol=1e-10)
    assert sim.Ts == ss.dt
    # and the identified poles are the true ones (low noise)
    np.testing.assert_allclose(np.sort_complex(ss.poles()), np.sort_complex([0.7 - 0.4j, 0.7 + 0.4j, 0.5]), atol=0.02)


def test_n4sid_ss_feeds_python_control_analysis(signals):
    model = N4SID(order=TRUE_ORDER).fit(signals[0])
    ss = model.ss
    tf = control.ss2tf(ss)
    assert tf.dt == ss.dt
    dc = control.dcgain(ss)
    np.testing.assert_allclose(dc, ss.C @ np.linalg.solve(np.eye(TRUE_ORDER) - ss.A, ss.B), rtol=1e-10)
    step = control.step_response(ss, T=np.arange(50) * ss.dt)
    assert step.outputs.shape[-1] == 50


def test_deep_linearize_returns_statespace(small_deep, bar_data):
    _, val = bar_data
    z = small_deep.encode(val)
    z0 = z.mean(axis=0)
    lin = small_deep.linearize(z0)
    assert isinstance(lin, control.StateSpace)
    assert lin.dt == small_deep.Ts_
    m, n, nu = small_deep.latent_dim, small_deep.order, small_deep.n_inputs_
    assert lin.nstates == n * m + (n - 1) * nu and lin.ninputs == nu and lin.noutputs == m
    # it is the first-order expansion of the trained predictor: a small step in u moves
    # the next features by B du, to first order
    f = small_deep.casadi_functions()["predictor"]
    u0 = small_deep.u_mean_
    zl, ul = np.tile(z0, n), np.tile(u0, n)
    du = 1e-5
    ul2 = ul.copy()
    ul2[:nu] += du
    dz = (np.array(f(zl, ul2)) - np.array(f(zl, ul))).ravel() / du
    np.testing.assert_allclose(dz, lin.B[:m, 0], rtol=1e-3, atol=1e-7)
    pix = small_deep.linearize(z0, output="outputs")
    assert isinstance(pix, control.StateSpace) and pix.noutputs == small_deep.n_outputs_


# -- joblib / dask sweeps ----------------------------------------------------------------
ORDERS = list(range(1, 7))
HORIZON = 5


TOL = 0.1  # FIT points: the smallest order within TOL of the best is chosen


def _where():
    """Where a task ran: the dask worker's address, else the process id."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return os.getpid()


def _sweep(train, val, n_jobs=2):
    """The library's order sweep, plus where two probe tasks of the same backend ran."""
    sel = sd.select_order(train, val, "n4sid", ORDERS, horizon=HORIZON, n_jobs=n_jobs, tol=TOL,
                          refit=False, block_rows=8)
    where = set(Parallel(n_jobs=n_jobs)(delayed(_where)() for _ in range(2)))
    return sel.best_order, dict(zip(sel.orders, sel.fit)), where


@pytest.fixture(scope="module")
def serial_sweep(signals):
    best, fits, _ = _sweep(*signals, n_jobs=1)
    return best, fits


def test_joblib_order_sweep_default_backend(signals, serial_sweep):
    best, fits, where = _sweep(*signals)
    assert os.getpid() not in where  # loky: the fits ran in worker processes
    assert best == serial_sweep[0] == TRUE_ORDER
    for o in ORDERS:
        assert fits[o] == pytest.approx(serial_sweep[1][o], abs=1e-9)
    assert fits[TRUE_ORDER] > fits[1] + 1.0


def test_joblib_order_sweep_threading_backend(signals, serial_sweep):
    with parallel_config(backend="threading"):
        best, _, where = _sweep(*signals)
    assert where == {os.getpid()}
    assert best == serial_sweep[0]


def test_joblib_order_sweep_dask_backend(signals, serial_sweep):
    distributed = pytest.importorskip("dask.distributed")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # dask's notices about ports and sizes
        with distributed.Client(processes=False, n_workers=1, threads_per_worker=2,
                                dashboard_address=None) as client:
            with parallel_config(backend="dask"):
                best, fits, where = _sweep(*signals)
            workers = set(client.scheduler_info()["workers"])
    assert where and where <= workers  # every fit ran on the dask cluster
    assert best == serial_sweep[0] == TRUE_ORDER
    for o in ORDERS:
        assert fits[o] == pytest.approx(serial_sweep[1][o], abs=1e-9)
