"""Argument checks shared by every estimator, ``minimize``, the simulators and the CLI.

Each check returns the value in its plain Python form (``int``, ``float``, ``str``
path) or raises with a message that names the argument and what was expected:
``TypeError`` for a value of the wrong kind, ``ValueError`` (or
:class:`~sysid_deep.exceptions.DataError` for data-dependent quantities such as a
horizon) for a value of the right kind out of range. This module imports nothing
else from the package but :mod:`sysid_deep.exceptions`, so every other module may
use it.
"""

import numbers
import os

import numpy as np

from .exceptions import DataError

__all__ = [
    "check_int",
    "check_positive",
    "check_unit_interval",
    "check_choice",
    "check_bounds",
    "check_flag",
    "check_flags",
    "check_horizon",
    "check_random_state",
    "check_real_array",
    "check_path",
    "check_save_path",
    "numbered_labels",
]


def check_int(value, name, low=None, *, allow_none=False):
    """Check an int (not a bool) ``>= low``; None passes through when ``allow_none``.

    Parameters
    ----------
    value : object
        The value to check.
    name : str
        The argument's name, for the message.
    low : int, optional
        The smallest allowed value (no bound when None).
    allow_none : bool, default False
        Whether None is allowed.

    Returns
    -------
    int or None
        ``value`` as a plain ``int`` (None when it was None and allowed).

    Raises
    ------
    TypeError
        ``value`` is not an int (or None when allowed).
    ValueError
        ``value < low``.
    """
    if value is None and allow_none:
        return None
    expected = "an int" + ("" if low is None else f" >= {low}") + (" or None" if allow_none else "")
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be {expected}, got {value!r}")
    if low is not None and value < low:
        raise ValueError(f"{name} must be {expected}, got {value!r}")
    return int(value)


