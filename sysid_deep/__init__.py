"""sysid_deep: deep dynamical models from image pixels, beside classical system identification.

Implements Wahlström, Schön and Deisenroth, "Learning deep dynamical models from image
pixels": a deep auto-encoder to low-dimensional features and a NARX predictor in
feature space, trained jointly by prediction-error minimisation, with N4SID and naive
baselines behind one ``identify`` / ``predict`` / ``compare`` API.
"""

from ._version import __version__

from .api import CompareResult, compare, costs, identify, predict, simulate
from .baselines import N4SID, NaivePredictor
from .data import IdData, MultiExperiment, merge
from .deep import DeepDynamicalModel
from .io import load
from .exceptions import (
    ConvergenceWarning,
    DataError,
    DataWarning,
    ModelFormatError,
    NotFittedError,
    TrainingError,
)
from .metrics import fit_percent, log_mse, nrmse_fit
from .preprocessing import PixelPCA
from .selection import OrderSelection, Selection, select, select_order

__all__ = [
    "IdData",
    "MultiExperiment",
    "merge",
    "identify",
    "predict",
    "simulate",
    "compare",
    "costs",
    "select",
    "Selection",
    "select_order",
    "OrderSelection",
    "CompareResult",
    "load",
    "DeepDynamicalModel",
    "NaivePredictor",
    "N4SID",
    "PixelPCA",
    "fit_percent",
    "nrmse_fit",
    "log_mse",
    "DataError",
    "ModelFormatError",
    "NotFittedError",
    "TrainingError",
    "ConvergenceWarning",
    "DataWarning",
]


def __getattr__(name):
    # sd.sources, sd.plot, sd.experiments, ...: submodules of higher layers that importing
    # the package does not import (docs/design.md, "Layers"); say how to reach them
    import pkgutil

    if name in {m.name for m in pkgutil.iter_modules(__path__)}:
        raise AttributeError(f"module 'sysid_deep' has no attribute {name!r}: sysid_deep.{name} is a submodule "
                             f"that 'import sysid_deep' does not import; import it first: "
                             f"'from sysid_deep import {name}' (or 'import sysid_deep.{name}')")
    raise AttributeError(f"module 'sysid_deep' has no attribute {name!r}")

