"""Tests of the paper's simulators (sysid_deep.experiments): data, physics, rendering, FIT."""

import time

import numpy as np
import pytest
from scipy.linalg import expm

import sysid_deep as sd
from sysid_deep.experiments import (
    TEST_SEED_OFFSET,
    VALIDATION_SEED_OFFSET,
    moving_tile,
    pendulum,
    pendulum_zoh,
    render_pendulum,
    render_tile,
    tile_coverage,
)

# the paper's naive (previous-frame) FIT_p curves, p = 0..8 (published_results.json)
PAPER_NAIVE = {
    "pendulum": [100, 92.9682, 90.9634, 90.0684, 89.5501, 89.2161, 88.9749, 88.8094, 88.6715],
    "tile": [100, 87.1909, 86.3216, 86.0445, 85.8246, 85.6132, 85.5812, 85.4631, 85.3723],
}


@pytest.fixture(scope="module")
def pend():
    return pendulum(return_state=True)


@pytest.fixture(scope="module")
def tile():
    return moving_tile(return_state=True)


# -- data -----------------------------------------------------------------------------
def test_pendulum_shapes_and_range(pend):
    data, state = pend
    assert isinstance(data, sd.IdData)
    assert data.frames.shape == (400, 51, 51) and data.frames.dtype == np.float64
    assert data.u.shape == (400, 1) and data.Ts == pytest.approx(0.1)
    assert state.shape == (400, 2)
    assert data.frames.min() == 0.0 and data.frames.max() == 1.0
    # background is 0: the corners are far from any bar
    assert np.all(data.frames[:, :3, :3] == 0) and np.all(data.frames[:, -3:, -3:] == 0)
    # the frame of the returned state is what was rendered
    np.testing.assert_array_equal(data.frames, render_pendulum(state[:, 0]))


def test_tile_shapes_and_range(tile):
    data, pos = tile
    assert data.frames.shape == (601, 51, 51) and data.frames.dtype == np.float64
    assert data.u.shape == (601, 2) and pos.shape == (601, 2)
    assert data.frames.min() >= 0.0 and data.frames.max() <= 1.0
    # the whole tile is always in the frame: the image holds all its area
    np.testing.assert_allclose(data.frames.sum(axis=(1, 2)), 5.75**2, rtol=1e-12)
    np.testing.assert_array_equal(data.frames, render_tile(pos))


@pytest.mark.parametrize("sim", [pendulum, moving_tile])
def test_deterministic_in_seed(sim):
    a, sa = sim(n_frames=120, seed=3, return_state=True)
    b, sb = sim(n_frames=120, seed=3, return_state=True)
    c = sim(n_frames=120, seed=4)
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(sa, sb)
    assert not np.array_equal(a.u, c.u) and not np.array_equal(a.frames, c.frames)
    # a Generator works as a seed too, consumed like the int seed
    g = sim(n_frames=120, seed=np.random.default_rng(3))
    np.testing.assert_array_equal(g.frames, a.frames)


@pytest.mark.parametrize("sim", [pendulum, moving_tile])
def test_return_state_off_gives_same_data(sim):
    data = sim(n_frames=50)
    with_state, _ = sim(n_frames=50, return_state=True)
    np.testing.assert_array_equal(data.frames, with_state.frames)


@pytest.mark.parametrize("sim", [pendulum, moving_tile])
def test_shorter_record_is_a_prefix(sim):
    short, s_short = sim(n_frames=80, seed=5, return_state=True)
    full, s_full = sim(n_frames=300, seed=5, return_state=True)
    np.testing.assert_array_equal(short.frames, full.frames[:80])
    np.testing.assert_array_equal(short.u, full.u[:80])
    np.testing.assert_array_equal(s_short, s_full[:80])


@pytest.mark.parametrize("seed", [0, VALIDATION_SEED_OFFSET, TEST_SEED_OFFSET])
def test_pendulum_visits_all_angles(seed):
    _, state = pendulum(seed=seed, return_state=True)
    sector = np.floor(np.mod(state[:, 0], 2 * np.pi) / (np.pi / 4)).astype(int)
    assert set(sector.tolist()) == set(range(8))
    assert np.ptp(state[:, 0]) > 2 * np.pi  # it rotates fully around, not only swings
    assert np.any(state[:, 1] > 0) and np.any(state[:, 1] < 0)  # in both directions


