"""The measurement helpers of validation/ that do more than call the package."""

import importlib.util
import os

import numpy as np

from sysid_deep.objectives import CostGraph

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _load(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(ROOT, "validation", f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _one_step_joint_cost(model, data):
    g = CostGraph(model.net_, model._to_features(data), model._scale_u(data.u), model._residual(data),
                  model.n_outputs_, "joint", 1)
    return float(g.cost(model.params_))


def test_refit_decoder_changes_only_the_decoder_and_lowers_its_cost(small_deep, bar_data):
    train, val = bar_data
    before = small_deep.params_.copy()
    sharp = _load("tradeoff").refit_decoder(small_deep, train, val)
    assert np.array_equal(small_deep.params_, before)  # the input model is not touched
    lay = small_deep.net_.layout
    dec = lay.indices("dec.")
    rest = np.setdiff1d(np.arange(lay.size), dec)
    assert np.array_equal(sharp.params_[rest], before[rest])  # encoder and NARX held
    assert not np.array_equal(sharp.params_[dec], before[dec])
    # the refit minimises the paper's one-step V_R + V_P and keeps its best point on
    # validation data, so neither cost can end above where it started
    assert _one_step_joint_cost(sharp, val) <= _one_step_joint_cost(small_deep, val)
    assert _one_step_joint_cost(sharp, train) < _one_step_joint_cost(small_deep, train)
    # the encoder is the model's, so are the features
    assert np.array_equal(sharp.encode(val), small_deep.encode(val))
