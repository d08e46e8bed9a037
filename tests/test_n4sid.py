"""N4SID: exact recovery, agreement with SLICOT, the predictor, and bad settings/data."""

import importlib.util
import sys
import warnings
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg as sla
from scipy.optimize import linear_sum_assignment

import sysid_deep as sd
from sysid_deep.baselines.n4sid import N4SID

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from _slicot import h2_distance, slicot_n4sid  # noqa: E402

HAVE_CTRLSYS = importlib.util.find_spec("ctrlsys") is not None
needs_slicot = pytest.mark.skipif(not HAVE_CTRLSYS, reason="ctrlsys (SLICOT) is not installed")


# -- helpers ---------------------------------------------------------------------------
def hankel_sv_ratio(G):
    A, B, C = (np.asarray(m) for m in (G.A, G.B, G.C))
    Wc = sla.solve_discrete_lyapunov(A, B @ B.T)
    Wo = sla.solve_discrete_lyapunov(A.T, C.T @ C)
    h = np.sort(np.sqrt(np.abs(np.linalg.eigvals(Wc @ Wo))))
    return h[0] / h[-1]


def random_system(seed, n, ny, nu):
    """``control.drss`` (global numpy state, restored afterwards), redrawn while the
    system is numerically non-minimal (smallest relative Hankel singular value below
    1e-5): such a system *is* of lower order at round-off precision, so no method
    can return its nominal order or eigenvalues to 1e-8."""
    state = np.random.get_state()
    try:
        for k in range(50):
            np.random.seed(1000 * seed + k)
            G = control.drss(n, ny, nu)
            if hankel_sv_ratio(G) > 1e-5 and np.max(np.abs(np.linalg.eigvals(G.A))) < 0.995:
                return G
    finally:
        np.random.set_state(state)
    raise AssertionError("no acceptable random system")  # pragma: no cover


def simulate_system(G, N, seed, noise=0.0):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((N, G.ninputs))
    y = control.forced_response(G, U=u.T).outputs.reshape(G.noutputs, N).T
    if noise:
        y = y + noise * y.std(axis=0) * rng.standard_normal(y.shape)
    return u, y


def eig_distance(A1, A2):
    e1, e2 = np.linalg.eigvals(A1), np.linalg.eigvals(A2)
    assert e1.shape == e2.shape
    D = np.abs(e1[:, None] - e2[None, :])
    r, c = linear_sum_assignment(D)
    return D[r, c].max()


def freq_error(G1, G2, n=256):
    w = np.linspace(0, np.pi, n)
    f1 = G1.frequency_response(w).frdata
    f2 = G2.frequency_response(w).frdata
    return np.max(np.abs(f1 - f2)) / np.max(np.abs(f1))


CASES = [  # (seed, order, outputs, inputs): orders 2..6, one or two inputs and outputs
    (0, 2, 1, 1), (1, 3, 1, 2), (2, 4, 2, 1), (3, 5, 2, 2), (4, 6, 1, 1), (5, 6, 2, 2),
    (6, 2, 2, 2), (7, 3, 2, 1), (8, 4, 1, 1), (9, 5, 1, 2), (10, 4, 2, 2), (11, 6, 2, 1),
]


# -- exact recovery ----------------------------------------------------------------------
@pytest.mark.parametrize("seed,n,ny,nu", CASES)
def test_noise_free_recovery_and_order(seed, n, ny, nu):
    G = random_system(seed, n, ny, nu)
    u, y = simulate_system(G, 1000, seed)
    model = N4SID(feedthrough=True).fit(sd.IdData(y, u))
    assert model.order_ == n
    assert eig_distance(G.A, model.A_) < 1e-8
    assert freq_error(G, model.ss) < 1e-8
    assert np.array_equal(model.ss.A, model.A_) and model.ss.dt == 1.0


@pytest.mark.parametrize("weighting", ["MOESP", "CVA", "moesp"])
def test_noise_free_recovery_other_weightings(weighting):
    G = random_system(3, 4, 2, 2)
    u, y = simulate_system(G, 1000, 3)
    model = N4SID(weighting=weighting, feedthrough=True).fit(sd.IdData(y, u))
    assert model.order_ == 4
    assert freq_error(G, model.ss) < 1e-8


