"""Exceptions and warnings of sysid_deep.

Every error subclasses a built-in (as python-control and scikit-learn do), so
``except ValueError`` keeps working for callers who do not know this package.
"""

import os
import sys
import warnings

from sklearn.exceptions import ConvergenceWarning as _SkConvergenceWarning
from sklearn.exceptions import NotFittedError

__all__ = [
    "DataError",
    "NotFittedError",
    "ModelFormatError",
    "TrainingError",
    "ConvergenceWarning",
    "DataWarning",
    "warn_external",
]

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__)) + os.sep


class DataError(ValueError):
    """Invalid identification data: wrong shape, non-finite values, too short a record."""


class ModelFormatError(ValueError):
    """A saved model file is corrupt, truncated, of another format version, or not a model."""


class TrainingError(FloatingPointError):
    """Training produced a non-finite cost or diverged and could not recover."""


class ConvergenceWarning(_SkConvergenceWarning):
    """The optimiser stopped without meeting its convergence test.

    Subclasses scikit-learn's warning so ``warnings.filterwarnings`` on either works.
    The solver's status is carried in the message and in the ``status`` attribute.

    Parameters
    ----------
    message : str
        What stopped, for the reader.
    status : object, optional
        The solver's own status (an IPOPT return status, scipy's message).

    Attributes
    ----------
    status : object or None
        The ``status`` given.
    """

    def __init__(self, message, status=None):
        super().__init__(message)
        self.status = status


class DataWarning(UserWarning):
    """Data that are accepted but look wrong.

    For example frames slightly outside [0, 1], a shape that suggests ``(H, W, N)``, or
    validation data identical to the training data.
    """


def warn_external(message, category=UserWarning):
    """Warn at the first caller outside this package (the user's line).

    ``stacklevel`` counted by hand would depend on the path into the package
    (``identify`` or ``fit``, ``select_order``, the CLI); walking the stack does not.
    Frames of joblib are passed over too: the package runs ``select``'s candidates and
    the reproduction's jobs through it, and a warning at ``joblib/parallel.py`` would
    name no line of the user's.

    Parameters
    ----------
    message : str or Warning
        The warning, or its message.
    category : type of Warning, default UserWarning
        The warning's class, when ``message`` is a str.
    """
    frame, level = sys._getframe(1), 2
    while frame is not None and _passed_over(frame.f_code.co_filename):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, category, stacklevel=level)


def _passed_over(filename):
    """True for a frame of this package or of joblib (not the user's line)."""
    path = os.path.abspath(filename)
    return path.startswith(_PACKAGE_DIR) or f"{os.sep}joblib{os.sep}" in path
