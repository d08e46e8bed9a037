"""The state readout: reading the simulators' state back from frames, and its score in compare."""

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep.baselines import NaivePredictor
from sysid_deep.experiments import moving_tile, pendulum, render_pendulum, render_tile
from sysid_deep.readout import (StateReadout, feature_r2, pendulum_readout, read_pendulum, read_tile,
                                tile_readout, wrap_angle)

HALF_DEG = 0.25  # half the step of the 720-angle grid, degrees
LO, HI = 0.5 * 5.75 - 0.5, 50.5 - 0.5 * 5.75  # the tile centres the simulator produces


def _grid_angles(n, seed=0):
    return -np.pi + 2 * np.pi * np.random.default_rng(seed).integers(0, 720, n) / 720


# -- reading back rendered frames ----------------------------------------------------------

def test_pendulum_readout_recovers_rendered_angles():
    th = np.random.default_rng(0).uniform(-4 * np.pi, 4 * np.pi, 300)  # unwrapped, as the simulator's
    err = np.degrees(np.abs(wrap_angle(read_pendulum(render_pendulum(th)) - th)))
    assert err.max() <= HALF_DEG
    # the parabola through the correlation peak does much better than the grid
    assert err.max() < 0.1
    coarse = np.degrees(np.abs(wrap_angle(read_pendulum(render_pendulum(th), refine=False) - th)))
    assert coarse.max() <= 2 * HALF_DEG and np.mean(coarse) < HALF_DEG


def test_pendulum_readout_is_exact_on_the_grid():
    # the true template is the unique maximiser of the normalised correlation (Cauchy-Schwarz)
    th = _grid_angles(200)
    np.testing.assert_array_equal(read_pendulum(render_pendulum(th), refine=False), wrap_angle(th))


def test_tile_readout_recovers_rendered_positions():
    pos = np.random.default_rng(1).uniform(LO, HI, (300, 2))
    err = np.abs(read_tile(render_tile(pos)) - pos)
    assert err.max() <= 0.25  # half the 0.5-pixel grid, per axis
    assert np.sqrt(np.mean(err**2)) < 0.05
    grid = LO + 0.5 * np.random.default_rng(2).integers(0, int((HI - LO) / 0.5) + 1, (100, 2))
    np.testing.assert_allclose(read_tile(render_tile(grid), refine=False), grid, atol=1e-12)


def test_tile_centroid_is_not_exact_but_within_its_bound():
    # why template matching: the intensity centroid counts a partly covered edge pixel
    # at its centre, off by up to 1 / (8 side) pixels (render_tile's docstring)
    pos = np.random.default_rng(3).uniform(LO, HI, (200, 2))
    F = render_tile(pos)
    j = np.arange(51)
    centroid = np.column_stack([(F.sum(1) * j).sum(1), (F.sum(2) * j).sum(1)]) / F.sum((1, 2))[:, None]
    err = np.abs(centroid - pos)
    assert 1e-3 < err.max() <= 1 / (8 * 5.75)


def test_readout_of_the_simulators_state():
    data, state = pendulum(n_frames=60, seed=4, return_state=True)
    r = pendulum_readout()
    assert r.error(r(data.frames), r.from_state(state)).max() <= HALF_DEG
    data, state = moving_tile(n_frames=60, seed=4, return_state=True)
    r = tile_readout()
    assert r.error(r(data.frames), r.from_state(state)).max() <= 0.25 * np.sqrt(2)


def test_readout_ignores_brightness():
    # a dim prediction in the right place reads back where it is
    th = _grid_angles(20, seed=5)
    np.testing.assert_array_equal(read_pendulum(0.3 * render_pendulum(th), refine=False), wrap_angle(th))


# -- wrapping --------------------------------------------------------------------------------

@pytest.mark.parametrize("angle, wrapped", [
    (0.0, 0.0), (np.pi, np.pi), (-np.pi, np.pi), (3 * np.pi, np.pi), (-3 * np.pi, np.pi),
    (2 * np.pi + 0.1, 0.1), (-0.1, -0.1), (-2 * np.pi - 0.1, -0.1), (np.pi + 0.1, -np.pi + 0.1),
])
def test_wrap_angle(angle, wrapped):
    assert wrap_angle(angle) == pytest.approx(wrapped, abs=1e-12)