def test_feedthrough_false_recovers_strictly_proper_system():
    G = random_system(4, 3, 2, 1)
    G = control.ss(G.A, G.B, G.C, np.zeros_like(G.D), dt=True)
    u, y = simulate_system(G, 800, 4)
    model = N4SID(feedthrough=False).fit(sd.IdData(y, u))
    assert np.all(model.D_ == 0)
    assert freq_error(G, model.ss) < 1e-8


@pytest.mark.parametrize("factorization", ["auto", "qr"])
def test_factorizations_agree_on_noisy_data(factorization):
    G = random_system(5, 4, 2, 2)
    u, y = simulate_system(G, 1000, 5, noise=0.02)
    ref = N4SID(order=4, factorization="qr").fit(sd.IdData(y, u))
    model = N4SID(order=4, factorization=factorization).fit(sd.IdData(y, u))
    assert model.factorization_ == ("cholesky" if factorization == "auto" else "qr")
    assert h2_distance(model.ss, ref.ss) < 1e-9 * h2_distance(ref.ss, 0 * ref.ss)


def test_noise_free_falls_back_to_qr():
    G = random_system(6, 3, 1, 1)
    u, y = simulate_system(G, 500, 6)
    assert N4SID().fit(sd.IdData(y, u)).factorization_ == "qr"


# -- SLICOT ------------------------------------------------------------------------------
@needs_slicot
@pytest.mark.parametrize("seed,n,ny,nu", [c for c in CASES if c[0] in (1, 3, 5, 7, 10)])
@pytest.mark.parametrize("weighting,tol", [("N4SID", 1e-2), ("MOESP", 1e-6)])
def test_h2_distance_to_slicot_with_output_noise(seed, n, ny, nu, weighting, tol):
    """2 % output noise: ||G - G_slicot||_H2 / ||G_slicot||_H2 below ``tol``.

    SLICOT's combined method (IB01BD METH='C') uses the same MOESP step for A, C and the
    same N4SID least squares for B, D as ours, so with the MOESP weighting the two
    agree to round-off; the N4SID weighting projects differently (noise-level gap).
    """
    G = random_system(seed, n, ny, nu)
    u, y = simulate_system(G, 1000, seed, noise=0.02)
    s = 10
    ref = slicot_n4sid(u, y, s, n, meth="M")
    G_ref = control.ss(ref["A"], ref["B"], ref["C"], ref["D"], dt=True)
    model = N4SID(order=n, block_rows=s, weighting=weighting, feedthrough=True).fit(sd.IdData(y, u))
    rel = h2_distance(model.ss, G_ref) / h2_distance(G_ref, 0 * G_ref)
    assert rel < tol
    if weighting == "MOESP":
        # the noise model x+ = A x + K e, y = C x + e agrees as well
        H = control.ss(model.A_, model.K_, model.C_, np.eye(ny), dt=True)
        H_ref = control.ss(ref["A"], ref["K"], ref["C"], np.eye(ny), dt=True)
        assert h2_distance(H, H_ref) < 1e-6 * h2_distance(H_ref, 0 * H_ref)


@needs_slicot
def test_singular_values_match_slicot_moesp():
    G = random_system(2, 4, 2, 1)
    u, y = simulate_system(G, 1000, 2, noise=0.02)
    ref = slicot_n4sid(u, y, 8, 4, meth="M", kalman=False)
    model = N4SID(order=4, block_rows=8, weighting="MOESP").fit(sd.IdData(y, u))
    j = 1000 - 2 * 8 + 1  # ours are normalised by the number of Hankel columns
    np.testing.assert_allclose(model.singular_values_ * np.sqrt(j), ref["sv"][: 8 * 2], rtol=1e-9)


