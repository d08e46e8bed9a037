"""The front door: ``identify``, ``predict``, ``simulate``, ``compare``.

``identify`` dispatches on a ``method`` string (as ``scipy.optimize.minimize`` does)
to an estimator class of :mod:`sysid_deep.registry` (``METHODS`` is re-exported
here); every estimator shares the interface of
:class:`sysid_deep.base.DynamicModel`, so ``predict`` and ``compare`` treat all of
them alike.
"""

import numpy as np

from .base import DynamicModel, scored_records
from .checks import check_horizon, check_labels, numbered_labels
from .data import as_float_array, as_records, record_list
from .exceptions import DataError
from .metrics import fit_percent, log_mse, nrmse_fit
from .registry import DEFAULT, METHODS, make_estimator

__all__ = ["identify", "predict", "simulate", "compare", "costs", "CompareResult", "METHODS"]

def identify(data, method="joint", order=DEFAULT, *, validation_data=None, **options):
    """Identify a dynamical model from data.

    Parameters
    ----------
    data : IdData, MultiExperiment or sequence of IdData
        Training data (frames or signals, with inputs): one record, or several
        records of the system (:func:`~sysid_deep.merge`, or a list), trained on
        without joining them (MATLAB's multi-experiment data).
    method : {"joint", "separate", "n4sid", "naive"}, default "joint"
        ``"joint"``: the paper's deep dynamical model, auto-encoder and NARX trained
        together on V_R + V_P; ``"separate"``: auto-encoder on V_R, then NARX on V_P;
        ``"n4sid"``: linear subspace identification; ``"naive"``: previous frame.
    order : int, optional
        NARX order ``n`` for the deep models (default 2); state dimension for
        ``"n4sid"`` (default None: chosen from the singular values). Not accepted by
        ``"naive"``.
    validation_data : IdData, MultiExperiment or sequence of IdData, optional
        For early stopping and for choosing among restarts; never fitted on.
    **options
        Settings of the estimator class (see its docstring), e.g. ``latent_dim``,
        ``solver``, ``max_iter``, ``random_state``, ``verbose``.

    Returns
    -------
    DynamicModel
        The fitted model.

    Raises
    ------
    TypeError
        ``order`` is several orders (MATLAB's ``n4sid(data, 1:10)``): the message
        names :func:`~sysid_deep.select_order`, which chooses one by validation FIT.
    """
    # an unknown method, or naive's order, first; validation_data is suggested for a near miss
    est = make_estimator(method, order, _also=("validation_data",), **options)
    if order is not DEFAULT and not isinstance(order, (str, bytes)) and np.ndim(order) > 0:
        raise TypeError(
            f"order must be one int, got {order!r}: to choose it among several by validation FIT "
            f"use sysid_deep.select_order(data, validation_data, {method!r}, orders={order!r})"
        )
    return est.fit(data, validation_data=validation_data)


def _check_model(model, name="model"):
    if not isinstance(model, DynamicModel):
        raise TypeError(f"{name} must be a fitted sysid_deep model (from identify), got {type(model).__name__}")
    return model


def predict(model, data, horizon=1):
    """Predict ``data`` ``horizon`` steps ahead with a fitted model.

    Parameters
    ----------
    model : DynamicModel
        A fitted model (from :func:`identify` or :func:`~sysid_deep.load`).
    data : IdData
        Measured outputs and inputs, compatible with the training data.
    horizon : int, default 1
        ``p`` in ``yhat(t | t - p)``; ``0`` gives the filtered (reconstructed) outputs.

    Returns
    -------
    ndarray, shape ``data.y.shape``
        The predictions; rows before ``model.first_defined(horizon)`` are NaN.

    Raises
    ------
    TypeError
        ``model`` is not a model of the package.

    See Also
    --------
    sysid_deep.base.DynamicModel.predict : The method this calls, and its errors.
    """
    return _check_model(model).predict(data, horizon)


