"""The deep dynamical model: graphs, gradients, pre-training, prediction, persistence."""

import warnings

import casadi as ca
import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.networks import AutoencoderNARX, Layout
from sysid_deep.objectives import CostGraph
from sysid_deep.predictor import rollout
from sysid_deep.pretraining import pretrain_autoencoder


@pytest.fixture(scope="module")
def tiny():
    rng = np.random.default_rng(3)
    N, d, nu = 30, 5, 1
    X = rng.standard_normal((N, d))
    U = rng.standard_normal((N, nu))
    r = rng.random(N)
    net = AutoencoderNARX(d, 2, (4, 3), (3,), 2, nu)
    w = 0.5 * rng.standard_normal(net.n_params)
    return net, X, U, r, w


def test_layout_roundtrip():
    lay = Layout([("a", (2, 3)), ("b", (3, 1)), ("c", (1, 1))])
    rng = np.random.default_rng(0)
    vals = {"a": rng.random((2, 3)), "b": rng.random((3, 1)), "c": rng.random((1, 1))}
    w = lay.pack(vals)
    back = lay.unpack(w)
    assert all(np.array_equal(back[k], vals[k]) for k in vals)
    # CasADi slicing of the same vector gives the same matrices (column-major layout)
    sym = lay.unpack(ca.DM(w))
    assert np.array_equal(np.array(sym["a"]), vals["a"])
    assert np.array_equal(lay.indices("b"), [6, 7, 8])


@pytest.mark.parametrize("kind,horizon", [("joint", 1), ("reconstruction", 1), ("prediction", 1), ("joint", 3),
                                          ("features", 3)])
def test_gradient_matches_central_differences(tiny, kind, horizon):
    net, X, U, r, w = tiny
    g = CostGraph(net, X, U, r, n_pixels=40, kind=kind, loss_horizon=horizon)
    J, grad = (np.array(v).ravel() for v in g.cost_grad(w))
    h = 1e-6
    E = np.eye(w.size)
    fd = np.array([(float(g.cost(w + h * e)) - float(g.cost(w - h * e))) / (2 * h) for e in E])
    # central differences are exact to O(h^2) ~ 1e-12 up to rounding ~ eps/h ~ 1e-10
    assert np.linalg.norm(grad - fd) / np.linalg.norm(fd) < 1e-6


def test_costs_equal_pixel_space_definition(tiny):
    """V_P, V_R on scores plus residual equal the paper's pixel-space formulas."""
    net, X, U, r, w = tiny
    rng = np.random.default_rng(1)
    M = 40
    # build pixels from an orthonormal basis V (M x d) plus an orthogonal residual part
    Q, _ = np.linalg.qr(rng.standard_normal((M, M)))
    V, W = Q[:, : X.shape[1]], Q[:, X.shape[1] :]
    res = rng.standard_normal((X.shape[0], M - X.shape[1]))
    Y = X @ V.T + res @ W.T
    g = CostGraph(net, X, U, np.sum(res**2, axis=1), n_pixels=M, kind="joint")
    vp, vr = (float(v) for v in g.terms(w))
    P = net.layout.unpack(w)
    Z = net.encoder(P, X.T)
    Yrec = net.decoder(P, Z).T @ V.T
    Us = U.T
    zp = rollout(lambda Phi: net.narx(P, Phi), Z, Us, 2, 1)[0]
    Ypred = net.decoder(P, zp).T @ V.T
    assert vr == pytest.approx(sd.log_mse(Y, Yrec), rel=1e-12)
    assert vp == pytest.approx(sd.log_mse(Y[2:], Ypred), rel=1e-12)


def _explicit_feature_cost(net, P, Z_in, Z, U, k, n=2):
    """log of the mean squared 1..k-step error of the rollouts from the lags ``Z_in``
    against the features ``Z``, over the variance of ``Z``: an explicit loop over the
    origins, every horizon j over all the origins it has inside the record."""
    N = Z.shape[1]
    per_h = {j: [] for j in range(1, k + 1)}
    for o in range(n - 1, N - 1):
        lags = [Z_in[:, o - i] for i in range(n)]
        for j in range(1, min(k, N - 1 - o) + 1):
            t = o + j
            phi = np.concatenate([np.concatenate([lags[i], U[t - 1 - i]]) for i in range(n)])
            z = np.asarray(net.narx(P, phi[:, None])).ravel()
            per_h[j].append(np.sum((Z[:, t] - z) ** 2))
            lags = [z] + lags[:-1]
    sq = np.concatenate([per_h[j] for j in per_h])
    return np.log(sq.mean() / np.sum(Z.var(axis=1)))


