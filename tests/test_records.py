"""Several records (multi-experiment data): merge, and training without joins.

The costs on several records are checked against the pooled log mean squared errors
computed by hand from each record's own rollouts; a concatenation differs from them
by exactly the windows that straddle the join. N4SID on two noise-free experiments of
a known system recovers its eigenvalues to rounding (the deterministic case is exact).
"""

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import DataError, experiments
from sysid_deep.base import DynamicModel
from sysid_deep.deep import _window_starts
from sysid_deep.networks import AutoencoderNARX
from sysid_deep.objectives import CostGraph
from sysid_deep.predictor import rollout, regressor
from sysid_deep.pretraining import narx_hidden_layers, narx_output_layer, slow_directions

ORDER = 2


@pytest.fixture(scope="module")
def records():
    """Two records of unequal length (features, inputs, residuals) and a network with parameters."""
    rng = np.random.default_rng(7)
    net = AutoencoderNARX(6, 2, (5,), (4,), ORDER, 1)
    w = 0.4 * rng.standard_normal(net.n_params)
    recs = [(rng.standard_normal((T, 6)), rng.standard_normal((T, 1)), rng.random(T)) for T in (23, 17)]
    return net, w, recs


def _hand_sums(net, w, X, U, r, k):
    """The sums of squares of one record by numpy, with its residuals, and their numbers of terms."""
    P = net.layout.unpack(w)
    Xt, n = X.T, net.order
    Z = net.encoder(P, Xt)
    preds = rollout(lambda Phi: net.step(P, Phi), Z, U.T, n, k)
    err = [np.sum((Xt[:, n - 1 + j:] - net.decoder(P, preds[j - 1])) ** 2) + r[n - 1 + j:].sum()
           for j in range(1, k + 1)]
    T = X.shape[0]
    sums = {"R": np.sum((Xt - net.decoder(P, Z)) ** 2) + r.sum(), "P1": err[0], "Pk": sum(err)}
    count = {"R": T, "P1": T - n, "Pk": sum(T - n - j + 1 for j in range(1, k + 1))}
    feat = [np.sum((Z[:, n - 1 + j:] - preds[j - 1]) ** 2) for j in range(1, k + 1)]
    return sums, count, Z, sum(feat)


def _pooled(net, w, recs, k, M):
    """``(V_P, V_R, joint cost, V_F)`` pooled over the records: every sum over every count, then the log."""
    parts = [_hand_sums(net, w, *rec, k) for rec in recs]
    tot = {t: sum(p[0][t] for p in parts) for t in ("R", "P1", "Pk")}
    cnt = {t: sum(p[1][t] for p in parts) for t in ("R", "P1", "Pk")}
    V = {t: np.log(tot[t] / (2.0 * cnt[t] * M)) for t in tot}
    Z = np.hstack([p[2] for p in parts])
    spread = np.sum((Z - Z.mean(axis=1, keepdims=True)) ** 2)
    V_F = np.log(sum(p[3] for p in parts) / cnt["Pk"] / (spread / cnt["R"]))
    return V["P1"], V["R"], V["R"] + V["Pk"], V_F


def _stack(recs):
    return [np.concatenate([rec[i] for rec in recs]) for i in range(3)]


# -- the data ---------------------------------------------------------------------------

def test_merge_keeps_the_records_as_given():
    a = sd.IdData(np.arange(20.0).reshape(10, 2), np.ones((10, 1)), Ts=0.5, name="a")
    b = sd.IdData(np.zeros((6, 2)), np.arange(6.0), Ts=0.5)
    data = sd.merge(a, b)
    assert (data.Ne, data.lengths, data.n_samples, len(data)) == (2, (10, 6), 16, 2)
    assert data.getexp(0) is a and data[1] is b and list(data) == [a, b]
    assert data.getexp([1, 0]).experiments == (b, a)
    assert (data.ny, data.nu, data.Ts, data.frame_shape, data.y_names) == (2, 1, 0.5, None, ("y1", "y2"))
    # a MultiExperiment or a list flattens; one record is that record
    assert sd.merge(data, a).lengths == (10, 6, 10) and sd.merge([a, b]).lengths == (10, 6)
    assert sd.data.as_records([a]) is a and sd.data.as_records(sd.merge(a)) is a
    joined = data.joined()
    np.testing.assert_array_equal(joined.y, np.vstack([a.y, b.y]))
    np.testing.assert_array_equal(joined.u, np.vstack([a.u, b.u]))


