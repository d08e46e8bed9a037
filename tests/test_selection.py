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
    ({"tol": -1}, ValueError, "tol must be"),
    ({"horizon": -1}, sd.DataError, "horizon must be >= 0"),
    ({"blocks": 3}, TypeError, "unknown option"),
    ({"method": "naive"}, TypeError, "takes no order"),
])
def test_bad_input(records, kwargs, exc, match):
    train, val = records
    kw = {"orders": range(1, 3), **kwargs}
    with pytest.raises(exc, match=match):
        sd.select_order(train, val, **kw)