# -- the predictor -----------------------------------------------------------------------
def _innovation_data(N=300, seed=0):
    A = np.array([[0.8, 0.3, 0.0], [-0.3, 0.8, 0.1], [0.0, 0.0, 0.5]])
    B = np.array([[1.0, 0.0], [0.5, 1.0], [0.0, 1.0]])
    C = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    D = np.array([[0.1, 0.0], [0.0, -0.2]])
    K = np.array([[0.5, 0.1], [0.0, 0.4], [0.2, 0.0]])
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((N, 2))
    e = 0.1 * rng.standard_normal((N, 2))
    x = np.array([1.0, -1.0, 0.5])
    y = np.empty((N, 2))
    for t in range(N):
        y[t] = C @ x + D @ u[t] + e[t]
        x = A @ x + B @ u[t] + K @ e[t]
    return (A, B, C, D, K), u, y


def _loop_predictions(mats, Kf, u, y, n0, p):
    """Explicit per-sample reference for yhat(t|t-p), with the same LS initial state."""
    A, B, C, D, K = mats
    N, n = y.shape[0], A.shape[0]
    F = A - K @ C

    def run(x0, T):
        xs = [x0]
        for t in range(T):
            xs.append(F @ xs[-1] + (B - K @ D) @ u[t] + K @ y[t])
        return np.array(xs)

    xz = run(np.zeros(n), n0)
    e0 = np.concatenate([y[t] - C @ xz[t] - D @ u[t] for t in range(n0)])
    obs = np.vstack([C @ np.linalg.matrix_power(F, t) for t in range(n0)])
    x0 = np.linalg.lstsq(obs, e0, rcond=None)[0]
    xp = run(x0, N)  # xp[t] = x(t|t-1)
    out = np.full((N, y.shape[1]), np.nan)
    for t in range(n0 - 1 + p, N):
        if p == 0:
            xf = xp[t] + Kf @ (y[t] - C @ xp[t] - D @ u[t])
            out[t] = C @ xf + D @ u[t]
            continue
        x = xp[t - p + 1]
        for k in range(1, p):
            x = A @ x + B @ u[t - p + k]
        out[t] = C @ x + D @ u[t]
    return out


@pytest.fixture(scope="module")
def known_model():
    mats, u, y = _innovation_data()
    data = sd.IdData(y, u)
    # the predictor is tested on its own: no output disturbance correction
    model = N4SID(order=3, block_rows=4, output_disturbance=None).fit(data)
    # Replace the estimate by the known system: the predictor is tested on its own.
    A, B, C, D, K = mats
    model.A_, model.B_, model.C_, model.D_, model.K_ = A, B, C, D, K
    model.Kf_ = np.array([[0.3, 0.0], [0.1, 0.2], [0.0, 0.1]])
    return model, mats, data


@pytest.mark.parametrize("p", [0, 1, 2, 3, 5, 8])
def test_k_step_prediction_matches_explicit_loop(known_model, p):
    model, mats, data = known_model
    got = model.predict(data, p)
    ref = _loop_predictions(mats, model.Kf_, data.u, data.y, model.init_samples_, p)
    assert model.first_defined(p) == model.init_samples_ - 1 + p
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    ok = ~np.isnan(ref)
    np.testing.assert_allclose(got[ok], ref[ok], rtol=0, atol=1e-10 * np.abs(ref[ok]).max())


def test_one_step_residuals_are_the_innovations(known_model):
    """With the true K, y - yhat(t|t-1) converges to the innovation sequence e_t."""
    model, mats, data = known_model
    _, u, y = _innovation_data()
    rng = np.random.default_rng(0)
    rng.standard_normal((300, 2))
    e = 0.1 * rng.standard_normal((300, 2))
    r = y - model.predict(data, 1)
    assert np.max(np.abs(r[100:] - e[100:])) < 1e-6


def test_identified_model_predicts_noisy_data_well():
    mats, u, y = _innovation_data(N=2000, seed=1)
    model = N4SID(feedthrough=True).fit(sd.IdData(y, u))
    assert model.order_ == 3
    r = y - model.predict(sd.IdData(y, u), 1)
    t0 = model.first_defined(1)
    # the innovation std is 0.1: the one-step error of a good model is close to it
    assert np.sqrt(np.mean(r[t0:] ** 2)) < 0.105
    np.testing.assert_allclose(model.innovation_cov_, 0.01 * np.eye(2), atol=2e-3)
    assert np.max(np.abs(np.linalg.eigvals(model.A_ - model.K_ @ model.C_))) < 1


