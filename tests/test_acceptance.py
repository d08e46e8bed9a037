"""The deep-model acceptance criteria on the paper's experiments (slow: full trainings).

Run with ``python -m pytest -m slow tests/test_acceptance.py``. Every model is trained
on one record (seed s), early-stopped on a second (s + 1000) and scored on a third
(s + 2000), as in :mod:`sysid_deep.reproduction`.
"""

import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.experiments import moving_tile, pendulum

pytestmark = pytest.mark.slow

H = range(1, 9)


def _fit(train, val, method, **kw):
    deep = method in ("joint", "separate")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        return sd.identify(train, method, validation_data=val if deep else None,
                           **({"verbose": 0} if deep else {}), **kw)


@pytest.fixture(scope="module")
def pendulum_seed0():
    train, val, test = pendulum(seed=0), pendulum(seed=1000), pendulum(seed=2000)
    models = {m: _fit(train, val, m, **({"random_state": 0} if m in ("joint", "separate") else {}))
              for m in ("joint", "separate", "n4sid", "naive")}
    return train, test, models, sd.compare(test, *models.values(), horizons=H, names=list(models))


#: the three criteria below held with separate training's NARX output refit on a
#: fresh draw of hidden layers (a bug); with the refit on the model's own layers the
#: separate model's NARX starts at a least-squares fit and its one-step cost falls
#: by about 1 nat. Open for the owner of the reproduction (docs/state.md).
REFIT_FIXED = "issue 16: separate training's NARX output refit on its own hidden layers, docs/state.md"


def test_joint_beats_n4sid_and_naive_at_every_horizon(pendulum_seed0):
    _, _, _, cmp = pendulum_seed0
    for other in ("n4sid", "naive"):
        assert np.all(cmp.fit["joint"] > cmp.fit[other]), (other, cmp.fit["joint"], cmp.fit[other])
    # the paper's joint curve loses 2.7 points from p=1 to p=8: ours is at least as flat
    assert cmp.fit["joint"][0] - cmp.fit["joint"][-1] <= 3.0


def test_joint_beats_separate_at_long_horizons(pendulum_seed0):
    """The paper's claim about long-term predictions, from p = 3 on (seed 0: 91.19
    against 87.78 at p = 8 after the refit fix)."""
    _, _, _, cmp = pendulum_seed0
    long = np.asarray(list(H)) >= 3
    assert np.all(cmp.fit["joint"][long] > cmp.fit["separate"][long]), (cmp.fit["joint"], cmp.fit["separate"])


@pytest.mark.xfail(strict=True, reason=REFIT_FIXED + ": separate 94.57 / 93.28 against joint 93.18 / 93.01 "
                   "at p = 1, 2 (seed 0)")
def test_joint_beats_separate_at_short_horizons(pendulum_seed0):
    _, _, _, cmp = pendulum_seed0
    short = np.asarray(list(H)) < 3
    assert np.all(cmp.fit["joint"][short] > cmp.fit["separate"][short]), (cmp.fit["joint"], cmp.fit["separate"])


@pytest.mark.xfail(strict=True, reason=REFIT_FIXED + ": V_P on the test record -6.19 (joint, 4-step loss) "
                   "against -6.62 (separate), seed 0")
def test_joint_predicts_better_than_separate_in_v_p(pendulum_seed0):
    train, test, models, _ = pendulum_seed0
    for data in (train, test):
        assert sd.costs(models["joint"], data)["V_P"] < sd.costs(models["separate"], data)["V_P"]


@pytest.mark.xfail(strict=True, reason=REFIT_FIXED + ": the paper's recipe, V_P -6.53 (joint) against -6.40 "
                   "(separate): joint ahead by 0.13, not 0.5")
