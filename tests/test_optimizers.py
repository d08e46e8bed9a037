"""The stopping rule at the plateau and the training history's terms (sysid_deep.optimizers)."""

import platform
import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.numpy_eval import numpy_or_casadi
from sysid_deep.objectives import CostGraph
from sysid_deep.optimizers import PlateauRule, Problem, minimize


def test_plateau_stops_one_window_after_the_cost_stops_falling():
    # the cost falls by 1e-4 per iteration until 500, then stays: over a window of 100
    # the decrease is 1e-2 until the window reaches past 500, and 0 from 600 on
    rule = PlateauRule(100, 1e-3)
    stops = [it for it in range(0, 1001, 10) if rule.update(it, -1e-4 * min(it, 500))]
    assert stops[0] == 600


def test_plateau_tolerance_is_on_the_best_cost_and_ignores_nan():
    rule = PlateauRule(20, 0.5)
    assert not rule.update(0, 0.0)
    assert not rule.update(10, np.nan)  # a non-finite cost never counts as progress
    assert not rule.update(20, -1.0)    # fell by 1 > 0.5 since iteration 0
    assert not rule.update(30, 5.0)     # worse than the best: the best is what counts
    assert rule.update(40, -1.2)        # fell by 0.2 < 0.5 since iteration 20


