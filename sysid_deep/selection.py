"""Model selection by validation: a grid of settings scored on validation FIT, in parallel.

:func:`select` fits every candidate of a grid (any settings of a method:
``latent_dim``, ``order``, ``loss_horizon``, ``hidden`` of the deep model, N4SID's
``order``, ...) on the training data and scores it by its FIT_p on validation data at
chosen horizons, every candidate on the same time steps. :func:`select_order` is its
one-parameter case, MATLAB's ``n4sid(data, 1:10)`` sweep.

The fits run through ``joblib.Parallel``, so any joblib backend chooses where they run:
processes (the default ``loky``), threads, or a dask cluster with
``joblib.parallel_config(backend="dask")``. A worker sends back only the squared
prediction error of every time step (a few numbers per step, not the predicted frames).
"""

import itertools

import numpy as np

from .api import fit_table_rows
from .checks import check_horizon, check_positive
from .data import IdData, MultiExperiment, as_records, check_same_system
from .exceptions import DataError
from .registry import accepts, make_estimator

__all__ = ["select", "Selection", "select_order", "OrderSelection", "choose"]


class Selection:
    """Result of :func:`select`: the scored grid and the chosen candidate.

    Parameters
    ----------
    candidates : list of dict
        The settings of every candidate, in the grid's order.
    fit : array_like, shape (n_candidates, n_horizons)
        Validation FIT_p (percent) of every candidate at every horizon.
    best_index : int
        The chosen candidate.
    horizons : sequence of int
        The scored horizons.
    t0 : int
        First scored time step of the validation data.
    model : DynamicModel or None
        The chosen candidate refitted on the training data.

    Attributes
    ----------
    candidates : list of dict
        The settings of every candidate, in the grid's order.
    fit : ndarray, shape (n_candidates, n_horizons)
        Validation FIT_p (percent) of every candidate at every horizon.
    score : ndarray, shape (n_candidates,)
        The mean of ``fit`` over the horizons: what candidates are compared on.
    best_index : int
        The first candidate, in the grid's order, whose score is within ``tol`` of the best.
    best_params : dict
        ``candidates[best_index]``.
    horizons : list of int
        The scored horizons.
    t0 : int
        First scored time step of the validation data.
    model : DynamicModel or None
        The chosen candidate refitted on the training data (when ``refit``).
    """

    def __init__(self, candidates, fit, best_index, horizons, t0, model):
        self.candidates = [dict(c) for c in candidates]
        self.fit = np.asarray(fit, dtype=float).reshape(len(self.candidates), len(horizons))
        self.score = self.fit.mean(axis=1)
        self.best_index = int(best_index)
        self.best_params = dict(self.candidates[self.best_index])
        self.horizons = [int(p) for p in horizons]
        self.t0 = int(t0)
        self.model = model

    def to_dict(self):
        """Every number of the table as plain Python values.

        Returns
        -------
        dict
            ``candidates``, ``horizons``, ``fit_percent``, ``score``, ``best_index`` and
            ``t0``, as lists, floats and ints that ``json.dump`` writes.
        """
        return {"candidates": [{k: (list(v) if isinstance(v, tuple) else v) for k, v in c.items()}
                               for c in self.candidates],
                "horizons": self.horizons, "fit_percent": self.fit.tolist(), "score": self.score.tolist(),
                "best_index": self.best_index, "t0": self.t0}

    def __str__(self):
        fits = {_label(c) + ("  <- chosen" if i == self.best_index else ""): f
                for i, (c, f) in enumerate(zip(self.candidates, self.fit))}
        rows = fit_table_rows(fits, self.horizons, "candidate (validation FIT_p, %)")
        rows.append(f"scored on validation t >= {self.t0}; compared on the mean over p = "
                    f"{', '.join(map(str, self.horizons))}")
        return "\n".join(rows)


def _label(candidate):
    return ", ".join(f"{k}={v!r}" for k, v in candidate.items()) or "(defaults)"


def _check_grid(grid):
    if not isinstance(grid, dict) or not grid:
        raise TypeError(f"grid must be a non-empty dict of setting -> list of values, got {grid!r}")
    out = {}
    for key, values in grid.items():
        if not isinstance(key, str):
            raise TypeError(f"grid keys must be setting names (str), got {key!r}")
        if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
            raise TypeError(f"grid[{key!r}] must be a list of values, got {values!r}")
        values = list(values)
        if not values:
            raise DataError(f"grid[{key!r}] must hold at least one value")
        out[key] = values
    return out