def test_feature_cost_is_the_explicit_multistep_feature_error(tiny):
    """V_F: log of the mean squared 1..k-step feature error of an explicit loop over the
    origins, divided by the features' variance (summed over the features)."""
    net, X, U, r, w = tiny
    P = net.layout.unpack(w)
    Z = np.asarray(net.encoder(P, X.T))
    g = CostGraph(net, X, U, r, n_pixels=40, kind="features", loss_horizon=3)
    assert float(g.cost(w)) == pytest.approx(_explicit_feature_cost(net, P, Z, Z, U, 3), rel=1e-12)


def test_denoising_feature_cost_scores_against_the_clean_features(tiny):
    """With corrupted encoder inputs (a denoising auto-encoder) V_F, as every cost, is
    scored against the clean record: the rollouts start from the corrupted features
    and are compared with (and normalised by) the features of the clean frames."""
    net, X, U, r, w = tiny
    P = net.layout.unpack(w)
    X_in = X + 0.3 * np.random.default_rng(7).standard_normal(X.shape)
    Z, Z_in = np.asarray(net.encoder(P, X.T)), np.asarray(net.encoder(P, X_in.T))
    g = CostGraph(net, X, U, r, n_pixels=40, kind="features", loss_horizon=3, X_input=X_in)
    assert float(g.cost(w)) == pytest.approx(_explicit_feature_cost(net, P, Z_in, Z, U, 3), rel=1e-12)


def test_rollout_matches_explicit_loop(tiny):
    net, X, U, r, w = tiny
    P = net.layout.unpack(w)
    Z = net.encoder(P, X.T)
    n, p = 2, 4
    preds = rollout(lambda Phi: net.narx(P, Phi), Z, U.T, n, p)
    # explicit: from origin o, iterate z_{t} = l(z_{t-1}, u_{t-1}, z_{t-2}, u_{t-2})
    for o in (n - 1, 10, Z.shape[1] - 1 - p):
        hist = {o - k: Z[:, o - k] for k in range(n)}
        for j in range(1, p + 1):
            t = o + j
            phi = np.concatenate([np.r_[hist[t - 1 - k], U[t - 1 - k]] for k in range(n)])
            hist[t] = net.narx(P, phi[:, None])[:, 0]
            i = o - (n - 1)
            assert np.allclose(preds[j - 1][:, i], hist[t], rtol=0, atol=1e-14)


def test_pretraining_close_to_pca(bar_data):
    train, _ = bar_data
    X = sd.PixelPCA(10).fit(train.Y).transform(train.Y)
    for hidden, tol in [((), 0.005), ((6, 4), 0.05)]:
        net = AutoencoderNARX(10, 2, hidden, (3,), 2, 1)
        P = pretrain_autoencoder(net, X)
        rec = net.decoder(P, net.encoder(P, X.T)).T
        pca2 = sd.PixelPCA(2).fit(X)
        e_pca = np.mean((X - pca2.inverse_transform(pca2.transform(X))) ** 2)
        e_ae = np.mean((X - rec) ** 2)
        # a single tanh pair is PCA up to the curvature of tanh on [-1, 1]
        assert e_pca <= e_ae * (1 + 1e-9) and e_ae <= e_pca * (1 + tol)


def test_prediction_shapes_and_definition(small_deep, bar_data):
    _, val = bar_data
    m = small_deep
    for p in (0, 1, 5):
        yhat = m.predict(val, p)
        assert yhat.shape == val.y.shape
        first = m.first_defined(p)
        assert first == (0 if p == 0 else p + m.order - 1)
        assert np.all(np.isnan(yhat[:first])) and np.all(np.isfinite(yhat[first:]))


def test_simulation_equals_long_prediction(small_deep, bar_data):
    """Free run from history equals the p-step prediction from the same origin (without the
    output disturbance correction, which reads the measured frames a free run has not)."""
    _, val = bar_data
    m = _uncorrected(small_deep)
    n, M, o = m.order, 6, 20  # origin o: history val[o-n+1 .. o]
    sim = m.simulate(val.u[o + 1 : o + 1 + M], initial=val[o - n + 1 : o + 1])
    for p in range(1, M + 1):
        assert np.allclose(sim.y[p - 1], m.predict(val, p)[o + p], rtol=0, atol=1e-12)


def _uncorrected(model):
    """The model without its output disturbance coefficients: the networks' own predictions."""
    return model.without_disturbance()


def test_casadi_functions_match_predictions(small_deep, bar_data):
    _, val = bar_data
    small_deep = _uncorrected(small_deep)  # the exported networks have no correction
    f = small_deep.casadi_functions()
    t = 30
    yl = np.concatenate([val.Y[t - 1], val.Y[t - 2]])
    ul = np.array([val.u[t - 1, 0], val.u[t - 2, 0]])
    y1 = np.array(f["one_step"](yl, ul)).ravel()
    assert np.allclose(y1, small_deep.predict(val, 1)[t].ravel(), atol=1e-12)
    z = np.array(f["encoder"](val.Y[t])).ravel()
    assert np.allclose(z, small_deep.encode(val)[t], atol=1e-13)
    assert np.allclose(np.array(f["decoder"](z)).ravel(), small_deep.decode(z[None])[0].ravel(), atol=1e-12)


