"""The training costs evaluated a block of the record at a time (``CostGraph(block=...)``).

Every cost is the log of a sum over the record, so the blocks' sums of squared errors
and their gradients, combined outside the logarithms, must give the one-graph
evaluation's values and gradients to rounding, for every cost kind, horizon, stride,
denoising input and set of free parameters; the blocks' graphs and the memory of an
evaluation must not grow with the record.
"""

import tracemalloc

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import objectives
from sysid_deep.networks import AutoencoderNARX
from sysid_deep.objectives import CostGraph, _block_layout

NAMES = ("cost", "terms", "cost_grad", "cost_grad_terms", "cost_terms")


@pytest.fixture(scope="module")
def record():
    rng = np.random.default_rng(11)
    N, d, nu = 159, 5, 1
    X, U, r = rng.standard_normal((N, d)), rng.standard_normal((N, nu)), rng.random(N)
    net = AutoencoderNARX(d, 2, (4, 3), (3,), 2, nu)
    w = 0.5 * rng.standard_normal(net.n_params)
    X_in = X + 0.3 * rng.standard_normal(X.shape)
    return net, X, U, r, w, X_in


def _assert_same(whole, blocked, x):
    for name in NAMES:
        got, want = blocked.evaluator(name)(x), whole.evaluator(name)(x)
        assert len(got) == len(want)
        for g, w in zip(got, want):
            assert g.shape == w.shape
            # sums split into blocks round differently: a few ulps of the largest entry
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-13 * np.max(np.abs(w)))


@pytest.mark.parametrize("kind", objectives.KINDS)
@pytest.mark.parametrize("horizon", [1, 4])
@pytest.mark.parametrize("denoising", [False, True])
def test_blocks_equal_the_whole_record(record, kind, horizon, denoising):
    net, X, U, r, w, X_in = record
    X_in = X_in if denoising else None
    whole = CostGraph(net, X, U, r, 40, kind, horizon, X_input=X_in, block=0)
    # 157 origins in blocks of 20: 7 full blocks and a longer last one (17 + 20 origins
    # at horizon 4, so the blocks before it keep their targets in the record)
    blocked = CostGraph(net, X, U, r, 40, kind, horizon, X_input=X_in, block=20)
    assert whole.block == 0 and blocked.block == 20 and len(blocked._layout) >= 7
    _assert_same(whole, blocked, w)


@pytest.mark.parametrize("kind", ["joint", "features"])
def test_blocks_of_interleaved_windows_and_free_parameters(record, kind):
    # subsequence training's strided records, and separate training's fixed parameters
    net, X, U, r, w, _ = record
    free = np.arange(12, net.n_params)
    for stride, block in ((3, 8), (3, 1)):
        args = (net, X, U, r, 40, kind, 3)
        kw = dict(w_fixed=w, free=free, stride=stride)
        blocked = CostGraph(*args, block=block, **kw)
        assert blocked.block == block
        _assert_same(CostGraph(*args, block=0, **kw), blocked, w[free])


@pytest.mark.parametrize("T, n, k", [(30, 1, 1), (30, 2, 4), (31, 3, 2), (100, 2, 8), (57, 4, 5)])
def test_block_layout_partitions_frames_and_origins(T, n, k):
    for B in range(1, T):
        layout = _block_layout(T, n, k, B)
        own, origins = [], []
        for first, stop, n_own, n_orig in layout:
            assert 0 <= first < stop <= T
            own.extend(range(first, first + n_own))
            # a block's origins start after its n - 1 lags; the last keeps all it has
            count = stop - first - n if n_orig is None else n_orig
            if n_orig is not None:
                assert count == B and stop == first + B + n - 1 + k  # lags + origins + targets
            origins.extend(range(first + n - 1, first + n - 1 + count))
        assert own == list(range(T))  # every frame reconstructed once
        assert origins == list(range(n - 1, T - 1))  # every origin rolled out once
        assert len(layout) == 1 or T - layout[-1][0] - n >= k  # the last block keeps k origins


def test_blocked_record_graphs_and_memory_do_not_grow_with_it():
    rng = np.random.default_rng(2)
    net = AutoencoderNARX(8, 2, (6,), (4,), 2, 1)
    w = 0.3 * rng.standard_normal(net.n_params)
    sources, peaks = {}, {}
    for N in (1200, 2400):
        X, U, r = rng.standard_normal((N, 8)), rng.standard_normal((N, 1)), rng.random(N)
        for block in (0, 100):
            f = CostGraph(net, X, U, r, 40, "joint", 4, block=block).evaluator("cost_grad_terms")
            f(w)
            tracemalloc.start()
            f(w)
            peaks[N, block] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            if block:
                sources[N] = [c.source for c in f._compiled.values()]
    # the blocks' compiled graphs are the same whatever the record's length
    assert sources[1200] == sources[2400]
    # one graph holds the record's activations: twice the frames, twice the memory;
    # the blocks hold one block's (within the per-block sums added up)
    assert peaks[2400, 0] > 1.8 * peaks[1200, 0]
    assert peaks[2400, 100] < 1.1 * peaks[1200, 100]
    assert peaks[2400, 100] < 0.2 * peaks[2400, 0]


