"""The NARX's bilinear input-feature term (``narx_bilinear``): graph, gradient, start, persistence."""

import warnings

import casadi as ca
import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.networks import AutoencoderNARX
from sysid_deep.objectives import CostGraph

D, M, ORDER, NU = 5, 2, 2, 2  # two inputs, so input and feature indices cannot be swapped unnoticed


def _net(linear=False, bilinear=True):
    return AutoencoderNARX(D, M, (4, 3), (3,), ORDER, NU, narx_linear=linear, narx_bilinear=bilinear)


def _explicit(net, P, Phi):
    """``l(phi)`` written out: the MLP, ``L phi``, and ``B`` times each product ``u_a z_b``."""
    out = net.narx(P, Phi) + (P["narx.L"] @ Phi if net.narx_linear else 0)
    B, block = P["narx.B"], M + NU
    for k in range(ORDER):            # lag of the input
        for i in range(NU):
            for j in range(ORDER):    # lag of the feature
                for c in range(M):
                    col = (k * NU + i) * ORDER * M + j * M + c
                    out = out + np.outer(B[:, col], Phi[k * block + M + i] * Phi[j * block + c])
    return out


@pytest.mark.parametrize("linear", [False, True])
def test_step_is_the_explicit_formula_in_numpy_and_casadi(linear):
    net = _net(linear)
    assert net.n_params == _net(linear, bilinear=False).n_params + M * (ORDER * NU) * (ORDER * M)
    rng = np.random.default_rng(0)
    w = rng.standard_normal(net.n_params)
    P = net.layout.unpack(w)
    Phi = rng.standard_normal((ORDER * (M + NU), 7))
    ref = _explicit(net, P, Phi)
    np.testing.assert_allclose(net.step(P, Phi), ref, rtol=1e-13, atol=1e-13)
    ws, Ps = ca.MX.sym("w", net.n_params), ca.MX.sym("Phi", *Phi.shape)
    f = ca.Function("step", [ws, Ps], [net.step(net.layout.unpack(ws), Ps)])
    np.testing.assert_allclose(np.array(f(w, Phi)), ref, rtol=1e-13, atol=1e-13)
    assert np.abs(ref - net.narx(P, Phi)).max() > 0.1  # the term is not a zero


def test_zero_bilinear_weights_leave_the_model_unchanged():
    plain, net = _net(bilinear=False), _net()
    rng = np.random.default_rng(1)
    w0 = rng.standard_normal(plain.n_params)
    P0 = plain.layout.unpack(w0)
    w = net.layout.pack(P0)  # narx.B missing: zero
    Phi = rng.standard_normal((ORDER * (M + NU), 9))
    assert np.array_equal(net.step(net.layout.unpack(w), Phi), plain.step(P0, Phi))


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(2)
    N = 30
    X, U, r = rng.standard_normal((N, D)), rng.standard_normal((N, NU)), rng.random(N)
    net = _net(linear=True)
    w = 0.3 * rng.standard_normal(net.n_params)
    g = CostGraph(net, X, U, r, n_pixels=40, kind="joint", loss_horizon=2)
    _, grad = (np.array(v).ravel() for v in g.cost_grad(w))
    B = net.layout.indices("narx.B")
    assert np.abs(grad[B]).max() > 1e-3  # the cost depends on the new weights
    h = 1e-6
    fd = np.array([(float(g.cost(w + h * e)) - float(g.cost(w - h * e))) / (2 * h) for e in np.eye(w.size)])
    assert np.linalg.norm(grad - fd) / np.linalg.norm(fd) < 1e-6


def test_no_inputs_is_an_error(bar_data):
    with pytest.raises(ValueError, match=r"narx_bilinear needs inputs \(nu > 0\), got nu=0"):
        AutoencoderNARX(D, M, (4,), (3,), ORDER, 0, narx_bilinear=True)
    train, _ = bar_data
    no_u = sd.IdData(train.frames, Ts=train.Ts)
    with pytest.raises(sd.DataError, match=r"narx_bilinear=True needs inputs"):
        sd.DeepDynamicalModel(narx_bilinear=True, pca_components=6, hidden=(4,), max_iter=2, verbose=0).fit(no_u)
    with pytest.raises(TypeError, match=r"narx_bilinear must be True or False, got 1"):
        sd.DeepDynamicalModel(narx_bilinear=1, verbose=0).fit(train)


@pytest.fixture(scope="module")
def bilinear_model(bar_data):
    """The fitted bilinear and plain models, and the parameters each training started from."""
    train, val = bar_data
    kw = dict(pca_components=6, hidden=(4,), narx_hidden=(3,), max_iter=25, random_state=0, verbose=0)
    starts, train_stages = [], sd.DeepDynamicalModel._train

    def record(self, w0, *args):
        starts.append(np.array(w0))
        return train_stages(self, w0, *args)

    with pytest.MonkeyPatch.context() as mp, warnings.catch_warnings():
        mp.setattr(sd.DeepDynamicalModel, "_train", record)
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        fitted = [sd.DeepDynamicalModel(narx_bilinear=b, **kw).fit(train, validation_data=val) for b in (True, False)]
    return fitted, starts


def test_training_starts_from_the_plain_model_and_moves_the_term(bilinear_model):
    (model, plain), (w0, w0_plain) = bilinear_model
    lay = model.net_.layout
    B = lay.indices("narx.B")
    assert np.all(w0[B] == 0)
    assert np.array_equal(np.delete(w0, B), w0_plain)  # the plain model's blocks come first, in its order
    assert np.abs(model.params_[B]).max() > 1e-3  # and training moves the term
    assert not np.array_equal(np.delete(model.params_, B), plain.params_)


def test_save_load_bit_identical(bilinear_model, bar_data, tmp_path):
    (model, _), _ = bilinear_model
    _, val = bar_data
    m2 = sd.load(model.save(tmp_path / "m.npz"))
    assert m2.get_params() == model.get_params() and m2.narx_bilinear is True
    assert np.array_equal(m2.params_, model.params_)
    for p in (1, 4):
        assert np.array_equal(m2.predict(val, p), model.predict(val, p), equal_nan=True)