def test_integer_and_float_frames_join_on_one_scale():
    frames = np.random.default_rng(0).integers(0, 256, (5, 4, 4)).astype(np.uint8)
    a = sd.IdData(frames, np.ones(5), Ts=0.1)
    b = sd.IdData(frames / 255.0, np.ones(5), Ts=0.1)
    np.testing.assert_array_equal(sd.merge(a, b).joined().y, np.concatenate([a.y, b.y]))
    assert sd.merge(a, a).joined().y_stored.dtype == np.uint8  # kept in its dtype when all agree


def _sig(N=30, ny=2, nu=1, Ts=1.0, **kw):
    rng = np.random.default_rng(N)
    return sd.IdData(rng.standard_normal((N, ny)), rng.standard_normal((N, nu)) if nu else None, Ts=Ts, **kw)


@pytest.mark.parametrize("records, error, match", [
    ((), sd.DataError, "at least one record"),
    ((_sig(), np.zeros((30, 2))), TypeError, r"records\[1\] must be a sysid_deep.IdData, got ndarray"),
    ((_sig(), _sig(ny=3)), sd.DataError, r"records\[1\] has 3 outputs, records\[0\] has 2 outputs"),
    ((_sig(), _sig(nu=2)), sd.DataError, r"records\[1\] has nu=2 inputs, records\[0\] has nu=1"),
    ((_sig(), _sig(nu=0)), sd.DataError,
     r"records\[1\] has no inputs, records\[0\] has nu=1 inputs: data of one system have the same inputs"),
    ((_sig(), _sig(Ts=0.5)), sd.DataError, r"records\[1\] has sample time Ts=0.5 s, records\[0\] has Ts=1 s"),
    ((_sig(), _sig(u_names=["torque"])), sd.DataError, r"records\[1\] names its signals"),
    ((_sig(), sd.IdData(np.zeros((30, 2, 1)), np.ones(30), Ts=1.0)), sd.DataError,
     r"records\[1\] has frames \(2, 1\), records\[0\] has 2 outputs"),
])
def test_merge_refuses_records_of_another_system(records, error, match):
    with pytest.raises(error, match=match):
        sd.merge(*records)


@pytest.mark.parametrize("other", [_sig(ny=3), _sig(nu=2), _sig(nu=0), _sig(Ts=0.5),
                                   sd.IdData(np.zeros((30, 2, 1)), np.ones(30), Ts=1.0)],
                         ids=["outputs", "inputs", "no inputs", "Ts", "frames"])
def test_records_and_models_refuse_another_system_in_one_wording(other):
    # one check (data.check_same_system): merge's record against the first, and a model's
    # data against its training data, each named, with what each has
    first = _sig()
    with pytest.raises(sd.DataError) as merged:
        sd.merge(first, other)
    with pytest.raises(sd.DataError) as predicted:
        sd.predict(sd.identify(first, "naive"), other, 1)
    expected = str(merged.value).replace("records[1]", "data").replace("records[0]", "the model's training data")
    assert str(predicted.value) == expected


@pytest.mark.parametrize("k, error, match", [
    (2, IndexError, "out of range for Ne=2"), ("0", TypeError, "k must be an int"), (True, TypeError, "k must"),
])
def test_getexp_refuses_bad_indices(k, error, match):
    with pytest.raises(error, match=match):
        sd.merge(_sig(), _sig(N=20)).getexp(k)


# -- the costs: pooled over the records, no window across a join ---------------------------

@pytest.mark.parametrize("block", [0, 3])
def test_cost_on_two_records_is_the_pooled_log_mse_of_their_own_windows(records, block):
    net, w, recs = records
    X, U, r = _stack(recs)
    lengths = [len(rec[0]) for rec in recs]
    k, M = 3, 40
    vp, vr, joint, vf = _pooled(net, w, recs, k, M)
    g = CostGraph(net, X, U, r, M, "joint", k, lengths=lengths, block=block)
    assert bool(g.block) == bool(block)
    got_vp, got_vr = (float(v.ravel()[0]) for v in g.evaluator("terms")(w))
    assert got_vp == pytest.approx(vp, rel=1e-12) and got_vr == pytest.approx(vr, rel=1e-12)
    assert float(g.evaluator("cost")(w)[0].ravel()[0]) == pytest.approx(joint, rel=1e-12)
    # CasADi's own Function (the graph of every record, what IPOPT uses) agrees
    assert float(g.cost(w)) == pytest.approx(joint, rel=1e-12)
    # and the gradients of the fast path are CasADi's
    J, grad = g.evaluator("cost_grad")(w)
    np.testing.assert_allclose(grad.ravel(), np.asarray(g.cost_grad(w)[1]).ravel(), rtol=1e-9, atol=1e-12)
    feat = CostGraph(net, X, U, r, M, "features", k, lengths=lengths, block=block)
    assert float(feat.evaluator("cost")(w)[0].ravel()[0]) == pytest.approx(vf, rel=1e-12)