@pytest.fixture(scope="module")
def bar_graph(bar_data):
    train, val = bar_data
    model = sd.DeepDynamicalModel(pca_components=8, hidden=(6, 4), max_iter=0, random_state=0, verbose=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        model.fit(train)
    X, r = model._to_features(train), model._residual(train)
    g = CostGraph(model.net_, X, model._scale_u(train.u), r, model.n_outputs_, "joint", model.loss_horizon)
    return model, g


def test_cost_grad_terms_equal_the_separate_functions(bar_graph):
    model, g = bar_graph
    x = model.params_ + 0.01 * np.random.default_rng(0).standard_normal(model.params_.size)
    J, grad, vp, vr = (np.asarray(v) for v in g.cost_grad_terms(x))
    J2, grad2 = (np.asarray(v) for v in g.cost_grad(x))
    vp2, vr2 = (np.asarray(v) for v in g.terms(x))
    Jc, vpc = (np.asarray(v) for v in g.cost_terms(x))
    assert np.array_equal(J, J2) and np.array_equal(grad, grad2) and np.array_equal(J, Jc)
    assert np.array_equal(vp, vp2) and np.array_equal(vr, vr2) and np.array_equal(vp, vpc)
    terms = numpy_or_casadi(g.terms)
    p = Problem(g.cost, g.cost_grad_terms, g.terms)
    p.fun_grad(x)
    n = p.nfev
    assert p.terms(x) == tuple(float(v.ravel()[0]) for v in terms(x)) and p.nfev == n  # from the last evaluation
    assert p.terms(x + 1e-3) == tuple(float(v.ravel()[0]) for v in terms(x + 1e-3))


def test_minimize_stops_at_the_plateau_without_warning(bar_graph):
    model, g = bar_graph
    window, tol = 50, 1e-3
    with warnings.catch_warnings():
        warnings.simplefilter("error", sd.ConvergenceWarning)
        res = minimize(Problem(g.cost, g.cost_grad_terms, g.terms), model.params_, max_iter=5000, verbose=0,
                       plateau=(window, tol))
    assert res.stopped_early and res.success and res.nit < 5000
    assert "plateau" in res.message and "training cost" in res.message
    its, best = np.array(res.history["iteration"]), np.minimum.accumulate(res.history["cost"])
    # the rule holds at the last record and at no record before (the start counts as iteration 0)
    f0 = float(g.cost(model.params_))
    its, best = np.r_[0, its], np.minimum.accumulate(np.r_[f0, best])

    def on_plateau(k):
        j = np.flatnonzero(its <= its[k] - window)
        return j.size > 0 and best[j[-1]] - best[k] < tol

    assert on_plateau(len(its) - 1)
    assert not any(on_plateau(k) for k in range(len(its) - 1))


@pytest.mark.parametrize("plateau, match", [
    ((0, 1e-3), "plateau window must be an int >= 1"),
    ((10.5, 1e-3), "plateau window"),
    ((10, -1.0), "plateau tol must be >= 0"),
    ((10, np.nan), "plateau tol"),
    ((10, "1e-3"), "plateau tol"),
])
def test_minimize_rejects_bad_plateau(bar_graph, plateau, match):
    model, g = bar_graph
    with pytest.raises((TypeError, ValueError), match=match):
        minimize(Problem(g.cost, g.cost_grad), model.params_, plateau=plateau, verbose=0)


@pytest.mark.parametrize("kw, match", [
    ({"plateau_window": 0}, "plateau_window must be an int >= 1"),
    ({"plateau_tol": -1e-3}, "plateau_tol must be >= 0"),
    ({"plateau_tol": "small"}, "plateau_tol must be a real number"),
])
def test_deep_model_rejects_bad_plateau_settings(bar_data, kw, match):
    with pytest.raises((TypeError, ValueError), match=match):
        sd.DeepDynamicalModel(pca_components=8, hidden=(4,), verbose=0, **kw).fit(bar_data[0])


def test_deep_model_default_stops_at_the_validation_plateau(bar_data):
    """With validation data the rule watches the validation cost; no warning is emitted."""
    train, val = bar_data
    with warnings.catch_warnings():
        warnings.simplefilter("error", sd.ConvergenceWarning)
        m = sd.DeepDynamicalModel(pca_components=8, hidden=(6, 4), random_state=0, verbose=0,
                                  plateau_window=100).fit(train, validation_data=val)
    res = m.training_result_
    assert res.stopped_early and "validation cost" in res.message and res.nit < m.max_iter
    off = sd.DeepDynamicalModel(pca_components=8, hidden=(6, 4), random_state=0, verbose=0, plateau_tol=None,
                                max_iter=res.nit)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        off.fit(train, validation_data=val)
    # the same path: the rule only decides where it ends
    assert np.array_equal(off.params_, m.params_)


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")
def test_large_arrays_are_reused_inside_a_training_run_only():
    # a 40 MB array is above glibc's largest mmap threshold: every allocation is a fresh
    # mapping, touched page by page, unless the thresholds are raised (as in minimize)
    import resource

    from sysid_deep.optimizers import _large_arrays_reused

    def faults():
        a = np.empty(5_000_000)
        a[:] = 1.0
        del a
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        a = np.empty(5_000_000)
        a[:] = 1.0
        del a
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

    outside = faults()
    with _large_arrays_reused():
        inside = faults()
    assert inside == 0 < outside
    assert faults() > 0  # afterwards a 40 MB array is mapped afresh again, as glibc does


@pytest.mark.parametrize("accepted", [(-3,), (-1,), (-3, -1), ()])
def test_raised_malloc_thresholds_are_set_back_even_when_one_is_refused(monkeypatch, accepted):
    # a C library that accepts only some of the two thresholds (mallopt returns 0 for
    # the others): each one raised is set back on exit, also after an exception
    import ctypes

    from sysid_deep import optimizers

    calls = []

    class FakeLibc:
        def mallopt(self, param, value):
            calls.append((param, value))
            return int(param in accepted)

        def malloc_trim(self, pad):
            calls.append(("trim", pad))
            return 1

    monkeypatch.setattr(platform, "system", lambda: "Linux")
    monkeypatch.setattr(platform, "libc_ver", lambda *a, **k: ("glibc", "2.36"))
    monkeypatch.setattr(ctypes, "CDLL", lambda name: FakeLibc())
    for var in ("GLIBC_TUNABLES", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_"):
        monkeypatch.delenv(var, raising=False)
    with pytest.raises(RuntimeError, match="inside"):
        with optimizers._large_arrays_reused():
            raise RuntimeError("inside")
    settled = {-3: 32 << 20, -1: 64 << 20}
    after = calls[2:]
    assert after == [(p, settled[p]) for p in (-3, -1) if p in accepted] + ([("trim", 0)] if accepted else [])
    # a threshold the environment sets is the process's own: it is the one set back
    calls.clear()
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "131072")
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.mmap_threshold=0x20000:glibc.malloc.arena_max=2")
    with optimizers._large_arrays_reused():
        pass
    own = {-3: 0x20000, -1: 131072}
    assert calls[2:] == [(p, own[p]) for p in (-3, -1) if p in accepted] + ([("trim", 0)] if accepted else [])


@pytest.mark.parametrize("environ, expected", [
    ({}, {}),
    ({"MALLOC_MMAP_THRESHOLD_": "65536"}, {-3: 65536}),
    ({"MALLOC_TRIM_THRESHOLD_": "0x1000", "MALLOC_MMAP_THRESHOLD_": "lots"}, {-1: 4096}),
    # the tunable wins over the legacy variable, as in glibc
    ({"GLIBC_TUNABLES": "glibc.malloc.trim_threshold=10", "MALLOC_TRIM_THRESHOLD_": "20"}, {-1: 10}),
    ({"GLIBC_TUNABLES": "glibc.malloc.mmap_threshold=1:bogus"}, {-3: 1}),
    # glibc's reader (measured on glibc 2.36): a leading 0 is octal, blanks and + are taken
    ({"MALLOC_MMAP_THRESHOLD_": "0200000"}, {-3: 65536}),
    ({"GLIBC_TUNABLES": "glibc.malloc.trim_threshold=010"}, {-1: 8}),
    ({"MALLOC_MMAP_THRESHOLD_": "0", "MALLOC_TRIM_THRESHOLD_": " +0X1F"}, {-3: 0, -1: 31}),
    # not one number: left out
    ({"MALLOC_MMAP_THRESHOLD_": "08", "MALLOC_TRIM_THRESHOLD_": "-1"}, {}),
    ({"MALLOC_MMAP_THRESHOLD_": "65536x", "MALLOC_TRIM_THRESHOLD_": ""}, {}),
])
def test_malloc_thresholds_from_the_environment(environ, expected):
    from sysid_deep.optimizers import _malloc_thresholds_set

    assert _malloc_thresholds_set(environ) == expected
