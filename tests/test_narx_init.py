"""``narx_init="linear-first"``: L and B start from their least-squares fit on the features."""

import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.networks import AutoencoderNARX
from sysid_deep.predictor import regressor
from sysid_deep.pretraining import narx_hidden_layers, narx_output_layer

D, M, ORDER, NU = 5, 2, 2, 2


def _net(linear=True, bilinear=True):
    return AutoencoderNARX(D, M, (4, 3), (3,), ORDER, NU, narx_linear=linear, narx_bilinear=bilinear)


def _regressors(net, Z, U):
    """``Phi`` and ``u (x) z`` of a record, and the next features, one column per sample."""
    N = Z.shape[1]
    Phi = regressor([Z[:, ORDER - 1 - k : N - 1 - k] for k in range(ORDER)],
                    [U[:, ORDER - 1 - k : N - 1 - k] for k in range(ORDER)])
    return Phi, net.bilinear_regressors(Phi), Z[:, ORDER:]


def test_bilinear_regressors_are_every_input_times_every_feature():
    # per column, the products are kron(u_lags, z_lags): row a * order * M + b is u_a * z_b
    import casadi as ca

    from sysid_deep.predictor import bilinear_regressors

    rng = np.random.default_rng(0)
    Phi = rng.standard_normal((ORDER * (M + NU), 7))
    blocks = Phi.reshape(ORDER, M + NU, -1)
    z, u = blocks[:, :M].reshape(ORDER * M, -1), blocks[:, M:].reshape(ORDER * NU, -1)
    expected = np.stack([np.kron(u[:, k], z[:, k]) for k in range(Phi.shape[1])], axis=1)
    np.testing.assert_array_equal(bilinear_regressors(Phi, ORDER, M, NU), expected)
    np.testing.assert_array_equal(_net().bilinear_regressors(Phi), expected)
    X = ca.MX.sym("Phi", *Phi.shape)
    graph = ca.Function("products", [X], [bilinear_regressors(X, ORDER, M, NU)])
    np.testing.assert_allclose(np.asarray(graph(Phi)), expected, rtol=0, atol=1e-15)


def _normal_equations(Phi, P, T):
    """``L, B`` of the affine least-squares fit of ``T`` on ``[Phi; P]``, solved by the normal equations."""
    A = np.vstack([Phi, P, np.ones((1, Phi.shape[1]))]).T
    coef = np.linalg.solve(A.T @ A, A.T @ T.T).T
    return coef[:, : Phi.shape[0]], coef[:, Phi.shape[0] : -1]


def _bilinear_record(net, L, B, N=300, seed=0):
    """Features that follow ``z_{t+1} = L phi_t + B (u (x) z)_t`` exactly, driven by random inputs."""
    rng = np.random.default_rng(seed)
    U = rng.uniform(-1, 1, (NU, N))
    Z = np.zeros((M, N))
    Z[:, :ORDER] = rng.standard_normal((M, ORDER))
    for t in range(ORDER, N):
        Phi, P, _ = _regressors(net, Z[:, t - ORDER : t + 1], U[:, t - ORDER : t + 1])
        Z[:, t] = (L @ Phi + B @ P)[:, 0]
    return Z, U


def _true_terms(net, seed=1):
    rng = np.random.default_rng(seed)
    L = 0.15 * rng.standard_normal((M, ORDER * (M + NU)))
    B = 0.05 * rng.standard_normal((M, ORDER * NU * ORDER * M))
    return L, B


def test_a_bilinear_record_is_recovered_exactly_and_leaves_the_mlp_nothing():
    net = _net()
    L, B = _true_terms(net)
    Z, U = _bilinear_record(net, L, B)
    assert np.abs(Z).max() < 10 and np.abs(Z[:, -50:]).max() > 1e-2  # bounded and still moving
    hidden = narx_hidden_layers(net, np.random.default_rng(2))
    blocks = {**hidden, **narx_output_layer(net, hidden, Z, U, linear_first=True)}
    # the fit is exact up to the conditioning of a 25-column least-squares problem
    np.testing.assert_allclose(blocks["narx.L"], L, atol=1e-10)
    np.testing.assert_allclose(blocks["narx.B"], B, atol=1e-10)
    assert np.abs(blocks["narx.W1"]).max() < 1e-8 and np.abs(blocks["narx.b1"]).max() < 1e-8
    P = net.layout.unpack(net.layout.pack(blocks))
    Phi, Pb, T = _regressors(net, Z, U)
    np.testing.assert_allclose(net.step(P, Phi), T, atol=1e-9)