def test_save_load_bit_identical(small_deep, bar_data, tmp_path):
    _, val = bar_data
    path = small_deep.save(tmp_path / "m.npz")
    m2 = sd.load(path)
    assert m2.get_params() == small_deep.get_params()
    for p in (0, 1, 4):
        assert np.array_equal(m2.predict(val, p), small_deep.predict(val, p), equal_nan=True)
    assert m2.training_result_.nit == small_deep.training_result_.nit
    assert m2.V_P_ == small_deep.V_P_


def test_determinism(bar_data):
    train, _ = bar_data
    kw = dict(pca_components=6, hidden=(4,), max_iter=15, verbose=0)
    with pytest.warns(sd.ConvergenceWarning):
        a = sd.DeepDynamicalModel(random_state=5, **kw).fit(train)
    with pytest.warns(sd.ConvergenceWarning):
        b = sd.DeepDynamicalModel(random_state=5, **kw).fit(train)
    with pytest.warns(sd.ConvergenceWarning):
        c = sd.DeepDynamicalModel(random_state=6, **kw).fit(train)
    assert np.array_equal(a.params_, b.params_)
    assert np.array_equal(a.predict(train, 3), b.predict(train, 3), equal_nan=True)
    assert not np.array_equal(a.params_, c.params_)


@pytest.mark.parametrize("validated", [True, False], ids=["with validation data", "without"])
def test_convergence_warning_says_which_parameters_were_kept(bar_data, validated):
    # the best on the validation data when there are some, else the last ones: never both
    train, val = bar_data
    kw = dict(pca_components=6, hidden=(4,), narx_hidden=(3,), max_iter=5, random_state=0, verbose=0)
    with pytest.warns(sd.ConvergenceWarning) as rec:
        sd.DeepDynamicalModel(**kw).fit(train, validation_data=val if validated else None)
    message = str(next(w for w in rec if issubclass(w.category, sd.ConvergenceWarning)).message)
    kept = message.split("; ")[-2]  # before the max_iter hint
    if validated:
        assert kept == "the parameters best on the validation data are kept", message
    else:
        assert kept == ("the parameters it ended at are kept (with validation_data, the ones best on it "
                        "would be)"), message


def test_separate_keeps_autoencoder_fixed_in_stage_two(bar_data):
    train, _ = bar_data
    m = sd.DeepDynamicalModel(training="separate", pca_components=6, hidden=(4,), max_iter=20, verbose=0,
                              random_state=0)
    with pytest.warns(sd.ConvergenceWarning):
        m.fit(train)
    assert len(m.stage_results_) == 2
    lay = m.net_.layout
    ae = np.concatenate([lay.indices("enc."), lay.indices("dec.")])
    # the reconstruction stage's result is the auto-encoder that was kept
    assert np.array_equal(m.stage_results_[0].x, m.params_[ae])
    assert m.stage_results_[1].x.size == lay.indices("narx.").size


@pytest.mark.parametrize("linear", [False, True])
def test_narx_output_refit_is_least_squares_on_the_models_own_hidden_layers(tiny, linear):
    """Separate training's refit of the NARX output layer: with the hidden layers in ``w``
    (random, biases non-zero) held, the one-step residual of the features is orthogonal to
    every regressor of the output layer (the normal equations), and the rest of ``w`` is kept."""
    _, X, U, _, _ = tiny
    net = AutoencoderNARX(X.shape[1], 2, (4, 3), (3, 3), 2, U.shape[1], narx_linear=linear)
    w = 0.5 * np.random.default_rng(7).standard_normal(net.n_params)
    model = sd.DeepDynamicalModel()
    model.net_ = net
    refit = model._refit_narx_output(w, X, U)
    lay, last = net.layout, net.narx.n_layers - 1
    out = [f"narx.W{last}", f"narx.b{last}"] + (["narx.L"] if linear else [])
    kept = np.setdiff1d(np.arange(w.size), np.concatenate([lay.indices(k) for k in out]))
    assert np.array_equal(refit[kept], w[kept])
    P = lay.unpack(refit)
    Z = net.encoder(P, X.T)
    n, N = net.order, X.shape[0]
    Phi = np.vstack([np.vstack([Z[:, n - 1 - k : N - 1 - k], U.T[:, n - 1 - k : N - 1 - k]]) for k in range(n)])
    H = Phi
    for k in range(last):
        H = np.tanh(P[f"narx.W{k}"] @ H + P[f"narx.b{k}"])
    A = np.vstack([H, np.ones((1, H.shape[1]))] + ([Phi] if linear else []))
    residual = net.step(P, Phi) - Z[:, n:]
    # zero up to rounding, relative to the sizes of the regressors and the residual
    assert np.abs(A @ residual.T).max() < 1e-10 * np.linalg.norm(A) * np.linalg.norm(residual)
    assert np.linalg.norm(residual) > 1e-3  # not a trivial zero residual