def simulate(model, u, initial=None):
    """Simulate a fitted model freely over future inputs.

    Parameters
    ----------
    model : DynamicModel
        A fitted model.
    u : array_like, shape (M, nu), or int
        Inputs of the ``M`` simulated steps; for a model without inputs, the number of
        steps.
    initial : IdData, optional
        Measured samples just before the simulation, from which the model's state is
        taken; required by models that start from history.

    Returns
    -------
    IdData
        The simulated outputs with the inputs ``u``.

    Raises
    ------
    TypeError
        ``model`` is not a model of the package.

    See Also
    --------
    sysid_deep.base.DynamicModel.simulate : The method this calls, and its errors.
    """
    return _check_model(model).simulate(u, initial)


def costs(model, data):
    """The paper's V_P (one-step prediction) and V_R (reconstruction) of a model on data.

    Computed from the model's predictions in data (pixel) space, so they are
    comparable across models; for the deep models on their training data they equal
    the training costs (``V_P_``, ``V_R_``), except that V_P here includes the
    ``output_disturbance="persistent"`` correction and the ``shrinkage="mean"`` weight,
    which training does not see (``costs(model.without_disturbance(), data)`` leaves
    both out); with ``observer="scalar"`` both start from the filtered features, which
    training does not see either, and ``without_disturbance()`` keeps the observer.
    V_R of the naive
    predictor is ``-inf`` (it reconstructs exactly).

    Parameters
    ----------
    model : DynamicModel
        A fitted model.
    data : IdData
        Data compatible with the training data.

    Returns
    -------
    dict
        ``{"V_P": float, "V_R": float}``, the log mean squared errors of the one-step
        predictions and of the reconstructions, each over the rows where it is defined.

    Raises
    ------
    TypeError
        ``model`` is not a model of the package.
    """
    _check_model(model)
    # each cost over the rows where its prediction is defined (N4SID's filtered
    # outputs start after the samples that estimate its initial state)
    t0, t1 = model.first_defined(0), model.first_defined(1)
    p0, p1 = model._predict_horizons(data, (0, 1))
    with np.errstate(divide="ignore"):
        return {"V_P": log_mse(data.Y[t1:], p1.reshape(data.N, -1)[t1:]),
                "V_R": log_mse(data.Y[t0:], p0.reshape(data.N, -1)[t0:])}


def model_label(model):
    """Short name of a model for tables and legends.

    Parameters
    ----------
    model : DynamicModel
        A model.

    Returns
    -------
    str
        Its method name (``"joint"``, ``"n4sid"``, ...), or its class name.
    """
    return getattr(model, "method_name", type(model).__name__)


def model_labels(models, sources=None):
    """Distinct default labels of several models, for tables and legends.

    Each model is labelled by its method (:func:`model_label`). Where two models of
    one method would share a label and differ in ``output_disturbance`` (a model and
    its :meth:`~sysid_deep.base.DynamicModel.without_disturbance`), the ones without
    the correction are labelled ``"<method> (plain)"``; labels still repeated are
    told apart by ``sources`` when given, else numbered (``"joint#1"``,
    ``"joint#2"``). Labels that do not repeat stay the method's.

    Parameters
    ----------
    models : iterable of DynamicModel
        The models, in order.
    sources : sequence of str, optional
        Where each model came from (the command line gives its files' names), one per
        model: a repeated label ``"joint"`` becomes ``"joint (source)"`` (and
        ``"joint (plain)"`` becomes ``"joint (plain, source)"``) when these are
        distinct among its models and no other model's label, and is numbered otherwise.

    Returns
    -------
    list of str
        One distinct label per model, in order.
    """
    models = list(models)
    methods = [model_label(m) for m in models]
    corrected = [getattr(m, "output_disturbance", None) is not None for m in models]
    mixed = {lab for lab, c in zip(methods, corrected) if c} & {lab for lab, c in zip(methods, corrected) if not c}
    # qualifiers in one pair of brackets: "joint (plain)", "joint (a)", "joint (plain, b)"
    quals = [["plain"] if lab in mixed and not c else [] for lab, c in zip(methods, corrected)]

    def label(i, extra=()):
        q = [*quals[i], *extra]
        return f"{methods[i]} ({', '.join(q)})" if q else methods[i]

    labels = [label(i) for i in range(len(models))]
    if sources is not None:
        out = list(labels)
        for lab in {lab for lab in labels if labels.count(lab) > 1}:
            where = [i for i, other in enumerate(labels) if other == lab]
            sourced = [label(i, [sources[i]]) for i in where]
            # a source may spell another model's label (a file named "plain" beside a
            # plain model): then the repeats are numbered, not labelled alike
            if len(set(sourced)) == len(where) and not set(sourced) & set(labels):
                for i, new in zip(where, sourced):
                    out[i] = new
        labels = out
    return numbered_labels(labels)


