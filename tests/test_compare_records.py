"""compare on several records: each predicted on its own, FIT pooled, NRMSE per record."""

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.metrics import fit_percent, nrmse_fit


def _records():
    rng = np.random.default_rng(3)
    # two records at different levels: a window across their join would see the jump
    a = sd.IdData(rng.random((25, 2)), rng.random((25, 1)), Ts=0.1)
    b = sd.IdData(5.0 + rng.random((15, 2)), rng.random((15, 1)), Ts=0.1)
    return a, b


def test_compare_scores_each_record_on_its_own_and_pools_the_errors():
    a, b = _records()
    naive = sd.identify(a, method="naive")
    res = sd.compare(sd.merge(a, b), naive, horizons=[1, 3])
    # the naive predictor's p-step prediction of y[t] is y[t - p]: scored from t0 = 3 in each record
    for k, p in enumerate([1, 3]):
        err = np.concatenate([r.Y[3:] - r.Y[3 - p:r.N - p] for r in (a, b)])
        assert res.fit["naive"][k] == pytest.approx(100 * (1 - np.sqrt(np.mean(err ** 2))), abs=1e-12)
    assert res.t0 == 3 and res.n_scored == (25 - 3) + (15 - 3)
    # laid end to end, the jump at the join is scored as an error of the prediction
    joined = sd.compare(sd.merge(a, b).joined(), naive, horizons=[1, 3])
    assert joined.n_scored == 40 - 3 and np.all(joined.fit["naive"] < res.fit["naive"] - 1.0)


def test_compare_on_one_record_merged_is_compare_on_the_record():
    a, _ = _records()
    naive = sd.identify(a, method="naive")
    one = sd.compare(sd.merge(a), naive, horizons=range(1, 4)).fit["naive"]
    np.testing.assert_array_equal(one, sd.compare(a, naive, horizons=range(1, 4)).fit["naive"])


def test_compare_skips_a_record_too_short_and_refuses_when_all_are():
    a, b = _records()
    naive = sd.identify(a, method="naive")
    short = b[:3]
    with pytest.warns(sd.DataWarning, match=r"data\[1\] \(N=3\) too short to score horizons up to 3.*not scored"):
        res = sd.compare(sd.merge(a, short), naive, horizons=[3])
    assert res.n_scored == 22
    assert str(res).splitlines()[-1] == "scored on data[0] t = 3..24, data[1] too short, not scored (22 steps)"
    assert res.nrmse["naive"].shape == (2, 1, 2) and np.all(np.isnan(res.nrmse["naive"][1]))
    assert res.fit["naive"][0] == pytest.approx(fit_percent(a.Y[3:], a.Y[:-3]), abs=1e-12)
    with pytest.raises(sd.DataError, match=r"every record of data \(N=\[3, 3\]\) is too short to score horizons up to 3"):
        sd.compare(sd.merge(short, short), naive, horizons=[3])
    # the NaN row is null in JSON (json.dump would write NaN, which is not JSON)
    import json

    out = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert out["nrmse_fit"]["naive"][1] == [[None, None]] and out["lengths"] == [25, 3]
    assert out["nrmse_fit"]["naive"][0] == res.nrmse["naive"][0].tolist()


def test_compare_gives_one_nrmse_per_record_each_normalised_by_its_own_spread():
    # b sits 5 above a: around the pooled mean that level difference would count as
    # explained spread and inflate a pooled NRMSE fit (83.6 against about -50 and -46)
    a, b = _records()
    naive = sd.identify(a, method="naive")
    res = sd.compare(sd.merge(a, b), naive, horizons=[1, 3])
    nrmse = res.nrmse["naive"]
    assert nrmse.shape == (2, 2, 2)  # (Ne, len(horizons), ny)
    for i, r in enumerate((a, b)):
        for k, p in enumerate([1, 3]):
            y, yhat = r.Y[3:], r.Y[3 - p:r.N - p]
            hand = 100 * (1 - np.linalg.norm(y - yhat, axis=0) / np.linalg.norm(y - y.mean(axis=0), axis=0))
            np.testing.assert_allclose(nrmse[i, k], hand, rtol=0, atol=1e-10)
        # each record's row is compare on that record alone, from the same t0
        np.testing.assert_allclose(nrmse[i], sd.compare(r, naive, horizons=[1, 3]).nrmse["naive"], atol=1e-12)
    assert np.all(nrmse < 0)  # the naive predictor of white noise explains nothing in either record
    pooled = nrmse_fit(np.concatenate([r.Y[2:] for r in (a, b)]), np.concatenate([r.Y[1:-1] for r in (a, b)]))
    assert np.all(pooled > 50)  # what a pooled normalisation would have reported at p = 1
    assert res.to_dict()["nrmse_fit"]["naive"] == nrmse.tolist() and res.to_dict()["lengths"] == [25, 15]