def test_simulate_matches_system_free_run():
    G = random_system(8, 4, 1, 1)
    u, y = simulate_system(G, 600, 8)
    model = N4SID().fit(sd.IdData(y[:400], u[:400]))
    # from the state reconstructed from the first 400 samples, continue with the inputs
    sim = model.simulate(u[400:], initial=sd.IdData(y[:400], u[:400]))
    np.testing.assert_allclose(sim.y, y[400:], atol=1e-8 * np.abs(y).max())
    # without history the state starts at zero, as the true system did at t = 0
    sim0 = model.simulate(u[:200])
    np.testing.assert_allclose(sim0.y, y[:200], atol=1e-8 * np.abs(y).max())


def test_time_series_stochastic_identification():
    A = np.array([[0.9, 0.2], [-0.2, 0.9]])
    C = np.array([[1.0, 0.5]])
    K = np.array([[0.4], [0.3]])
    rng = np.random.default_rng(3)
    N = 4000
    e = rng.standard_normal(N)
    x = np.zeros(2)
    y = np.empty(N)
    for t in range(N):
        y[t] = C[0] @ x + e[t]
        x = A @ x + K[:, 0] * e[t]
    data = sd.IdData(y)
    model = N4SID().fit(data)
    assert model.order_ == 2
    assert model.B_.shape == (2, 0) and model.D_.shape == (1, 0)
    assert eig_distance(A, model.A_) < 0.05
    # the innovations model is the system: its input is e_t
    assert model.ss.ninputs == 1 and np.allclose(model.ss.D, 1)
    r = y[:, None] - model.predict(data, 1)
    assert abs(np.std(r[20:]) - 1.0) < 0.05
    sim = model.simulate(50, initial=data[:100])
    assert sim.y.shape == (50, 1)


def test_front_door_identify_and_compare():
    G = random_system(9, 3, 2, 1)
    u, y = simulate_system(G, 600, 9, noise=0.01)
    train, val = sd.IdData(y, u).split(0.5)
    model = sd.identify(train, "n4sid", order=3)
    assert isinstance(model, N4SID) and model.order_ == 3
    naive = sd.identify(train, "naive")
    res = sd.compare(val, model, naive)
    assert res.t0 == model.first_defined(8)
    assert np.all(res.fit["n4sid"][1:] > res.fit["naive"][1:])


def test_image_outputs_use_pca_scores(bar_data):
    train, val = bar_data
    model = N4SID(order=4).fit(train)
    assert model.pca_ is not None and model.pca_.n_components == model.pca_components
    pred = model.predict(val, 2)
    assert pred.shape == val.y.shape
    assert np.all(np.isnan(pred[: model.first_defined(2)]))
    assert np.all(np.isfinite(pred[model.first_defined(2):]))


# -- robustness ------------------------------------------------------------------------
def _good_data(N=500, nu=2):
    G = random_system(10, 3, 2, nu)
    u, y = simulate_system(G, N, 10, noise=0.01)
    return u, y


@pytest.mark.parametrize(
    "kwargs,exc,match",
    [
        (dict(order=0), ValueError, "order must be an int >= 1 or None, got -?[02]"),
        (dict(order=-2), ValueError, "order must be an int >= 1 or None, got -?[02]"),
        (dict(order=2.5), TypeError, "order must be an int >= 1 or None, got"),
        (dict(order=True), TypeError, "order must be an int >= 1 or None, got"),
        (dict(order="3"), TypeError, "order must be an int >= 1 or None, got"),
        (dict(block_rows=1), ValueError, "block_rows must be an int >= 2 or None, got 1"),
        (dict(block_rows=3.0), TypeError, "block_rows must be an int >= 2 or None, got 3.0"),
        (dict(order=19, block_rows=10), ValueError, r"order=19 is too large for block_rows=10.*at most .* 18"),
        (dict(block_rows=200), sd.DataError, r"block_rows=200 needs more than .* got N=500"),
        (dict(weighting="PCA"), ValueError, "weighting must be one of N4SID, MOESP, CVA"),
        (dict(weighting=None), ValueError, "weighting must be one of"),
        (dict(pca_components=0), ValueError, "pca_components must be an int >= 1 or None, got 0"),
        (dict(stable="yes"), TypeError, "stable must be True or False"),
        (dict(feedthrough=1), TypeError, "feedthrough must be True or False"),
        (dict(factorization="lu"), ValueError, r"factorization must be one of \('auto', 'qr'\), got 'lu'"),
    ],
)
def test_bad_settings(kwargs, exc, match):
    u, y = _good_data()
    with pytest.raises(exc, match=match):
        N4SID(**kwargs).fit(sd.IdData(y, u))


