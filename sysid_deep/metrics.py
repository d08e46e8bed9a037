"""Prediction-quality metrics: the paper's FIT_p, MATLAB's NRMSE fit, and V_P / V_R.

All functions take time-first arrays ``(N, ...)``; rows containing NaN in the
prediction (time steps where a predictor is not defined) are rejected, so callers
choose the time indices explicitly and every model is scored on the same ones.
"""

import numpy as np

from .checks import check_real_array
from .exceptions import DataError

__all__ = ["fit_percent", "nrmse_fit", "log_mse"]


def _pair(y, yhat):
    y = check_real_array(y, "y")
    yhat = check_real_array(yhat, "yhat")
    if y.shape != yhat.shape:
        raise DataError(f"y and yhat must have the same shape, got {y.shape} and {yhat.shape}")
    if y.ndim == 0 or y.shape[0] == 0:
        raise DataError(f"y must hold at least one time step, got shape {y.shape}")
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(yhat))):
        raise DataError("y and yhat must be finite; select the time steps where predictions are defined")
    return y.reshape(y.shape[0], -1), yhat.reshape(yhat.shape[0], -1)


def fit_percent(y, yhat):
    """The paper's fit, ``FIT = 1 - sqrt(1/(N M) sum_t ||y_t - yhat_t||^2)``, in percent.

    Parameters
    ----------
    y, yhat : array_like, shape (N, ...)
        Measured and predicted outputs (frames are flattened to ``M`` pixels).

    Returns
    -------
    float
        ``100 * FIT``. With gray values in [0, 1] it is 100 for a perfect
        prediction and 0 for an RMS error of one full gray scale.

    Raises
    ------
    TypeError
        ``y`` or ``yhat`` is not a numeric array of real values.
    DataError
        ``y`` and ``yhat`` differ in shape, hold no time step, or are not finite
        (select the time steps where the predictions are defined).
    """
    y, yhat = _pair(y, yhat)
    return float(100.0 * (1.0 - np.sqrt(np.mean((y - yhat) ** 2))))


def nrmse_fit(y, yhat):
    """MATLAB's ``compare`` fit per output, ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``.

    Parameters
    ----------
    y, yhat : array_like, shape (N, ...)
        Measured and predicted outputs (frames are flattened to pixels).

    Returns
    -------
    ndarray, shape (ny,)
        Fit in percent for each output channel; ``-inf`` where a channel is constant
        and not predicted exactly (its normalisation is zero), 100 where it is.

    Raises
    ------
    TypeError
        ``y`` or ``yhat`` is not a numeric array of real values.
    DataError
        ``y`` and ``yhat`` differ in shape, hold no time step, or are not finite
        (select the time steps where the predictions are defined).
    """
    y, yhat = _pair(y, yhat)
    num = np.linalg.norm(y - yhat, axis=0)
    den = np.linalg.norm(y - y.mean(axis=0), axis=0)
    # a constant channel's mean is not always exactly its value in floating point; a
    # rounding-sized normalisation would turn "-inf" into an arbitrary huge number
    den[np.ptp(y, axis=0) == 0] = 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        fit = 100.0 * (1.0 - num / den)
    fit[(den == 0) & (num == 0)] = 100.0
    fit[(den == 0) & (num > 0)] = -np.inf
    return fit


def log_mse(y, yhat):
    """The paper's cost ``V = log(1/(2 N M) sum_t ||y_t - yhat_t||^2)``.

    Used for both V_P (``yhat`` the one-step predictions) and V_R (``yhat`` the
    reconstructions).

    Parameters
    ----------
    y, yhat : array_like, shape (N, ...)
        Measured and predicted outputs (frames are flattened to ``M`` pixels).

    Returns
    -------
    float
        The cost in nats; ``-inf`` for an exact prediction.

    Raises
    ------
    TypeError
        ``y`` or ``yhat`` is not a numeric array of real values.
    DataError
        ``y`` and ``yhat`` differ in shape, hold no time step, or are not finite
        (select the time steps where the predictions are defined).
    """
    y, yhat = _pair(y, yhat)
    return float(np.log(0.5 * np.mean((y - yhat) ** 2)))