def _squared_errors(method, params, options, train, fit_val, val, horizons):
    # runs in a worker: returns the fitted model's first scored step and the squared
    # error of every validation step at every horizon, cheap to send back
    model = make_estimator(method, **params, **options).fit(train, validation_data=fit_val)
    first = max(model.first_defined(p) for p in horizons)
    err = np.full((val.N, len(horizons)), np.nan)
    for j, P in enumerate(model._predict_horizons(val, horizons, "validation_data")):
        P = P.reshape(val.N, -1)
        err[first:, j] = np.sum((val.Y[first:] - P[first:]) ** 2, axis=1)
    return first, err


def select(data, validation_data, method="joint", grid=None, *, horizons=(1,), n_jobs=None, tol=0.1,
           refit=True, fit_validation_data=None, **options):
    """Choose a method's settings by validation FIT, fitting a grid of candidates in parallel.

    Parameters
    ----------
    data : IdData, MultiExperiment or sequence of IdData
        The training record, or several (trained on without joins, as by
        :func:`~sysid_deep.identify`).
    validation_data : IdData
        The one record every candidate is scored on.
    method : str, default "joint"
        Any method of :func:`sysid_deep.identify`.
    grid : dict of str -> list
        Settings to search and their values, e.g. ``{"latent_dim": [2, 3], "order": [1, 2, 3]}``;
        every combination is a candidate. List each setting's values from the simplest:
        candidates are ordered as ``itertools.product`` of the values (the first setting
        varying slowest), and the first one within ``tol`` of the best is chosen.
    horizons : iterable of int, default ``(1,)``
        Prediction horizons ``p`` of the score; a candidate's score is its mean
        validation FIT_p over them (e.g. ``(1, 8)`` for short and long horizons alike).
    n_jobs : int, optional
        Number of joblib workers (None: joblib's default, or the active ``parallel_config``).
    tol : float, default 0.1
        FIT points by which the chosen candidate may trail the best: a more complex
        candidate often gains only hundredths of a point by fitting noise.
    refit : bool, default True
        Refit the chosen candidate on ``data`` and return it as ``model``.
    fit_validation_data : IdData, MultiExperiment or sequence of IdData, optional
        Handed to every candidate's fit and to the refit as
        :func:`~sysid_deep.identify`'s ``validation_data``: the deep models stop early
        on it and choose among their restarts by it, each candidate trained as one
        ``identify(data, validation_data=...)`` would be (``validation_data`` itself
        is a natural choice: the CLI's ``--order`` range passes it). None (default):
        the candidates are fitted on ``data`` alone, so a deep candidate trains to the
        plateau of its training cost (or ``max_iter``) and keeps the restart best on
        the training cost; ``validation_data`` then only scores them.
    **options
        Settings shared by every candidate (e.g. ``max_iter``, ``random_state``,
        ``verbose``, ``pca_components``).

    Returns
    -------
    Selection
        The fit of every candidate, the chosen one and (with ``refit``) its model.

    Raises
    ------
    TypeError
        ``data``, ``validation_data`` or ``fit_validation_data`` is not an
        :class:`~sysid_deep.IdData`, ``horizons`` is not an iterable of ints, ``tol`` is not a real number, or a
        setting is given both in ``grid`` and as an option.
    ValueError
        ``tol`` is negative or not finite.
    DataError
        ``horizons`` is empty, ``validation_data`` is too short to score them, or
        ``validation_data`` or ``fit_validation_data`` is not data of the training
        data's system (outputs, inputs, sample time): all before any candidate trains.

    Examples
    --------
    >>> sel = select(train, val, "n4sid", {"order": range(1, 9)}, horizons=(1, 8))  # doctest: +SKIP
    >>> print(sel)                                                                   # doctest: +SKIP
    >>> sel.best_params, sel.model                                                   # doctest: +SKIP
    """
    from joblib import Parallel, delayed

    # the candidates train on one record or several, as identify does; they are scored on one
    data = as_records(data, "data")
    if fit_validation_data is not None:
        fit_validation_data = as_records(fit_validation_data, "fit_validation_data")
    if not isinstance(validation_data, IdData):
        hint = ("; score on one record (validation_data.getexp(k)) or join them"
                if isinstance(validation_data, (MultiExperiment, list, tuple)) else "")
        raise TypeError(f"validation_data must be a sysid_deep.IdData (the one record the "
                        f"candidates are scored on), got {type(validation_data).__name__}{hint}")
    # data of another system fail here, not in every worker after its training
    for name, other in (("validation_data", validation_data), ("fit_validation_data", fit_validation_data)):
        if other is not None:
            check_same_system(other, name, "the training data", data.ny, data.frame_shape, data.nu, data.Ts)
    grid = _check_grid(grid)
    if isinstance(horizons, (str, bytes)) or not hasattr(horizons, "__iter__"):
        raise TypeError(f"horizons must be an iterable of non-negative ints such as (1, 8), got {horizons!r}")
    horizons = [check_horizon(p, "horizons") for p in horizons]
    if not horizons:
        raise DataError("horizons must hold at least one horizon")
    tol = check_positive(tol, "tol", allow_zero=True)
    shared = set(grid) & set(options)
    if shared:
        raise TypeError(f"{', '.join(sorted(shared))} given both in grid and as an option")
    candidates = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
    # unknown or invalid settings, and a validation record too short for a candidate's
    # horizons, fail here, before any candidate trains
    longest, channels = max(horizons), validation_data.Y.reshape(validation_data.N, -1).shape[1]
    for c in candidates:
        estimator = make_estimator(method, **c, **options)
        estimator._check_settings()
        need, why = estimator._min_scored_length(longest, channels, least=True)
        if validation_data.N < need:
            raise DataError(f"validation_data has N={validation_data.N} samples, too short to score the "
                            f"candidate {_label(c)} at horizons up to {longest}: {longest}-step predictions with "
                            f"{why} need at least {need}; use a longer validation record or shorter horizons")
    results = Parallel(n_jobs=n_jobs)(
        delayed(_squared_errors)(method, c, options, data, fit_validation_data, validation_data, horizons)
        for c in candidates
    )
    t0 = max(first for first, _ in results)
    if t0 >= validation_data.N:
        raise DataError(f"validation_data has N={validation_data.N} samples, too short to score "
                        f"horizons up to {max(horizons)}")
    M = validation_data.Y.shape[1]
    # FIT_p = 100 (1 - RMS error) over the common steps t0.., as metrics.fit_percent
    fit = np.array([100.0 * (1.0 - np.sqrt(err[t0:].sum(axis=0) / (err[t0:].shape[0] * M))) for _, err in results])
    best = choose(fit.mean(axis=1), tol)
    model = (make_estimator(method, **candidates[best], **options).fit(data, validation_data=fit_validation_data)
             if refit else None)
    return Selection(candidates, fit, best, horizons, t0, model)


