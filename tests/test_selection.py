import control
import numpy as np
import pytest

import sysid_deep as sd


@pytest.fixture(scope="module")
def records():
    rng = np.random.default_rng(4)
    G = control.ss([[0.8, 0.3, 0], [-0.3, 0.8, 0], [0, 0, 0.5]], [[1.0], [0.0], [1.0]], [[1.0, 0, 0.5]], [[0.0]], 1.0)
    out = []
    for _ in range(2):
        u = rng.standard_normal(600)
        y = control.forced_response(G, U=u).outputs + 0.01 * rng.standard_normal(600)
        out.append(sd.IdData(y, u))
    return out


def test_selects_the_true_order_and_refits(records):
    train, val = records
    sel = sd.select_order(train, val, "n4sid", range(1, 6), n_jobs=1, horizon=2)
    assert sel.best_order == 3 and sel.model.order_ == 3
    assert sel.fit[2] > sel.fit[0] + 5 and len(sel.fit) == 5
    # parsimony: with a huge tolerance the smallest order wins
    assert sd.select_order(train, val, "n4sid", range(1, 6), n_jobs=1, tol=1e9, refit=False).best_order == 1
    assert "<- chosen" in str(sel) and sel.to_dict()["best_order"] == 3


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"orders": []}, sd.DataError, "orders must hold"),
    ({"tol": -1}, ValueError, "tol must be >= 0 and finite, got -1"),
    ({"horizon": -1}, sd.DataError, "horizon must be >= 0"),
    ({"blocks": 3}, TypeError, "unknown option"),
    ({"method": "naive"}, TypeError, "takes no order"),
])
def test_bad_input(records, kwargs, exc, match):
    train, val = records
    kw = {"orders": range(1, 3), **kwargs}
    with pytest.raises(exc, match=match):
        sd.select_order(train, val, **kw)


def test_select_picks_the_true_order_on_a_grid_and_matches_compare(records):
    train, val = records
    sel = sd.select(train, val, "n4sid", {"order": range(1, 6)}, horizons=(1, 4), n_jobs=1)
    assert sel.best_params == {"order": 3} and sel.model.order_ == 3
    assert sel.fit.shape == (5, 2) and np.allclose(sel.score, sel.fit.mean(axis=1))
    # the workers' squared errors give exactly compare's FIT on the same steps
    best = sd.identify(train, "n4sid", order=3)
    for j, p in enumerate((1, 4)):
        P = best.predict(val, p)[sel.t0:]
        np.testing.assert_allclose(sel.fit[2, j], sd.fit_percent(val.Y[sel.t0:], P), rtol=0, atol=1e-10)
    assert "<- chosen" in str(sel) and sel.to_dict()["best_index"] == 2


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_select_searches_every_combination_of_a_deep_grid(bar_data):
    train, val = bar_data
    grid = {"latent_dim": [1, 2], "loss_horizon": [1, 3]}
    sel = sd.select(train, val, "joint", grid, horizons=(1, 4), n_jobs=1, refit=False, tol=1e9,
                    pca_components=8, hidden=(6,), narx_hidden=(4,), max_iter=5, random_state=0, verbose=0)
    assert sel.candidates == [{"latent_dim": 1, "loss_horizon": 1}, {"latent_dim": 1, "loss_horizon": 3},
                              {"latent_dim": 2, "loss_horizon": 1}, {"latent_dim": 2, "loss_horizon": 3}]
    # with an unbounded tolerance the simplest (first) candidate is chosen
    assert sel.best_index == 0 and sel.model is None and np.all(np.isfinite(sel.fit))


@pytest.mark.filterwarnings("ignore::sysid_deep.ConvergenceWarning")
def test_deep_candidates_train_with_the_fit_validation_record_as_identify_would(bar_data):
    train, val = bar_data
    kw = dict(pca_components=8, hidden=(6,), narx_hidden=(4,), max_iter=40, n_restarts=2, patience=3,
              random_state=0, verbose=0)
    sel = sd.select_order(train, val, "joint", [1, 2], n_jobs=1, tol=1e9, fit_validation_data=val, **kw)
    # each candidate is the model identify trains with validation_data (early stopping, restarts)
    for j, n in enumerate([1, 2]):
        direct = sd.identify(train, "joint", order=n, validation_data=val, **kw)
        P = direct.predict(val, 1).reshape(val.N, -1)[sel.t0:]
        assert sel.fit[j] == pytest.approx(sd.fit_percent(val.Y[sel.t0:], P), abs=1e-10)
        if n == sel.best_order:  # and so is the refit
            assert np.array_equal(sel.model.params_, direct.params_)
    assert np.isfinite(sel.model.training_result_.validation_cost)
    # without it the candidates are fitted on the training record alone
    plain = sd.select_order(train, val, "joint", [1], n_jobs=1, **kw)
    assert np.isnan(plain.model.training_result_.validation_cost)
    with pytest.raises(TypeError, match=r"fit_validation_data must be a sysid_deep.IdData \(or several.*got ndarray"):
        sd.select_order(train, val, "joint", [1], fit_validation_data=val.Y, **kw)