def fit_table_rows(fits, horizons, title, min_width=8):
    """Format a FIT table: a header, a rule and one row per model.

    Parameters
    ----------
    fits : dict of str -> sequence of float
        The values of every model, one per horizon.
    horizons : sequence of int
        The horizons, for the header.
    title : str
        The first column's header.
    min_width : int, default 8
        The smallest width of the first column.

    Returns
    -------
    list of str
        The table's lines.
    """
    width = max(min_width, len(title), *(len(n) for n in fits))
    head = title.ljust(width) + "".join(f"{'p=' + str(p):>8}" for p in horizons)
    rows = [head, "-" * len(head)]
    for name, vals in fits.items():
        rows.append(name.ljust(width) + "".join(f"{float(v):8.2f}" for v in vals))
    return rows


class CompareResult:
    """FIT of several models at several horizons, scored on the same time steps.

    Made by :func:`compare`; each parameter is stored as the attribute of the same
    name (``horizons`` as an int array).

    Parameters
    ----------
    horizons : ndarray of int
        The prediction horizons.
    fit : dict of str -> ndarray
        The paper's FIT_p in percent, one value per horizon, for every model; over
        several records, pooled over the scored steps of all of them (an absolute
        RMS error, so the same as scoring them end to end).
    nrmse : dict of str -> ndarray or None
        MATLAB's per-output NRMSE fit, shape ``(len(horizons), ny)``; over several
        records one fit per record, shape ``(Ne, len(horizons), ny)``, as MATLAB's
        ``compare`` (each normalised by its own record's spread; NaN for a record
        too short to score). None for frames.
    t0 : int
        First scored time index of each record (the latest at which every model is
        defined).
    n_scored : int
        Number of scored time steps (of all records together).
    state_error : dict of str -> dict, or None
        With a ``readout`` and the true ``state`` given to :func:`compare`: for every
        model ``{"rms": ndarray, "median": ndarray}``, one value per horizon, of the
        distance between the state read back from each predicted frame and the true
        state (in ``state_unit``); None otherwise.
    peak_ratio : dict of str -> ndarray, or None
        With a readout: the mean over the scored frames of each predicted frame's
        brightest pixel, divided by the same mean of the true frames, per horizon (a
        prediction drawn at half brightness scores 0.5).
    state_unit : str or None
        Unit of ``state_error`` (the readout's: ``"deg"``, ``"px"``).
    lengths : tuple of int or None
        With several records, the samples of each (None for one record).
    """

    def __init__(self, horizons, fit, nrmse, t0, n_scored, state_error=None, peak_ratio=None, state_unit=None,
                 lengths=None):
        self.lengths = None if lengths is None else tuple(int(n) for n in lengths)
        self.horizons = np.asarray(horizons, dtype=int)
        self.fit = fit
        self.nrmse = nrmse
        self.t0 = t0
        self.n_scored = n_scored
        self.state_error = state_error
        self.peak_ratio = peak_ratio
        self.state_unit = state_unit

    @property
    def names(self):
        """The models' labels (a list of str), in order."""
        return list(self.fit)

    def to_dict(self):
        """Every number as plain Python values, valid JSON.

        Returns
        -------
        dict
            ``horizons``, ``fit_percent``, ``nrmse_fit`` (None for frames), ``t0``,
            ``n_scored``, ``state_error``, ``peak_ratio``, ``state_unit`` and
            ``lengths`` (None for one record), as lists, floats and ints.

        Notes
        -----
        JSON has no NaN or infinity, so every number that is not finite is None
        (``null``), in every field: ``json.dumps(result.to_dict(), allow_nan=False)``
        always works. The attributes keep the values themselves: a record too short
        to score has a NaN ``nrmse`` row, and the NRMSE fit of an output channel that
        is constant over the scored steps is ``-inf`` when it is not predicted
        exactly (its normalisation is zero; :func:`~sysid_deep.nrmse_fit`), and both
        become None here. ``numpy.asarray(row, dtype=float)`` reads None back as NaN.
        """
        return {
            "horizons": self.horizons.tolist(),
            "fit_percent": {k: _plain(v) for k, v in self.fit.items()},
            "nrmse_fit": None if self.nrmse is None else {k: _plain(v) for k, v in self.nrmse.items()},
            "t0": self.t0,
            "n_scored": self.n_scored,
            "state_error": None if self.state_error is None else {
                k: {s: _plain(a) for s, a in v.items()} for k, v in self.state_error.items()},
            "peak_ratio": None if self.peak_ratio is None else {k: _plain(v) for k, v in self.peak_ratio.items()},
            "state_unit": self.state_unit,
            "lengths": None if self.lengths is None else list(self.lengths),
        }

    def __str__(self):
        rows = fit_table_rows(self.fit, self.horizons, "FIT_p (%)")
        if self.state_error is not None:
            for stat in ("rms", "median"):
                rows += [""] + fit_table_rows({k: v[stat] for k, v in self.state_error.items()}, self.horizons,
                                              f"state error {stat} ({self.state_unit})")
            rows += [""] + fit_table_rows(self.peak_ratio, self.horizons, "peak / true peak")
        if self.lengths is None:
            rows.append(f"scored on t = {self.t0}..{self.t0 + self.n_scored - 1} ({self.n_scored} steps)")
        else:
            spans = [f"data[{k}] t = {self.t0}..{n - 1}" if n > self.t0 else f"data[{k}] too short, not scored"
                     for k, n in enumerate(self.lengths)]
            rows.append(f"scored on {', '.join(spans)} ({self.n_scored} steps)")
        return "\n".join(rows)

    def __repr__(self):
        return f"CompareResult(models={self.names}, horizons={self.horizons.tolist()})"