def test_compare_prints_the_scored_range_of_every_record():
    a, b = _records()
    naive = sd.identify(a, method="naive")
    res = sd.compare(sd.merge(a, b), naive, horizons=[1, 3])
    assert str(res).splitlines()[-1] == "scored on data[0] t = 3..24, data[1] t = 3..14 (34 steps)"
    assert str(sd.compare(a, naive, horizons=[1, 3])).splitlines()[-1] == "scored on t = 3..24 (22 steps)"


def test_compare_joins_the_records_only_to_score_a_state(monkeypatch):
    a, b = _records()
    naive = sd.identify(a, method="naive")

    def no_join(self):
        raise AssertionError("compare joined the records without a state to score")

    monkeypatch.setattr(sd.MultiExperiment, "joined", no_join)
    assert sd.compare(sd.merge(a, b), naive, horizons=[1]).n_scored == 24 + 14


def test_simulate_of_several_records_says_to_pass_one():
    a, b = _records()
    naive = sd.identify(a, method="naive")
    with pytest.raises(TypeError, match=r"u must be the inputs \(M, nu\) or a number of steps, got "
                                        r"MultiExperiment; pass one record \(data.getexp\(k\)\)"):
        sd.simulate(naive, sd.merge(a, b))
    with pytest.raises(TypeError, match=r"got IdData; simulate\(rec.u\[n:\], rec\[:n\]\)"):
        naive.simulate(a)


# -- score: scikit-learn's convention, the FIT compare prints --------------------------

@pytest.mark.filterwarnings("ignore:the estimated A was unstable:RuntimeWarning")
def test_every_model_scores_the_fit_compare_prints(small_deep, bar_data):
    train, val = bar_data
    for model in (small_deep, sd.identify(train, "n4sid", order=3), sd.identify(train, "naive")):
        name = sd.api.model_label(model)
        for p in (0, 1, 4):
            assert model.score(val, p) == sd.compare(val, model, horizons=[p]).fit[name][0]
        assert model.score(val) == model.score(val, horizon=1)  # the default: one step
    naive = sd.identify(train, "naive")
    p = 3
    by_hand = 100 * (1 - np.sqrt(np.mean((val.Y[p:] - val.Y[:-p]) ** 2)))
    assert naive.score(val, p) == pytest.approx(by_hand, abs=1e-12)
    assert naive.score(val, 0) == 100.0  # higher is better: the frame itself is perfect


def test_score_pools_several_records_as_compare_does():
    a, b = _records()
    naive = sd.identify(a, method="naive")
    both = sd.merge(a, b)
    assert naive.score(both, 2) == sd.compare(both, naive, horizons=[2]).fit["naive"][0]
    with pytest.warns(sd.DataWarning, match=r"data\[1\] \(N=2\) too short to score horizons up to 2"):
        assert naive.score(sd.merge(a, b[:2]), 2) == naive.score(a, 2)


@pytest.mark.parametrize("horizon, error, match", [
    (-1, sd.DataError, "horizon must be"), (1.5, TypeError, "horizon must be"), (None, TypeError, "horizon must be"),
])
def test_score_refuses_a_bad_horizon_by_name(horizon, error, match):
    a, _ = _records()
    with pytest.raises(error, match=match):
        sd.identify(a, "naive").score(a, horizon)