@pytest.mark.parametrize("training", ["joint", "separate"])
def test_refine_decoder_refits_only_the_decoder_and_lowers_its_cost(bar_data, training):
    """The refit is one more stage after the same, deterministic training."""
    train, val = bar_data
    kw = {"training": training, "pca_components": 8, "hidden": (6, 4), "max_iter": 30, "verbose": 0,
          "random_state": 0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        plain = sd.DeepDynamicalModel(**kw).fit(train, validation_data=val)
        sharp = sd.DeepDynamicalModel(refine_decoder=True, **kw).fit(train, validation_data=val)
    assert len(sharp.stage_results_) == len(plain.stage_results_) + 1
    lay = plain.net_.layout
    dec = lay.indices("dec.")
    rest = np.setdiff1d(np.arange(lay.size), dec)
    assert np.array_equal(sharp.params_[rest], plain.params_[rest])  # encoder and NARX held
    assert np.array_equal(sharp.encode(val), plain.encode(val))
    assert not np.array_equal(sharp.params_[dec], plain.params_[dec])
    # the refit minimises the one-step V_R + V_P from the trained decoder and returns
    # its best point on validation data, the starting point included
    def joint(m, data):
        c = sd.costs(m, data)
        return c["V_P"] + c["V_R"]
    assert joint(sharp, val) <= joint(plain, val) + 1e-12
    # and here, with a briefly trained decoder, it does lower the training cost
    assert joint(sharp, train) < joint(plain, train)
    assert sharp.stage_results_[-1].x.size == dec.size


def test_refine_narx_refits_only_the_narx_on_the_feature_cost(bar_data, tmp_path):
    """``refine_narx=k``: one more stage, the NARX alone on the k-step feature cost V_F from
    the trained model; the encoder and decoder are held bit for bit, and the stage returns
    its best point on validation data (its start included), so V_F on it cannot rise."""
    train, val = bar_data
    kw = {"pca_components": 8, "hidden": (6, 4), "max_iter": 30, "verbose": 0, "random_state": 0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        plain = sd.DeepDynamicalModel(**kw).fit(train, validation_data=val)
        refit = sd.DeepDynamicalModel(refine_narx=6, **kw).fit(train, validation_data=val)
    assert [s.name for s in refit.stages_] == ["joint", "refine_narx"]
    stage = refit.stages_[-1]
    assert (stage.cost, stage.loss_horizon, stage.free) == ("features", 6, ("narx.",))
    lay = plain.net_.layout
    narx = lay.indices("narx.")
    rest = np.setdiff1d(np.arange(lay.size), narx)
    assert np.array_equal(refit.params_[rest], plain.params_[rest])
    assert not np.array_equal(refit.params_[narx], plain.params_[narx])
    assert refit.stage_results_[-1].x.size == narx.size

    def v_f(m, data):
        X = m._to_features(data)
        g = CostGraph(m.net_, X, m._scale_u(data.u), np.zeros(data.N), X.shape[1], "features", 6)
        return float(g.cost(m.params_))
    assert v_f(refit, val) <= v_f(plain, val) + 1e-12
    assert v_f(refit, train) < v_f(plain, train)  # and the 30 iterations did lower it
    back = sd.load(refit.save(tmp_path / "refit.npz"))
    assert [s.name for s in back.stages_] == ["joint", "refine_narx"] and back.refine_narx == 6
    assert np.array_equal(back.predict(val, 4), refit.predict(val, 4), equal_nan=True)


def test_training_decreases_cost_and_records_history(small_deep):
    h = small_deep.training_result_.history
    assert h["cost"][-1] < h["cost"][0]
    assert np.all(np.isfinite(h["validation_fit1"]))
    assert small_deep.training_result_.solver == "bfgs"


def test_linearize_matches_nonlinear_step(small_deep):
    m = small_deep
    n, k, nu = m.order, m.latent_dim, m.n_inputs_
    rng = np.random.default_rng(0)
    z_lags, u_lags = 0.3 * rng.standard_normal((n, k)), rng.standard_normal((n, nu))
    ss = m.linearize(z_lags, u_lags)
    assert ss.dt == m.Ts_ and ss.A.shape == (n * k + (n - 1) * nu,) * 2
    pred = m.casadi_functions()["predictor"]

    def step(zl, ul):
        return np.array(pred(zl.ravel(), ul.ravel())).ravel()

    eps = 1e-6
    dz, du = eps * rng.standard_normal((n, k)), eps * rng.standard_normal((n, nu))
    # state deviation: [z_t..z_{t-n+1}; u_{t-1}..u_{t-n+1}], input deviation u_t
    dxi = np.concatenate([dz.ravel(), du[1:].ravel()])
    lin = (ss.A @ dxi + ss.B @ du[0])[:k]
    true = step(z_lags + dz, u_lags + du) - step(z_lags, u_lags)
    assert np.linalg.norm(lin - true) <= 1e-4 * np.linalg.norm(true)
    # the shift structure: the next state's second block is the current z_t
    assert np.allclose((ss.A @ dxi)[k : 2 * k], dz[0])
    with pytest.raises(sd.DataError, match="z0 must have shape"):
        m.linearize(np.zeros(k + 1))


def test_slow_directions_recover_the_slow_source():
    from sysid_deep.pretraining import slow_directions

    t = np.arange(2000)
    rng = np.random.default_rng(0)
    S = np.column_stack([np.sin(0.01 * t), np.sin(0.7 * t), rng.standard_normal(t.size)])
    H = S @ rng.standard_normal((3, 3))  # mixed: PCA alone cannot unmix
    mean, V = slow_directions(H, 1)
    y = (H - mean) @ V[:, 0]
    # the slowest feature is the slow sine up to sign and scale, unit variance
    assert abs(np.corrcoef(y, S[:, 0])[0, 1]) > 0.999
    assert np.var(y) == pytest.approx(1.0, rel=1e-9)


def test_linear_narx_gradient_and_init(tiny):
    net0, X, U, r, _ = tiny
    net = AutoencoderNARX(X.shape[1], 2, (4, 3), (3,), 2, U.shape[1], narx_linear=True)
    assert net.n_params == net0.n_params + 2 * 6
    w = 0.3 * np.random.default_rng(2).standard_normal(net.n_params)
    g = CostGraph(net, X, U, r, n_pixels=40, kind="joint", loss_horizon=2)
    _, grad = (np.array(v).ravel() for v in g.cost_grad(w))
    h = 1e-6
    fd = np.array([(float(g.cost(w + h * e)) - float(g.cost(w - h * e))) / (2 * h) for e in np.eye(w.size)])
    assert np.linalg.norm(grad - fd) / np.linalg.norm(fd) < 1e-6


@pytest.mark.parametrize("horizon,linear", [(1, False), (4, False), (3, True)])
def test_numpy_evaluator_matches_casadi_on_training_graphs(tiny, horizon, linear):
    """The fast path that training uses computes the CasADi graph's cost and gradient."""
    from sysid_deep.numpy_eval import NumpyFunction

    _, X, U, r, _ = tiny
    net = AutoencoderNARX(X.shape[1], 2, (4, 3), (3,), 2, U.shape[1], narx_linear=linear)
    w = 0.4 * np.random.default_rng(7).standard_normal(net.n_params)
    narx = net.layout.indices("narx.")
    for kind, free in (("joint", None), ("reconstruction", None), ("prediction", None), ("prediction", narx)):
        g = CostGraph(net, X, U, r, n_pixels=40, kind=kind, loss_horizon=horizon, w_fixed=w, free=free)
        x = w if free is None else w[free]
        ref = [np.array(v) for v in g.cost_grad(x)]
        fast = NumpyFunction(g.cost_grad)(x)
        for a, b in zip(fast, ref):
            np.testing.assert_allclose(a.reshape(b.shape), b, rtol=1e-12, atol=1e-12 * np.abs(b).max())


def test_parallel_restarts_equal_the_serial_run(bar_data):
    train, val = bar_data
    kw = dict(pca_components=6, hidden=(4,), max_iter=25, n_restarts=3, random_state=2, verbose=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        serial = sd.DeepDynamicalModel(**kw).fit(train, validation_data=val)
        par = sd.DeepDynamicalModel(n_jobs=2, **kw).fit(train, validation_data=val)
    assert np.array_equal(par.restart_scores_, serial.restart_scores_)
    assert np.array_equal(par.params_, serial.params_)
    assert len(set(serial.restart_scores_.tolist())) == 3  # three different trainings
    assert par.training_result_.nit == serial.training_result_.nit


@pytest.mark.parametrize("n_jobs", [0, 1.5, True, "2"])
def test_n_jobs_is_checked(bar_data, n_jobs):
    with pytest.raises((TypeError, ValueError), match="n_jobs must be"):
        sd.DeepDynamicalModel(pca_components=6, hidden=(4,), n_jobs=n_jobs, verbose=0).fit(bar_data[0])


# -- denoising auto-encoder -------------------------------------------------------------
@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_denoising_reduces_the_reconstruction_error_of_noisy_frames():
    # Vincent et al.'s setting: trained on clean frames, shown noisy ones; an encoder
    # trained on corrupted inputs has learnt to ignore the noise directions
    from conftest import rotating_bar

    clean_train, clean_test = rotating_bar(150, seed=0), rotating_bar(100, seed=1)
    noisy_test = sd.IdData(clean_test.frames + 0.3 * np.random.default_rng(6).standard_normal(clean_test.frames.shape),
                           clean_test.u, clean_test.Ts, unit_range=False)
    for seed in (0, 1, 2):
        errs = []
        for denoising in (0.0, 0.15):
            m = sd.DeepDynamicalModel(pca_components=20, hidden=(8,), narx_hidden=(4,), max_iter=300,
                                      denoising=denoising, random_state=seed, verbose=0).fit(clean_train)
            errs.append(np.mean((m.predict(noisy_test, 0) - clean_test.frames) ** 2))
        assert errs[1] < errs[0], (seed, errs)


def test_denoising_zero_is_the_plain_model_and_bad_values_are_refused(bar_data):
    train, _ = bar_data
    kw = dict(pca_components=8, hidden=(6,), narx_hidden=(4,), max_iter=5, random_state=0, verbose=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        a = sd.DeepDynamicalModel(**kw).fit(train)
        b = sd.DeepDynamicalModel(denoising=0.0, **kw).fit(train)
        c = sd.DeepDynamicalModel(denoising=0.1, **kw).fit(train)
    np.testing.assert_array_equal(a.params_, b.params_)
    assert not np.array_equal(a.params_, c.params_)
    for bad, exc in ((-0.1, ValueError), (np.inf, ValueError), (True, TypeError), ("0.1", TypeError)):
        with pytest.raises(exc, match="denoising must be"):
            sd.DeepDynamicalModel(denoising=bad, **kw).fit(train)


@pytest.mark.parametrize("entry", ["identify", "fit", "parallel restarts"])
def test_one_convergence_warning_at_the_callers_line(bar_data, entry, capsys):
    # 2 restarts x 2 stages that all stop at max_iter: one warning for the fit, reported
    # at this file's line (not inside the package), and no printed line repeating it
    train, val = bar_data
    kw = dict(pca_components=6, hidden=(4,), narx_hidden=(3,), max_iter=5, n_restarts=2, random_state=0,
              verbose=1)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        if entry == "identify":
            model = sd.identify(train, "separate", validation_data=val, **kw)
        elif entry == "parallel restarts":
            model = sd.identify(train, "separate", validation_data=val, n_jobs=2, **kw)
        else:
            model = sd.DeepDynamicalModel(training="separate", **kw).fit(train, validation_data=val)
    hits = [w for w in rec if issubclass(w.category, sd.ConvergenceWarning)]
    assert len(hits) == 1, [str(w.message) for w in hits]
    assert hits[0].filename == __file__
    assert "4 of 4 training runs" in str(hits[0].message) and "raise max_iter (now 5)" in str(hits[0].message)
    assert all(r.warnings for r in model.stage_results_)
    assert "bfgs:" not in capsys.readouterr().out  # the summary line of a run that ended well


# -- training on random subsequences ----------------------------------------------------
def _interleave(blocks):
    """Rows of equally long records, time-major: row t * B + b is time t of block b."""
    return np.stack(blocks, axis=1).reshape(-1, blocks[0].shape[1]) if blocks[0].ndim == 2 else \
        np.stack(blocks, axis=1).ravel()


@pytest.mark.parametrize("horizon", [1, 3])
def test_interleaved_windows_pool_the_costs_of_each_window(tiny, horizon):
    # the strided graph is the sum of squared errors of every window rolled out on its
    # own, normalised by the total count: exp(V) times the count adds up over windows
    net, X, U, r, w = tiny
    starts, L = (0, 7, 12), 15
    cut = [(X[s:s + L], U[s:s + L], r[s:s + L]) for s in starts]
    pooled = CostGraph(net, _interleave([c[0] for c in cut]), _interleave([c[1] for c in cut]),
                       _interleave([c[2] for c in cut]), n_pixels=40, kind="joint", loss_horizon=horizon,
                       stride=len(starts))
    vp, vr = (float(v) for v in pooled.terms(w))
    parts = [[float(v) for v in CostGraph(net, *c, n_pixels=40, loss_horizon=horizon).terms(w)] for c in cut]
    n = net.order
    assert np.exp(vr) * len(starts) * L == pytest.approx(sum(np.exp(p[1]) * L for p in parts), rel=1e-13)
    assert np.exp(vp) * len(starts) * (L - n) == pytest.approx(sum(np.exp(p[0]) * (L - n) for p in parts),
                                                               rel=1e-13)
    # and its gradient is exact: central differences, as for one record
    J, grad = (np.array(v).ravel() for v in pooled.cost_grad(w))
    h = 1e-6
    fd = np.array([(float(pooled.cost(w + h * e)) - float(pooled.cost(w - h * e))) / (2 * h)
                   for e in np.eye(w.size)])
    assert np.linalg.norm(grad - fd) / np.linalg.norm(fd) < 1e-6


def test_stride_must_divide_the_rows(tiny):
    net, X, U, r, _ = tiny
    with pytest.raises(ValueError, match="stride must be a positive divisor"):
        CostGraph(net, X, U, r, n_pixels=40, stride=7)


def test_one_window_covering_the_record_is_the_full_batch(bar_data):
    train, val = bar_data
    kw = dict(pca_components=8, hidden=(6,), narx_hidden=(4,), max_iter=30, random_state=0, verbose=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        full = sd.DeepDynamicalModel(**kw).fit(train, validation_data=val)
        window = sd.DeepDynamicalModel(subsequence_length=train.N, n_subsequences=1, resample_every=30,
                                       **kw).fit(train, validation_data=val)
    np.testing.assert_array_equal(window.params_, full.params_)
    assert window.training_result_.nit == full.training_result_.nit == 30
    assert window.training_result_.history["cost"] == full.training_result_.history["cost"]


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_subsequence_rounds_count_iterations_and_keep_the_best_on_validation(bar_data):
    train, val = bar_data
    m = sd.DeepDynamicalModel(pca_components=8, hidden=(6,), narx_hidden=(4,), max_iter=45, subsequence_length=20,
                              n_subsequences=4, resample_every=10, plateau_tol=None, random_state=0,
                              verbose=0).fit(train, validation_data=val)
    res = m.training_result_
    assert res.nit == 45 and "5 rounds" in res.message
    it = np.array(res.history["iteration"])
    # the rounds' records joined in one history, counted from the first round
    assert np.all(np.diff(it) > 0) and it[0] == 1 and 41 <= it[-1] <= 45
    # the parameters returned are the best of every round on validation data
    assert res.validation_cost <= min(res.history["validation"])
    # deterministic given random_state: the same windows are drawn again
    again = sd.DeepDynamicalModel(**m.get_params()).fit(train, validation_data=val)
    np.testing.assert_array_equal(again.params_, m.params_)


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")  # 60 iterations: a short training on purpose
def test_subsequence_result_reports_the_cost_of_the_round_it_keeps(bar_data, monkeypatch):
    """``fun`` belongs to the parameters returned: the best round's on validation data."""
    import sysid_deep.deep as deep_module

    rounds, minimize = [], deep_module.minimize

    def recording(*args, **kwargs):
        res = minimize(*args, **kwargs)
        rounds.append((res.fun, res.validation_cost))
        return res

    monkeypatch.setattr(deep_module, "minimize", recording)
    train, val = bar_data
    # short windows, so that the validation cost goes up and down between rounds
    m = sd.DeepDynamicalModel(pca_components=8, hidden=(6,), narx_hidden=(4,), max_iter=60, subsequence_length=12,
                              n_subsequences=2, resample_every=10, plateau_tol=None, random_state=0,
                              verbose=0).fit(train, validation_data=val)
    res = m.training_result_
    best = min(rounds, key=lambda fv: fv[1])
    assert len(rounds) == 6 and best is not rounds[-1], "the case needs a best round before the last"
    assert res.validation_cost == best[1]
    assert res.fun == best[0]


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_subsequence_rounds_without_validation_are_scored_on_the_same_windows(bar_data, monkeypatch):
    """Without validation data the plateau rule and the restarts compare costs on one fixed draw of windows."""
    import sysid_deep.deep as deep_module
    from sysid_deep.optimizers import PlateauRule

    graphs, xs, scores = [], [], []
    make_graph, minimize, update = deep_module.DeepDynamicalModel._graph, deep_module.minimize, PlateauRule.update

    def graph(self, X, *args, **kwargs):
        graphs.append((X, make_graph(self, X, *args, **kwargs)))
        return graphs[-1][1]

    def recording(*args, **kwargs):
        res = minimize(*args, **kwargs)
        xs.append(res.x)
        return res

    def scored(self, it, cost):
        scores.append(cost)
        return update(self, it, cost)

    monkeypatch.setattr(deep_module.DeepDynamicalModel, "_graph", graph)
    monkeypatch.setattr(deep_module, "minimize", recording)
    monkeypatch.setattr(PlateauRule, "update", scored)
    train, _ = bar_data
    m = sd.DeepDynamicalModel(pca_components=8, hidden=(6,), narx_hidden=(4,), max_iter=30, subsequence_length=12,
                              n_subsequences=3, resample_every=10, plateau_tol=1e-12, n_restarts=2, random_state=0,
                              verbose=0).fit(train)
    # per restart: the scoring windows, then one graph per round (3 rounds, the last
    # one ends on max_iter before the rule is asked)
    assert len(graphs) == 2 * 4 and len(xs) == 6 and len(scores) == 2 * 2
    score_X = [graphs[0][0], graphs[4][0]]
    np.testing.assert_array_equal(score_X[0], score_X[1])  # the same windows for both restarts
    assert not any(np.array_equal(score_X[0], X) for X, _ in graphs[1:4] + graphs[5:8])
    for restart in range(2):
        scoring = graphs[4 * restart][1]
        for k in range(2):
            x = xs[3 * restart + k]
            assert scores[2 * restart + k] == pytest.approx(float(np.asarray(scoring.cost(x)).ravel()[0]), rel=1e-12)
    # the restarts compete on those windows too: the stage's fun is the cost there
    for restart in range(2):
        expected = float(np.asarray(graphs[4 * restart][1].cost(xs[3 * restart + 2])).ravel()[0])
        assert m.restart_scores_[restart] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("name,bad,exc", [("subsequence_length", 0, ValueError), ("subsequence_length", 2.5, TypeError),
                                          ("n_subsequences", 0, ValueError), ("resample_every", "10", TypeError)])
def test_subsequence_settings_are_checked(bar_data, name, bad, exc):
    with pytest.raises(exc, match=f"{name} must be"):
        sd.DeepDynamicalModel(pca_components=6, hidden=(4,), verbose=0, **{name: bad}).fit(bar_data[0])


def test_subsequence_shorter_than_the_loss_is_refused(bar_data):
    from sysid_deep.registry import min_record_length

    msg = r"subsequence_length=4 is too short for order=2 and loss_horizon=4: need at least 7"
    with pytest.raises(ValueError, match=msg):
        sd.DeepDynamicalModel(pca_components=6, hidden=(4,), verbose=0, subsequence_length=4).fit(bar_data[0])
    # a setting, refused before any data (a learning loop asks before its excitation)
    with pytest.raises(ValueError, match=msg):
        min_record_length("joint", subsequence_length=4)
    assert min_record_length("joint", subsequence_length=7)[0] == 7


def test_cost_graph_feeds_its_own_copy_of_the_record(tiny):
    # the record is an input of the compiled graph, not constants: the evaluator equals
    # CasADi's Function of x (the record embedded), and changing the caller's arrays
    # afterwards changes nothing
    net, X, U, r, w = tiny
    X, U = X.copy(), U.copy()
    g = CostGraph(net, X, U, r, n_pixels=40, kind="joint", loss_horizon=3)
    fast = g.evaluator("cost_grad_terms")
    ref = [np.asarray(v) for v in g.cost_grad_terms(w)]
    before = fast(w)
    for got, want in zip(before, ref):
        np.testing.assert_allclose(got.reshape(want.shape), want, rtol=1e-12, atol=1e-14)
    X += 1.0
    U *= 2.0
    assert all(np.array_equal(a, b) for a, b in zip(fast(w), before))
    assert all(not v.flags.writeable for v in g.data.values())


@pytest.mark.parametrize("kw, match", [
    ({}, r"data has N=10 samples, too short for order=2 and refine_narx=8: need at least 11"),
    ({"subsequence_length": 9}, r"subsequence_length=9 is too short for order=2 and refine_narx=8: need at least 11"),
])
def test_a_record_too_short_for_refine_narx_names_it(bar_data, kw, match):
    # the longest horizon of the stages sets the length needed: the error names that setting
    train = bar_data[0][:10] if not kw else bar_data[0]
    with pytest.raises(ValueError if kw else sd.DataError, match=match):
        sd.DeepDynamicalModel(pca_components=6, hidden=(4,), verbose=0, refine_narx=8, **kw).fit(train)


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"pca_components": "Auto"}, ValueError, r"pca_components must be an int >= 1, 'auto' or None, got 'Auto'"),
    ({"pca_components": 0}, ValueError, "pca_components must be"),
    ({"pca_components": 6, "max_iter": -1}, ValueError, "max_iter must be"),
    ({"pca_components": 6, "hidden": "wide"}, TypeError, "hidden entries must be"),
    ({"pca_components": "auto", "training": "Joint"}, ValueError, r"training must be one of \('joint', 'separate'\)"),
])
def test_settings_are_refused_before_the_pca_is_fitted(bar_data, monkeypatch, kwargs, exc, match):
    def fitted(*args, **kw):
        raise AssertionError("the PCA was fitted before the settings were checked")

    monkeypatch.setattr(sd.base, "auto_pca", fitted)
    monkeypatch.setattr(sd.base.PixelPCA, "fit", fitted)
    with pytest.raises(exc, match=match):
        sd.DeepDynamicalModel(verbose=0, **kwargs).fit(bar_data[0])