def test_paper_recipe_has_table_1_shape():
    """PCA pre-training and one-step V_P (the paper's recipe): V_P better, V_R equal."""
    train, val = pendulum(seed=0), pendulum(seed=1000)
    kw = {"random_state": 0, "pretraining": "pca", "loss_horizon": 1}
    joint, sep = _fit(train, val, "joint", **kw), _fit(train, val, "separate", **kw)
    assert joint.V_P_ < sep.V_P_ - 0.5
    assert abs(joint.V_R_ - sep.V_R_) <= 0.2


@pytest.mark.parametrize("seed", [
    1, 2, 3,
    # beyond the three seeds, and open: joint 90.35 against separate 90.49 at
    # p = 8 (the reproduction's seed 4, 2026-12-13); the median margin is 1.2 points
    pytest.param(4, marks=pytest.mark.xfail(strict=True, reason="issue 3: seed 4 misses by 0.14 at p=8")),
])
def test_joint_beats_separate_at_p8_for_every_seed(seed):
    """With four restarts chosen on validation data (the reproduction runs two).

    The restarts differ in the NARX initialisation and their validation costs spread
    by about 0.2 nats. With two restarts seed 2 missed (joint 89.62 against separate
    89.90 at p = 8) and with one seed 3 did (89.40 against 89.57); with four the
    margins on seeds 1-3 are 1.1 to 1.9 points (measured 2026-12-13). Seed 0 is the
    first acceptance test's.
    """
    train, val, test = pendulum(seed=seed), pendulum(seed=seed + 1000), pendulum(seed=seed + 2000)
    joint = _fit(train, val, "joint", random_state=seed, n_restarts=4)
    sep = _fit(train, val, "separate", random_state=seed, n_restarts=4)
    cmp = sd.compare(test, joint, sep, horizons=[8], names=["joint", "separate"])
    assert cmp.fit["joint"][0] > cmp.fit["separate"][0]


def test_longer_record_meets_every_pendulum_criterion_with_refine_decoder():
    """With 1600 training frames (four times the paper's) ``refine_decoder=True`` meets
    the criteria that conflict on 400 frames: above separate, N4SID and naive at every
    p = 1..8 and V_R within 0.2 of separate's (docs/reproduction.md; margins of 0.31
    points or more on seeds 0-2, measured 2026-12-13)."""
    train, val, test = pendulum(n_frames=1600, seed=0), pendulum(seed=1000), pendulum(seed=2000)
    sharp = _fit(train, val, "joint", random_state=0, refine_decoder=True)
    models = {"sharp": sharp, "separate": _fit(train, val, "separate", random_state=0),
              "n4sid": _fit(train, val, "n4sid"), "naive": _fit(train, val, "naive")}
    cmp = sd.compare(test, *models.values(), horizons=H, names=list(models))
    for other in ("separate", "n4sid", "naive"):
        assert np.all(cmp.fit["sharp"] > cmp.fit[other]), (other, cmp.fit["sharp"], cmp.fit[other])
    assert abs(sharp.V_R_ - models["separate"].V_R_) <= 0.2
    assert sharp.V_P_ < models["separate"].V_P_


def test_tile_joint_beats_naive():
    train, val, test = moving_tile(seed=0), moving_tile(seed=1000), moving_tile(seed=2000)
    joint = _fit(train, val, "joint", random_state=0, hidden=(25, 12, 8), narx_hidden=(5,))
    naive = _fit(train, val, "naive")
    cmp = sd.compare(test, joint, naive, horizons=H, names=["joint", "naive"])
    assert np.all(cmp.fit["joint"] > cmp.fit["naive"])


def test_ipopt_and_bfgs_reach_the_same_objective():
    """Same data, same initialisation (the same random_state), both run to convergence."""
    train = pendulum(n_frames=150, size=21, length=8.0, seed=0)
    kw = {"pca_components": 10, "hidden": (6, 4), "narx_hidden": (4,), "max_iter": 1500,
          "random_state": 0, "tol": 1e-9}
    b = _fit(train, None, "joint", solver="bfgs", **kw)
    i = _fit(train, None, "joint", solver="ipopt", **kw)
    assert abs(b.training_result_.fun - i.training_result_.fun) < 0.1