@pytest.mark.parametrize("seed", [0, VALIDATION_SEED_OFFSET, TEST_SEED_OFFSET])
def test_tile_stays_inside_and_visits_every_quadrant(seed):
    _, pos = moving_tile(seed=seed, return_state=True)
    lo, hi = 5.75 / 2 - 0.5, 51 - 0.5 - 5.75 / 2
    assert pos.min() >= lo - 1e-9 and pos.max() <= hi + 1e-9
    c = 25.0
    quadrants = set(zip((pos[:, 0] > c).tolist(), (pos[:, 1] > c).tolist()))
    assert len(quadrants) == 4
    # and it gets near every border, not only into the quadrants
    assert pos[:, 0].min() < 10 and pos[:, 0].max() > 41
    assert pos[:, 1].min() < 10 and pos[:, 1].max() > 41


# -- physics ----------------------------------------------------------------------------
def test_pendulum_state_satisfies_zoh_equations(pend):
    data, state = pend
    Ts, J, b = 0.1, 1.0, 1.0  # the documented defaults
    a = b / J
    e = np.exp(-a * Ts)
    th, om, tau = state[:, 0], state[:, 1], data.u[:, 0]
    om_next = e * om[:-1] + (1 - e) / b * tau[:-1]
    th_next = th[:-1] + (1 - e) / a * om[:-1] + (Ts - (1 - e) / a) / b * tau[:-1]
    np.testing.assert_allclose(om[1:], om_next, rtol=0, atol=1e-12)
    np.testing.assert_allclose(th[1:], th_next, rtol=0, atol=1e-12)
    assert state[0, 1] == 0.0  # starts at rest


