"""The interface shared by every model: fit, predict (k steps ahead), simulate.

A model sees outputs through an *output map*: for image data (or any data with more
outputs than ``pca_components``) the outputs are reduced by :class:`PixelPCA`, fitted
on the training data only; otherwise the outputs are used as they are. Subclasses
implement three methods on those *features* (PCA scores or raw outputs):

``_fit_features(X, U, X_val, U_val, residual, residual_val)``
    learn from time-first arrays ``X`` ``(N, nx)`` and ``U`` ``(N, nu)`` or None
    (validation arrays None without validation data); ``residual`` is the PCA
    truncation residual of every sample (zeros without PCA), for models whose costs
    are in pixel space; a model with ``_supports_records = True`` also takes
    ``lengths=`` and ``lengths_val=``, given for several records (a
    :class:`~sysid_deep.data.MultiExperiment`): the records are end to end in the
    rows, and no window of the model may span two of them; a model whose
    ``_wants_outputs()`` is True also takes ``outputs=``, the training outputs as
    given (flattened frames in rows, records end to end), for an initialisation that
    needs the frames themselves rather than their PCA scores;
``_predict_features(X, U, horizon, start=None)``
    return ``(N, nx)`` predictions of ``X[t]`` from ``X[:t - horizon + 1]`` and
    ``U[:t]``, NaN in rows where the prediction is not defined; ``start`` is what
    ``_prediction_start(X, U)`` returned for the same record (None: compute it);
``_prediction_start(X, U)`` (optional)
    what every horizon's predictions of one record start from (a filtered state), so
    that it is computed once for the nine horizons of a ``compare``; None by default;
``_simulate_features(X0, U0, U, M)``
    free run of ``M`` steps over the future inputs ``U`` (None without inputs) from
    the initial samples ``X0``, ``U0`` (None when no history is given).

and the two ints ``n_initial_`` (samples of history needed before a prediction) and
``first_defined(horizon)``. A model with settings overrides ``_check_settings()``,
which :meth:`DynamicModel.fit` calls before any work. The base class does
validation, the output map, shapes and the conversion back to pixels, once for all
models, and the output disturbance model (``output_disturbance``): a correction of
the ``p``-step predictions by the residual of the frame measured at ``t - p``, fitted
after ``_fit_features`` and applied in :meth:`DynamicModel.predict`, and the shrinkage
(``shrinkage``) of those predictions towards the mean training frame, fitted after
it: the same for every model that has the settings.
"""

import copy
import numbers

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from .checks import check_choice, check_horizon, check_int, numbered_labels
from .data import (IdData, MultiExperiment, as_float_array, as_record, as_records, check_same_system,
                   record_list, transposed_hint)
from .exceptions import DataError, DataWarning, warn_external
from .metrics import fit_percent
from .preprocessing import PixelPCA, auto_pca

__all__ = ["DynamicModel"]

# a fitted PixelPCA's settings and scalars, saved beside its arrays (JSON)
_PCA_SCALARS = ("n_components", "svd_solver", "solver_", "n_passes_", "total_variance_")

#: the values of ``output_disturbance``
OUTPUT_DISTURBANCES = (None, "persistent")
#: horizons p = 1..DISTURBANCE_HORIZONS whose predictions output_disturbance corrects (its
#: coefficients fall to about 0 by p = 3-5 on the systems of docs/suite.md, to 0.2 by p = 6
#: on gym-pendulum)
DISTURBANCE_HORIZONS = 10
#: the values of ``shrinkage``
SHRINKAGES = (None, "mean")