def test_the_pooled_cost_does_not_depend_on_the_order_of_the_records(records):
    net, w, recs = records
    one = CostGraph(net, *_stack(recs), 40, "joint", 3, lengths=[23, 17]).evaluator("cost")(w)
    other = CostGraph(net, *_stack(recs[::-1]), 40, "joint", 3, lengths=[17, 23]).evaluator("cost")(w)
    assert float(one[0].ravel()[0]) == pytest.approx(float(other[0].ravel()[0]), rel=1e-12)


def test_a_concatenation_differs_by_the_windows_across_the_join(records):
    net, w, recs = records
    X, U, r = _stack(recs)
    M, n, T_a = 40, net.order, len(recs[0][0])
    # the concatenation is one record of 40: its one-step sum has n more terms, the
    # predictions of the first n frames of the second record from lags in the first
    cat = CostGraph(net, X, U, r, M, "prediction", 1).evaluator("terms")(w)[0]
    pooled = CostGraph(net, X, U, r, M, "prediction", 1, lengths=[T_a, 17]).evaluator("terms")(w)[0]
    P = net.layout.unpack(w)
    Z = net.encoder(P, X.T)
    straddle = np.arange(T_a, T_a + n)  # targets whose lags reach back into the first record
    Phi = regressor([Z[:, straddle - 1 - i] for i in range(n)], [U.T[:, straddle - 1 - i] for i in range(n)])
    extra = np.sum((X.T[:, straddle] - net.decoder(P, net.step(P, Phi))) ** 2) + r[straddle].sum()
    parts = [_hand_sums(net, w, *rec, 1) for rec in recs]
    pooled_sum = sum(p[0]["P1"] for p in parts)
    pooled_count = sum(p[1]["P1"] for p in parts)
    assert float(pooled[0, 0]) == pytest.approx(np.log(pooled_sum / (2 * pooled_count * M)), rel=1e-12)
    assert float(cat[0, 0]) == pytest.approx(np.log((pooled_sum + extra) / (2 * (pooled_count + n) * M)), rel=1e-12)
    assert abs(float(cat[0, 0]) - float(pooled[0, 0])) > 1e-3


@pytest.mark.parametrize("lengths, match", [
    ([23, 16], "add up to the N=40 rows"), ([38, 2], "a record of N=2 is too short for order=2"),
    ([0, 40], "positive"),
])
def test_cost_graph_refuses_lengths_that_do_not_fit(records, lengths, match):
    net, w, recs = records
    with pytest.raises(ValueError, match=match):
        CostGraph(net, *_stack(recs), 40, "joint", 2, lengths=lengths)


def test_cost_graph_refuses_lengths_with_a_stride(records):
    net, w, recs = records
    with pytest.raises(ValueError, match="cannot be combined with stride=2"):
        CostGraph(net, *_stack(recs), 40, "joint", 1, stride=2, lengths=[20, 20])


# -- initialisation within records ---------------------------------------------------------