def test_pendulum_zoh_is_the_exact_discretisation():
    Ts, J, b = 0.07, 2.5, 0.4
    A, B = pendulum_zoh(Ts, J, b)
    # ZOH by the matrix exponential of the augmented system [[Ac, Bc], [0, 0]]
    M = np.zeros((3, 3))
    M[0, 1] = 1.0
    M[1, 1] = -b / J
    M[1, 2] = 1.0 / J
    E = expm(M * Ts)
    np.testing.assert_allclose(A, E[:2, :2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(B, E[:2, 2], rtol=0, atol=1e-12)


def test_pendulum_torque_is_piecewise_constant(pend):
    data, _ = pend
    tau = data.u[:, 0]
    changes = np.count_nonzero(np.diff(tau))
    # mean hold 0.5 s = 5 samples: about 80 switches in 400 samples
    assert 50 <= changes <= 110
    # levels N(+-0.6, 0.9^2): one direction of drift per record
    assert tau.std() == pytest.approx(0.9, rel=0.3)
    assert abs(tau.mean()) == pytest.approx(0.6, abs=0.3)


def test_tile_state_satisfies_integrator(tile):
    data, pos = tile
    np.testing.assert_allclose(pos[1:], pos[:-1] + data.u[:-1], rtol=0, atol=1e-12)
    # the input is the motion, about step_std = 4 pixels per step and axis
    assert 3.0 < data.u.std() < 5.0


# -- rendering --------------------------------------------------------------------------
def test_pendulum_image_is_lipschitz_in_angle():
    theta = np.linspace(0, 2 * np.pi, 97)
    delta = 1e-3
    d = render_pendulum(theta + delta) - render_pendulum(theta)
    # every pixel moves at most as fast as the tip (length 19 px) times the rotation
    assert np.abs(d).max() <= 19.0 * delta * (1 + 1e-9)
    assert np.all(np.abs(d).max(axis=(1, 2)) > 0)  # and it does move
    # the image change is proportional to the angle change for small steps
    d2 = render_pendulum(theta + 2 * delta) - render_pendulum(theta)
    ratio = np.linalg.norm(d2.reshape(97, -1), axis=1) / np.linalg.norm(d.reshape(97, -1), axis=1)
    np.testing.assert_allclose(ratio, 2.0, rtol=0.15)
    np.testing.assert_allclose(render_pendulum(theta + 2 * np.pi), render_pendulum(theta), atol=1e-9)


def test_pendulum_image_mass_does_not_depend_on_angle():
    img = render_pendulum(np.linspace(0, 2 * np.pi, 50))
    mass = img.sum(axis=(1, 2))
    # antialiasing: no angle is drawn bolder than another (aliasing would make it vary a lot)
    assert mass.std() / mass.mean() < 0.02


def test_tile_centroid_is_the_true_position(tile):
    data, pos = tile
    f = data.frames
    rows, cols = np.arange(51), np.arange(51)
    mass = f.sum(axis=(1, 2))
    cx = (f.sum(axis=1) * cols).sum(axis=1) / mass
    cy = (f.sum(axis=2) * rows).sum(axis=1) / mass
    err = np.hypot(cx - pos[:, 0], cy - pos[:, 1])
    assert err.max() <= np.sqrt(2) / (8 * 5.75) + 1e-9


def test_tile_coverage_is_one_axis_of_the_drawing():
    """Inside the frame an axis' coverage sums to the side and its first moment is the
    centre (exact for a box: every fully covered pixel weighs 1, the two partial ones
    their covered lengths); the frame is the outer product of the rows' and columns'."""
    c = np.array([3.0, 10.3, 25.0, 47.1])
    C = tile_coverage(c, 51, 5.75)
    assert C.shape == (4, 51) and C.min() >= 0 and C.max() <= 1
    np.testing.assert_allclose(C.sum(axis=1), 5.75, rtol=0, atol=1e-12)
    # a partial pixel's mass sits at the pixel centre, off by at most 1 / (8 side) from the centre
    assert np.abs(C @ np.arange(51) / 5.75 - c).max() <= 1 / (8 * 5.75) + 1e-12
    pos = np.array([[10.3, 25.0], [47.1, 3.0]])
    np.testing.assert_array_equal(render_tile(pos), tile_coverage(pos[:, 1])[:, :, None] * tile_coverage(pos[:, 0])[:, None, :])
    # a tile beyond the frame covers nothing
    assert tile_coverage([-10.0, 70.0]).max() == 0
    with pytest.raises(ValueError, match="side"):
        tile_coverage(c, side=0)


def test_tile_image_is_lipschitz_in_position():
    rng = np.random.default_rng(0)
    p = rng.uniform(5, 45, size=(50, 2))
    delta = 1e-3
    d = render_tile(p + delta) - render_tile(p)
    assert np.abs(d).max() <= 2 * delta * (1 + 1e-9)
    assert np.all(np.abs(d).max(axis=(1, 2)) > 0)


def test_rendering_is_fast():
    theta = np.linspace(0, 20, 400)
    t0 = time.perf_counter()
    render_pendulum(theta)
    render_tile(np.column_stack([theta, theta]) + 20)
    assert time.perf_counter() - t0 < 1.0


# -- the paper's naive curves ------------------------------------------------------------
@pytest.mark.parametrize("name, sim", [("pendulum", pendulum), ("tile", moving_tile)])
def test_naive_fit_matches_paper(name, sim):
    data = sim()
    fit = sd.compare(data, sd.identify(data, method="naive"), horizons=range(9)).fit["naive"]
    paper = PAPER_NAIVE[name]
    assert fit[0] == pytest.approx(100.0)
    assert abs(fit[1] - paper[1]) <= 2.0, fit
    assert abs(fit[8] - paper[8]) <= 2.5, fit
    # the paper's shape: a big drop at p = 1, then a slower, monotone decay
    assert np.all(np.diff(fit) < 0)
    assert fit[0] - fit[1] > fit[1] - fit[8]
    assert fit[1] - fit[2] > fit[7] - fit[8]


# -- argument checks ---------------------------------------------------------------------
@pytest.mark.parametrize("sim,kwargs,exc,match", [
    (pendulum, {"n_frames": 1}, ValueError, "n_frames"),
    (moving_tile, {"n_frames": 10.0}, TypeError, "n_frames"),
    (pendulum, {"size": 21}, ValueError, "does not fit"),
    (moving_tile, {"side": 60}, ValueError, "does not fit"),
    (moving_tile, {"drift": 1.0}, ValueError, "drift"),
    (pendulum, {"damping": 0}, ValueError, "damping"),
])
def test_bad_arguments(sim, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        sim(**kwargs)


# -- the symmetries of the square (symmetric_copies) --------------------------------------

def test_symmetric_copies_are_frames_of_the_turned_and_mirrored_arm():
    from sysid_deep.readout import pendulum_readout, wrap_angle

    data, state = pendulum(n_frames=40, seed=5, return_state=True)
    copies, states = sd.experiments.symmetric_copies(data, state=state)
    assert isinstance(copies, sd.MultiExperiment) and copies.Ne == 8 and copies.lengths == (40,) * 8
    reader = pendulum_readout()
    A, B = pendulum_zoh()
    for k, (rec, x) in enumerate(zip(copies, states)):
        sign = -1.0 if k >= 4 else 1.0
        np.testing.assert_allclose(x[:, 0], sign * state[:, 0] + (k % 4) * np.pi / 2, atol=1e-15)
        # the renderer's pivot is the centre pixel: the turned frames are the renderer's
        # frames of the turned angle, to rounding, and read back to the readout's own
        # precision (0.05 degrees)
        np.testing.assert_allclose(rec.frames, render_pendulum(x[:, 0]), atol=1e-12)
        err = np.degrees(np.abs(wrap_angle(reader(rec.frames)[:, 0] - x[:, 0])))
        assert err.max() < 0.05
        # and the turned (mirrored: torque negated) states obey the same ZOH dynamics
        np.testing.assert_allclose(x[1:], x[:-1] @ A.T + np.outer(rec.u[:-1, 0], B), atol=1e-12)
        assert rec.Ts == data.Ts
    np.testing.assert_array_equal(copies.getexp(0).frames, data.frames)
    np.testing.assert_array_equal(copies.getexp(0).u, data.u)
    assert sd.experiments.symmetric_copies(data).Ne == 8


def test_symmetric_copies_of_the_tile_turn_its_centre_and_increments():
    from sysid_deep.readout import tile_readout

    data, state = moving_tile(n_frames=30, seed=1, return_state=True)
    copies, states = sd.experiments.symmetric_copies(data, "tile", state)
    reader = tile_readout()
    centre = np.full(2, (data.frames.shape[1] - 1) / 2)
    for rec, x in zip(copies, states):
        # the renderer's frames of the turned centres, to rounding; read back within the
        # readout's precision on rendered frames (0.22 px)
        np.testing.assert_allclose(rec.frames, render_tile(x), atol=1e-12)
        assert np.linalg.norm(reader(rec.frames) - x, axis=1).max() < 0.22
        # the integrator p[k+1] = p[k] + u[k] holds for the turned centres and increments,
        # and every map keeps the distance to the frame centre
        np.testing.assert_allclose(x[1:], x[:-1] + rec.u[:-1], atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(x - centre, axis=1), np.linalg.norm(state - centre, axis=1))
    # the 8 maps are distinct: the first frame's centre lands in 8 different places
    assert len({tuple(np.round(x[0], 6)) for x in states}) == 8


@pytest.mark.parametrize("call, error, match", [
    (lambda d, t: sd.experiments.symmetric_copies(d.frames), TypeError, "data must be a sysid_deep.IdData"),
    (lambda d, t: sd.experiments.symmetric_copies(d, "cartpole"), ValueError, "experiment must be"),
    (lambda d, t: sd.experiments.symmetric_copies(d, "tile"), sd.DataError, "nu=2 inputs, got nu=1"),
    (lambda d, t: sd.experiments.symmetric_copies(d, "pendulum", t[:5]), sd.DataError, r"state must have shape \(12, 2\)"),
    (lambda d, t: sd.experiments.symmetric_copies(sd.IdData(d.frames[:, :, :50], d.u, Ts=0.1)), sd.DataError,
     "square frames"),
])
def test_symmetric_copies_refuse_what_has_not_the_symmetry(call, error, match):
    data, state = pendulum(n_frames=12, seed=0, return_state=True)
    with pytest.raises(error, match=match):
        call(data, state)