def test_select_trains_on_several_records_and_scores_on_one():
    rng = np.random.default_rng(3)
    A, B, C = np.array([[0.7, 0.3], [-0.3, 0.7]]), np.array([[1.0], [0.5]]), np.array([[1.0, 0.0]])

    def record(N):
        u, x, y = rng.standard_normal((N, 1)), np.zeros(2), np.empty((N, 1))
        for t in range(N):
            y[t] = C @ x + 0.01 * rng.standard_normal(1)
            x = A @ x + B @ u[t]
        return sd.IdData(y, u)

    train, val = [record(150), record(120)], record(200)
    sel = sd.select_order(train, val, "n4sid", range(1, 5), n_jobs=1)
    assert sel.best_order == 2  # the true order (two states), as on one record
    # the refit trains on the records as identify does
    assert np.array_equal(sel.model.A_, sd.identify(train, "n4sid", order=2).A_)
    with pytest.raises(TypeError, match=r"validation_data must be a sysid_deep.IdData \(the one record.*getexp"):
        sd.select_order(val, train, "n4sid", [1, 2])


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"grid": {}}, TypeError, "grid must be a non-empty dict"),
    ({"grid": {"order": []}}, sd.DataError, r"grid\['order'\] must hold"),
    ({"grid": {"order": 3}}, TypeError, r"grid\['order'\] must be a list"),
    ({"grid": {"order": [1]}, "horizons": ()}, sd.DataError, "horizons must hold"),
    ({"grid": {"order": [1]}, "order": 2}, TypeError, "given both in grid and as an option"),
    ({"grid": {"blocks": [1]}}, TypeError, "unknown option"),
])
def test_select_bad_input(records, kwargs, exc, match):
    train, val = records
    with pytest.raises(exc, match=match):
        sd.select(train, val, "n4sid", **kwargs)


@pytest.mark.parametrize("score, tol, expected", [([90.0, 91.0, 91.05], 0.1, 1), ([91.0, 91.05], 0.1, 0),
                                                  ([91.0, 91.05], 0.0, 1), ([92.0, 91.0, 93.0], 1.0, 0)])
def test_choose_takes_the_first_candidate_within_tol_of_the_best(score, tol, expected):
    from sysid_deep.selection import choose

    assert choose(score, tol) == expected


def test_choose_passes_over_candidates_without_a_score_and_checks_its_arguments():
    # a diverged candidate scores NaN (its FIT is undefined): it is never chosen, and it
    # does not hide the others (NaN compares false with every score)
    from sysid_deep.selection import choose

    assert choose([np.nan, 90.0, 91.0], 2.0) == 1
    assert choose([91.0, np.nan], 0.1) == 0
    for score, tol, exc, match in (([np.nan, np.nan], 0.1, sd.DataError, "no candidate has a finite score"),
                                   ([], 0.1, ValueError, "score must be a 1-D array of at least one"),
                                   ([[1.0, 2.0]], 0.1, ValueError, "score must be a 1-D array of at least one"),
                                   ([1.0], -1.0, ValueError, "tol must be >= 0 and finite, got -1"),
                                   ([1.0], np.nan, ValueError, "tol must be >= 0 and finite, got nan"),
                                   ([1.0], "0.1", TypeError, "tol must be a real number, got str"),
                                   ([1.0], True, TypeError, "tol must be a real number, got bool")):
        with pytest.raises(exc, match=match):
            choose(score, tol)


@pytest.mark.parametrize("method, grid, options, n_val, match", [
    # the deep candidates' NARX lags come first: order 3 scores p = 8 from t = 10 on
    ("joint", {"order": [1, 3]}, {"max_iter": 1}, 10,
     r"validation_data has N=10 samples, too short to score the candidate order=3 at horizons up to 8: "
     r"8-step predictions with order=3 need at least 11"),
    ("n4sid", {"order": [1, 2]}, {"block_rows": 6}, 12,
     r"N=12 .* candidate order=1 .* with block_rows=6 need at least 14"),
    # the automatic block rows are at least ceil(order / ny) + 1 = 4 for one output
    ("n4sid", {"order": [3]}, {}, 10, r"automatic block_rows >= 4 with 1 output need at least 12"),
    ("naive", {"shrinkage": [None]}, {}, 8, r"candidate shrinkage=None .* one frame of history need at least 9"),
])
def test_select_refuses_a_too_short_validation_record_before_training(records, monkeypatch, method, grid,
                                                                      options, n_val, match):
    # it trained every candidate first and only then found the record too short
    import sysid_deep.selection as selection

    def no_training(*args, **kwargs):
        raise AssertionError("a candidate was trained")

    monkeypatch.setattr(selection, "_squared_errors", no_training)
    train, val = records
    if method == "joint":
        options = {**options, "verbose": 0}
    with pytest.raises(sd.DataError, match=match):
        sd.select(train, val[:n_val], method, grid, horizons=(1, 8), n_jobs=1, **options)


def test_select_still_scores_a_record_the_automatic_block_rows_fit(records):
    # the least automatic block rows decide: 120 training samples lower them from 20 to 14
    train, val = records
    sel = sd.select(train[:120], val[:18], "n4sid", {"order": [2]}, horizons=(1,), n_jobs=1, refit=False)
    assert np.isfinite(sel.fit).all() and sel.t0 < 18


@pytest.mark.parametrize("which, val, match", [
    ("validation_data", sd.IdData(np.ones((50, 2)), np.ones(50)),
     "validation_data has 2 outputs, the training data has 1 output: data of one system"),
    ("validation_data", sd.IdData(np.ones((50, 1)), np.ones((50, 2))),
     "validation_data has nu=2 inputs, the training data has nu=1 inputs"),
    ("fit_validation_data", sd.IdData(np.ones((50, 1)), np.ones(50), Ts=2.0),
     "fit_validation_data has sample time Ts=2 s, the training data has Ts=1 s"),
])
def test_select_refuses_data_of_another_system_before_training(records, monkeypatch, which, val, match):
    # each candidate trained and then failed on it
    import sysid_deep.selection as selection

    monkeypatch.setattr(selection, "_squared_errors", lambda *a, **k: pytest.fail("a candidate was trained"))
    train, good = records
    kwargs = {"validation_data": good, which: val}
    with pytest.raises(sd.DataError, match=match):
        sd.select(train, method="n4sid", grid={"order": [1]}, n_jobs=1, **kwargs)