def test_narx_least_squares_uses_the_pairs_of_each_record(records):
    net, w, recs = records
    rng = np.random.default_rng(1)
    Zs = [rng.standard_normal((2, len(rec[0]))) for rec in recs]
    Us = [rec[1].T for rec in recs]
    hidden = narx_hidden_layers(net, rng)
    got = narx_output_layer(net, hidden, np.hstack(Zs), np.hstack(Us), lengths=[23, 17])
    # by hand: each record's regressors and next features, stacked, and one least squares
    n = net.order
    Phi = np.hstack([regressor([Z[:, n - 1 - i: Z.shape[1] - 1 - i] for i in range(n)],
                               [U[:, n - 1 - i: U.shape[1] - 1 - i] for i in range(n)]) for Z, U in zip(Zs, Us)])
    H = np.tanh(hidden["narx.W0"] @ Phi + hidden["narx.b0"])
    T = np.hstack([Z[:, n:] for Z in Zs])
    coef = np.linalg.lstsq(np.vstack([H, np.ones((1, H.shape[1]))]).T, T.T, rcond=None)[0].T
    np.testing.assert_allclose(got["narx.W1"], coef[:, :-1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(got["narx.b1"], coef[:, -1:], rtol=1e-9, atol=1e-12)


def test_slow_directions_of_records_do_not_depend_on_their_order():
    rng = np.random.default_rng(3)
    A = np.cumsum(rng.standard_normal((60, 4)), axis=0)
    B = np.cumsum(rng.standard_normal((45, 4)), axis=0) + 20.0  # far apart: the join is a jump
    _, V = slow_directions(np.vstack([A, B]), 2, [60, 45])
    _, V_swapped = slow_directions(np.vstack([B, A]), 2, [45, 60])
    np.testing.assert_allclose(V, V_swapped, rtol=1e-8, atol=1e-10)
    _, V_joined = slow_directions(np.vstack([A, B]), 2)
    assert not np.allclose(np.abs(V), np.abs(V_joined), atol=1e-3)  # the jump is not slow


def test_subsequence_windows_lie_within_one_record():
    rng = np.random.default_rng(0)
    lengths, L = (30, 12, 50), 10
    firsts = _window_starts(rng, 92, L, 4000, lengths)
    ends = np.cumsum(lengths)
    record = np.searchsorted(ends, firsts, side="right")
    assert np.all(firsts + L <= ends[record])  # never past the end of its record
    # every window of every record is drawn, uniformly (8% of 4000 draws each record's 21 + 3 + 41 = 65)
    assert len(np.unique(firsts)) == 65
    # one record: the draws of one record as they always were
    assert np.array_equal(_window_starts(np.random.default_rng(5), 92, L, 7),
                          np.random.default_rng(5).integers(0, 83, size=7))


# -- the models ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pend():
    return [experiments.pendulum(n_frames=40, seed=s) for s in (0, 1, 1000, 1001)]


# short trainings: the budget, not convergence, is under test
@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_one_record_merged_trains_exactly_as_the_record(pend):
    kw = dict(order=2, max_iter=5, random_state=0, verbose=0, pca_components=10)
    a = sd.identify(pend[0], **kw)
    b = sd.identify(sd.merge(pend[0]), **kw)
    c = sd.identify([pend[0]], validation_data=[pend[2]], **kw)
    d = sd.identify(pend[0], validation_data=pend[2], **kw)
    np.testing.assert_array_equal(a.params_, b.params_)
    np.testing.assert_array_equal(c.params_, d.params_)


# short trainings: the budget, not convergence, is under test
@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_deep_model_on_records_stops_on_the_pooled_validation_cost(pend):
    train, val = sd.merge(pend[0], pend[1][:30]), [pend[2], pend[3][:25]]
    model = sd.identify(train, order=2, max_iter=40, random_state=0, verbose=0, pca_components=10,
                        validation_data=val)
    # the validation cost reported is the pooled cost of the validation records at the
    # parameters returned (the best point on them)
    X = np.vstack([model._to_features(d) for d in val])
    U = model._scale_u(np.vstack([d.u for d in val]))
    r = np.concatenate([model._residual(d) for d in val])
    stage = model.stages_[-1]
    g = CostGraph(model.net_, X, U, r, model.n_outputs_, stage.cost, stage.loss_horizon, lengths=[40, 25])
    assert float(g.evaluator("cost")(model.params_)[0].ravel()[0]) == pytest.approx(
        model.training_result_.validation_cost, rel=1e-10)
    # and V_P_, V_R_ are the pooled costs of the training records
    Xt = model._to_features(train.joined())
    terms = CostGraph(model.net_, Xt, model._scale_u(train.joined().u), model._residual(train.joined()),
                      model.n_outputs_, "joint", lengths=[40, 30]).evaluator("terms")(model.params_)
    assert model.V_P_ == pytest.approx(float(terms[0].ravel()[0]), rel=1e-12)
    assert model.predict(pend[1], 1).shape == pend[1].y.shape


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")  # a 5-iteration budget on purpose
def test_disturbance_coefficients_pool_the_records(pend):
    model = sd.identify(pend[0], order=2, max_iter=5, random_state=0, verbose=0, pca_components=10,
                        output_disturbance="persistent")
    one = model._disturbance_coefficients(pend[0])
    np.testing.assert_array_equal(one, model.disturbance_coef_)
    # twice the same record: every sum doubles, the coefficients do not move
    np.testing.assert_array_equal(model._disturbance_coefficients(sd.merge(pend[0], pend[0])), one)


@pytest.mark.parametrize("method", ["joint", "n4sid"])
def test_records_each_constant_are_refused(method):
    # two constant records at different levels vary only across the join, which no
    # model trains on: N4SID fitted A to the jumps alone
    flat = [sd.IdData(np.full((30, 4), level), np.arange(30.0)[:, None]) for level in (0.2, 0.7)]
    with pytest.raises(DataError, match="the outputs y of every record of data are constant over time"):
        sd.identify(flat, method, order=1)


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")  # a 2-iteration budget on purpose
def test_a_short_record_shortening_the_windows_is_said(pend):
    with pytest.warns(RuntimeWarning, match=r"subsequence_length=30 is longer than data\[1\] \(25 samples\)") as seen:
        sd.identify([pend[0], pend[1][:25]], order=2, max_iter=2, random_state=0, verbose=0,
                    pca_components=10, subsequence_length=30, n_subsequences=4)
    said = [str(w.message) for w in seen if "subsequence_length" in str(w.message)]
    assert said and "every window is 25 samples long" in said[0]


@pytest.mark.filterwarnings("ignore:the estimated A was unstable:RuntimeWarning")  # not what is tested
def test_records_and_the_list_given_are_not_changed(pend):
    given = [pend[0], pend[1]]
    before = [d.y.copy() for d in given]
    sd.identify(given, "n4sid", order=2)
    sd.identify(given, "naive")
    assert given == [pend[0], pend[1]]
    for d, y in zip(given, before):
        np.testing.assert_array_equal(d.y, y)


DEEP = dict(order=2, max_iter=1, pca_components=10)


@pytest.mark.parametrize("method, kw, data, val, error, match", [
    ("joint", DEEP, lambda p: [p[0], p[1][:5]], None, sd.DataError,
     r"data\[1\] has N=5 samples, too short for order=2 and loss_horizon=4: need at least 7"),
    ("joint", DEEP, lambda p: [p[0], p[1]], lambda p: [p[2], p[3][:6]], sd.DataError,
     r"validation_data\[1\] has N=6 samples, too short for order=2 and loss_horizon=4: need at least 7"),
    ("joint", DEEP, lambda p: p[0], lambda p: p[2][:6], sd.DataError,
     r"^validation_data has N=6 samples, too short for order=2 and loss_horizon=4: need at least 7$"),
    ("joint", DEEP, lambda p: [p[0], p[1]], lambda p: [p[2], sd.IdData(p[3].frames[:, :50, :50], p[3].u, Ts=0.1)],
     sd.DataError, r"validation_data\[1\] has frames \(50, 50\), validation_data\[0\] has frames \(51, 51\)"),
    ("n4sid", dict(block_rows=2), lambda p: [p[0], p[1][:3]], None, sd.DataError,
     r"data\[1\] has N=3 samples, fewer than 2\*block_rows = 4"),
    ("naive", {}, lambda p: [p[0], p[1][:1]], None, sd.DataError, r"data\[1\] has N=1 sample"),
    ("joint", DEEP, lambda p: [p[0], p[1].frames], None, TypeError, r"data\[1\] must be a sysid_deep.IdData"),
    ("joint", DEEP, lambda p: {"a": p[0]}, None, TypeError, "data must be a sysid_deep.IdData .or several"),
])
@pytest.mark.filterwarnings("ignore:block_rows=2 leaves only:RuntimeWarning")  # tiny records on purpose
def test_fit_refuses_records_that_cannot_be_trained_on(pend, method, kw, data, val, error, match):
    with pytest.raises(error, match=match):
        sd.identify(data(pend), method, **kw, validation_data=None if val is None else val(pend))


def test_a_model_of_one_record_refuses_several(pend):
    class OneRecord(DynamicModel):
        def _fit_features(self, X, U, X_val, U_val, residual, residual_val):
            self.n_initial_ = 1

    with pytest.raises(TypeError, match="OneRecord trains on one record; data holds Ne=2 records"):
        OneRecord().fit([pend[0], pend[1]])


def _lti_record(rng, N, A, B, C):
    u = rng.standard_normal((N, 1))
    x, y = rng.standard_normal(A.shape[0]), np.empty((N, C.shape[0]))
    for t in range(N):
        y[t] = C @ x
        x = A @ x + B @ u[t]
    return sd.IdData(y, u, Ts=1.0)


@pytest.mark.parametrize("factorization", ["auto", "qr"])
def test_n4sid_on_two_experiments_recovers_the_eigenvalues(factorization):
    rng = np.random.default_rng(4)
    A = np.array([[0.9, 0.2, 0.0], [-0.2, 0.9, 0.0], [0.0, 0.0, 0.5]])
    B, C = np.array([[1.0], [0.0], [1.0]]), np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    recs = [_lti_record(rng, N, A, B, C) for N in (160, 110)]
    true = np.sort_complex(np.linalg.eigvals(A))
    model = sd.identify(recs, "n4sid", order=3, factorization=factorization)
    # noise-free data of an order-3 system: the subspace steps are exact (VODM, Theorem 2),
    # so only rounding separates the estimate from the truth
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(model.A_)), true, atol=1e-8)
    # the two records end to end are not a trajectory of the system: the Hankel columns
    # across the join carry a jump of the state, and the estimate moves off the truth
    joined = sd.identify(sd.merge(recs).joined(), "n4sid", order=3, factorization=factorization)
    assert np.max(np.abs(np.sort_complex(np.linalg.eigvals(joined.A_)) - true)) > 1e-4