def _plain(values):
    """An array as nested lists of floats, every number that is not finite as None (JSON has
    neither NaN nor infinity)."""
    a = np.asarray(values, dtype=float)
    return np.where(np.isfinite(a), a.astype(object), None).tolist()


def compare(data, *models, horizons=range(9), names=None, state=None, readout=None):
    """Compare models by their k-step-ahead predictions (MATLAB's ``compare``).

    Parameters
    ----------
    data : IdData, MultiExperiment or sequence of IdData
        Validation data, compatible with every model. Several records are each
        predicted on their own (no prediction window spans two records): FIT_p is
        pooled over the scored steps of every record (an absolute RMS error: the
        same as scoring them end to end), the NRMSE fit is one per record (as
        MATLAB's ``compare``: a pooled mean would count a level difference between
        records as explained spread). A record too short for the horizons is left
        out with a warning.
    *models : DynamicModel
        Fitted models.
    horizons : iterable of int, default ``range(9)``
        Prediction horizons ``p``.
    names : sequence of str, optional
        Labels (default: each model's method; of two models of
        one method, the one without the output disturbance correction is
        ``"<method> (plain)"``; labels still repeated are numbered ``#1``, ``#2``).
    state : array_like, shape (N, ...), optional
        The true state of every sample (e.g. the simulators' ``return_state=True``;
        several records: their states end to end, ``N`` their samples together).
        With ``readout``, the state is read back from every predicted frame and its
        error reported per horizon beside FIT_p.
    readout : sysid_deep.readout.StateReadout, optional
        The reader of the state from frames (:func:`sysid_deep.readout.pendulum_readout`,
        :func:`~sysid_deep.readout.tile_readout`); given together with ``state``.

    Returns
    -------
    CompareResult
        Every model and horizon is scored on the same time indices
        ``t0 .. N-1`` (of every record), ``t0`` the latest first-defined index among
        them; with a readout also ``state_error`` and ``peak_ratio``.

    Raises
    ------
    DataError
        If ``data`` (every record) is too short for the horizons, or ``state`` does not
        have one row per sample.
    TypeError
        If ``state`` and ``readout`` are not given together, or the data are not frames.

    Warns
    -----
    DataWarning
        A record of several too short for the horizons (named ``data[k]``): not scored.
    """
    data = as_records(data)
    records = record_list(data)
    if not models:
        raise TypeError("compare needs at least one model")
    for i, m in enumerate(models):
        _check_model(m, f"models[{i}]")
    if isinstance(horizons, (str, bytes)) or not hasattr(horizons, "__iter__"):
        raise TypeError(f"horizons must be an iterable of non-negative ints such as range(9), got {horizons!r}")
    hz = [check_horizon(p, "horizons") for p in horizons]
    if not hz:
        raise DataError("horizons must hold at least one horizon")
    if names is None:
        names = model_labels(models)
    else:
        names = check_labels(names, len(models))
    t0 = max(m.first_defined(p) for m in models for p in hz)
    # a record too short for the horizons adds nothing to score (all of them: an error)
    multi = len(records) > 1
    scored = scored_records(data, t0, hz)
    true_state = _check_state(data.n_samples if multi else data.N, data.is_image, state, readout)
    if true_state is not None:  # the scored steps of every record, as Y below
        starts = np.cumsum([0] + [rec.N for rec in records[:-1]])
        true_state = np.concatenate([true_state[a + t0:a + rec.N] for a, rec in zip(starts, records) if rec.N > t0])
    fit, nrmse = {}, (None if data.is_image else {})
    errors, peaks = ({}, {}) if readout is not None else (None, None)

    def joined(parts):  # the scored steps of every record end to end (one record: a view, no copy)
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    Y = joined([rec.Y[t0:] for _, rec in scored])
    for name, m in zip(names, models):
        # one pass over the horizons per record, its features and residual computed once;
        # a horizon at a time (of every record together), so that a long record's
        # predictions are never all held at once (nine horizons: nine copies of the record)
        streams = [m._predict_horizons(rec, hz, what) for what, rec in scored]
        fits, fits_nrmse, rms, median, peak = [], [], [], [], []
        for _ in hz:
            predicted = [next(s) for s in streams]  # not zip(), whose cached tuple keeps a horizon more
            parts = [P.reshape(rec.N, -1)[t0:] for P, (_, rec) in zip(predicted, scored)]
            P = joined(parts)
            fits.append(fit_percent(Y, P))
            if nrmse is not None and not multi:
                fits_nrmse.append(nrmse_fit(Y, P))
            elif nrmse is not None:
                # per record, normalised by its own spread; NaN rows keep data[k] at index k
                per = iter(parts)
                fits_nrmse.append([nrmse_fit(rec.Y[t0:], next(per)) if rec.N > t0 else np.full(data.ny, np.nan)
                                   for rec in records])
            if readout is not None:
                e = readout.error(readout(P.reshape((-1,) + data.frame_shape)), true_state)
                rms.append(np.sqrt(np.mean(e**2)))
                median.append(np.median(e))
                peak.append(np.mean(P.max(axis=1)))
        fit[name] = np.array(fits)
        if nrmse is not None:
            # (len(horizons), ny), or one per record (Ne, len(horizons), ny) as MATLAB's compare
            nrmse[name] = np.array(fits_nrmse) if not multi else np.array(fits_nrmse).transpose(1, 0, 2)
        if readout is not None:
            errors[name] = {"rms": np.array(rms), "median": np.array(median)}
            peaks[name] = np.array(peak) / np.mean(Y.max(axis=1))
    return CompareResult(hz, fit, nrmse, t0, len(Y), errors, peaks,
                         None if readout is None else readout.unit, data.lengths if multi else None)


def _check_state(n_samples, is_image, state, readout):
    """The readout's quantity of the true ``state``, checked against the ``n_samples`` of the
    data (None without)."""
    if (state is None) != (readout is None):
        raise TypeError("state and readout must be given together (the true state and its reader)")
    if readout is None:
        return None
    if not callable(getattr(readout, "error", None)) or not callable(readout):
        raise TypeError(f"readout must be a sysid_deep.readout.StateReadout, got {type(readout).__name__}")
    if not is_image:
        raise TypeError("a state readout reads frames, but data holds signals")
    true_state = readout.from_state(as_float_array(state, "state"))
    if true_state.shape[0] != n_samples:
        raise DataError(f"state must have one row per sample (N={n_samples}), got {np.shape(state)[0]} rows")
    return true_state
