"""The measurement tools of issue 16 (validation/state_decompose.py, state_unfold.py, state.py).

Each check has its answer from geometry or from the simulator's own equations.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "validation"))

import state  # noqa: E402
import state_decompose  # noqa: E402
import state_unfold  # noqa: E402
import sysid_deep as sd  # noqa: E402
from sysid_deep import experiments, reproduction  # noqa: E402
from sysid_deep.readout import pendulum_readout  # noqa: E402
from sysid_deep.readout import wrap_angle  # noqa: E402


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


def test_unfold_criterion_is_zero_for_features_of_the_structure_it_fits():
    # features that follow z_{t+1} = L phi_t + B (u (x) z)_t + c exactly: the least-squares fit
    # of the criterion recovers them, so its validation error is zero to rounding; a feature
    # that is not a function of the regressors (noise) is unpredictable, so about 1 (2 / 2 parts)
    from sysid_deep.predictor import bilinear_regressors, regressor

    rng = np.random.default_rng(0)
    order, m, nu, N = 2, 2, 1, 400
    L = 0.2 * rng.standard_normal((m, order * (m + nu)))
    B = 0.1 * rng.standard_normal((m, order * nu * order * m))
    c = 0.05 * rng.standard_normal(m)

    def record(seed):
        r = np.random.default_rng(seed)
        U, Z = r.uniform(-1, 1, (nu, N)), np.zeros((m, N))
        Z[:, :order] = r.standard_normal((m, order))
        for t in range(order, N):
            Phi = regressor([Z[:, t - 1 - k:t - k] for k in range(order)], [U[:, t - 1 - k:t - k] for k in range(order)])
            Z[:, t] = L @ Phi[:, 0] + B @ bilinear_regressors(Phi, order, m, nu)[:, 0] + c
        return Z, U

    (Z, U), (Zv, Uv) = record(1), record(2)
    assert np.abs(Z).max() < 10 and Zv[:, -50:].std() > 1e-2  # bounded and still moving
    assert state_unfold.one_step_error(Z, U, Zv, Uv, order) < 1e-20
    noise = rng.standard_normal((m, N))
    assert 0.9 < state_unfold.one_step_error(noise, U, rng.standard_normal((m, N)), Uv, order) < 1.2


def test_to_naive_is_zero_for_naive_and_the_step_for_the_true_frames():
    """Naive's p-step prediction is the frame t - p, so its read-back distance to naive's is
    0 at every p; a "model" predicting the true frame t is as far as the state moved in p
    steps (the readout of two rendered frames: their angles' difference within 0.1 deg)."""
    data, st = experiments.pendulum(n_frames=40, seed=5, return_state=True)
    reader = pendulum_readout()
    naive = sd.identify(data, "naive")
    assert state.to_naive(data, naive, reader, 8)["median"] == [0.0] * 8

    class Oracle:
        def predict(self, d, p):
            return d.frames

    step = state.to_naive(data, Oracle(), reader, 8, horizons=[1, 3])
    for k, p in enumerate([1, 3]):
        moved = np.degrees(np.abs(wrap_angle(st[8:, 0] - st[8 - p:40 - p, 0])))
        assert abs(step["median"][k] - np.median(moved)) < 0.1


def test_reproduction_scale_is_the_reproductions_settings():
    """--scale reproduction trains what sysid-deep reproduce trains (its networks and budget)."""
    for experiment in ("pendulum", "tile"):
        _, _, training = reproduction._settings(experiment, False, None, None)
        assert state.settings(experiment, "reproduction") == {**sd.paper.EXPERIMENTS[experiment]["model"], **training}
        assert training["max_iter"] == 3000 and training["plateau_tol"] is None
    assert state.settings("tile", "reproduction")["n_restarts"] == 4
    assert state.settings("pendulum", "issue") == {"order": 2}


def test_training_set_of_the_copies_pairs_each_frame_with_its_state():
    """--symmetry trains on the 8 copies; their states, end to end, are the copies' frames' states."""
    from sysid_deep.readout import tile_readout

    copies, st = state.training_set("tile", 3, train_frames=20, symmetry=True)
    assert copies.Ne == 8 and st.shape == (160, 2)
    # the readout's precision on rendered frames is 0.22 px (docs/state.md)
    assert np.linalg.norm(tile_readout()(copies.joined().frames) - st, axis=1).max() < 0.22
    record, st0 = state.training_set("tile", 3, train_frames=20)
    np.testing.assert_array_equal(record.frames, copies.experiments[0].frames)
    np.testing.assert_array_equal(st0, st[:20])
    # the 4 of the mirrors' group: the record, its half turn, its row and column mirrors
    four, st4 = state.training_set("tile", 3, train_frames=20, symmetry=4)
    np.testing.assert_array_equal(four.experiments[1].frames, record.frames[:, ::-1, ::-1])
    np.testing.assert_array_equal(four.experiments[2].frames, record.frames[:, ::-1, :])
    np.testing.assert_array_equal(four.experiments[3].frames, record.frames[:, :, ::-1])
    np.testing.assert_array_equal(st4[20:40], st[40:60])
    np.testing.assert_array_equal(st4[40:60], st[80:100])  # copies 4 and 6 of the 8
    np.testing.assert_array_equal(st4[60:80], st[120:140])
    # the 2: the record and its half turn
    two, st2 = state.training_set("tile", 3, train_frames=20, symmetry=2)
    assert two.Ne == 2
    np.testing.assert_array_equal(two.experiments[1].frames, record.frames[:, ::-1, ::-1])
    np.testing.assert_array_equal(st2, np.concatenate([st[:20], st[40:60]]))  # copies 0 and 2 of the 8


def test_pca_floor_fits_its_basis_on_the_copies_the_models_train_on():
    """Under --symmetry the floor's basis is the 8 copies', as the models' ``pca_`` is.

    The first copy is the record itself, so the copies' affine hull contains the
    record's: with every direction kept (k = N - 1) the copies' basis reconstructs the
    test frames at least as well, and strictly better unless the test frames had no part
    outside the record's hull.
    """
    plain = state.pca_floor("tile", 3, components=(19,), train_frames=20)["19"]
    copies = state.pca_floor("tile", 3, components=(159,), train_frames=20, symmetry=True)["159"]
    assert copies["fit_0"] > plain["fit_0"]


FIGURES = Path(__file__).resolve().parent.parent / "docs" / "figures"


def test_merge_keeps_one_recipe_and_each_runs_settings(tmp_path):
    """Runs on other seeds of one recipe merge (their settings kept); runs of two recipes, or a seed twice, do not."""
    s1, s3 = FIGURES / "state_symmetry4_tile_s1.json", FIGURES / "state_symmetry4_tile_s3.json"
    out = tmp_path / "m.json"
    state.merge([str(s1), str(s3)], str(out))
    merged = json.loads(out.read_text())
    assert [r["seed"] for r in merged["tile"]["per_seed"]] == [1, 3]
    assert merged["settings"]["recipe"]["symmetry"] == 4
    assert [r["seed_list"] for r in merged["settings"]["runs"]] == [[1], [3]]
    # 8 copies against 4: a median over them would be of no one recipe
    with pytest.raises(SystemExit, match=r"different recipes \(symmetry 8 against 4\)"):
        state.merge([str(FIGURES / "state_symmetry_tile_s2.json"), str(s1)], str(out))
    with pytest.raises(SystemExit, match=r"tile seed 1 has isomap_linear_wide_refine in two runs"):
        state.merge([str(s1), str(s1)], str(out))
    # a merged file carries its runs' recipe: 4 copies, not the plain record of session 9's run
    with pytest.raises(SystemExit, match=r"different recipes \(symmetry 4 against 0\)"):
        state.merge([str(out), str(FIGURES / "state_isomap_tile_restarts4_seed2.json")], str(tmp_path / "x.json"))


def test_training_set_refuses_a_group_it_does_not_have():
    with pytest.raises(ValueError, match=r"symmetry must be False, True or one of \[2, 4, 8\] copies, got 3"):
        state.training_set("tile", 0, train_frames=10, symmetry=3)


def test_merge_compares_the_baselines_to_rounding():
    """Two machines' BLAS round differently (1e-15): the same baselines; a real difference is another recipe."""
    assert state._same({"rms": [1.0, 2.0], "peak_ratio": 0.5}, {"rms": [1.0 + 4e-15, 2.0], "peak_ratio": 0.5 + 7e-17})
    assert not state._same({"rms": [1.0, 2.0]}, {"rms": [1.0, 2.001]})
    assert not state._same({"rms": [1.0]}, {"rms": [1.0, 2.0]}) and state._same([float("nan")], [float("nan")])


def test_merge_refuses_a_file_merged_before_it_said_its_recipe(tmp_path):
    old = {"settings": {"merged": ["a.json", "b.json"]}, "variants": {}, "horizons": state.HORIZONS}
    (tmp_path / "old.json").write_text(json.dumps(old))
    with pytest.raises(SystemExit, match=r"merged before session 11 .* does not say its runs' recipe"):
        state.merge([str(tmp_path / "old.json"), str(FIGURES / "state_symmetry4_tile_s1.json")], str(tmp_path / "x"))