def test_bad_data():
    u, y = _good_data()
    const = u.copy()
    const[:, 1] = 3.0
    with pytest.raises(sd.DataError, match="input u2 is constant"):
        N4SID().fit(sd.IdData(y, const))
    collinear = np.column_stack([u[:, 0], 2 * u[:, 0] + 1])
    with pytest.raises(sd.DataError, match="collinear"):
        N4SID().fit(sd.IdData(y, collinear))
    sine = np.column_stack([np.sin(0.3 * np.arange(500))])
    with pytest.raises(sd.DataError, match="not persistently exciting of order"):
        N4SID().fit(sd.IdData(y, sine))
    with pytest.raises(sd.DataError, match="identically zero"):
        N4SID().fit(sd.IdData(np.zeros_like(y), u))
    with pytest.raises(sd.DataError, match="too few samples: N=30"):
        N4SID().fit(sd.IdData(y[:30], u[:30]))
    with pytest.warns(RuntimeWarning) as record:  # (it may also warn of an unstable A)
        N4SID(block_rows=2).fit(sd.IdData(y[:25], u[:25]))
    assert any("poorly determined" in str(r.message) for r in record)
    with pytest.raises(sd.DataError, match="too few samples.*order=12"):
        N4SID(order=12).fit(sd.IdData(y[:60], u[:60]))
    with pytest.raises(TypeError, match="must be a sysid_deep.IdData"):
        N4SID().fit(y)


def test_order_beyond_numerical_rank_warns():
    G = random_system(11, 2, 1, 1)
    u, y = simulate_system(G, 500, 11)
    with pytest.warns(RuntimeWarning, match="exceeds the numerical rank 2"):
        model = N4SID(order=4, block_rows=6).fit(sd.IdData(y, u))
    # the order asked for is kept (with the warning), and the model is not unstable
    assert model.order_ == 4
    assert np.max(np.abs(np.linalg.eigvals(model.A_))) < 1.0


def _unstable_data(N=300):
    G = control.ss([[1.01, 0.1], [0.0, 0.7]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]], dt=True)
    u, y = simulate_system(G, N, 12, noise=0.01)
    return sd.IdData(y, u)


def test_unstable_estimate_is_stabilised_with_warning():
    with pytest.warns(RuntimeWarning, match="was unstable .* re-estimated"):
        model = N4SID(order=2).fit(_unstable_data())
    assert model.stabilised_
    assert np.max(np.abs(np.linalg.eigvals(model.A_))) <= 1.0 + 1e-12


@pytest.mark.parametrize("entry", ["fit", "identify"])
def test_n4sid_warnings_point_at_the_callers_line(entry):
    # through fit or through identify, the warning names this file (not the package)
    with pytest.warns(RuntimeWarning, match="was unstable") as record:
        if entry == "fit":
            N4SID(order=2).fit(_unstable_data())
        else:
            sd.identify(_unstable_data(), "n4sid", order=2)
    assert {w.filename for w in record} == {__file__}


def test_unstable_estimate_kept_with_warning_when_not_stable():
    with pytest.warns(RuntimeWarning, match="is unstable"):
        model = N4SID(order=2, stable=False).fit(_unstable_data())
    assert not model.stabilised_
    assert np.max(np.abs(np.linalg.eigvals(model.A_))) > 1.0


