"""Model files written by an earlier version still load and predict as they did.

``tests/data/model_files_v1/`` was written by ``make_fixtures.py`` (beside the files)
with the code of commit ba4cf76, before the restructuring of issue 14: a joint, a
refined and a separately trained deep model on small pendulum frames, a deep model
on signals without PCA, N4SID and the naive predictor, with their predictions at
horizons 0, 1 and 3 (every fifth row from row 5). Loading must reproduce those
predictions, and a fresh fit with the same settings and ``random_state`` must
reproduce them too (training is deterministic, so a refactoring that changes it
shows here), except where training was changed on purpose (``CHANGED``).
"""

import json
import os
import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.registry import METHODS, class_from_key

HERE = os.path.join(os.path.dirname(__file__), "data", "model_files_v1")
ROWS = slice(5, None, 5)
HORIZONS = (0, 1, 3)

with open(os.path.join(HERE, "settings.json")) as _f:
    SETTINGS = json.load(_f)


@pytest.fixture(scope="module")
def stored():
    with np.load(os.path.join(HERE, "predictions.npz")) as f:
        preds = {k: f[k] for k in f.files}
    data = {k: sd.IdData.load(os.path.join(HERE, f"{k}.npz")) for k in ("frames", "signals")}
    return preds, data


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_old_file_loads_and_predicts_as_before(name, stored):
    preds, data = stored
    model = sd.load(os.path.join(HERE, f"{name}.npz"))
    d = data[SETTINGS[name]["data"]]
    for p in HORIZONS:
        np.testing.assert_allclose(model.predict(d, p)[ROWS], preds[f"{name}/p{p}"], rtol=0, atol=1e-12)


#: deliberate changes of training since the files were written: model -> (horizons
#: still reproduced, why the others changed)
CHANGED = {"deep_separate": ((0,), "issue 16: separate training refits the NARX output layer on the "
                                   "model's own hidden layers (it used a fresh draw); the auto-encoder "
                                   "stage, hence the reconstructions, is unchanged")}


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_fresh_fit_reproduces_the_old_file(name, stored):
    preds, data = stored
    s = SETTINGS[name]
    opts = {k: tuple(v) if isinstance(v, list) else v for k, v in s["options"].items()}
    # the settings whose default changed since the files were written, at the value they had
    opts = {**type(sd.load(os.path.join(HERE, f"{name}.npz")))._defaults_before, **opts}
    d = data[s["data"]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        # the stored N4SID model went through the stability re-estimation too: its
        # predictions, not the warning, are what this test checks
        warnings.filterwarnings("ignore", "the estimated A was unstable", RuntimeWarning)
        model = sd.identify(d, s["method"], **opts)
    kept = CHANGED.get(name, (HORIZONS,))[0]
    for p in HORIZONS:
        got, old = model.predict(d, p)[ROWS], preds[f"{name}/p{p}"]
        if p in kept:
            np.testing.assert_allclose(got, old, rtol=0, atol=1e-12)
        else:
            assert np.abs(got - old).max() > 1e-6  # the change is real, so CHANGED stays accurate


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_a_setting_whose_default_changed_loads_at_the_value_the_file_was_fitted_with(name):
    # output_disturbance became "persistent" after these files were written without it
    model = sd.load(os.path.join(HERE, f"{name}.npz"))
    for setting, before in model._defaults_before.items():
        assert getattr(model, setting) == before != type(model)().get_params()[setting]
    assert model.disturbance_coef_ is None


@pytest.mark.parametrize("name,expected", [
    ("deep_joint", [("joint", "joint", 4, None)]),
    ("deep_refine", [("joint", "joint", 2, None), ("refine", "joint", 1, ("dec.",))]),
    ("deep_separate", [("reconstruction", "reconstruction", 1, ("enc.", "dec.")),
                       ("prediction", "prediction", 4, ("narx.",))]),
])
def test_old_files_get_their_training_stages(name, expected):
    """The stages are rebuilt from the settings, so files that never stored them carry them."""
    model = sd.load(os.path.join(HERE, f"{name}.npz"))
    got = [(s.name, s.cost, s.loss_horizon, s.free) for s in model.stages_]
    assert got == expected
    assert [r.stage for r in model.stage_results_] == model.stages_
    # only the NARX stage of separate training starts from a refitted output layer
    assert [s.refit_narx_output for s in model.stages_] == [s[0] == "prediction" for s in expected]


# -- versions: a change of settings raises the version (docs/design.md, "Versions") ----------
with open(os.path.join(os.path.dirname(__file__), "data", "settings_by_version.json")) as _f:
    SETTINGS_BY_VERSION = json.load(_f)


def _release(version):
    return tuple(int(x) for x in version.split("."))


def test_a_change_of_settings_raises_the_version():
    """Every model class's settings are those of the latest version in the table.

    A setting added, removed or renamed without a new entry, and a new entry without a
    new ``__version__``, both fail: ``written_by`` in a model file names the version a
    refused setting came from only if the number goes up with the settings.
    """
    versions = list(SETTINGS_BY_VERSION)
    assert versions == sorted(versions, key=_release) and len(set(versions)) == len(versions)
    for earlier, later in zip(versions, versions[1:]):  # an entry only where the settings changed
        assert SETTINGS_BY_VERSION[earlier] != SETTINGS_BY_VERSION[later], (earlier, later)
        # a setting changes the MINOR number (or the MAJOR), not the PATCH
        assert _release(later)[:2] > _release(earlier)[:2], (earlier, later)
    latest = versions[-1]
    running = {key: sorted(class_from_key(key)().get_params(deep=False)) for key in sorted(set(METHODS.values()))}
    assert _release(latest) <= _release(sd.__version__)
    for key in sorted(set(running) | set(SETTINGS_BY_VERSION[latest])):
        now, then = set(running.get(key, ())), set(SETTINGS_BY_VERSION[latest].get(key, ()))
        assert now == then, (
            f"{key}: settings added {sorted(now - then)}, removed {sorted(then - now)} since {latest}. "
            "Raise the MINOR of __version__ (sysid_deep/_version.py) and add its entry to "
            "tests/data/settings_by_version.json; never edit an entry of a version on main")
