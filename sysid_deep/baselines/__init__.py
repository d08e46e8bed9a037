"""Classical baselines: the naive previous-frame predictor and N4SID subspace identification."""

from .n4sid import N4SID
from .naive import NaivePredictor

__all__ = ["NaivePredictor", "N4SID"]
