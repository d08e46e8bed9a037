"""The method registry: method names, the estimator classes behind them, construction.

``identify``, ``select_order``, ``load`` and the CLI all build and recognise
estimators here. Classes are named as ``"module:Class"`` strings and imported only
when asked for, so this module imports nothing from the package and the baselines
load without the deep model's CasADi work.
"""

import difflib
import importlib
import inspect
import sys

__all__ = ["METHODS", "DEEP_METHODS", "estimator_class", "accepts", "make_estimator", "class_key",
           "class_from_key", "is_deep", "min_record_length"]

#: Method name -> ``"module:Class"`` of its estimator.
METHODS = {
    "joint": "sysid_deep.deep:DeepDynamicalModel",
    "separate": "sysid_deep.deep:DeepDynamicalModel",
    "n4sid": "sysid_deep.baselines.n4sid:N4SID",
    "naive": "sysid_deep.baselines.naive:NaivePredictor",
}

#: The methods whose estimator is the deep model; the method sets its ``training``.
DEEP_METHODS = ("joint", "separate")

#: The default of ``order``: not given (distinct from ``order=None``, N4SID's "choose it").
DEFAULT = object()


def class_from_key(key):
    """Import the class named by a ``"module:Class"`` value of :data:`METHODS`.

    Parameters
    ----------
    key : str
        ``"module:Class"``.

    Returns
    -------
    type
        The class.
    """
    module, _, name = key.partition(":")
    return getattr(importlib.import_module(module), name)


def estimator_class(method):
    """Look up the estimator class of a method.

    Parameters
    ----------
    method : str
        A key of :data:`METHODS`.

    Returns
    -------
    type
        The estimator class (imported on first use).

    Raises
    ------
    ValueError
        ``method`` is not a key of :data:`METHODS`.
    """
    if not isinstance(method, str) or method not in METHODS:
        # MATLAB's n4sid is lower case, the class N4SID upper: name the one meant
        meant = method.lower() if isinstance(method, str) and method.lower() in METHODS else None
        raise ValueError(f"method must be one of {sorted(METHODS)}, got {method!r}"
                         + (f" (did you mean {meant!r}?)" if meant else ""))
    return class_from_key(METHODS[method])


def _options(method):
    return set(inspect.signature(estimator_class(method).__init__).parameters) - {"self"}


def accepts(method, option):
    """Tell whether the estimator of a method has a setting.

    Parameters
    ----------
    method : str
        A key of :data:`METHODS`.
    option : str
        The name of a setting (an ``__init__`` parameter).

    Returns
    -------
    bool
        Whether the estimator takes ``option``.

    Raises
    ------
    ValueError
        ``method`` is not a key of :data:`METHODS`.
    """
    return option in _options(method)


def make_estimator(method="joint", order=DEFAULT, *, _also=(), **options):
    """Build an unfitted estimator for a method.

    Parameters
    ----------
    method : str, default "joint"
        A key of :data:`METHODS`.
    order : int or None, optional
        The model order, for the estimators that have one (see
        :func:`sysid_deep.identify`); not given keeps the estimator's default.
    _also : sequence of str, default ()
        The caller's own keyword arguments (``identify``'s ``validation_data``),
        suggested beside the settings for a mistyped option.
    **options
        Other settings of the estimator.

    Returns
    -------
    DynamicModel
        The estimator, not fitted.

    Raises
    ------
    ValueError
        ``method`` is not a key of :data:`METHODS`.
    TypeError
        ``training`` is passed to a deep method, ``order`` to a method without one, or
        an option the estimator does not have (the message lists the valid ones).
    """
    cls = estimator_class(method)
    accepted = _options(method)
    if method in DEEP_METHODS:
        if "training" in options:
            raise TypeError(f"training is set by method={method!r}; do not pass it as well")
        options["training"] = method
    if order is not DEFAULT:
        if "order" not in accepted:
            raise TypeError(f"method={method!r} takes no order (it has no model order)")
        options["order"] = order
    unknown = sorted(set(options) - accepted)
    if unknown:
        # a typo among some thirty settings: name the one meant, not only the list
        close = {name: difflib.get_close_matches(name, sorted(accepted | set(_also)), n=1) for name in unknown}
        hints = [f"{name} -> {match[0]}" for name, match in close.items() if match]
        raise TypeError(
            f"unknown option(s) {', '.join(unknown)} for method={method!r}"
            + (f" (did you mean {', '.join(hints)}?)" if hints else "")
            + f"; valid options are: {', '.join(sorted(accepted)) or 'none'}"
        )
    return cls(**options)


def min_record_length(method="joint", **options):
    """The fewest samples a record of the training data may have for a method and settings.

    What :func:`sysid_deep.identify` refuses a record for, known before any data:
    a loop that records its own data (``learn_to_control``, ``servo_learning``)
    checks its record lengths with it up front.

    Parameters
    ----------
    method : str, default "joint"
        A key of :data:`METHODS`.
    **options
        Settings of the estimator (``order``, ``loss_horizon``, ...), as
        :func:`sysid_deep.identify` takes them.

    Returns
    -------
    need : int
        A record of fewer samples is refused (``order + loss_horizon + 1`` for the
        deep models; ``2 * block_rows`` for N4SID, with ``block_rows=None`` the
        smallest its automatic choice can be; 2 for the naive predictor). Data may
        ask for more where the limit depends on them (N4SID's Hankel columns).
    why : str
        The settings that ask for it, for messages (``"order=2 and loss_horizon=4"``).

    Raises
    ------
    TypeError, ValueError
        As :func:`make_estimator`, or a setting out of range.
    """
    estimator = make_estimator(method, **options)
    estimator._check_settings()
    return estimator._min_record_length()


def class_key(model):
    """Find the ``"module:Class"`` key of a package estimator, as model files store it.

    Parameters
    ----------
    model : object
        An estimator.

    Returns
    -------
    str
        Its value in :data:`METHODS`.

    Raises
    ------
    TypeError
        ``model`` is not one of the package's estimators.
    """
    key = f"{type(model).__module__}:{type(model).__name__}"
    if key not in METHODS.values():
        raise TypeError(f"model must be one of the package's estimators, got {type(model).__name__}")
    return key


def is_deep(model):
    """Tell whether a model is a deep dynamical model (it has features to encode and decode).

    Asking never imports the deep model's module (and so CasADi).

    Parameters
    ----------
    model : object
        Any object.

    Returns
    -------
    bool
        Whether ``model`` is a :class:`~sysid_deep.DeepDynamicalModel`.
    """
    module = METHODS[DEEP_METHODS[0]].partition(":")[0]
    # a deep model exists only once its module is imported; asking must not import CasADi
    return module in sys.modules and isinstance(model, estimator_class(DEEP_METHODS[0]))