def test_long_records_are_blocked_and_the_papers_are_not(record):
    net, X, U, r, w, _ = record
    assert CostGraph(net, X, U, r, 40).block == 0  # below BLOCKED_ABOVE
    rng = np.random.default_rng(0)
    N = objectives.BLOCKED_ABOVE + 1
    long = CostGraph(net, rng.standard_normal((N, 5)), rng.standard_normal((N, 1)), rng.random(N), 40)
    assert long.block == objectives.BLOCK_SAMPLES
    # interleaved windows: a block is BLOCK_SAMPLES samples, whole time steps of them
    M = N + 9  # a multiple of the stride
    strided = CostGraph(net, rng.standard_normal((M, 5)), None, rng.random(M), 40, stride=10)
    assert strided.block == objectives.BLOCK_SAMPLES // 10
    # a block as long as the record is the one graph
    assert CostGraph(net, X, U, r, 40, block=len(X)).block == 0
    with pytest.raises(ValueError, match=r"block must be an int >= 0, got -1"):
        CostGraph(net, X, U, r, 40, block=-1)
    for bad in (2.7, True, "abc"):  # int() would take the first two and misname the third
        with pytest.raises(TypeError, match=r"block must be an int >= 0"):
            CostGraph(net, X, U, r, 40, block=bad)


def test_blocked_training_follows_the_whole_record(record, monkeypatch):
    # the fitted model of a blocked record is the one-graph fit's up to the rounding of
    # the sums (a few L-BFGS iterations stay within it)
    net, X, U, r, w, _ = record
    rng = np.random.default_rng(5)
    data, val = (sd.IdData(rng.random((159, 12)), rng.standard_normal(159), 0.1) for _ in range(2))
    fits = {}
    for above in (10**9, 100):
        monkeypatch.setattr(objectives, "BLOCKED_ABOVE", above)
        monkeypatch.setattr(objectives, "BLOCK_SAMPLES", 40)
        m = sd.DeepDynamicalModel(pca_components=5, hidden=(4,), narx_hidden=(3,), max_iter=15, verbose=0,
                                  random_state=0, loss_horizon=3)
        with pytest.warns(sd.ConvergenceWarning):
            fits[above] = m.fit(data, validation_data=val).params_
    np.testing.assert_allclose(fits[100], fits[10**9], rtol=0, atol=1e-8 * np.max(np.abs(fits[10**9])))


def test_terms_and_targets_only_where_used(record):
    # the stacked k-step targets of the one-graph record exist for the costs that use them
    net, X, U, r, w, _ = record
    for kind in objectives.KINDS:
        g = CostGraph(net, X, U, r, 40, kind, 3, block=0)
        assert ("targets" in g.data) == (kind in ("joint", "prediction")), kind
        # and still give the costs (their graphs take no targets)
        assert all(np.isfinite(v).all() for v in g.evaluator("cost_grad_terms")(w))
    # a blocked record copies nothing for the whole-record graph unless it is asked for
    g = CostGraph(net, X, U, r, 40, "joint", 3, block=20)
    g.evaluator("cost_grad_terms")(w)
    assert "data" not in g.__dict__


def test_the_casadi_fallback_is_the_embedded_graph(record, monkeypatch):
    # where the numpy compiler cannot take a graph, CasADi evaluates its Function of x
    # alone (the record embedded once), not the record converted to DM at every call
    net, X, U, r, w, _ = record

    def refuse(*args, **kwargs):
        raise sd.numpy_eval.UnsupportedOperation("OP_TEST")

    for block in (0, 20):
        want = [CostGraph(net, X, U, r, 40, "joint", 3, block=block).evaluator(n)(w) for n in NAMES]
        with monkeypatch.context() as m:
            m.setattr(objectives, "NumpyFunction", refuse)
            g = CostGraph(net, X, U, r, 40, "joint", 3, block=block)
            for name, ref in zip(NAMES, want):
                ev = g.evaluator(name)
                assert isinstance(ev, sd.numpy_eval.CasadiFunction) and ev.n_in == 1
                assert ev.function is getattr(g, name)
                for got, exp in zip(ev(w), ref):
                    np.testing.assert_allclose(got, exp, rtol=1e-12, atol=1e-13 * np.max(np.abs(exp)))