def choose(score, tol=0.1):
    """Index of the first candidate whose score is within ``tol`` of the best (the rule of :func:`select`).

    Parameters
    ----------
    score : array_like, shape (n_candidates,)
        Each candidate's score (higher is better), simplest candidate first. A NaN
        score (a candidate whose predictions diverged) is never chosen.
    tol : float, default 0.1
        How far below the best score the chosen one may be.

    Returns
    -------
    int
        The chosen index.

    Raises
    ------
    TypeError
        ``tol`` is not a real number.
    ValueError
        ``score`` is not a non-empty 1-D array, or ``tol`` is negative or not finite.
    DataError
        No candidate has a finite score.
    """
    tol = check_positive(tol, "tol", allow_zero=True)
    score = np.asarray(score, dtype=float)
    if score.ndim != 1 or score.size == 0:
        raise ValueError(f"score must be a 1-D array of at least one candidate's score, got shape {score.shape}")
    # NaN compares false with everything: as the best it would leave no candidate within tol
    valid = ~np.isnan(score)
    if not valid.any():
        raise DataError(f"no candidate has a finite score (got {score.tolist()}): every one diverged")
    return int(np.flatnonzero(valid & (score >= score[valid].max() - tol))[0])


class OrderSelection(Selection):
    """Result of :func:`select_order` (a :class:`Selection` over ``order``).

    Parameters
    ----------
    selection : Selection
        The selection over ``order`` at one horizon.

    Attributes
    ----------
    orders : list of int
        The candidate orders, in the order tried.
    fit : ndarray
        Validation FIT_p (percent) of every order (one horizon: shape ``(n_orders,)``).
    best_order : int
        The smallest order within ``tol`` points of the best fit.
    horizon, t0 : int
        The scored horizon and first scored time step.
    model : DynamicModel or None
        The chosen order refitted on the training data (when ``refit``).
    """

    def __init__(self, selection):
        super().__init__(selection.candidates, selection.fit, selection.best_index, selection.horizons,
                         selection.t0, selection.model)
        self.fit = self.fit[:, 0]
        self.orders = [c["order"] for c in self.candidates]
        self.best_order = int(self.best_params["order"])
        self.horizon = self.horizons[0]

    def to_dict(self):
        """Every number as plain Python values.

        Returns
        -------
        dict
            ``orders``, ``fit_percent``, ``best_order``, ``horizon`` and ``t0``, as lists,
            floats and ints that ``json.dump`` writes (the model is left out).
        """
        return {"orders": self.orders, "fit_percent": self.fit.tolist(), "best_order": self.best_order,
                "horizon": self.horizon, "t0": self.t0}

    def __str__(self):
        rows = [f"order  FIT_{self.horizon} (%)"]
        rows += [f"{n:5d}  {f:8.3f}" + ("  <- chosen" if n == self.best_order else "")
                 for n, f in zip(self.orders, self.fit)]
        return "\n".join(rows)