class DynamicModel(BaseEstimator):
    """Base class of the identified models (scikit-learn estimator conventions).

    Settings are stored as given in ``__init__`` and validated in :meth:`fit`;
    learned attributes end in ``_``. Every fitted model has the attributes below;
    each model adds its own.

    Attributes
    ----------
    n_outputs_ : int
        Output channels of the training data (pixels for frames).
    n_inputs_ : int
        Inputs of the training data (0 for a time series).
    frame_shape_ : tuple of int or None
        ``(H, W)`` for image data.
    output_shape_ : tuple of int
        Shape of one output sample (``(H, W)`` or ``(ny,)``).
    Ts_ : float
        Sample time of the training data.
    y_names_, u_names_ : tuple of str or None
        Signal names of the training data.
    pca_ : PixelPCA or None
        The output map, fitted on the training data; None when the outputs are used
        as they are.
    n_initial_ : int
        Samples of history needed before a prediction.
    disturbance_coef_ : ndarray of shape (10,) or None
        ``c_1 .. c_10`` of ``output_disturbance="persistent"`` (models with the
        setting); None without it.
    shrinkage_coef_ : ndarray of shape (10,) or None
        ``a_1 .. a_10`` of ``shrinkage="mean"``, each in [0, 1]; None without it.
    shrinkage_target_ : ndarray of shape ``(n_outputs_,)`` or None
        The mean training output (frame) that ``shrinkage="mean"`` shrinks
        towards; None without it.

    Notes
    -----
    **The output disturbance model** (``output_disturbance="persistent"``, a setting
    of the deep models and N4SID). The ``p``-step prediction of ``y_t`` adds
    ``c_p r_{t-p}``, where ``r_s = y_s - yhat(s | s)`` is the frame measured at
    ``s`` minus the model's reconstruction of it (:meth:`predict` with horizon 0;
    the PCA residual included) and ``c_p`` is the least-squares coefficient of the
    model's ``p``-step prediction error on that residual over the training record:
    ``c_p = sum_t e_t . r_{t-p} / sum_t r_{t-p} . r_{t-p}``, ``p = 1..10``, up to
    the first that is not positive (zero from there on: the residual's memory has
    ended). Nothing is added to the reconstruction (``p = 0``), beyond ``p = 10``, or
    to :meth:`simulate`, which sees no frames; training is unchanged, the
    coefficients are fitted after it. It uses nothing measured after ``t - p``. The
    classical view: an output disturbance with its own predictor, as a Box-Jenkins
    model's noise model enters ``predict`` but not ``sim``. The naive predictor has
    no such setting: its reconstruction is the frame itself, so the residual, and
    the correction, are zero.

    **Shrinkage towards the mean frame** (``shrinkage="mean"``, a setting of the deep
    models, N4SID and the naive predictor). The ``p``-step prediction (with its
    output disturbance correction, if any) becomes ``(1 - a_p) yhat_p + a_p m``,
    where ``m`` is the mean training frame and ``a_p`` the least-squares weight of
    ``m - yhat_p`` in the ``p``-step error over the training record, constrained to
    [0, 1] (for a one-parameter quadratic that is the unconstrained weight clipped):
    ``a_p = clip(sum_t e_t . (m - yhat_t) / sum_t (m - yhat_t) . (m - yhat_t), 0, 1)``,
    ``p = 1..10``, and ``a_10`` beyond. Under a squared error the best guess of a frame
    the model cannot predict is the mean frame, so a model's sharp but uncertain
    long-horizon predictions gain from moving part of the way to it; the weights
    measure how far (0: not at all, 1: the mean frame itself). A weight outside
    [0, 1] would move the prediction away from the mean or past it, which is a
    correction of the model's sign, not a shrinkage. Fitted on the training records
    only (pooled over several), after the correction and after training, which
    neither sees it; nothing is applied to the reconstruction (``p = 0``) or to
    :meth:`simulate`. It uses nothing measured after ``t - p``.
    """

    # class attributes; None means "never reduce the outputs" and "no disturbance model"
    pca_components = None
    output_disturbance = None
    shrinkage = None
    #: settings whose default changed, with the value a model file saved without them was
    #: fitted with (``io.load`` gives it to such files: backward compatibility)
    _defaults_before = {}
    #: models that learn dynamics refuse outputs that never change (nothing to identify)
    _requires_varying_outputs = True
    #: models whose ``_fit_features`` takes ``lengths=`` and ``lengths_val=``: several
    #: records end to end in the rows, each a record of its own (MultiExperiment data);
    #: the others are refused such data
    _supports_records = False

    # -- what subclasses provide ------------------------------------------------------
    def _check_settings(self):
        """Validate the settings; :meth:`fit` calls it before any work (the PCA included).

        Raises TypeError or ValueError naming the setting and what it accepts. The
        base class checks the settings it reads itself, ``pca_components``,
        ``output_disturbance`` and ``shrinkage``; a subclass that overrides this method
        calls :meth:`_check_pca_components` and :meth:`_check_output_disturbance` (or
        ``super()._check_settings()``) too.
        """
        self._check_pca_components()
        self._check_output_disturbance()

    def _check_output_disturbance(self):
        """Check ``output_disturbance`` (None or ``"persistent"``) and ``shrinkage`` (None or ``"mean"``)."""
        check_choice(self.output_disturbance, "output_disturbance", OUTPUT_DISTURBANCES)
        check_choice(self.shrinkage, "shrinkage", SHRINKAGES)

    def _check_pca_components(self, allow_auto=True):
        """Check ``pca_components``: an int >= 1 or None, and ``"auto"`` where the model allows it."""
        n = self.pca_components
        if allow_auto and isinstance(n, str):
            if n != "auto":
                raise ValueError(f"pca_components must be an int >= 1, 'auto' or None, got {n!r}")
            return
        check_int(n, "pca_components", 1, allow_none=True)

    def _min_record_length(self):
        """The fewest samples a record of the training data may have, and why.

        Returns
        -------
        need : int
            A record of fewer samples is refused by :meth:`fit` (the base class
            needs two: one step of dynamics).
        why : str
            The settings that ask for it, for messages.
        """
        return 2, "one step of dynamics"

    def _min_scored_length(self, horizon, n_channels=None, least=False):
        """The fewest samples a record needs for a ``horizon``-step prediction to be scored.

        ``first_defined(horizon) + 1`` of the model :meth:`fit` would make, known from
        the settings before any data (a learning loop checks its validation records
        with it up front, :func:`~sysid_deep.select` its validation record).

        Parameters
        ----------
        horizon : int
            The prediction horizon ``p >= 1``.
        n_channels : int, optional
            Channels of the outputs (pixels of a frame), where the limit depends on
            them; None: the largest any outputs could ask for.
        least : bool, default False
            Where the training data can lower the limit, the least it can be instead
            of the most (what a record may be refused by before any training).

        Returns
        -------
        need : int
            ``p + 1`` in the base class (one frame of history).
        why : str
            The settings that ask for it beside the horizon, for messages.
        """
        return horizon + 1, "one frame of history"

    def _fit_features(self, X, U, X_val, U_val, residual, residual_val):  # pragma: no cover - abstract
        raise NotImplementedError

    def _wants_outputs(self):
        """Whether ``_fit_features`` takes the training outputs themselves (``outputs=``)."""
        return False

    def _predict_features(self, X, U, horizon, start=None):  # pragma: no cover - abstract
        raise NotImplementedError

    def _prediction_start(self, X, U):
        """What every horizon's predictions of the record ``X``, ``U`` start from; None: nothing shared."""
        return None

    def _simulate_features(self, X0, U0, U, M):  # pragma: no cover - abstract
        raise NotImplementedError

    def first_defined(self, horizon):
        """First time index at which the ``horizon``-step prediction is defined.

        Parameters
        ----------
        horizon : int
            The prediction horizon ``p`` (``0`` for the filtered outputs).

        Returns
        -------
        int
            The first row of :meth:`predict` ``(data, horizon)`` that is not NaN.

        Raises
        ------
        NotFittedError
            The model is not fitted.
        TypeError, DataError
            ``horizon`` is not an int, or is negative.
        """
        check_is_fitted(self)
        horizon = check_horizon(horizon)
        return horizon + max(self.n_initial_ - 1, 0) if horizon > 0 else 0

    # -- the shared mechanism ---------------------------------------------------------
    def fit(self, data, validation_data=None):
        """Identify the model from training data.

        Parameters
        ----------
        data : IdData, MultiExperiment or sequence of IdData
            Training data: one record, or several records of the system
            (:func:`~sysid_deep.merge`, or a list), trained on without joining them:
            no prediction window spans two records.
        validation_data : IdData, MultiExperiment or sequence of IdData, optional
            Used by models that stop early or choose among restarts; never for fitting.

        Returns
        -------
        self
            The fitted model.

        Raises
        ------
        TypeError, ValueError
            A setting has the wrong type or is out of range (the message names it and
            what it accepts); checked before any work.
        TypeError
            ``data`` or ``validation_data`` is not an :class:`~sysid_deep.IdData`
            (or several), or holds several records for a model that trains on one.
        DataError
            The outputs never change, records disagree (the message names
            ``data[k]``), or ``validation_data`` does not match ``data`` (outputs,
            frame shape, inputs).
        """
        # settings first: a typo such as pca_components="Auto" must not cost a PCA
        self._check_settings()
        data = self._check_records(data, "data")
        multi = isinstance(data, MultiExperiment)
        records = data.experiments if multi else [data]
        for where, rec in _named_records(data, "data"):
            if rec.N < 2:
                raise DataError(f"{where} has N={rec.N} sample, too short to identify dynamics from")
        whole = data.joined() if multi else data
        # within each record: constant records at different levels vary only across the joins
        if self._requires_varying_outputs and not any(np.any(np.ptp(rec.y_stored, axis=0)) for rec in records):
            what = ("identically zero" if not np.any(whole.y_stored)
                    else "constant over time (every sample is the same)")
            where = "every record of data" if multi else "data"
            raise DataError(f"the outputs y of {where} are {what}: there is nothing to identify")
        self.n_outputs_ = whole.ny
        self.n_inputs_ = whole.nu
        self.frame_shape_ = whole.frame_shape
        self.output_shape_ = tuple(whole.y_stored.shape[1:])
        self.Ts_ = whole.Ts
        self.y_names_ = whole.y_names
        self.u_names_ = whole.u_names
        val_whole = lengths_val = None
        if validation_data is not None:
            validation_data = self._check_records(validation_data, "validation_data")
            val_multi = isinstance(validation_data, MultiExperiment)
            val_records = validation_data.experiments if val_multi else [validation_data]
            for where, rec in _named_records(validation_data, "validation_data"):
                self._check_compatible(rec, where)
            if any(_same_record(a, b) for a in records for b in val_records):
                warn_external(
                    "validation_data is the training data: early stopping and the choice among restarts "
                    "then follow the training cost; validate on an independent record (another seed "
                    "of the simulator, or another part of the recording)", DataWarning,
                )
            val_whole = validation_data.joined() if val_multi else validation_data
            lengths_val = validation_data.lengths if val_multi else None
        n_pca = self.pca_components
        # the PCA of every training frame (it does not depend on their order)
        if n_pca == "auto":  # checked above: frames only
            self.pca_ = auto_pca(whole, lengths=data.lengths if multi else None) \
                if whole.frame_shape is not None else None
        elif n_pca is not None and whole.ny > n_pca:
            self.pca_ = PixelPCA(n_pca).fit(whole)
        else:
            self.pca_ = None
        X, r = self._to_features(whole), self._residual(whole)
        Xv = Uv = rv = None
        if val_whole is not None:
            Xv, Uv, rv = self._to_features(val_whole), val_whole.u, self._residual(val_whole)
        if self._wants_outputs() and whole.frame_shape is None:
            raise DataError(f"pretraining={self.pretraining!r} embeds frames by their overlaps, and data are "
                            f"signals (ny={whole.ny}): use pretraining='slow' or 'pca'")
        extra = {"outputs": whole.Y} if self._wants_outputs() else {}
        if multi or lengths_val is not None:
            # records end to end in the rows, with their lengths: the model keeps its
            # windows within them
            self._fit_features(X, whole.u, Xv, Uv, r, rv, lengths=data.lengths if multi else None,
                               lengths_val=lengths_val, **extra)
        else:
            self._fit_features(X, data.u, Xv, Uv, r, rv, **extra)
        try:
            self._fit_corrections(data)
        except BaseException:
            # a model whose corrections could not be fitted is not fitted (NotFittedError
            # after), rather than one that predicts with a setting silently off
            for name in [k for k in vars(self) if k.endswith("_") and not k.startswith("_")]:
                delattr(self, name)
            raise
        return self

    def _fit_corrections(self, data):
        """Fit what ``predict`` adds after the model: the disturbance coefficients, then the shrinkage weights.

        ``data``: the training data (an IdData or a MultiExperiment). Each is fitted
        on the predictions of the stages before it (the coefficients on the model's
        own, the weights on the corrected ones), so a refit starts from neither.
        """
        self.disturbance_coef_ = self.shrinkage_coef_ = self.shrinkage_target_ = None
        if self.output_disturbance == "persistent":
            self.disturbance_coef_ = self._disturbance_coefficients(data)
        if self.shrinkage == "mean":
            self.shrinkage_coef_, self.shrinkage_target_ = self._shrinkage_weights(data)

    def _check_records(self, data, name):
        """One IdData or a MultiExperiment of several, refused for a model that trains on one."""
        data = as_records(data, name)
        if isinstance(data, MultiExperiment) and not self._supports_records:
            raise TypeError(
                f"{type(self).__name__} trains on one record; {name} holds Ne={data.Ne} records "
                "(train on one of them, data.getexp(k))"
            )
        return data

    def _disturbance_coefficients(self, data):
        """``c_p``, p = 1..DISTURBANCE_HORIZONS: least squares of the p-step error on the residual p before.

        ``data``: an IdData, or a MultiExperiment whose records' sums are pooled (each
        record predicted on its own, in one pass over the horizons); zero from the first
        ``p`` whose coefficient is not positive on (see the class Notes).
        """
        num, den = np.zeros(DISTURBANCE_HORIZONS), np.zeros(DISTURBANCE_HORIZONS)
        for data in record_list(data):
            Y = data.Y
            predictions = self._predictions(data, range(DISTURBANCE_HORIZONS + 1), corrected=False)
            r = Y - next(predictions).reshape(data.N, -1)
            for p, P in enumerate(predictions, start=1):
                t0 = self.first_defined(p)
                if t0 >= data.N:  # a record too short for this horizon: nothing to fit on
                    break
                e, rr = Y[t0:] - P.reshape(data.N, -1)[t0:], r[t0 - p:data.N - p]
                num[p - 1] += float(np.sum(e * rr))
                den[p - 1] += float(np.sum(rr * rr))
        coef = np.zeros(DISTURBANCE_HORIZONS)
        for p in range(DISTURBANCE_HORIZONS):
            c = num[p] / den[p] if den[p] > 0 else 0.0
            if c <= 0:  # the residual's memory has ended: a negative fit there is the model's error, not it
                break
            coef[p] = c
        return coef

    def _shrinkage_weights(self, data):
        """``(a, m)``: the weights a_1..a_10 of the shrinkage to the mean training frame ``m`` (class Notes).

        ``data``: an IdData, or a MultiExperiment whose records' sums are pooled and
        whose frames are averaged together; fitted on the predictions with the
        correction (``disturbance_coef_`` set before).
        """
        records = record_list(data)
        target = sum(rec.Y.sum(axis=0) for rec in records) / sum(rec.N for rec in records)
        last = self.first_defined(DISTURBANCE_HORIZONS)
        if all(rec.N <= last for rec in records):
            # a weight of 0 (or one held from a shorter horizon) would be a guess, not a fit
            raise DataError(
                f"shrinkage='mean' fits a weight for each horizon 1..{DISTURBANCE_HORIZONS} on data, which needs "
                f"a record of more than {last} samples (the model's {DISTURBANCE_HORIZONS}-step prediction is "
                f"first defined at t={last}); data has N={list(data.lengths) if len(records) > 1 else data.N}"
            )
        num, den = np.zeros(DISTURBANCE_HORIZONS), np.zeros(DISTURBANCE_HORIZONS)
        for rec in records:
            Y = rec.Y
            for p, P in enumerate(self._predictions(rec, range(1, DISTURBANCE_HORIZONS + 1), shrunk=False), start=1):
                t0 = self.first_defined(p)
                if t0 >= rec.N:  # this record is too short for this horizon; another one fits it
                    break
                P = P.reshape(rec.N, -1)[t0:]
                d = target - P
                num[p - 1] += float(np.sum((Y[t0:] - P) * d))
                den[p - 1] += float(np.sum(d * d))
        weights = np.clip(np.divide(num, den, out=np.zeros_like(num), where=den > 0), 0.0, 1.0)
        return weights, target

    def predict(self, data, horizon=1):
        """Predictions ``horizon`` steps ahead, with the future inputs known.

        Parameters
        ----------
        data : IdData
            Measured outputs and inputs; compatible with the training data.
        horizon : int, default 1
            ``p`` in ``yhat[t] = yhat(t | t - p)``: the prediction of ``y[t]`` from the
            outputs up to ``t - p`` and the inputs up to ``t - 1``. ``0`` gives the
            model's filtered (reconstructed) outputs.

        Returns
        -------
        ndarray, shape ``data.y.shape``
            The predicted outputs (frames for image data); rows
            ``t < first_defined(horizon)`` are NaN. For a model with
            ``output_disturbance="persistent"`` the correction is included at horizons
            1 to 10, and with ``shrinkage="mean"`` the shrinkage at every horizon
            from 1; :meth:`without_disturbance` gives the model without either.

        Raises
        ------
        NotFittedError
            The model is not fitted.
        TypeError
            ``data`` is not an :class:`~sysid_deep.IdData` or ``horizon`` not an int.
        DataError
            ``data`` does not match the training data, is too short for ``horizon``,
            or ``horizon`` is negative.
        """
        check_is_fitted(self)
        horizon = check_horizon(horizon)
        data = self._check_prediction_data(data, [horizon])
        return next(self._predictions(data, [horizon]))

    def score(self, data, horizon=1):
        """FIT_p in percent of the ``horizon``-step predictions of ``data`` (higher is better).

        scikit-learn's ``score`` for this package's models: one number, higher is
        better, 100 for a perfect prediction. It is the paper's
        ``FIT_p = 1 - sqrt(1 / (N M) sum_t ||y_t - yhat(t | t - p)||^2)`` (an RMS error
        in the outputs' own units, so for frames with gray values in [0, 1] it is 0
        for an error of one full gray scale; :func:`~sysid_deep.fit_percent`), over
        the time steps from :meth:`first_defined` ``(horizon)`` on: the value
        :func:`~sysid_deep.compare` prints for this model and horizon alone,
        ``compare(data, model, horizons=[horizon]).fit[name][0]`` (a comparison of
        several horizons or models scores them all from their common first step). For signals MATLAB's per-output NRMSE fit
        is ``compare(...).nrmse``.

        Parameters
        ----------
        data : IdData, MultiExperiment or sequence of IdData
            Measured outputs and inputs, compatible with the training data. Several
            records are each predicted on their own and the FIT pooled over their
            scored steps, as :func:`~sysid_deep.compare` does.
        horizon : int, default 1
            ``p``: the prediction horizon (``0`` scores the reconstruction).

        Returns
        -------
        float
            The fit in percent.

        Raises
        ------
        NotFittedError
            The model is not fitted.
        TypeError, DataError
            ``horizon`` is not an int >= 0, ``data`` is not data of the model's system,
            or it is too short for ``horizon`` (every record of it).

        Warns
        -----
        DataWarning
            A record of several too short for ``horizon``: not scored.

        Examples
        --------
        >>> import sysid_deep as sd
        >>> from sysid_deep.experiments import pendulum
        >>> train, test = pendulum(n_frames=200, seed=0), pendulum(n_frames=100, seed=1)
        >>> naive = sd.identify(train, "naive")
        >>> naive.score(test, horizon=1) > naive.score(test, horizon=8)  # the frame moves on
        True
        """
        check_is_fitted(self)
        horizon = check_horizon(horizon)
        data = as_records(data)
        t0 = self.first_defined(horizon)
        scored = scored_records(data, t0, [horizon])
        Y = np.concatenate([rec.Y[t0:] for _, rec in scored])
        P = np.concatenate([next(self._predict_horizons(rec, [horizon], name)).reshape(rec.N, -1)[t0:]
                            for name, rec in scored])
        return fit_percent(Y, P)

    def without_disturbance(self):
        """The model without its output disturbance correction: the same fit, ``output_disturbance=None``.

        The correction is fitted after training and training does not see it, so the
        copy is the model that ``fit`` with ``output_disturbance=None`` would have
        given (bit for bit), without training again. The shrinkage towards the mean
        frame (``shrinkage="mean"``), fitted on the corrected predictions, goes with
        it (``shrinkage=None``): the copy gives the model's own predictions. Its :meth:`predict` gives the
        model's own predictions, and everything built on it follows: ``compare``,
        ``costs`` and ``plot.compare`` score them (pass both models to set the
        corrected and uncorrected predictions side by side), and it saves and loads as
        a model without the correction. A model without the correction (or without
        the setting, as the naive predictor) gives an equal copy.

        Returns
        -------
        DynamicModel
            A shallow copy with ``output_disturbance=None``, ``shrinkage=None`` and
            their coefficients None; it shares the fitted arrays with this model (read them, do not change
            them in place), which is left as it was.

        Raises
        ------
        NotFittedError
            The model is not fitted.

        See Also
        --------
        predict : Adds the correction at horizons 1 to 10 when the model has it.

        Examples
        --------
        >>> import sysid_deep as sd
        >>> from sysid_deep.experiments import pendulum
        >>> data = pendulum(n_frames=200, seed=0)
        >>> model = sd.identify(data, "n4sid", order=2)
        >>> res = sd.compare(data, model, model.without_disturbance(),
        ...                  names=["corrected", "plain"], horizons=[0, 1, 5])
        >>> bool(res.fit["corrected"][0] == res.fit["plain"][0])  # the reconstruction is not corrected
        True
        """
        check_is_fitted(self)
        plain = copy.copy(self)
        if self.output_disturbance is not None:  # the naive predictor has no such setting
            plain.output_disturbance = None
        if self.shrinkage is not None:
            plain.shrinkage = None
        plain.disturbance_coef_ = plain.shrinkage_coef_ = plain.shrinkage_target_ = None
        return plain

    def with_shrinkage(self, data):
        """The model with ``shrinkage="mean"``, its weights fitted on ``data``, without training again.

        Training does not see the weights (they are fitted after it, on the corrected
        predictions), so given the training data the copy is the model that ``fit``
        with ``shrinkage="mean"`` would have given, bit for bit. Given another record
        of the system (a validation record), the weights and the mean frame are that
        record's: a choice the setting itself does not offer (``fit`` fits them on the
        training data, as it fits the output disturbance coefficients).

        Parameters
        ----------
        data : IdData, MultiExperiment or sequence of IdData
            The record(s) the weights and the mean frame are fitted on; compatible with
            the training data.

        Returns
        -------
        DynamicModel
            A shallow copy with ``shrinkage="mean"``, ``shrinkage_coef_`` and
            ``shrinkage_target_``; it shares the fitted arrays with this model, which
            is left as it was.

        Raises
        ------
        NotFittedError
            The model is not fitted.
        TypeError, DataError
            ``data`` is not a record of the system the model was identified on, or
            no record of it is long enough to fit the weight of every horizon 1..10.

        See Also
        --------
        without_disturbance : The model's own predictions, without either correction.

        Examples
        --------
        >>> import sysid_deep as sd
        >>> from sysid_deep.experiments import pendulum
        >>> data = pendulum(n_frames=200, seed=0)
        >>> model = sd.identify(data, "n4sid", order=2)
        >>> shrunk = model.with_shrinkage(data)
        >>> bool(((shrunk.shrinkage_coef_ >= 0) & (shrunk.shrinkage_coef_ <= 1)).all())
        True
        """
        check_is_fitted(self)
        data = self._compatible_records(data)
        shrunk = copy.copy(self)
        shrunk.shrinkage = "mean"
        shrunk.shrinkage_coef_, shrunk.shrinkage_target_ = shrunk._shrinkage_weights(data)
        return shrunk

    def _check_prediction_data(self, data, horizons, name="data"):
        """``data`` checked against the training data and long enough for every horizon (ints >= 0)."""
        data = self._check_compatible(data, name)
        for horizon in horizons:
            need = self.first_defined(horizon) + 1
            if data.N < need:
                raise DataError(
                    f"{name} has N={data.N} samples, too short for horizon={horizon}: this model "
                    f"needs at least {need} (its {horizon}-step predictions start at t={need - 1})"
                )
        return data

    def _predict_horizons(self, data, horizons, name="data"):
        """Yield :meth:`predict` ``(data, p)`` for each ``p`` of ``horizons`` (ints >= 0), ``data`` checked once.

        One pass (:meth:`_predictions`) unless a subclass overrides :meth:`predict`,
        whose own predictions are then asked for at each horizon.
        """
        if type(self).predict is not DynamicModel.predict:
            return (self.predict(data, p) for p in horizons)
        check_is_fitted(self)
        return self._predictions(self._check_prediction_data(data, horizons, name), horizons)

    def _predictions(self, data, horizons, corrected=True, shrunk=True):
        """Yield :meth:`predict` ``(data, p)`` for each ``p`` of ``horizons``, ``data`` checked by the caller.

        The features, where the predictions start (``_prediction_start``) and the
        residual the disturbance correction reads are computed once for all the
        horizons (``compare`` asks for nine); ``corrected=False``
        gives the model's own predictions (what the coefficients are fitted on), and
        ``shrunk=False`` leaves out the shrinkage (what its weights are fitted on).
        """
        X, coef = self._to_features(data), self.disturbance_coef_ if corrected else None
        weights = self.shrinkage_coef_ if corrected and shrunk else None
        start, residual = self._prediction_start(X, data.u), None
        # a model without a start keeps _predict_features(X, U, horizon), as written before 0.6.0
        shared = () if start is None else (start,)
        for p in horizons:
            Yhat = self._from_features(self._predict_features(X, data.u, p, *shared))
            if p == 0 and residual is None and coef is not None:
                residual = data.Y - Yhat
            elif coef is not None and 1 <= p <= coef.size and coef[p - 1]:
                if residual is None:
                    residual = data.Y - self._from_features(self._predict_features(X, data.u, 0, *shared))
                Yhat[p:] += coef[p - 1] * residual[:-p]
            if weights is not None and p >= 1:
                a = weights[min(p, weights.size) - 1]
                Yhat += a * (self.shrinkage_target_ - Yhat)
            yield Yhat.reshape(data.y_stored.shape)

    def simulate(self, u, initial=None):
        """Free-run simulation over future inputs.

        Parameters
        ----------
        u : array_like, shape (M, nu), or None for a model without inputs
            Inputs at the M simulated time steps.
        initial : IdData, optional
            Measured samples just before the simulation (at least ``n_initial_``); the
            model's state is taken from them. Required by models with ``n_initial_ > 0``.

        Returns
        -------
        IdData
            The simulated outputs (frames for image models) with the inputs ``u``: the
            ``M`` samples after ``initial``, the first from ``initial`` alone (its last
            input acts on it) and ``u[k]`` first showing in output ``k + 1``, so
            ``simulate(data.u[n:], data[:n])`` lines up with ``data[n:]``.

        Raises
        ------
        NotFittedError
            The model is not fitted.
        TypeError
            ``u`` is not a number of steps for a model without inputs, is a number (or
            None) for a model with inputs, or is data
            (an IdData or several: the message says to pass one record's inputs and
            history, ``data.getexp(k)``).
        DataError
            ``initial`` is missing or too short for a model that needs history, does not
            match the training data, or ``u`` has the wrong number of columns or no rows.
        """
        check_is_fitted(self)
        if isinstance(u, (IdData, MultiExperiment)):
            # MATLAB's sim(model, data): here the inputs and the history are given apart
            several = "" if isinstance(u, IdData) else "pass one record (data.getexp(k)): "
            raise TypeError(f"u must be the inputs (M, nu) or a number of steps, got {type(u).__name__}; "
                            f"{several}simulate(rec.u[n:], rec[:n]) simulates a record rec after its first n samples")
        if initial is None:
            if self.n_initial_ > 0:
                raise DataError(
                    f"initial must be an IdData with at least {self.n_initial_} samples: "
                    "this model starts from measured history"
                )
            X0 = U0 = None
        else:
            initial = self._check_compatible(initial, "initial")
            if initial.N < self.n_initial_:
                raise DataError(
                    f"initial has N={initial.N} samples, this model needs at least {self.n_initial_}"
                )
            X0, U0 = self._to_features(initial), initial.u
        if self.n_inputs_:
            if u is None or isinstance(u, numbers.Number):
                raise TypeError(f"u must be the inputs of the simulated steps, shape (M, {self.n_inputs_}): this model "
                                f"has nu={self.n_inputs_} inputs (a number of steps is for a model without inputs), "
                                f"got {u!r}")
            U = as_float_array(u, "u", ndim=(1, 2))
            if U.ndim == 1:
                U = U[:, None]
            if U.shape[1] != self.n_inputs_:
                raise DataError(f"u must have shape (M, nu) with nu={self.n_inputs_} columns (the training data's), "
                                f"got shape {np.shape(u)}{transposed_hint('u', np.shape(u), cols=self.n_inputs_)}"
                                + ("; one step of the inputs is u[None, :]" if np.ndim(u) == 1 and len(u) == self.n_inputs_
                                   else ""))
            M = U.shape[0]
        else:
            if u is None or isinstance(u, bool):
                raise TypeError(f"u must be an int number of steps for a model without inputs, got {u!r}")
            if isinstance(u, numbers.Integral):
                M, U = int(u), None
            else:
                raise DataError(
                    "this model was fitted without inputs: pass u as the number of steps to simulate"
                )
        if M < 1:
            raise DataError(f"u must hold at least one time step, got {M}")
        Xs = self._simulate_features(X0, U0, U, M)
        Y = self._from_features(Xs).reshape((M,) + self.output_shape_)
        return IdData._trusted(Y, U, self.Ts_, y_names=self.y_names_, u_names=self.u_names_ or None)

    # -- persistence --------------------------------------------------------------------
    def save(self, path):
        """Write the fitted model to a file (``.npz``, no pickle).

        Parameters
        ----------
        path : str or os.PathLike
            The file to write, in a folder that exists.

        Returns
        -------
        str
            The path written.

        See Also
        --------
        sysid_deep.load : Read the file back (in this version or a later one; an
            earlier version without one of the model's settings refuses the file).
        """
        from .io import save

        return save(self, path)

    # fitted attributes rebuilt by ``_set_state`` instead of being stored
    _state_rebuilt = ()

    def _get_state(self):
        """Fitted attributes as ``(arrays, json_attrs)``.

        Arrays are stored exactly (bit for bit); PCA and ``control.StateSpace``
        attributes are stored as their matrices; other values must be JSON-able.
        """
        import control

        arrays, attrs, kinds = {}, {}, {}
        for name, value in vars(self).items():
            if not name.endswith("_") or name.startswith("_") or name in self._state_rebuilt:
                continue
            if isinstance(value, np.ndarray):
                arrays[name], kinds[name] = value, "array"
            elif isinstance(value, PixelPCA):
                arrays[name + ".mean"], arrays[name + ".components"] = value.mean_, value.components_
                arrays[name + ".evr"] = value.explained_variance_ratio_
                # its settings and fitted scalars too, so it loads back whole
                attrs[name] = {k: getattr(value, k) for k in _PCA_SCALARS if hasattr(value, k)}
                kinds[name] = "pca"
            elif isinstance(value, control.StateSpace):
                for m in "ABCD":
                    arrays[f"{name}.{m}"] = np.asarray(getattr(value, m))
                attrs[name], kinds[name] = value.dt, "ss"
            else:
                attrs[name], kinds[name] = value, "json"
        attrs["__kinds__"] = kinds
        return arrays, attrs

    def _set_state(self, arrays, attrs):
        """Inverse of :meth:`_get_state`."""
        import control

        # files written before output_disturbance, or shrinkage, existed
        self.disturbance_coef_ = self.shrinkage_coef_ = self.shrinkage_target_ = None
        kinds = attrs.pop("__kinds__")
        for name, kind in kinds.items():
            if kind == "array":
                value = arrays[name]
            elif kind == "pca":
                value = PixelPCA.from_arrays(arrays[name + ".mean"], arrays[name + ".components"])
                value.explained_variance_ratio_ = arrays[name + ".evr"]
                # files written before 2026-12-15 hold the arrays only
                stored = attrs.get(name, {})
                for k in _PCA_SCALARS:
                    if k in stored:
                        setattr(value, k, stored[k])
            elif kind == "ss":
                value = control.StateSpace(*(arrays[f"{name}.{m}"] for m in "ABCD"), attrs[name])
            elif kind == "json":
                value = attrs[name]
            else:
                raise ValueError(f"unknown stored attribute kind {kind!r}")
            setattr(self, name, value)

    def _expected_shapes(self):
        """``[(name, array, shape)]``: fitted arrays and the shapes the fitted sizes imply.

        Checked when a model is loaded, so a file edited by hand or assembled from two
        models fails there, naming the array, rather than later in ``predict``.
        """
        shapes = []
        if self.shrinkage_coef_ is not None:
            shapes += [("shrinkage_coef_", self.shrinkage_coef_, (DISTURBANCE_HORIZONS,)),
                       ("shrinkage_target_", self.shrinkage_target_, (self.n_outputs_,))]
        if self.pca_ is None:
            return shapes
        k = self.pca_.components_.shape[0]
        return shapes + [("pca_ components", self.pca_.components_, (k, self.n_outputs_)),
                         ("pca_ mean", self.pca_.mean_, (self.n_outputs_,))]

    def _feature_dim(self):
        """Dimension of what the models work on: PCA scores, or the outputs themselves."""
        return self.pca_.components_.shape[0] if self.pca_ is not None else self.n_outputs_

    def _signal_labels(self):
        """``(inputs, features)``: names for the signals of a ``control.StateSpace`` of the
        model, the data's ``u_names`` and ``y_names`` (``pc1, ...`` for PCA scores), made
        distinct (python-control keeps one of two equal labels, and the system breaks)."""
        inputs = [str(s) for s in (getattr(self, "u_names_", None) or ())]
        if len(inputs) != self.n_inputs_:
            inputs = [f"u{i + 1}" for i in range(self.n_inputs_)]
        if self.pca_ is not None:
            features = [f"pc{i + 1}" for i in range(self._feature_dim())]
        else:
            features = [str(s) for s in (getattr(self, "y_names_", None) or ())]
            if len(features) != self.n_outputs_:
                features = [f"y{i + 1}" for i in range(self.n_outputs_)]
        return numbered_labels(inputs), numbered_labels(features)

    def _check_state(self):
        """Raise ValueError when the fitted arrays do not fit together (see ``_expected_shapes``)."""
        size = int(np.prod(self.output_shape_))
        if size != self.n_outputs_:
            raise ValueError(f"output_shape_ {tuple(self.output_shape_)} holds {size} values, n_outputs_ is {self.n_outputs_}")
        for name, value, shape in self._expected_shapes():
            got = np.shape(value)
            if got != tuple(shape):
                raise ValueError(f"{name} has shape {got}, expected {tuple(shape)} for this model")
        # a setting without what it fitted predicts as if it were off, and fitted values without
        # their setting as if it were on (predictions read the values): both silently
        for setting, fitted in (("shrinkage", "shrinkage_coef_"), ("output_disturbance", "disturbance_coef_")):
            value, coef = getattr(self, setting, None), getattr(self, fitted)
            if (value is None) != (coef is None):
                raise ValueError(f"{setting}={value!r} but {fitted} is {'None' if coef is None else 'set'}")

    # -- helpers ------------------------------------------------------------------------
    def _to_features(self, data):
        return self.pca_.transform(data) if self.pca_ is not None else np.array(data.Y)

    def _residual(self, data):
        return self.pca_.residual(data) if self.pca_ is not None else np.zeros(data.N)

    def _from_features(self, X):
        return self.pca_.inverse_transform(X) if self.pca_ is not None else np.asarray(X, dtype=float)

    def _compatible_records(self, data, name="data"):
        """``data`` as one record or a MultiExperiment, each record checked against the training data (named ``name[k]``)."""
        data = as_records(data, name)
        for where, rec in _named_records(data, name):
            self._check_compatible(rec, where)
        return data

    def _check_compatible(self, data, name):
        """``data`` as one record of the system the model was identified on (``data.check_same_system``)."""
        data = as_record(data, name)
        check_same_system(data, name, "the model's training data", self.n_outputs_, self.frame_shape_,
                          self.n_inputs_, self.Ts_)
        return data


