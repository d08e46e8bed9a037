"""The naive predictor of the paper: the prediction p steps ahead is the frame p steps back."""

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ..base import DynamicModel
from ..checks import check_horizon

__all__ = ["NaivePredictor"]


class NaivePredictor(DynamicModel):
    """Constant prediction ``yhat(t | t - p) = y(t - p)`` (the paper's "const. pred.").

    It learns nothing; ``fit`` only records the data's shapes so the model checks
    later data like any other. Its FIT_0 is 100 % by construction. It has no
    ``output_disturbance`` setting: its reconstruction is the frame itself, so the
    residual that correction reads, and the correction, are zero (its
    ``disturbance_coef_`` is None).

    Parameters
    ----------
    shrinkage : {None, "mean"}, default None
        ``"mean"``: each ``p``-step prediction moved part of the way to the mean
        training frame by a least-squares weight in [0, 1] fitted on the training
        record (``shrinkage_coef_``; the mechanism, the same for every model, is in
        the Notes of :class:`~sysid_deep.base.DynamicModel`).

    Attributes
    ----------
    n_initial_ : int
        1: a prediction needs the frame it repeats. The other fitted attributes are
        those of :class:`~sysid_deep.base.DynamicModel`.
    shrinkage_coef_, shrinkage_target_ : ndarray or None
        ``a_1 .. a_10`` and the mean training frame of ``shrinkage="mean"``; None
        without it.
    """

    method_name = "naive"
    # constant frames are predicted exactly; there is nothing to refuse
    _requires_varying_outputs = False

    def __init__(self, shrinkage=None):
        self.shrinkage = shrinkage

    _supports_records = True

    def _fit_features(self, X, U, X_val, U_val, residual, residual_val, lengths=None, lengths_val=None):
        self.n_initial_ = 1

    def first_defined(self, horizon):
        """First time index at which the ``horizon``-step prediction is defined.

        Parameters
        ----------
        horizon : int
            The prediction horizon ``p``.

        Returns
        -------
        int
            ``p``: the first frame ``p`` steps back is frame 0.

        Raises
        ------
        NotFittedError
            The model is not fitted.
        TypeError, DataError
            ``horizon`` is not an int, or is negative.
        """
        check_is_fitted(self)
        return check_horizon(horizon)

    def _predict_features(self, X, U, horizon, start=None):
        out = np.full_like(X, np.nan)
        out[horizon:] = X[: X.shape[0] - horizon]
        return out

    def _simulate_features(self, X0, U0, U, M):
        return np.repeat(X0[-1:], M, axis=0)