def select_order(data, validation_data, method="n4sid", orders=range(1, 11), *, horizon=1, n_jobs=None,
                 tol=0.1, refit=True, fit_validation_data=None, **options):
    """Choose a model order by validation FIT, fitting the candidates in parallel.

    The one-setting case of :func:`select`: ``select(data, validation_data, method,
    {"order": orders}, horizons=(horizon,), ...)``.

    Parameters
    ----------
    data : IdData, MultiExperiment or sequence of IdData
        The training record, or several.
    validation_data : IdData
        The one record every candidate is scored on.
    method : str, default "n4sid"
        Any method of :func:`sysid_deep.identify` that takes an order.
    orders : iterable of int, default ``range(1, 11)``
        The candidate orders.
    horizon : int, default 1
        The prediction horizon ``p`` of the score.
    n_jobs : int, optional
        Number of joblib workers (None: joblib's default, or the active ``parallel_config``).
    tol : float, default 0.1
        The chosen order is the smallest within ``tol`` FIT points of the best: higher
        orders often gain only hundredths of a point by fitting noise.
    refit : bool, default True
        Refit the chosen order on ``data`` and return it as ``model``.
    fit_validation_data : IdData, MultiExperiment or sequence of IdData, optional
        Handed to every fit as ``validation_data`` (early stopping and the choice
        among restarts of the deep models); None fits on ``data`` alone (as in
        :func:`select`).
    **options
        Other settings of the estimator (e.g. ``pca_components``, ``max_iter``).

    Returns
    -------
    OrderSelection
        The fit of every order, the chosen order and (with ``refit``) its model.

    Raises
    ------
    TypeError
        ``data`` or ``validation_data`` is not an :class:`~sysid_deep.IdData`, ``tol``
        is not a real number, or an option is unknown to the method.
    ValueError
        ``tol`` is negative or not finite, or ``method`` is unknown.
    DataError
        ``orders`` is empty, ``horizon`` negative, or ``validation_data`` too short to
        score ``horizon``.
    """
    orders = sorted(int(n) for n in orders)
    if not orders:
        raise DataError("orders must hold at least one order")
    horizon = check_horizon(horizon)
    make_estimator(method, **options)  # unknown options are named before the order
    if not accepts(method, "order"):
        raise TypeError(f"method={method!r} takes no order (it has no model order)")
    return OrderSelection(select(data, validation_data, method, {"order": orders}, horizons=(horizon,),
                                 n_jobs=n_jobs, tol=tol, refit=refit, fit_validation_data=fit_validation_data,
                                 **options))