def test_score_before_fit_and_on_too_short_data():
    a, _ = _records()
    with pytest.raises(sd.NotFittedError):
        sd.N4SID().score(a)
    with pytest.raises(sd.DataError, match=r"data has N=3 samples, too short to score horizons up to 3"):
        sd.identify(a, "naive").score(a[:3], 3)


# -- to_dict: valid JSON ---------------------------------------------------------------

@pytest.mark.filterwarnings("ignore:the estimated A was unstable:RuntimeWarning")
def test_to_dict_is_json_when_a_constant_output_makes_the_nrmse_fit_infinite():
    import json

    a, b = _records()
    lin = sd.identify(a, "n4sid", order=1, output_disturbance=None)
    # the second output does not move on the validation record: its NRMSE normalisation is zero
    y = b.y.copy()
    y[:, 1] = 5.0
    flat = sd.IdData(y, b.u, Ts=0.1)
    with pytest.warns(sd.DataWarning, match=r"data\[1\] \(N=2\)"):
        res = sd.compare(sd.merge(flat, b[:2]), lin, sd.identify(a, "naive"), horizons=[0, 1])
    assert np.all(res.nrmse["n4sid"][0, :, 1] == -np.inf) and np.all(np.isnan(res.nrmse["n4sid"][1]))
    out = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    # not finite -> null, everywhere; the finite numbers as they are
    assert out["nrmse_fit"]["n4sid"][0] == [[res.nrmse["n4sid"][0, k, 0], None] for k in range(2)]
    assert out["nrmse_fit"]["n4sid"][1] == [[None, None]] * 2
    assert out["nrmse_fit"]["naive"][0][1] == [res.nrmse["naive"][0, 1, 0], 100.0]  # constant, and predicted so
    assert out["fit_percent"] == {k: v.tolist() for k, v in res.fit.items()}
    np.testing.assert_array_equal(np.asarray(out["nrmse_fit"]["n4sid"], dtype=float)[0, :, 1], [np.nan, np.nan])


def test_to_dict_is_json_for_every_field_that_can_be_nan():
    # made by hand: the convention holds in every field (a state read back as NaN, a peak
    # ratio of black frames)
    import json

    res = sd.CompareResult([1, 2], {"m": np.array([50.0, np.nan])}, None, 2, 10,
                           state_error={"m": {"rms": np.array([np.inf, 1.0]), "median": np.array([np.nan, 0.5])}},
                           peak_ratio={"m": np.array([np.nan, 0.9])}, state_unit="deg")
    out = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert out["fit_percent"] == {"m": [50.0, None]} and out["peak_ratio"] == {"m": [None, 0.9]}
    assert out["state_error"] == {"m": {"rms": [None, 1.0], "median": [None, 0.5]}}


@pytest.mark.filterwarnings("ignore:the estimated A was unstable:RuntimeWarning")
@pytest.mark.parametrize("n_records", [1, 2])
def test_compare_holds_one_horizon_of_predictions_at_a_time(n_records):
    # it held every horizon's predicted record at once: nine copies of the record for
    # horizons 0..8 (1.9 GB above a 62 MB record of 3000 frames, with three models)
    import weakref

    a, b = _records()
    data = sd.merge(a, b) if n_records == 2 else a
    model = sd.identify(a, "n4sid", 1)
    alive, most = [], [0]
    predict_horizons = model._predict_horizons

    def watched(*args):
        for P in predict_horizons(*args):
            alive.append(weakref.ref(P if P.base is None else P.base))  # the memory, not a view of it
            most[0] = max(most[0], sum(r() is not None for r in alive))
            yield P

    expected = sd.compare(data, model, horizons=range(6))
    model._predict_horizons = watched
    got = sd.compare(data, model, horizons=range(6))
    # the horizon being scored and the one just made, of every record
    assert most[0] <= 2 * n_records
    assert np.array_equal(got.fit["n4sid"], expected.fit["n4sid"])
    assert np.array_equal(got.nrmse["n4sid"], expected.nrmse["n4sid"])
    assert got.nrmse["n4sid"].shape == ((2, 6, 2) if n_records == 2 else (6, 2))