@pytest.mark.parametrize("linear, bilinear", [(True, True), (True, False), (False, True)])
def test_terms_are_the_normal_equations_solution_and_the_mlp_fits_the_residual(linear, bilinear):
    net, full = _net(linear, bilinear), _net()
    L, B = _true_terms(full)
    Z, U = _bilinear_record(full, L, B)
    Z = Z + 0.05 * np.random.default_rng(3).standard_normal(Z.shape)  # no exact fit any more
    hidden = narx_hidden_layers(net, np.random.default_rng(4))
    blocks = narx_output_layer(net, hidden, Z, U, linear_first=True)
    Phi, Pb, T = _regressors(full, Z, U)
    rows = [R for R, on in ((Phi, linear), (Pb, bilinear)) if on]
    A = np.vstack(rows + [np.ones((1, Phi.shape[1]))]).T
    coef = np.linalg.solve(A.T @ A, A.T @ T.T).T
    k = Phi.shape[0] if linear else 0
    if linear:
        np.testing.assert_allclose(blocks["narx.L"], coef[:, :k], rtol=1e-8, atol=1e-10)
    if bilinear:
        np.testing.assert_allclose(blocks["narx.B"], coef[:, k:-1], rtol=1e-8, atol=1e-10)
    # the output layer: the affine least squares of the residual on the hidden features
    H = np.tanh(hidden["narx.W0"] @ Phi + hidden["narx.b0"])
    Rz = T - (blocks["narx.L"] @ Phi if linear else 0) - (blocks["narx.B"] @ Pb if bilinear else 0)
    A = np.vstack([H, np.ones((1, H.shape[1]))]).T
    coef = np.linalg.solve(A.T @ A, A.T @ Rz.T).T
    np.testing.assert_allclose(blocks["narx.W1"], coef[:, :-1], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(blocks["narx.b1"], coef[:, -1:], rtol=1e-8, atol=1e-10)
    # and it differs from the default start, which fits the output layer and L together
    joint = narx_output_layer(net, hidden, Z, U)
    assert np.abs(joint["narx.W1"] - blocks["narx.W1"]).max() > 1e-3


@pytest.mark.parametrize("linear, bilinear, linear_first",
                         [(a, b, c) for a in (False, True) for b in (False, True) for c in (False, True)])
def test_the_output_fit_returns_the_blocks_it_fits_and_a_refit_changes_only_those(linear, bilinear, linear_first):
    net = _net(linear, bilinear)
    rng = np.random.default_rng(6)
    Z, U = rng.standard_normal((M, 40)), rng.standard_normal((NU, 40))
    hidden = narx_hidden_layers(net, rng)
    fitted = {"narx.W1", "narx.b1"} | ({"narx.L"} if linear else set()) | (
        {"narx.B"} if bilinear and linear_first else set())
    assert set(narx_output_layer(net, hidden, Z, U, linear_first)) == fitted
    # the refit of separate training: every other block of w as it was
    model = sd.DeepDynamicalModel(narx_init="linear-first" if linear_first else "joint")
    model.net_ = net
    w = rng.standard_normal(net.layout.size)
    X = rng.standard_normal((40, D))
    changed = {k for k, v in net.layout.unpack(model._refit_narx_output(w, X, U.T)).items()
               if not np.array_equal(v, net.layout.unpack(w)[k])}
    assert changed == fitted


def test_without_structured_terms_it_is_the_default_start():
    net = _net(False, False)
    rng = np.random.default_rng(5)
    Z, U = rng.standard_normal((M, 40)), rng.standard_normal((NU, 40))
    hidden = narx_hidden_layers(net, rng)
    a, b = narx_output_layer(net, hidden, Z, U), narx_output_layer(net, hidden, Z, U, linear_first=True)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_bad_narx_init_is_an_error(bar_data):
    train, _ = bar_data
    with pytest.raises(ValueError, match=r"narx_init must be one of \('joint', 'linear-first'\), got 'linear'"):
        sd.DeepDynamicalModel(narx_init="linear", verbose=0).fit(train)


@pytest.fixture(scope="module")
def lsinit_model(bar_data):
    """A model fitted with ``narx_init="linear-first"`` and what its training started from."""
    train, val = bar_data
    kw = dict(pca_components=6, hidden=(4,), narx_hidden=(3,), max_iter=25, random_state=0, verbose=0,
              narx_linear=True, narx_bilinear=True, narx_init="linear-first")
    starts, train_stages = [], sd.DeepDynamicalModel._train

    def record(self, w0, X, U, *args):
        starts.append((np.array(w0), X, U))
        return train_stages(self, w0, X, U, *args)

    with pytest.MonkeyPatch.context() as mp, warnings.catch_warnings():
        mp.setattr(sd.DeepDynamicalModel, "_train", record)
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        model = sd.DeepDynamicalModel(**kw).fit(train, validation_data=val)
    return model, starts[0]


def test_training_starts_from_the_least_squares_terms_of_the_pretrained_features(lsinit_model):
    model, (w0, X, U) = lsinit_model
    net = model.net_
    P0 = net.layout.unpack(w0)
    Z0 = net.encoder(P0, X.T)  # w0 holds the pre-trained encoder
    L, B = _normal_equations(*_regressors(net, Z0, U.T))
    np.testing.assert_allclose(P0["narx.L"], L, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(P0["narx.B"], B, rtol=1e-7, atol=1e-9)
    assert np.abs(P0["narx.B"]).max() > 1e-3  # not the default's zero


def test_save_load_bit_identical(lsinit_model, bar_data, tmp_path):
    model, _ = lsinit_model
    _, val = bar_data
    m2 = sd.load(model.save(tmp_path / "m.npz"))
    assert m2.get_params() == model.get_params() and m2.narx_init == "linear-first"
    assert np.array_equal(m2.params_, model.params_)
    for p in (1, 4):
        assert np.array_equal(m2.predict(val, p), model.predict(val, p), equal_nan=True)


def test_separate_trainings_refit_uses_the_same_start(lsinit_model):
    # the refit before separate training's NARX stage: the same least squares on the
    # features of the encoder then in w, B refitted with L
    model, (_, X, U) = lsinit_model
    net = model.net_
    P = net.layout.unpack(model._refit_narx_output(model.params_, X, U))
    L, B = _normal_equations(*_regressors(net, net.encoder(P, X.T), U.T))
    np.testing.assert_allclose(P["narx.L"], L, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(P["narx.B"], B, rtol=1e-7, atol=1e-9)
    assert np.abs(P["narx.B"] - model.net_.layout.unpack(model.params_)["narx.B"]).max() > 1e-6
