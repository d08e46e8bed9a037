"""The measurement tools of issue 16 (validation/state_decompose.py, validation/state_narx.py).

Each check has its answer from geometry or from the simulator's own equations.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "validation"))

import state_decompose  # noqa: E402
import state_narx  # noqa: E402
from sysid_deep import experiments  # noqa: E402
from sysid_deep.readout import pendulum_readout, tile_readout, wrap_angle  # noqa: E402


@pytest.fixture(scope="module")
def angles():
    return np.random.default_rng(3).uniform(0.0, 2 * np.pi, 400)


def test_closest_approach_of_a_circle_is_the_chord_of_the_gap(angles):
    loop = state_decompose.Loop(angles, 0.8 * np.vstack([np.cos(angles), np.sin(angles)]))
    d, a, b = loop.closest_approach(apart=30.0)
    # two points of a circle of radius r at least 30 degrees apart: nearest at exactly 30
    assert d == pytest.approx(2 * 0.8 * np.sin(np.radians(15.0)), rel=1e-9)
    assert abs(wrap_angle(np.radians(a - b))) == pytest.approx(np.radians(30.0), abs=1e-9)


@pytest.mark.parametrize("block", [97, 500])
def test_closest_approach_finds_the_crossing_of_a_figure_eight(angles, block):
    # (cos t, sin 2t) crosses itself at t = 90 and 270 degrees (both at (0, 0))
    loop = state_decompose.Loop(angles, np.vstack([np.cos(angles), np.sin(2 * angles)]))
    d, a, b = loop.closest_approach(block=block)
    assert d < 1e-9
    assert sorted([a, b]) == pytest.approx([90.0, 270.0], abs=1e-9)


def test_true_dynamics_are_exact_on_exact_angles():
    data, state = experiments.pendulum(n_frames=60, seed=4, return_state=True)
    for order in (2, 3):
        for p, pred in enumerate(state_decompose.true_dynamics(state[:, 0], data.u, order)):
            np.testing.assert_allclose(pred, state[order - 1 + p:, 0][:len(pred)], atol=1e-9)


def test_symmetric_records_are_frames_of_the_turned_and_mirrored_arm():
    data, state = experiments.pendulum(n_frames=40, seed=5, return_state=True)
    records = state_narx.symmetric_records(data, state)
    assert len(records) == 8
    reader = pendulum_readout()
    A, B = experiments.pendulum_zoh()
    for k, (rec, x) in enumerate(records):
        sign = -1.0 if k >= 4 else 1.0
        np.testing.assert_allclose(x[:, 0], sign * state[:, 0] + (k % 4) * np.pi / 2, atol=1e-15)
        # the renderer's pivot is the centre pixel: the turned frames are the renderer's
        # frames of the turned angle, to rounding, and read back to the readout's own
        # precision (0.05 degrees)
        np.testing.assert_allclose(rec.frames, experiments.render_pendulum(x[:, 0]), atol=1e-12)
        err = np.degrees(np.abs(wrap_angle(reader(rec.frames)[:, 0] - x[:, 0])))
        assert err.max() < 0.05
        # and the turned (mirrored: torque negated) states obey the same ZOH dynamics
        np.testing.assert_allclose(x[1:], x[:-1] @ A.T + np.outer(rec.u[:-1, 0], B), atol=1e-12)
    np.testing.assert_array_equal(records[0][0].frames, data.frames)
    assert len(state_narx.symmetric_records(data)) == 8


def test_symmetric_records_of_the_tile_turn_its_centre_and_increments():
    data, state = experiments.moving_tile(n_frames=30, seed=1, return_state=True)
    records = state_narx.symmetric_records(data, state, "tile")
    reader = tile_readout()
    centre = np.full(2, (data.frames.shape[1] - 1) / 2)
    for rec, x in records:
        # the renderer's frames of the turned centres, to rounding; read back within the
        # readout's precision on rendered frames (0.22 px)
        np.testing.assert_allclose(rec.frames, experiments.render_tile(x), atol=1e-12)
        assert np.linalg.norm(reader(rec.frames) - x, axis=1).max() < 0.22
        # the integrator p[k+1] = p[k] + u[k] holds for the turned centres and increments,
        # and every map keeps the distance to the frame centre
        np.testing.assert_allclose(x[1:], x[:-1] + rec.u[:-1], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(x - centre, axis=1), np.linalg.norm(state - centre, axis=1))
    # the 8 maps are distinct: the first frame's centre lands in 8 different places
    assert len({tuple(np.round(x[0], 6)) for _, x in records}) == 8