def test_settings_are_stored_as_given_and_clone():
    from sklearn.base import clone

    est = N4SID(order=3, weighting="moesp", block_rows=7)
    assert est.get_params()["weighting"] == "moesp"
    c = clone(est)
    assert c.get_params() == est.get_params()
    with pytest.raises(sd.NotFittedError):
        est.first_defined(1)


def test_caller_arrays_are_not_mutated():
    u, y = _good_data()
    u0, y0 = u.copy(), y.copy()
    data = sd.IdData(y, u)
    N4SID().fit(data)
    np.testing.assert_array_equal(u, u0)
    np.testing.assert_array_equal(y, y0)


def test_no_warnings_on_ordinary_data():
    u, y = _good_data(1000)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails the test
        m = N4SID().fit(sd.IdData(y, u))
        p = m.predict(sd.IdData(y, u), 4)
    first = m.first_defined(4)
    assert np.all(np.isfinite(p[first:])) and np.all(np.isnan(p[:first]))


# -- the paper's pendulum ------------------------------------------------------------------
def test_pendulum_n4sid_beats_naive_for_horizons_3_and_more():
    """Exp. 1 of the paper: the linear subspace model beats the previous frame for p >= 3.

    (Published: 91.84 vs 90.07 at p = 3, 91.48 vs 88.67 at p = 8.) Measured here with the
    defaults (10 PCA components, order from the singular values) on seed 0.
    """
    experiments = pytest.importorskip("sysid_deep.experiments")
    train = experiments.pendulum(seed=0)
    val = experiments.pendulum(seed=experiments.VALIDATION_SEED_OFFSET)
    model = sd.identify(train, "n4sid")
    naive = sd.identify(train, "naive")
    res = sd.compare(val, model, naive)
    fit, base = res.fit["n4sid"], res.fit["naive"]
    assert np.all(fit[3:] > base[3:]), (fit, base)
    # and it is a linear model of an image: FIT_0 below 100, in the paper's range
    assert 90 < fit[0] < 95


def test_many_outputs_fast_path_matches_full_svd(monkeypatch):
    """Above _FULL_SVD_ROWS projection rows the SVD vectors come from the Gram's
    eigenvectors and the oblique projection from normal equations: same model."""
    import sysid_deep.baselines.subspace as n4

    rng = np.random.default_rng(7)
    G = random_system(7, 4, 1, 1)
    G = control.ss(G.A, G.B, rng.standard_normal((40, 4)), np.zeros((40, 1)), dt=True)
    u, y = simulate_system(G, 1500, 7, noise=0.02)
    data = sd.IdData(y, u)
    fast = N4SID(order=4, block_rows=4, pca_components=None).fit(data)
    assert 4 * 40 > n4._FULL_SVD_ROWS
    monkeypatch.setattr(n4, "_FULL_SVD_ROWS", 10**9)
    full = N4SID(order=4, block_rows=4, pca_components=None).fit(data)
    assert h2_distance(fast.ss, full.ss) < 1e-9 * h2_distance(full.ss, 0 * full.ss)
    assert h2_distance(fast.ss, G) < 1e-2 * h2_distance(G, 0 * G)


@pytest.mark.filterwarnings("ignore:the estimated A was unstable:RuntimeWarning")
def test_order_rule_on_a_nonlinearly_observed_pendulum():
    # the pendulum's state (angle, rate) is order 2 seen linearly; its harmonics
    # cos k theta, sin k theta are what PCA makes of its frames, and a linear model needs
    # one state per harmonic: the rule gives the number of outputs, with room to go higher
    from sysid_deep.experiments import pendulum

    data, state = pendulum(400, seed=0, return_state=True)
    th = state[:, 0]
    assert N4SID().fit(sd.IdData(state, data.u, Ts=0.1)).order_ == 2
    harmonics = np.column_stack([f(k * th) for k in (1, 2, 3) for f in (np.cos, np.sin)])
    m = N4SID().fit(sd.IdData(harmonics, data.u, Ts=0.1))
    assert m.order_ == 6 and (m.block_rows_ - 1) * 6 > 6
    m = N4SID(pca_components=6).fit(data)
    assert m.order_ == 6 and (m.block_rows_ - 1) * 6 > 6
