import os
import stat
import warnings

import numpy as np
import pytest

import sysid_deep as sd
import sysid_deep.sources  # noqa: F401 (sd.sources)
from sysid_deep import DataError, IdData


def test_shapes_and_views():
    y = np.arange(24.0).reshape(4, 2, 3) / 24
    d = IdData(y, np.ones(4), Ts=0.5)
    assert (d.N, d.ny, d.nu, d.frame_shape) == (4, 6, 1, (2, 3))
    assert d.Y.shape == (4, 6) and np.array_equal(d.Y[1], y[1].ravel())
    assert d.u.shape == (4, 1)
    assert np.allclose(d.time, [0, 0.5, 1.0, 1.5])
    s = IdData(np.zeros((5, 2)))
    assert s.frame_shape is None and s.nu == 0 and s.y_names == ("y1", "y2")
    with pytest.raises(AttributeError, match="frames"):
        s.frames


def test_copies_and_read_only():
    y = np.zeros((5, 2))
    u = np.zeros((5, 1))
    d = IdData(y, u)
    y[0, 0] = 7.0
    assert d.y[0, 0] == 0.0
    with pytest.raises(ValueError):
        d.y[0, 0] = 1.0


def test_slicing_and_split():
    d = IdData(np.arange(10.0)[:, None], np.arange(10.0), Ts=0.2, y_names=["pos"], u_names=["force"])
    a, b = d.split(0.7)
    assert (a.N, b.N) == (7, 3)
    assert b.y[0, 0] == 7.0 and b.u[0, 0] == 7.0 and b.y_names == ("pos",) and b.u_names == ("force",)
    a, b = d.split(4)
    assert (a.N, b.N) == (4, 6)
    assert d[::2].Ts == pytest.approx(0.4)