def check_positive(value, name, allow_zero=False):
    """Check a finite real number ``> 0`` (``>= 0`` with ``allow_zero``).

    Parameters
    ----------
    value : object
        The value to check.
    name : str
        The argument's name, for the message.
    allow_zero : bool, default False
        Whether zero is allowed.

    Returns
    -------
    float
        ``value`` as a float.

    Raises
    ------
    TypeError
        ``value`` is not a real number (a bool is not one).
    ValueError
        ``value`` is not finite, negative, or zero when zero is not allowed.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    value = float(value)
    if not np.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'} and finite, got {value}")
    return value


def check_unit_interval(value, name):
    """Check a real number in ``[0, 1]`` (a gain, a fraction, a forgetting factor).

    Parameters
    ----------
    value : object
        The value to check.
    name : str
        The argument's name, for the message.

    Returns
    -------
    float
        ``value`` as a float.

    Raises
    ------
    TypeError
        ``value`` is not a real number (a bool is not one).
    ValueError
        ``value`` is not finite or outside ``[0, 1]``.
    """
    try:
        checked = check_positive(value, name, allow_zero=True)
    except ValueError:  # below 0 or not finite: one message for every value out of range
        checked = np.nan
    if not checked <= 1:
        raise ValueError(f"{name} must be in [0, 1], got {float(value)}")
    return checked


def check_choice(value, name, choices):
    """Check that a value is one of ``choices``.

    Parameters
    ----------
    value : object
        The value to check.
    name : str
        The argument's name, for the message.
    choices : sequence
        The allowed values.

    Returns
    -------
    object
        ``value``, unchanged.

    Raises
    ------
    ValueError
        ``value`` is not in ``choices``.
    """
    if value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value


def check_bounds(bounds, n, name="bounds"):
    """Check input bounds ``(lo, hi)``: finite, ``lo < hi`` and 0 (the input at rest) inside.

    Parameters
    ----------
    bounds : (lo, hi)
        Scalars or one value per input each.
    n : int
        Number of inputs; scalars are broadcast to it.
    name : str, default "bounds"
        The argument's name, for the message.

    Returns
    -------
    lo : ndarray, shape (n,)
        The lower bounds, a new float array.
    hi : ndarray, shape (n,)
        The upper bounds, a new float array.

    Raises
    ------
    TypeError
        ``bounds`` is not a pair of numbers (or of ``n`` numbers each).
    ValueError
        Non-finite bounds, ``lo >= hi`` for an input, or 0 outside ``[lo, hi]``.
    """
    try:
        lo, hi = bounds
        if lo is None or hi is None:  # np.asarray(None, float) would be NaN: "not finite" misleads
            raise TypeError
        lo = np.broadcast_to(np.asarray(lo, dtype=float), (n,)).copy()
        hi = np.broadcast_to(np.asarray(hi, dtype=float), (n,)).copy()
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a pair (lo, hi) of numbers or of {n} numbers each, got {bounds!r}") from None
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"{name} must be finite, got lo={lo}, hi={hi}")
    if np.any(lo >= hi):
        raise ValueError(f"{name} must have lo < hi for every input, got lo={lo}, hi={hi} (inverted or empty)")
    if np.any(lo > 0) or np.any(hi < 0):
        raise ValueError(f"{name} must contain 0 (the input at rest), got lo={lo}, hi={hi}")
    return lo, hi


def check_flag(value, name):
    """Check True or False (numpy booleans included).

    Parameters
    ----------
    value : object
        The value to check.
    name : str
        The argument's name, for the message.

    Returns
    -------
    bool
        ``value`` as a Python bool.

    Raises
    ------
    TypeError
        ``value`` is not a bool or ``numpy.bool_``.
    """
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_flags(obj, *names):
    """Check that the settings ``names`` of ``obj`` are all True or False.

    Parameters
    ----------
    obj : object
        The estimator whose settings are checked.
    *names : str
        The attribute names of the boolean settings.

    Raises
    ------
    TypeError
        One of the settings is not True or False (the message names it).
    """
    for name in names:
        check_flag(getattr(obj, name), name)


def check_horizon(horizon, name="horizon"):
    """Check a prediction horizon: an int ``>= 0``.

    Parameters
    ----------
    horizon : object
        The value to check.
    name : str, default "horizon"
        The argument's name, for the message.

    Returns
    -------
    int
        ``horizon`` as a plain ``int``.

    Raises
    ------
    TypeError
        ``horizon`` is not an int (a bool is not one).
    DataError
        ``horizon`` is negative.
    """
    if isinstance(horizon, bool) or not isinstance(horizon, numbers.Integral):
        raise TypeError(f"{name} must be a non-negative int, got {horizon!r}")
    if horizon < 0:
        raise DataError(f"{name} must be >= 0, got {horizon}")
    return int(horizon)


def check_random_state(value, name="random_state"):
    """Check a ``random_state``: None, a non-negative int or a ``numpy.random.Generator``.

    Parameters
    ----------
    value : object
        The value to check.
    name : str, default "random_state"
        The argument's name, for the message.

    Returns
    -------
    None, int or numpy.random.Generator
        ``value``, unchanged.

    Raises
    ------
    TypeError
        ``value`` is none of the three.
    """
    ok = (value is None or isinstance(value, np.random.Generator)
          or (isinstance(value, numbers.Integral) and not isinstance(value, bool) and value >= 0))
    if not ok:
        raise TypeError(f"{name} must be None, a non-negative int or a numpy Generator, got {value!r}")
    return value


def check_real_array(value, name, copy=False):
    """Check an array of real numbers and return it as float64.

    Complex values would lose their imaginary part, strings and dates would be parsed
    or reinterpreted: they are refused rather than converted silently. Shape and
    finiteness are the caller's to check (each says what to do about a NaN).

    Parameters
    ----------
    value : array_like
        The values to check.
    name : str
        The argument's name, for the message.
    copy : bool, default False
        Always return a new array (else ``value`` itself when it is a float64 array).

    Returns
    -------
    ndarray
        ``value`` as float64.

    Raises
    ------
    TypeError
        ``value`` is None, a string, a mapping, or not numeric real values.
    """
    if value is None or isinstance(value, (str, bytes, dict)):
        raise TypeError(f"{name} must be a numeric array, got {type(value).__name__}")
    try:
        raw = np.asarray(value)
        if raw.dtype.kind in "cUSMmV":
            raise TypeError(f"dtype {raw.dtype}")
        return np.array(raw, dtype=np.float64, copy=True) if copy else np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array of real values: {exc}") from None


def check_path(path, name="path", what="file name"):
    """Check a ``str``, ``bytes`` or ``os.PathLike`` path.

    Parameters
    ----------
    path : object
        The value to check.
    name : str, default "path"
        The argument's name, for the message.
    what : str, default "file name"
        What the path names, for the message.

    Returns
    -------
    str
        ``path`` as a ``str``.

    Raises
    ------
    TypeError
        ``path`` is not a str, bytes or ``os.PathLike``.
    """
    if isinstance(path, bool) or not isinstance(path, (str, bytes, os.PathLike)):
        raise TypeError(f"{name} must be a str or os.PathLike {what}, got {type(path).__name__}")
    return os.fsdecode(os.fspath(path))


def check_save_path(path, what=""):
    """Check a file name to write to, in a folder that exists.

    Parameters
    ----------
    path : str, bytes or os.PathLike
        The file to write.
    what : str, default ""
        The thing saved, for the message (``"the model "``, with a trailing space).

    Returns
    -------
    str
        ``path`` as a ``str``.

    Raises
    ------
    TypeError
        ``path`` is not a path.
    FileNotFoundError
        The folder of ``path`` does not exist.
    IsADirectoryError
        ``path`` is a folder.
    PermissionError
        The folder of ``path`` cannot be written to.
    """
    path = check_path(path)
    if os.path.isdir(path):
        raise IsADirectoryError(f"cannot save {what}to {path!r}: it is a folder; give a file name in it, "
                                f"such as {os.path.join(path, 'model.npz')!r}")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"cannot save {what}to {path!r}: the folder {folder!r} does not exist")
    # checked here, not left to the write, so that a caller can refuse before minutes of work
    if not os.access(folder, os.W_OK):
        raise PermissionError(f"cannot save {what}to {path!r}: the folder {folder!r} is not writable")
    return path


def check_labels(names, n, name="names"):
    """Check user-given labels for ``n`` items: a sequence of ``n`` distinct strings.

    Parameters
    ----------
    names : sequence of str
        The labels, one per item, in order: a list, tuple or 1-D array (a bare string
        is refused: it is a sequence of characters; so are a set and a dict, whose
        order is not the items').
    n : int
        How many items they name.
    name : str, default "names"
        The argument's name, for the error message.

    Returns
    -------
    list of str
        The labels as strings, in the order given.

    Raises
    ------
    DataError
        If ``names`` is not a 1-D sequence of ``n`` distinct labels.
    """
    want = "1 label" if n == 1 else f"{n} distinct labels"
    # np.ndim is 0 for a set, a dict and a 0-d array (and for a generator, which has no len)
    try:
        flat = not isinstance(names, (str, bytes)) and hasattr(names, "__len__") and np.ndim(names) == 1
    except ValueError:  # ragged nesting
        flat = False
    labels = [str(x) for x in names] if flat else []
    if not flat or len(labels) != n or len(set(labels)) != n:
        raise DataError(f"{name} must be a list of {want}, got {names!r}")
    return labels


def numbered_labels(labels):
    """Make labels distinct by numbering repeats.

    ``["joint", "joint", "n4sid"]`` becomes ``["joint#1", "joint#2", "n4sid"]``.

    Parameters
    ----------
    labels : iterable of str
        The labels, in order.

    Returns
    -------
    list of str
        The labels, each repeated one suffixed ``#k`` by its occurrence.
    """
    labels = list(labels)
    return [f"{lab}#{labels[:i].count(lab) + 1}" if labels.count(lab) > 1 else lab
            for i, lab in enumerate(labels)]
