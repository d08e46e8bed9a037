"""Exceptions and warnings of sysid_deep.

Every error subclasses a built-in (as python-control and scikit-learn do), so
``except ValueError`` keeps working for callers who do not know this package.
"""

from sklearn.exceptions import ConvergenceWarning as _SkConvergenceWarning
from sklearn.exceptions import NotFittedError

__all__ = [
    "DataError",
    "NotFittedError",
    "ModelFormatError",
    "TrainingError",
    "ConvergenceWarning",
]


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
    """

    def __init__(self, message, status=None):
        super().__init__(message)
        self.status = status
