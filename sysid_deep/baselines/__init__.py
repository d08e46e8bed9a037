"""Classical baselines: the naive previous-frame predictor and N4SID subspace identification."""

from .naive import NaivePredictor

__all__ = ["NaivePredictor"]