def test_save_load_roundtrip(tmp_path):
    d = IdData(np.random.default_rng(0).random((6, 3, 4)), np.arange(6.0), Ts=0.05, u_names=["tau"], name="x")
    p = d.save(tmp_path / "d.npz")
    e = IdData.load(p)
    assert np.array_equal(e.y, d.y) and np.array_equal(e.u, d.u)
    assert (e.Ts, e.u_names, e.name, e.frame_shape) == (0.05, ("tau",), "x", (3, 4))


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        ({"y": np.zeros((5, 2)), "u": np.zeros((4, 1))}, DataError, r"u must have shape \(N, nu\) with N=5"),
        ({"y": np.array([[np.nan], [1.0]])}, DataError, "y contains 1 NaN or inf"),
        ({"y": np.zeros((3, 1)), "u": np.array([1.0, np.inf, 0.0])}, DataError, "u contains 1 NaN"),
        ({"y": np.zeros((2, 2, 2, 5))}, DataError, "y must have 1 or 2 or 3 dimensions"),
        ({"y": np.zeros((3, 1)), "Ts": 0.0}, DataError, "Ts must be a positive"),
        ({"y": np.zeros((3, 1)), "Ts": -1}, DataError, "Ts must be a positive"),
        ({"y": np.zeros((3, 1)), "Ts": "fast"}, TypeError, "Ts must be a positive real"),
        ({"y": np.zeros((0, 2))}, DataError, "at least one sample"),
        ({"y": "abc"}, TypeError, "y must be a numeric array"),
        ({"y": None}, TypeError, "y must be an array"),
        ({"y": np.zeros((3, 2)), "y_names": ["a"]}, DataError, "y_names must name 2"),
    ],
)
def test_bad_data(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        IdData(**kwargs)


@pytest.mark.parametrize("channels, kind", [(2, "gray and alpha"), (3, "RGB"), (4, "RGBA")])
@pytest.mark.parametrize("as_list", [False, True], ids=["array", "list of frames"])
def test_colour_frames_are_pointed_to_the_gray_pipeline(channels, kind, as_list):
    rgb = np.random.default_rng(0).integers(0, 256, (5, 4, 4, channels)).astype(np.uint8)
    with pytest.raises(DataError, match=r"y must be gray frames \(N, H, W\) or signals \(N, ny\), got shape "
                       r"\(5, 4, 4, %d\): frames with channels \(%s\) .* sysid_deep.sources.from_frames\(y, u, Ts\)"
                       % (channels, kind)):
        IdData(list(rgb) if as_list else rgb, np.zeros(5), Ts=0.1)
    # what the message suggests works
    d = sd.sources.from_frames(rgb, np.zeros(5), Ts=0.1)
    assert d.frame_shape == (4, 4) and d.N == 5
    with pytest.raises(DataError, match=r"got shape \(5, 4, 4, 1\): one channel: pass y\[\.\.\., 0\]"):
        IdData(rgb[..., :1], Ts=0.1)
    assert IdData(rgb[..., 0], Ts=0.1).frame_shape == (4, 4)


def test_bad_split():
    d = IdData(np.zeros((4, 1)))
    with pytest.raises(DataError, match="fraction"):
        d.split(1.5)
    with pytest.raises(DataError, match="both sides"):
        d.split(4)


def test_load_not_data(tmp_path):
    np.savez(tmp_path / "x.npz", z=np.zeros(3))
    with pytest.raises(DataError, match="no array 'y'"):
        IdData.load(tmp_path / "x.npz")
    (tmp_path / "bad.npz").write_bytes(b"garbage")
    with pytest.raises(DataError, match=r"bad.npz is not a .npz data file .*sysid_deep.sources"):
        IdData.load(tmp_path / "bad.npz")


def test_load_checks_its_path_once(tmp_path, monkeypatch):
    # by the one reader (read_npz); the file's name still reaches the messages, as a str
    import sysid_deep.data as data_module

    calls = []
    check = data_module.check_path
    monkeypatch.setattr(data_module, "check_path", lambda *a, **k: (calls.append(a), check(*a, **k))[1])
    d = IdData(np.zeros((4, 2)), Ts=0.5)
    back = IdData.load(d.save(tmp_path / "d.npz"))
    assert len(calls) == 1 and np.array_equal(back.y, d.y)
    np.savez(tmp_path / "x.npz", z=np.zeros(3))
    with pytest.raises(DataError, match=r"^/.*x\.npz holds no array 'y'"):
        IdData.load(os.fsencode(tmp_path / "x.npz"))  # a bytes path, named as text
    with pytest.raises(TypeError, match="path must be a str or os.PathLike file name, got int"):
        IdData.load(3)


# -- the checks a newcomer's data meet ------------------------------------------------

FRAMES = np.linspace(0.0, 1.0, 5 * 4 * 3).reshape(5, 4, 3)


@pytest.mark.parametrize(
    "y, kwargs, exc, match",
    [
        (255.0 * FRAMES, {"Ts": 0.1}, DataError, r"gray values in \[0, 1\], found values in \[0, 255\].*from_frames"),
        (FRAMES - 0.5, {"Ts": 0.1}, DataError, r"found values in \[-0.5, 0.5\]"),
        (1.2 * FRAMES, {"Ts": 0.1}, DataError, r"found values in \[0, 1.2\]"),
        # frames stored (H, W, N): the inputs' length gives it away
        (np.zeros((4, 3, 5)), {"u": np.arange(5.0), "Ts": 0.1}, DataError,
         r"u has 5 samples and y has shape \(4, 3, 5\).*np.moveaxis\(y, -1, 0\)"),
        (FRAMES, {}, TypeError, r"Ts is required for frames"),
        (FRAMES, {"Ts": None}, TypeError, r"Ts is required for frames"),
    ],
)
def test_frames_refused(y, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        IdData(y, **kwargs)


@pytest.mark.parametrize(
    "y, kwargs, match",
    [
        # what an overshooting resize filter leaves
        (1.02 * FRAMES - 0.01, {}, r"found values in \[-0.01, 1.01\]"),
        # square frames, more "pixels" than frames, no inputs to tell: likely (H, W, N)
        (np.zeros((8, 8, 40)), {}, r"shape \(8, 8, 40\) is read as 8 frames of 8 x 40 pixels.*np.moveaxis"),
    ],
)
def test_frames_warned(y, kwargs, match):
    with pytest.warns(sd.DataWarning, match=match) as rec:
        d = IdData(y, Ts=0.1, **kwargs)
    assert rec[0].filename == __file__  # the user's line, not the package's
    assert d.y.shape == y.shape  # used as given


def test_signals_keep_their_range_and_default_Ts():
    # signals are not gray values: any finite range, and Ts defaults to 1 as in MATLAB's iddata
    d = IdData(1000.0 * np.arange(6.0)[:, None] - 7.0)
    assert d.Ts == 1.0 and d.y.max() == 4993.0


def test_frames_in_range_pass_silently():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = IdData(FRAMES, Ts=0.1)
        # slices and model outputs are not checked again (predicted frames may leave [0, 1])
        assert d[1:3].N == 2


def test_load_frames_without_sample_time(tmp_path):
    np.savez(tmp_path / "raw.npz", y=FRAMES)
    with pytest.raises(DataError, match=r"holds frames but no sample time"):
        IdData.load(tmp_path / "raw.npz")
    np.savez(tmp_path / "sig.npz", y=np.arange(4.0))
    assert IdData.load(tmp_path / "sig.npz").Ts == 1.0


def test_load_reads_the_sample_time_of_a_plain_npz(tmp_path):
    # np.savez(path, y=..., u=..., Ts=...) is how one saves a record by hand: its Ts was
    # ignored (signals got Ts = 1 silently, frames were refused as having no sample time)
    np.savez(tmp_path / "sig.npz", y=np.arange(4.0), u=np.ones(4), Ts=0.05)
    np.savez(tmp_path / "frames.npz", y=(FRAMES * 255).astype(np.uint8), Ts=np.float32(0.1))
    assert IdData.load(tmp_path / "sig.npz").Ts == 0.05
    d = IdData.load(tmp_path / "frames.npz")
    assert d.Ts == np.float32(0.1) and d.frame_shape == FRAMES.shape[1:]
    # MATLAB's and scipy.io's scalars are (1, 1) arrays
    for shape in ((1,), (1, 1)):
        np.savez(tmp_path / "m.npz", y=np.arange(4.0), Ts=np.full(shape, 0.25))
        assert IdData.load(tmp_path / "m.npz").Ts == 0.25


@pytest.mark.parametrize("Ts, exc, match", [
    ([0.1, 0.2], DataError, r"bad.npz holds an array 'Ts' of shape \(2,\) and dtype float64: the sample time is one real number"),
    ("0.1", DataError, r"bad.npz holds an array 'Ts' of shape \(\) and dtype <U3: the sample time is one real number"),
    (np.array([0.1 + 0j]), DataError, r"bad.npz holds an array 'Ts' of shape \(1,\) and dtype complex128: the sample "
                                      r"time is one real number"),
    (None, DataError, r"bad.npz holds an array 'Ts' of Python objects \(np.savez of None, or of a ragged list\), "
                      r"which is not read without pickle: save numbers"),
    (-1.0, DataError, "Ts must be a positive finite sample time, got -1.0"),
])
def test_load_refuses_a_bad_sample_time_of_a_plain_npz(tmp_path, Ts, exc, match):
    np.savez(tmp_path / "bad.npz", y=np.arange(4.0), Ts=Ts)
    with pytest.raises(exc, match=match):
        IdData.load(tmp_path / "bad.npz")


def test_saved_files_follow_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        path = IdData(FRAMES, Ts=0.1).save(tmp_path / "d.npz")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o640  # 0666 less the umask, as open() gives


# -- what a model says about the data it meets -----------------------------------------

def _signals(Ts=0.1, seed=0, N=60):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(N)
    return IdData(np.convolve(u, [0.0, 1.0, 0.5])[:N], u, Ts=Ts)


@pytest.fixture(scope="module")
def naive():
    return sd.identify(_signals(), "naive")


@pytest.mark.parametrize(
    "call",
    [
        lambda m, d: sd.predict(m, d, 1),
        lambda m, d: sd.compare(d, m),
        lambda m, d: sd.simulate(m, d.u, initial=d[:2]),
        lambda m, d: sd.identify(_signals(), "naive", validation_data=d),
    ],
    ids=["predict", "compare", "simulate", "identify validation_data"],
)
def test_other_sample_time_refused(naive, call):
    with pytest.raises(DataError, match=r"has sample time Ts=0.05 s, the model's training data has Ts=0.1 s: "
                       r"data of one system share one sample time; resample (data|initial|validation_data) to "
                       r"Ts=0.1 s \((data|initial|validation_data)\[::2\] keeps every 2nd sample, at Ts=0.1 s\)"):
        call(naive, _signals(Ts=0.05, seed=1))


def test_other_sample_time_suggests_decimation_only_by_a_whole_factor(naive):
    # data at 0.05 s: [::2] is the model's 0.1 s (above); at 0.03 s or 0.2 s no slice gives 0.1 s
    for Ts in (0.03, 0.2):
        with pytest.raises(DataError, match=r"resample data to Ts=0.1 s$"):
            sd.predict(naive, _signals(Ts=Ts, seed=1), 1)
    with pytest.raises(DataError, match=r"data\[::3\] keeps every 3rd sample"):
        sd.predict(naive, _signals(Ts=0.1 / 3, seed=1), 1)
    got = _signals(Ts=0.05, seed=1)[::2]
    assert got.Ts == 0.1 and sd.predict(naive, got, 1).shape == got.y.shape  # the suggestion works


@pytest.mark.parametrize("call", [lambda m, d: sd.compare(d, m), lambda m, d: m.score(d)], ids=["compare", "score"])
def test_other_sample_time_of_several_records_names_the_record(naive, call):
    # data[::2] of a MultiExperiment keeps every other record, not every other sample: the
    # hint names the record whose samples to take, which is what works
    data = sd.merge(_signals(Ts=0.05, seed=1), _signals(Ts=0.05, seed=2))
    with pytest.raises(DataError, match=r"resample data\[0\] to Ts=0.1 s \(data\[0\]\[::2\] keeps every 2nd"):
        call(naive, data)
    assert data[0][::2].Ts == 0.1 and data[::2].Ne == 1  # the record's slice is the fix; the records' is not


def test_one_sample_is_too_short():
    frame = IdData(FRAMES[:1], np.ones(1), Ts=0.1)
    for method in ("naive", "n4sid", "joint"):
        with pytest.raises(DataError, match=r"data has N=1 sample, too short"):
            sd.identify(frame, method)


def test_validation_equal_to_training_warns_at_the_callers_line():
    train = _signals()
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        sd.identify(train, "naive", validation_data=_signals())  # the same record, built twice
    hits = [w for w in rec if issubclass(w.category, sd.DataWarning)]
    assert len(hits) == 1 and "validation_data is the training data" in str(hits[0].message)
    assert hits[0].filename == __file__
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sd.identify(train, "naive", validation_data=_signals(seed=1))


def test_small_frame_stacks_are_not_taken_for_hwn():
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        one = IdData(np.zeros((1, 1, 3)), Ts=0.1)  # one frame of 1 x 3 pixels
        small = IdData(np.zeros((7, 7, 40)), Ts=0.1)
    assert [str(w.message) for w in rec] == []
    # taken as given: time first, no reinterpretation of the axes
    assert (one.N, one.frame_shape) == (1, (1, 3))
    assert (small.N, small.frame_shape) == (7, (7, 40))


def test_integer_frames_are_not_range_checked_as_floats():
    # uint8 0..255 frames are scaled from their dtype's range (issue 13), so they are in
    # [0, 1] by construction; the same values as floats are on another scale and refused
    y8 = np.round(255 * FRAMES).astype(np.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert IdData(y8, Ts=0.1).y.max() == 1.0
    with pytest.raises(DataError, match=r"found values in \[0, 255\]"):
        IdData(y8.astype(float), Ts=0.1)


def test_frames_off_range_on_purpose(tmp_path):
    # a noise study adds unclipped Gaussian noise: refused by default, kept as given
    # with unit_range=False, and the choice survives a save/load round trip
    rng = np.random.default_rng(0)
    noisy = rng.uniform(0, 1, (6, 4, 4)) + 0.5 * rng.standard_normal((6, 4, 4))
    with pytest.raises(DataError, match="unit_range=False"):
        IdData(noisy, Ts=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = IdData(noisy, Ts=0.1, unit_range=False)
        np.testing.assert_array_equal(d.frames, noisy)
        back = IdData.load(d.save(tmp_path / "noisy.npz"))
    np.testing.assert_array_equal(back.frames, noisy)


def test_other_outputs_refused_in_plain_words():
    two = sd.identify(IdData(np.random.default_rng(0).random((30, 2)), None, Ts=0.1), "naive")
    with pytest.raises(DataError, match=r"^data has 1 output, the model's training data has 2 outputs: "):
        two.predict(IdData(np.random.default_rng(1).random((30, 1)), None, Ts=0.1))
