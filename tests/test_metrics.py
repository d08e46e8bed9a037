import numpy as np
import pytest

from sysid_deep import DataError, fit_percent, log_mse, nrmse_fit


def test_fit_percent_by_hand():
    y = np.array([[0.0, 1.0], [1.0, 0.0]])
    yhat = np.array([[0.0, 0.5], [1.0, 0.5]])
    # errors 0, .5, 0, -.5: mean square 0.125
    assert fit_percent(y, yhat) == pytest.approx(100 * (1 - np.sqrt(0.125)))
    assert fit_percent(y, y) == 100.0
    # frames are flattened: same value in (N, H, W) form
    assert fit_percent(y.reshape(2, 1, 2), yhat.reshape(2, 1, 2)) == pytest.approx(fit_percent(y, yhat))


def test_nrmse_by_hand():
    y = np.array([[1.0, 2.0], [3.0, 2.0], [5.0, 2.0]])
    yhat = np.array([[1.0, 2.0], [4.0, 2.0], [5.0, 2.0]])
    fit = nrmse_fit(y, yhat)
    assert fit[0] == pytest.approx(100 * (1 - 1 / np.sqrt(8)))
    assert fit[1] == 100.0  # a constant channel predicted exactly
    assert nrmse_fit(y, yhat + 1)[1] == -np.inf


def test_log_mse_by_hand():
    y = np.zeros((2, 2))
    e = np.array([[1.0, 1.0], [1.0, 1.0]])
    assert log_mse(y, e) == pytest.approx(np.log(0.5))


@pytest.mark.parametrize("f", [fit_percent, nrmse_fit, log_mse])
def test_metric_errors(f):
    with pytest.raises(DataError, match="same shape"):
        f(np.zeros((3, 2)), np.zeros((3, 1)))
    with pytest.raises(DataError, match="finite"):
        f(np.zeros((2, 1)), np.array([[np.nan], [0.0]]))
