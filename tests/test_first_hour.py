"""What a new user meets in the first hour with their own video: each test is a
friction point found by trying the package as a student would (docs/design.md)."""

import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import sources
from sysid_deep.exceptions import warn_external


def _frames(n=30, h=6, w=7, seed=0):
    return np.random.default_rng(seed).uniform(0, 1, (n, h, w))


# -- integer frames ------------------------------------------------------------------

@pytest.mark.parametrize("dtype", [np.int16, np.int32, np.int64])
def test_signed_integer_frames_in_0_255_are_8_bit_values(dtype):
    # np.array(list_of_frames).astype(int) gives int64 frames of 0..255; scaled from
    # int64's range they were all 0.5 to within 1e-17, i.e. constant after rounding
    f8 = np.round(_frames() * 255).astype(np.uint8)
    d = sd.IdData(f8.astype(dtype), np.zeros(30), Ts=0.1)
    np.testing.assert_array_equal(d.y, f8 / 255.0)
    assert d.scale == (0, 255) and d.y_stored.dtype == dtype
    # the same rule as the data sources, so both doors give the same frames
    np.testing.assert_array_equal(sources.from_frames(f8.astype(dtype), np.zeros(30), 0.1).y, d.y)
    # slices and saved copies keep it
    np.testing.assert_array_equal(d[5:9].y, f8[5:9] / 255.0)


def test_signed_integer_frames_round_trip(tmp_path):
    f = np.round(_frames() * 255).astype(np.int64)
    d = sd.IdData(f, np.zeros(30), Ts=0.1)
    e = sd.IdData.load(d.save(tmp_path / "d.npz"))
    assert e.scale == (0, 255) and np.array_equal(e.y, d.y)


@pytest.mark.parametrize("values, dtype", [
    ([-1, 200], np.int64),
    ([0, 256], np.int32),
    ([-128, 127], np.int8),
])
def test_signed_integer_frames_outside_0_255_are_refused_by_name(values, dtype):
    y = np.zeros((4, 3, 3), dtype=dtype)
    y[0, 0, 0], y[1, 0, 0] = values
    with pytest.raises(sd.DataError, match=rf"y frames of dtype {np.dtype(dtype).name} .*\[{values[0]}, {values[1]}\].*"
                                           r"value_range"):
        sd.IdData(y, Ts=0.1)


def test_unsigned_integer_frames_keep_their_full_scale():
    y = np.full((3, 2, 2), 1000, dtype=np.uint16)  # a 10-bit camera's frames stored as uint16
    assert sd.IdData(y, Ts=0.1).scale == (0, 65535)


# -- several orders, as MATLAB's n4sid(data, 1:10) takes them ------------------------

@pytest.mark.parametrize("method, order", [("n4sid", range(1, 4)), ("n4sid", [1, 2]), ("joint", (1, 2)),
                                           ("separate", np.arange(1, 3))])
def test_several_orders_point_to_select_order(method, order):
    data = sd.IdData(_frames(), np.arange(30.0), Ts=0.1)
    with pytest.raises(TypeError, match=rf"order must be one int, got .*select_order\(data, validation_data, "
                                        rf"'{method}', orders="):
        sd.identify(data, method, order=order)
    # a method without an order says so first
    with pytest.raises(TypeError, match=r"method='naive' takes no order"):
        sd.identify(data, "naive", order=order)


# -- linearize: bad operating points -------------------------------------------------