def test_periodic_error_takes_the_short_way_round():
    r = pendulum_readout()
    est, true = np.radians([[359.0], [1.0], [-179.0]]), np.radians([[1.0], [359.0 + 720.0], [179.0]])
    np.testing.assert_allclose(r.error(est, true), [2.0, 2.0, 2.0], atol=1e-9)


# -- the state error in compare -----------------------------------------------------------------

class _Oracle(NaivePredictor):
    """Predicts every frame exactly (the true next frame at every horizon)."""

    def predict(self, data, horizon=1):
        return data.frames.copy()


class _Dim(NaivePredictor):
    """The naive prediction at half brightness."""

    def predict(self, data, horizon=1):
        return 0.5 * super().predict(data, horizon)


@pytest.fixture(scope="module")
def grid_pendulum():
    """A pendulum record whose angles lie on the readout's grid, given unwrapped."""
    th = _grid_angles(40, seed=6) + 2 * np.pi * (np.arange(40) // 7)  # several turns
    u = np.random.default_rng(7).standard_normal((40, 1))
    return sd.IdData(render_pendulum(th), u, 0.1), np.column_stack([th, np.zeros(40)])


def test_compare_state_error_of_exact_and_naive_predictions(grid_pendulum):
    data, state = grid_pendulum
    r = pendulum_readout(refine=False)
    naive, oracle = sd.identify(data, "naive"), _Oracle().fit(data)
    hz = [0, 1, 3]
    res = sd.compare(data, oracle, naive, horizons=hz, names=["oracle", "naive"], state=state, readout=r)
    # zero but for the rounding of the turns (2 pi k) taken off the unwrapped angles
    np.testing.assert_allclose(res.state_error["oracle"]["rms"], 0.0, atol=1e-9)
    np.testing.assert_allclose(res.state_error["oracle"]["median"], 0.0, atol=1e-9)
    # the naive p-step prediction shows the angle p steps back: its error is the wrapped motion
    t0 = res.t0
    for k, p in enumerate(hz):
        e = np.degrees(np.abs(wrap_angle(state[t0:, 0] - state[t0 - p:data.N - p, 0])))
        assert res.state_error["naive"]["rms"][k] == pytest.approx(np.sqrt(np.mean(e**2)), abs=1e-9)
        assert res.state_error["naive"]["median"][k] == pytest.approx(np.median(e), abs=1e-9)
    np.testing.assert_allclose(res.peak_ratio["naive"], 1.0)
    assert res.state_unit == "deg"
    d = res.to_dict()
    assert d["state_error"]["naive"]["rms"] == res.state_error["naive"]["rms"].tolist()
    assert "state error median (deg)" in str(res)


def test_compare_peak_ratio_of_a_dim_prediction(grid_pendulum):
    data, state = grid_pendulum
    r = pendulum_readout(refine=False)
    res = sd.compare(data, _Dim().fit(data), sd.identify(data, "naive"), horizons=[1, 2],
                     names=["dim", "naive"], state=state, readout=r)
    np.testing.assert_allclose(res.peak_ratio["dim"], 0.5)
    np.testing.assert_array_equal(res.state_error["dim"]["rms"], res.state_error["naive"]["rms"])


def test_compare_without_state_has_none(grid_pendulum):
    data, _ = grid_pendulum
    res = sd.compare(data, sd.identify(data, "naive"), horizons=[1])
    assert res.state_error is None and res.peak_ratio is None and res.to_dict()["state_error"] is None


def test_compare_state_bad_input(grid_pendulum):
    data, state = grid_pendulum
    naive, r = sd.identify(data, "naive"), pendulum_readout()
    signals = sd.IdData(np.zeros((30, 2)), np.random.default_rng(0).standard_normal((30, 1)))
    cases = [
        (dict(state=state), TypeError, "together"),
        (dict(readout=r), TypeError, "together"),
        (dict(state=state[:-1], readout=r), sd.DataError, "one row per sample"),
        (dict(state=state, readout="angle"), TypeError, "StateReadout"),
    ]
    for kw, exc, match in cases:
        with pytest.raises(exc, match=match):
            sd.compare(data, naive, horizons=[1], **kw)
    with pytest.raises(TypeError, match="signals"):
        sd.compare(signals, sd.identify(signals, "naive"), horizons=[1], state=np.zeros((30, 2)), readout=r)


def test_readers_bad_input():
    with pytest.raises(sd.DataError, match=r"\(N, 51, 51\)"):
        read_pendulum(np.zeros((3, 20, 20)))
    with pytest.raises(sd.DataError, match="finite"):
        read_tile(np.full((1, 51, 51), np.nan))
    with pytest.raises(ValueError, match="n_angles"):
        read_pendulum(np.zeros((1, 51, 51)), n_angles=2)
    with pytest.raises(ValueError, match="step"):
        read_tile(np.zeros((1, 51, 51)), step=0)
    with pytest.raises(TypeError, match="callables"):
        StateReadout("read", lambda s: s)
    with pytest.raises(sd.DataError, match="same shape"):
        tile_readout().error(np.zeros((3, 2)), np.zeros((4, 2)))


# -- the feature-space number ------------------------------------------------------------------

def test_feature_r2_exact_quadratic_and_unrelated():
    rng = np.random.default_rng(8)
    Z = rng.standard_normal((500, 2))
    Y = np.column_stack([1 + Z[:, 0] ** 2 - 2 * Z[:, 0] * Z[:, 1], 3 * Z[:, 1] + 0.5 * Z[:, 1] ** 2])
    assert feature_r2(Z, Y) == pytest.approx(1.0, abs=1e-12)
    # a linear map explains only 3 z2: 9 of the pooled variance 6 + 9.5
    assert feature_r2(Z, Y, degree=1) == pytest.approx(9 / 15.5, abs=0.05)
    # unrelated features explain about (monomials - 1) / N of the variance
    assert feature_r2(Z, rng.standard_normal((500, 2))) < 5 * 5 / 500
    with pytest.raises(sd.DataError, match="same length"):
        feature_r2(Z, Y[:-1])
    with pytest.raises(sd.DataError, match="more than 6 samples"):
        feature_r2(Z[:5], Y[:5])



def test_feature_r2_fitted_on_training_scored_on_test():
    rng = np.random.default_rng(9)

    def quadratic(Z):
        return np.column_stack([1 + Z[:, 0] ** 2 - 2 * Z[:, 0] * Z[:, 1], 3 * Z[:, 1]])

    Z, Zt = rng.standard_normal((50, 2)), rng.standard_normal((400, 2))
    # an exact relation learnt on one record holds on another
    assert feature_r2(Zt, quadratic(Zt), train_features=Z, train_target=quadratic(Z)) == pytest.approx(1.0, abs=1e-12)
    # noise fitted with 6 monomials on 20 samples: in-sample about 5 / 19 of the variance is
    # "explained", out of sample the map is worse than the mean (expected test error
    # 1 + 6 / 13 of the variance, so R^2 near -0.46)
    noise, noise_t = rng.standard_normal((20, 1)), rng.standard_normal((400, 1))
    assert feature_r2(Z[:20], noise) > 0.0
    assert feature_r2(Zt, noise_t, train_features=Z[:20], train_target=noise) < 0.0
    with pytest.raises(sd.DataError, match="given together, got only train_features"):
        feature_r2(Zt, quadratic(Zt), train_features=Z)
    with pytest.raises(sd.DataError, match="train_features and train_target must have the same length"):
        feature_r2(Zt, quadratic(Zt), train_features=Z, train_target=quadratic(Z)[:-1])
    with pytest.raises(sd.DataError, match="must have the columns of features and target"):
        feature_r2(Zt, quadratic(Zt), train_features=Z[:, :1], train_target=quadratic(Z))

def test_structure_target_of_an_angle_is_its_cosine_and_sine():
    state = np.column_stack([[0.0, np.pi / 2, 2 * np.pi + np.pi], [1.0, 2.0, 3.0]])
    np.testing.assert_allclose(pendulum_readout().structure_target(state), [[1, 0], [0, 1], [-1, 0]], atol=1e-12)
    np.testing.assert_array_equal(tile_readout().structure_target(state), state)
