"""compare on several records: each predicted on its own, the scored steps pooled."""

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.metrics import fit_percent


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
    res = sd.compare(sd.merge(a, short), naive, horizons=[3])
    assert res.n_scored == 22
    assert res.fit["naive"][0] == pytest.approx(fit_percent(a.Y[3:], a.Y[:-3]), abs=1e-12)
    with pytest.raises(sd.DataError, match=r"every record of data \(N=\[3, 3\]\) is too short to score horizons up to 3"):
        sd.compare(sd.merge(short, short), naive, horizons=[3])