@pytest.fixture(scope="module")
def small_deep():
    rng = np.random.default_rng(0)
    data = sd.IdData(rng.uniform(0, 1, (60, 4, 4)), rng.uniform(-1, 1, (60, 1)), Ts=0.1, u_names=["torque"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        return sd.identify(data, method="joint", order=2, pca_components=4, hidden=(4,), max_iter=3,
                           random_state=0, verbose=0), data


@pytest.mark.parametrize("kwargs, match", [
    (dict(z0=[np.nan, 0.0]), r"z0 contains 1 NaN"),
    (dict(z0=[[0.0, np.inf], [0.0, 0.0]]), r"z0 contains 1 NaN or inf"),
    (dict(z0=[0.0, 0.0], u0=[np.nan]), r"u0 contains 1 NaN"),
    (dict(z0=[0.0, 0.0, 0.0]), r"z0 must have shape \(2,\) or \(2, 2\), got \(3,\)"),
    (dict(z0=[0.0, 0.0], u0=[0.0, 0.0]), r"u0 must have shape \(1,\) or \(2, 1\), got \(2,\)"),
])
def test_linearize_refuses_bad_operating_points_by_name(small_deep, kwargs, match):
    model, _ = small_deep
    with pytest.raises(sd.DataError, match=match):
        model.linearize(**kwargs)


def test_linearize_does_not_mutate_the_operating_point(small_deep):
    model, _ = small_deep
    z0, u0 = np.array([0.1, -0.2]), np.array([0.3])
    model.linearize(z0, u0)
    assert z0.tolist() == [0.1, -0.2] and u0.tolist() == [0.3]


# -- state-space models carry the data's signal names ---------------------------------

def test_linearized_model_names_its_signals(small_deep):
    model, _ = small_deep
    ss = model.linearize([0.0, 0.0], u0=[0.0])
    assert ss.input_labels == ["torque"]
    assert ss.output_labels == ["z1", "z2"]
    # xi_t = [z_t; z_{t-1}; u_{t-1}] (the docstring's state, order 2)
    assert ss.state_labels == ["z1[t]", "z2[t]", "z1[t-1]", "z2[t-1]", "torque[t-1]"]
    assert model.linearize([0.0, 0.0], output="outputs").input_labels == ["torque"]


def test_n4sid_state_space_names_its_signals():
    rng = np.random.default_rng(1)
    u = rng.uniform(-1, 1, (200, 2))
    y = np.c_[np.convolve(u[:, 0], [0, 0.5, 0.25])[:200], np.convolve(u[:, 1], [0, 1.0])[:200]]
    data = sd.IdData(y, u, Ts=0.5, y_names=["angle", "rate"], u_names=["torque", "force"])
    ss = sd.identify(data, method="n4sid", order=3).ss
    assert ss.input_labels == ["torque", "force"] and ss.output_labels == ["angle", "rate"]
    assert ss.dt == 0.5
    # without inputs the model is driven by the innovations, one per output
    ts = sd.identify(sd.IdData(y, Ts=0.5, y_names=["angle", "rate"]), method="n4sid", order=2).ss
    assert ts.input_labels == ["e_angle", "e_rate"] and ts.output_labels == ["angle", "rate"]


def test_repeated_signal_names_are_numbered_so_the_state_space_works():
    import control

    rng = np.random.default_rng(3)
    u = rng.uniform(-1, 1, (200, 2))
    y = np.c_[np.convolve(u[:, 0], [0, 0.5])[:200], np.convolve(u[:, 1], [0, 1.0])[:200]]
    data = sd.IdData(y, u, Ts=0.5, y_names=["y", "y"], u_names=["u", "u"])
    ss = sd.identify(data, method="n4sid", order=2).ss
    assert ss.input_labels == ["u#1", "u#2"] and ss.output_labels == ["y#1", "y#2"]
    assert control.forced_response(ss, U=np.ones((2, 5))).outputs.shape == (2, 5)


def test_n4sid_on_frames_names_its_pca_scores():
    rng = np.random.default_rng(2)
    data = sd.IdData(rng.uniform(0, 1, (80, 5, 5)), rng.uniform(-1, 1, (80, 1)), Ts=0.1, u_names=["torque"])
    ss = sd.identify(data, method="n4sid", order=2, pca_components=3).ss
    assert ss.input_labels == ["torque"] and ss.output_labels == ["pc1", "pc2", "pc3"]


# -- warnings at the user's line, also through joblib ---------------------------------

def test_warnings_from_joblib_workers_point_at_the_users_line():
    joblib = pytest.importorskip("joblib")
    from sysid_deep import selection  # a package module that calls joblib

    def inside_the_package():
        warn_external("from a candidate", sd.DataWarning)

    # a package frame, then joblib's frames, then a package frame again, as select_order's
    inside_the_package.__code__ = inside_the_package.__code__.replace(co_filename=selection.__file__)

    def dispatch():
        return joblib.Parallel(n_jobs=None)(joblib.delayed(inside_the_package)() for _ in range(1))

    dispatch.__code__ = dispatch.__code__.replace(co_filename=selection.__file__)
    with pytest.warns(sd.DataWarning) as record:
        dispatch()
    assert record[0].filename == __file__

    # the user's own code called back by the package (a controller in a closed loop)
    # is the user's line, the innermost one
    def users_callback():
        inside_the_package()

    def package_loop():
        users_callback()

    package_loop.__code__ = package_loop.__code__.replace(co_filename=selection.__file__)
    with pytest.warns(sd.DataWarning) as record:
        package_loop()
    assert record[0].filename == __file__ and record[0].lineno == users_callback.__code__.co_firstlineno + 1


# -- simulate lines up with the record it continues (docs/conventions.rst) ------------

@pytest.mark.parametrize("method", ["n4sid", "naive", "joint"])
def test_simulate_continues_the_record_it_starts_from(method, small_deep):
    _, data = small_deep
    if method == "joint":
        model = small_deep[0].without_disturbance()  # the model's own one-step prediction
    else:
        model = sd.identify(data, method, **({"order": 2, "pca_components": 4, "output_disturbance": None}
                                             if method == "n4sid" else {}))
    n = 30
    sim = sd.simulate(model, data.u[n:], initial=data[:n])
    assert sim.N == data.N - n and np.array_equal(sim.u, data.u[n:])
    # the first output from the history alone: the one-step prediction of sample n
    np.testing.assert_allclose(sim.y[0], sd.predict(model, data, 1)[n], rtol=0, atol=1e-12)
    # u[n] first shows in output 1: changing it leaves output 0 as it was and moves output 1
    u = data.u[n:].copy()
    u[0] += 1.0
    other = sd.simulate(model, u, initial=data[:n])
    np.testing.assert_array_equal(other.y[0], sim.y[0])
    if method != "naive":
        assert np.abs(other.y[1] - sim.y[1]).max() > 1e-9


# -- a GIF written from a record with a repeated frame ---------------------------------

def test_gif_with_merged_identical_frames_reads_back_one_frame_per_sample(tmp_path):
    iio = pytest.importorskip("imageio.v3")
    pytest.importorskip("PIL")
    frames = np.stack([np.full((8, 8), 30 * k, dtype=np.uint8) for k in (0, 1, 1, 1, 2, 3, 3, 4)])
    frames[:, :2, :2] = 255
    path = tmp_path / "clip.gif"
    iio.imwrite(path, frames, duration=50, loop=0)
    assert iio.imread(path).shape[0] == 5  # Pillow stored 1 1 1 and 3 3 as one frame each
    u = np.arange(8.0)
    with pytest.warns(sd.DataWarning, match=r"2 of the 5 frames in the whole of .*clip\.gif.* last several sample times of "
                                            r"50 ms \(up to 3\).*8 frames\); pass Ts") as record:
        d = sources.from_video(path, u=u, size=None)
    assert record[0].filename == __file__
    assert d.Ts == pytest.approx(0.05) and d.N == 8
    np.testing.assert_allclose(d.frames, frames / 255.0, atol=1 / 255)  # gray through the GIF palette
    np.testing.assert_array_equal(d.u.ravel(), u)
    # max_frames still counts samples
    with pytest.warns(sd.DataWarning):
        assert sources.from_video(path, u=u, size=None, max_frames=3).N == 3
    # with Ts given, the frames are read as stored
    assert sources.from_video(path, Ts=0.05, size=None).N == 5


def test_gif_cut_after_merged_frames_keeps_the_files_sample_time(tmp_path):
    # the first four samples are two pairs of identical frames, stored as two frames of
    # 100 ms: a cut after them must still read the file's 50 ms, not 100 ms
    iio = pytest.importorskip("imageio.v3")
    pytest.importorskip("PIL")
    frames = np.stack([np.full((8, 8), 30 * k, dtype=np.uint8) for k in (0, 0, 1, 1, 2, 3)])
    frames[:, :2, :2] = 255
    path = tmp_path / "clip.gif"
    iio.imwrite(path, frames, duration=50, loop=0)
    assert iio.imread(path).shape[0] == 4
    with pytest.warns(sd.DataWarning, match="2 of the 4 frames"):
        whole = sources.from_video(path, size=None)
    assert whole.Ts == pytest.approx(0.05) and whole.N == 6
    for cut in (1, 2, 3, 4, 5):
        with pytest.warns(sd.DataWarning, match="2 of the 4 frames"):
            d = sources.from_video(path, u=np.arange(6.0), size=None, max_frames=cut)
        assert d.Ts == pytest.approx(0.05) and d.N == cut
        np.testing.assert_array_equal(d.frames, whole.frames[:cut])
        np.testing.assert_array_equal(d.u.ravel(), np.arange(cut))


# -- a first hour with the tutorial and the front door ------------------------------------

def test_a_mistyped_validation_keyword_points_to_validation_data():
    # the CLI's flag is --validation; identify's keyword is validation_data (was: "did you
    # mean validation -> factorization?")
    data = sd.IdData(np.random.default_rng(0).standard_normal((60, 2)), Ts=1.0)
    with pytest.raises(TypeError, match=r"unknown option\(s\) validation for method='n4sid' \(did you mean "
                                        r"validation -> validation_data\?\)"):
        sd.identify(data, "n4sid", validation=data)


@pytest.mark.parametrize("method, meant", [("N4SID", "n4sid"), ("Joint", "joint"), ("NAIVE", "naive")])
def test_a_method_in_capitals_names_the_one_meant(method, meant):
    data = sd.IdData(np.random.default_rng(0).standard_normal((60, 2)), Ts=1.0)
    with pytest.raises(ValueError, match=rf"got '{method}' \(did you mean '{meant}'\?\)"):
        sd.identify(data, method)
    with pytest.raises(ValueError, match=r"got 'n4'$"):  # no near name in capitals: no guess
        sd.identify(data, "n4")


@pytest.mark.filterwarnings("ignore:the estimated A was unstable:RuntimeWarning")
def test_the_tutorials_n4sid_with_and_without_the_disturbance_model():
    # docs/tutorial.rst, step 3's "what to expect" for N4SID on the tutorial's records:
    # its own one-step prediction scores below the naive predictor's, the corrected one
    # above it, and nothing changes where c_p = 0
    from sysid_deep.experiments import TEST_SEED_OFFSET, pendulum

    train, test = pendulum(400, seed=0), pendulum(400, seed=TEST_SEED_OFFSET)
    lin = sd.identify(train, "n4sid")
    res = sd.compare(test, lin, lin.without_disturbance(), sd.identify(train, "naive"),
                     names=["n4sid", "plain", "naive"])
    fit, coef = res.fit, lin.disturbance_coef_
    assert fit["plain"][1] < fit["naive"][1] < fit["n4sid"][1]
    assert fit["n4sid"][0] == fit["plain"][0] and coef[2:].max() == 0
    assert np.array_equal(fit["n4sid"][3:], fit["plain"][3:])


def test_an_option_named_like_the_suggestion_list_is_refused_as_unknown():
    # make_estimator's own list of the caller's keywords must not collide with a user's option
    data = sd.IdData(np.random.default_rng(0).standard_normal((60, 2)), Ts=1.0)
    with pytest.raises(TypeError, match=r"unknown option\(s\) keywords for method='n4sid'"):
        sd.identify(data, "n4sid", keywords=("x",))


# -- a long noisy video (session 11) -----------------------------------------------------

@pytest.mark.parametrize("name, match", [
    # was numpy's bare "module 'sysid_deep' has no attribute 'sources'"
    ("sources", r"sysid_deep.sources is a submodule .* 'from sysid_deep import sources'"),
    ("experiments", r"'from sysid_deep import experiments' \(or 'import sysid_deep.experiments'\)"),
    ("plot", r"'from sysid_deep import plot'"),
    ("no_such_thing", r"^module 'sysid_deep' has no attribute 'no_such_thing'$"),
])
def test_a_submodule_not_imported_says_how_to_import_it(name, match):
    # called directly: the test session may have imported the submodule already
    with pytest.raises(AttributeError, match=match):
        sd.__getattr__(name)


def test_a_submodule_import_still_works_through_the_hook():
    import subprocess
    import sys

    code = ("import sysid_deep as sd\n"
            "try:\n    sd.sources\nexcept AttributeError as e:\n    assert 'from sysid_deep import sources' in str(e)\n"
            "from sysid_deep import sources\nassert sd.sources is sources and not hasattr(sd, '__wrapped__')\n")
    import os

    root = os.path.dirname(os.path.dirname(sd.__file__))  # this copy of the package, not another install
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