def _named_records(data, name):
    """``[(label, record)]``: ``name`` for one record, ``name[k]`` for record ``k`` of a MultiExperiment (as messages name them)."""
    if isinstance(data, MultiExperiment):
        return [(f"{name}[{k}]", rec) for k, rec in enumerate(data.experiments)]
    return [(name, data)]


def scored_records(data, t0, horizons):
    """The records of ``data`` long enough to score from ``t0``; a warning names the others.

    Parameters
    ----------
    data : IdData or MultiExperiment
        The data scored (:func:`~sysid_deep.data.as_records` of what was given).
    t0 : int
        The first scored time index of every record.
    horizons : sequence of int
        The horizons scored, for the messages.

    Returns
    -------
    list of (str, IdData)
        The records with more than ``t0`` samples, in order, each with the name messages
        give it (``"data"`` for one record, ``"data[k]"`` for record ``k`` of several).

    Raises
    ------
    DataError
        No record (or the one record) has more than ``t0`` samples.

    Warns
    -----
    DataWarning
        Some records of several are too short (named ``data[k]``): not scored.
    """
    records = record_list(data)
    multi = len(records) > 1
    scored = [(f"data[{k}]" if multi else "data", rec) for k, rec in enumerate(records) if rec.N > t0]
    if not scored:
        what = f"data has N={data.N} samples," if not multi else \
            f"every record of data (N={list(data.lengths)}) is"
        raise DataError(f"{what} too short to score horizons up to {max(horizons)} "
                        f"(the models are first defined at t={t0})")
    short = [f"data[{k}] (N={rec.N})" for k, rec in enumerate(records) if rec.N <= t0]
    if short:
        warn_external(f"{', '.join(short)} too short to score horizons up to {max(horizons)} (the models are first "
                      f"defined at t={t0}): not scored", DataWarning)
    return scored


def _same_record(a, b):
    """True when two IdData hold the same samples (the cheap tests first)."""
    if a.N != b.N or a.nu != b.nu:
        return False
    # as stored: integer frames are compared without scaling them to float64
    return (a.scale == b.scale and np.array_equal(a.y_stored, b.y_stored)
            and (a.u is None or np.array_equal(a.u, b.u)))