def test_n4sid_chooses_block_rows_that_every_record_can_hold():
    # a long and a short record: the automatic choice counted the short one's columns as
    # zero, picked block_rows = 20 and then refused the 30-sample record for it
    rng = np.random.default_rng(5)
    A, B, C = np.array([[0.8]]), np.array([[1.0]]), np.array([[1.0]])
    recs = [_lti_record(rng, N, A, B, C) for N in (2000, 30)]
    model = sd.identify(recs, "n4sid", order=1)
    assert model.block_rows_ <= 15  # 30 samples hold a column of 2 * 15 block rows
    np.testing.assert_allclose(model.A_, A, atol=1e-8)  # noise-free: exact to rounding


def test_auto_pca_measures_the_motion_within_records():
    from sysid_deep.preprocessing import PixelPCA, auto_pca

    rng = np.random.default_rng(2)
    a = np.cumsum(0.05 * rng.standard_normal((50, 30)), axis=0)
    b = a[::-1] + 1.0  # a jump at the join
    Y = np.vstack([a, b])
    # by hand: the fewest components whose mean residual is a tenth of the mean step
    # within the records (98 steps, 49 in each)
    step = (np.sum(np.diff(a, axis=0) ** 2) + np.sum(np.diff(b, axis=0) ** 2)) / 98
    full = PixelPCA(30).fit(Y)
    residual = np.maximum(1 - np.cumsum(full.explained_variance_ratio_), 0) * full.total_variance_
    want = int(np.flatnonzero(residual <= 0.1 * step)[0]) + 1
    assert auto_pca(Y, lengths=[50, 50]).n_components == want
    assert auto_pca(Y).n_components < want  # the jump counted as motion asks for fewer


def test_merge_of_a_record_without_names_says_how_to_name_it():
    # a closed-loop record built without names beside the simulator's named record
    from sysid_deep.experiments import pendulum

    named = pendulum(12, seed=0)
    plain = sd.IdData(named.frames, named.u, Ts=named.Ts)
    fix = r"records\[{}\] has the default names: if its signals are the same, build it with " \
          r"IdData\(y, u, Ts, u_names=\('torque',\)\)$"
    for pair, k in (((named, plain), 1), ((plain, named), 0)):
        with pytest.raises(sd.DataError, match=fix.format(k)):
            sd.merge(*pair)
    again = sd.IdData(plain.y, plain.u, plain.Ts, u_names=("torque",))
    assert sd.merge(named, again).Ne == 2  # the suggestion works
    # both named, differently: no suggestion
    with pytest.raises(sd.DataError, match=r"mixed up\)$"):
        sd.merge(_sig(u_names=["force"]), _sig(u_names=["torque"]))
