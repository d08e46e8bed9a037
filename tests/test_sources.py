"""sysid_deep.sources: frames from arrays, image folders, GIF/video files and Gymnasium."""

import gc
import os
import tracemalloc
import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import sources

try:
    import imageio.v3 as iio
except ImportError:  # the file readers need the video extra; from_frames and gym do not
    iio = None
needs_imageio = pytest.mark.skipif(iio is None, reason="imageio is not installed (pip install sysid_deep[video])")

R, G, B = sources.LUMA_WEIGHTS

# imageio leaves files of its own open, which Python reports when they are collected
# (shown with -W always::ResourceWarning or -X dev): imageio-ffmpeg closes the ffmpeg
# pipes only if ffmpeg still runs when a read ends (imageio_ffmpeg/_io.py, read_frames),
# and the legacy plugins that probe an unreadable image keep the file they opened. Only
# warnings raised inside imageio are ignored (others, if a leaked file is collected
# elsewhere); test_readers_close_what_they_open checks that every file left open was
# opened by imageio.
pytestmark = pytest.mark.filterwarnings("ignore:unclosed file:ResourceWarning:imageio")


# -- from_frames ---------------------------------------------------------------------
def test_luma_weights_are_bt601():
    assert (R, G, B) == (0.299, 0.587, 0.114)
    assert R + G + B == pytest.approx(1.0, abs=1e-15)


def test_from_frames_uint8_rgb_gray_by_hand():
    rgb = np.zeros((3, 4, 5, 3), dtype=np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 200, 100, 50
    rgb[1, 2, 3] = (255, 255, 255)
    d = sources.from_frames(rgb, u=np.arange(3.0), Ts=0.1)
    assert isinstance(d, sd.IdData)
    assert d.frames.shape == (3, 4, 5) and d.u.shape == (3, 1) and d.Ts == 0.1
    expected = (0.299 * 200 + 0.587 * 100 + 0.114 * 50) / 255  # 124.2 / 255
    assert d.frames[0, 0, 0] == pytest.approx(expected, abs=1e-12)
    assert d.frames[1, 2, 3] == pytest.approx(1.0, abs=1e-12)


def test_from_frames_rgba_drops_alpha_and_single_channel():
    rgba = np.zeros((2, 3, 3, 4), dtype=np.uint8)
    rgba[..., :3] = (10, 20, 30)
    rgba[..., 3] = 7  # alpha must not matter
    d = sources.from_frames(rgba, None, 1.0)
    assert d.frames[0, 0, 0] == pytest.approx((0.299 * 10 + 0.587 * 20 + 0.114 * 30) / 255)
    one = sources.from_frames(np.full((2, 3, 3, 1), 51, dtype=np.uint8), None, 1.0)
    assert np.allclose(one.frames, 0.2)


@pytest.mark.parametrize(
    "frames, expected",
    [
        (np.array([[[0, 65535]]], dtype=np.uint16), [0.0, 1.0]),  # full scale of the type
        (np.array([[[0, 255]]], dtype=np.int64), [0.0, 1.0]),  # 8-bit values in a wide int
        (np.array([[[0.25, 0.5]]]), [0.25, 0.5]),  # floats in [0, 1] untouched
        (np.array([[[-2.0, 2.0]]]), [0.0, 1.0]),  # other floats: record min..max
        (np.array([[[True, False]]]), [1.0, 0.0]),
    ],
)
def test_from_frames_value_scaling(frames, expected):
    d = sources.from_frames(frames, None, 1.0)
    assert np.allclose(d.frames.ravel(), expected)
    assert d.frames.min() >= 0 and d.frames.max() <= 1


def test_from_frames_minmax_is_over_the_whole_record():
    f = np.stack([np.full((2, 2), 10.0), np.full((2, 2), 20.0), np.full((2, 2), 30.0)])
    d = sources.from_frames(f, None, 1.0)
    assert np.allclose(d.frames[:, 0, 0], [0.0, 0.5, 1.0])  # not normalised per frame


def test_from_frames_value_range_override():
    d = sources.from_frames(np.array([[[100, 150, 300]]], dtype=np.uint16), None, 1.0, value_range=(100, 200))
    assert np.allclose(d.frames.ravel(), [0.0, 0.5, 1.0])  # clipped above hi


def test_resize_area_average_by_hand():
    f = np.arange(16.0).reshape(1, 4, 4) / 15.0
    d = sources.from_frames(f, None, 1.0, size=(2, 2))
    hand = np.array([[0 + 1 + 4 + 5, 2 + 3 + 6 + 7], [8 + 9 + 12 + 13, 10 + 11 + 14 + 15]]) / 4 / 15.0
    assert np.allclose(d.frames[0], hand)


def test_resize_non_integer_factor_keeps_constants_and_range():
    rng = np.random.default_rng(0)
    f = rng.uniform(size=(3, 37, 53))
    d = sources.from_frames(f, None, 1.0, size=51)  # shrink one axis, enlarge the other
    assert d.frames.shape == (3, 51, 51)
    assert d.frames.min() >= f.min() - 1e-12 and d.frames.max() <= f.max() + 1e-12
    const = sources.resize_frames(np.full((1, 37, 53), 0.3), (51, 20))
    assert np.allclose(const, 0.3)
    # area averaging keeps the mean exactly when shrinking by any factor
    shrunk = sources.resize_frames(f, (10, 13))
    assert np.allclose(shrunk.mean(axis=(1, 2)), f.mean(axis=(1, 2)))


def test_resized_frames_in_range_stay_in_range():
    # a resize's rounding can overshoot 1 by an ulp; the frames' range before resizing said
    # "nothing to clip", so values above 1 (and a DataWarning) reached the data
    for frames in (np.ones((4, 11, 11)), np.ones((4, 11, 11), dtype=bool)):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            got = sources.from_frames(frames, np.arange(4.0), 0.1, size=(3, 3)).frames
            again = sources.prepare_frames(frames, (3, 3))
        assert got.max() == 1.0 and got.min() == 1.0 and again.max() == 1.0
    assert np.all(frames)  # the caller's frames as given


def test_crop_then_resize():
    f = np.zeros((2, 10, 12), dtype=np.uint8)
    f[:, 2:6, 3:7] = 255
    d = sources.from_frames(f, None, 1.0, crop=(2, 3, 4, 4), size=(2, 2))
    assert np.allclose(d.frames, 1.0)
    with pytest.raises(ValueError, match="crop"):
        sources.from_frames(f, None, 1.0, crop=(8, 0, 4, 4))


def test_from_frames_does_not_alias_or_modify_input():
    f = np.random.default_rng(1).uniform(size=(4, 5, 5))
    keep = f.copy()
    d = sources.from_frames(f, None, 0.5)
    f[:] = 0
    assert np.array_equal(d.frames, keep)


@pytest.mark.parametrize(
    "kwargs, exc, word",
    [
        (dict(frames="abc", u=None, Ts=1.0), TypeError, "frames"),
        (dict(frames=np.zeros((4, 4)), u=None, Ts=1.0), ValueError, "frames"),
        (dict(frames=np.zeros((2, 4, 4, 5)), u=None, Ts=1.0), ValueError, "channels"),
        (dict(frames=np.zeros((3, 4, 4)), u=np.zeros(4), Ts=1.0), ValueError,
         r"u must have shape \(N, nu\) with N=3, one row per frame, got shape \(4,\)$"),
        (dict(frames=np.zeros((3, 4, 4)), u=np.zeros((2, 3)), Ts=1.0), ValueError,
         r"got shape \(2, 3\); u looks transposed: pass u.T, of shape \(3, 2\)"),
        (dict(frames=np.zeros((3, 4, 4)), u="u.csv", Ts=1.0), TypeError, "u must be an array"),
        (dict(frames=np.zeros((3, 4, 4)), u=None, Ts=None), TypeError, "Ts"),
        (dict(frames=np.zeros((3, 4, 4)), u=None, Ts=-1.0), ValueError, "Ts"),
        (dict(frames=np.zeros((3, 4, 4)), u=None, Ts=1.0, size=(0, 3)), ValueError, "size"),
        (dict(frames=np.zeros((3, 4, 4)), u=None, Ts=1.0, size=2.5), TypeError, "size"),
        (dict(frames=np.zeros((3, 4, 4)), u=None, Ts=1.0, crop=(0, 0, 2)), TypeError, "crop"),
        (dict(frames=np.full((3, 4, 4), np.nan), u=None, Ts=1.0), ValueError, "NaN"),
        (dict(frames=np.zeros((3, 4, 4), complex), u=None, Ts=1.0), TypeError, "real"),
    ],
)
def test_from_frames_bad_inputs(kwargs, exc, word):
    with pytest.raises(exc, match=word) as info:
        sources.from_frames(**kwargs)
    if exc is ValueError:
        assert isinstance(info.value, sd.DataError)  # the package's data error, a ValueError


def test_from_frames_feeds_identify():
    from sysid_deep.experiments import pendulum

    sim = pendulum(n_frames=120, seed=0)
    raw = np.round(np.asarray(sim.frames) * 255).astype(np.uint8)
    d = sources.from_frames(raw, sim.u, sim.Ts)
    assert np.max(np.abs(d.frames - sim.frames)) <= 0.5 / 255 + 1e-12
    model = sd.identify(d, method="naive")
    assert sd.compare(d, model, horizons=[1]).fit["naive"][0] > 0


# -- from_image_folder ---------------------------------------------------------------
def _write_pngs(folder, values, shape=(20, 30), rgb=False):
    os.makedirs(folder, exist_ok=True)
    for i, v in enumerate(values):
        img = np.full(shape + ((3,) if rgb else ()), v, dtype=np.uint8)
        iio.imwrite(os.path.join(folder, f"frame{i}.png"), img)


@needs_imageio
def test_from_image_folder_natural_order_and_resize(tmp_path):
    values = [0, 20, 40, 60, 80, 100, 120, 140, 160, 180, 200, 220]  # frame0 .. frame11
    _write_pngs(tmp_path, values)
    (tmp_path / "notes.txt").write_text("not a frame")
    d = sources.from_image_folder(tmp_path, u=np.arange(12), Ts=0.04, size=(5, 7))
    assert d.frames.shape == (12, 5, 7) and d.u.shape == (12, 1) and d.Ts == 0.04
    # frame10 comes after frame9, not after frame1
    assert np.allclose(d.frames[:, 0, 0], np.array(values) / 255)
    assert d.name == os.path.basename(tmp_path)


@needs_imageio
def test_from_image_folder_rgb_gray_by_hand_and_default_size(tmp_path):
    img = np.zeros((60, 80, 3), dtype=np.uint8)
    img[..., 0], img[..., 1], img[..., 2] = 30, 60, 90
    for i in range(3):
        iio.imwrite(tmp_path / f"img_{i:03d}.png", img)
    d = sources.from_image_folder(tmp_path, Ts=0.1)
    assert d.frames.shape == (3, 51, 51) and d.u is None
    assert np.allclose(d.frames, (0.299 * 30 + 0.587 * 60 + 0.114 * 90) / 255)


@needs_imageio
def test_from_image_folder_pattern_and_sixteen_bit(tmp_path):
    for i in range(3):
        iio.imwrite(tmp_path / f"a{i}.png", np.full((4, 4), 1000 * (i + 1), dtype=np.uint16))
        iio.imwrite(tmp_path / f"b{i}.png", np.full((4, 4), 9, dtype=np.uint8))
    d = sources.from_image_folder(tmp_path, Ts=1.0, size=None, pattern="a*.png")
    assert np.allclose(d.frames[:, 0, 0], np.array([1000, 2000, 3000]) / 65535)


@needs_imageio
def test_from_image_folder_errors(tmp_path):
    with pytest.raises(TypeError, match="Ts"):
        sources.from_image_folder(tmp_path, Ts=None)
    with pytest.raises(ValueError, match="no file"):
        sources.from_image_folder(tmp_path, Ts=1.0)
    with pytest.raises(ValueError, match="not a folder"):
        sources.from_image_folder(tmp_path / "missing", Ts=1.0)
    iio.imwrite(tmp_path / "f0.png", np.zeros((4, 4), np.uint8))
    iio.imwrite(tmp_path / "f1.png", np.zeros((5, 4), np.uint8))
    with pytest.raises(ValueError, match="same size"):
        sources.from_image_folder(tmp_path, Ts=1.0, size=None)
    assert sources.from_image_folder(tmp_path, Ts=1.0, size=(4, 4)).N == 2  # resizing reconciles
    with pytest.raises(ValueError, match=r"u must have shape \(N, nu\) with N=2, one row per frame, got shape \(3,\)"):
        sources.from_image_folder(tmp_path, u=np.zeros(3), Ts=1.0)
    (tmp_path / "f2.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="cannot read image"):
        sources.from_image_folder(tmp_path, Ts=1.0)
    with warnings.catch_warnings():  # imageio's probe left the file in a reference cycle (see the top)
        warnings.simplefilter("ignore", ResourceWarning)
        gc.collect()


# -- from_video ----------------------------------------------------------------------
def _write_gif(path, n=6, duration=50, shape=(24, 32)):
    # distinct frames (Pillow merges identical consecutive GIF frames)
    frames = np.stack([np.full(shape, 30 * k, dtype=np.uint8) for k in range(n)])
    frames[:, :4, :4] = 255
    iio.imwrite(path, frames, duration=duration, loop=0)
    return frames


@needs_imageio
def test_readers_close_what_they_open(tmp_path):
    # every file left open by a read, a failed one too, was opened inside imageio (see the
    # module's filter): none by sysid_deep
    _write_gif(tmp_path / "clip.gif")
    for k in range(3):
        iio.imwrite(tmp_path / f"f{k}.png", np.full((8, 8), 40 * k, np.uint8))
    (tmp_path / "f3.png").write_bytes(b"not a png")  # the failing read must close too
    tracemalloc.start(25)  # where each file left open was opened: imageio's are ignored
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always", ResourceWarning)
        sources.from_video(tmp_path / "clip.gif", max_frames=3)
        sources.from_image_folder(tmp_path, pattern="f[0-2].png", Ts=1.0)
        with pytest.raises(ValueError, match="cannot read image"):
            sources.from_image_folder(tmp_path, pattern="f*.png", Ts=1.0)
        with pytest.raises(ValueError, match="cannot read video"):
            sources.from_video(tmp_path / "f3.png")
        _leak_one_file(tmp_path / "f0.png")  # the control: a file this test leaves open is seen
        gc.collect()
        opened = [tracemalloc.get_object_traceback(w.source) for w in seen if issubclass(w.category, ResourceWarning)]
    tracemalloc.stop()
    imageio_dir = os.path.dirname(os.path.dirname(iio.__file__))  # imageio/ (and imageio_ffmpeg/ beside it)
    assert all(tb is not None for tb in opened)
    ours = [tb for tb in opened if not any(f.filename.startswith(os.path.join(imageio_dir, "imageio"))
                                           for f in tb)]
    # the one left open outside imageio is the control's, opened in this file
    assert len(ours) == 1 and ours[0][-1].filename == __file__, [tb.format() for tb in ours]


def _leak_one_file(path):
    open(path, "rb")  # noqa: SIM115 - left open on purpose, for the check above to find


@needs_imageio
def test_from_video_gif(tmp_path):
    path = tmp_path / "clip.gif"
    raw = _write_gif(path)
    d = sources.from_video(path, u=np.ones((6, 2)))
    assert d.frames.shape == (6, 51, 51) and d.u.shape == (6, 2)
    assert d.Ts == pytest.approx(0.05)  # from the GIF's 50 ms frame duration
    full = sources.from_video(path, size=None)
    assert full.frames.shape == (6, 24, 32)
    assert np.allclose(full.frames, raw / 255.0, atol=1 / 255)  # gray survives the GIF palette
    assert 0 <= d.frames.min() and d.frames.max() <= 1
    assert d.name == "clip.gif"


@needs_imageio
def test_from_video_max_frames_cuts_u_and_ts_override(tmp_path):
    path = tmp_path / "clip.gif"
    _write_gif(path, n=8)
    d = sources.from_video(path, u=np.arange(8.0), Ts=0.02, max_frames=3, size=(8, 8))
    assert d.N == 3 and np.array_equal(d.u.ravel(), [0, 1, 2]) and d.Ts == 0.02
    with pytest.raises(ValueError, match=r"u must have shape \(N, nu\) with N=8, one row per frame, got shape \(5,\)"):
        sources.from_video(path, u=np.arange(5.0))
    # cut to max_frames: u may be longer, so a transposed u is one with at least N columns
    with pytest.raises(ValueError, match=r"with at least N=3, one row per frame, got shape \(1, 8\); u looks "
                       r"transposed: pass u.T, of shape \(8, 1\)"):
        sources.from_video(path, u=np.arange(8.0)[None, :], max_frames=3, size=(8, 8))


@needs_imageio
def test_from_video_uneven_frame_times_need_ts(tmp_path):
    path = tmp_path / "uneven.gif"
    frames = np.stack([np.full((8, 8), 40 * k, dtype=np.uint8) for k in range(4)])
    iio.imwrite(path, frames, duration=[40, 60, 40, 40])
    with pytest.raises(ValueError, match="Ts"):
        sources.from_video(path)
    assert sources.from_video(path, Ts=0.05).N == 4


@needs_imageio
def test_from_video_container_without_ffmpeg_names_the_install(tmp_path, monkeypatch):
    path = tmp_path / "movie.mp4"
    path.write_bytes(b"\x00" * 64)
    monkeypatch.setattr(sources, "_has_video_plugin", lambda: False)
    with pytest.raises(ImportError, match=r"pip install imageio\[ffmpeg\]"):
        sources.from_video(path)


@needs_imageio
def test_from_video_errors(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="no such file"):
        sources.from_video(tmp_path / "none.gif")
    with pytest.raises(ValueError, match="folder"):
        sources.from_video(tmp_path)
    bad = tmp_path / "bad.gif"
    # a damaged GIF or PNG is not a reason to install FFMPEG (it said so, with or without it)
    for plugin in (True, False):
        monkeypatch.setattr(sources, "_has_video_plugin", lambda: plugin)
        for path, raw in ((bad, b"GIF89a not really"), (tmp_path / "bad.png", b"not a png")):  # (no reader at all)
            path.write_bytes(raw)
            with pytest.raises(ValueError, match=r"cannot read (frame 0 of )?video .*bad\.(gif|png)"):
                sources.from_video(path)
    monkeypatch.undo()
    _write_gif(tmp_path / "ok.gif")
    with pytest.raises(ValueError, match="max_frames"):
        sources.from_video(tmp_path / "ok.gif", max_frames=0)


@needs_imageio
def test_from_video_mp4_with_ffmpeg(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    path = tmp_path / "movie.mp4"
    frames = np.stack([np.full((32, 32, 3), 20 * k, dtype=np.uint8) for k in range(10)])
    iio.imwrite(path, frames, fps=20, plugin="FFMPEG")
    d = sources.from_video(path, size=(16, 16))
    assert d.N == 10 and d.Ts == pytest.approx(0.05)


def test_missing_imageio_names_the_extra(monkeypatch, tmp_path):
    import builtins

    real = builtins.__import__

    def fake(name, *args, **kwargs):
        if name.startswith("imageio"):
            raise ImportError("no imageio")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake)
    (tmp_path / "x.png").write_bytes(b"")
    with pytest.raises(ImportError, match=r"sysid_deep\[video\]"):
        sources.from_image_folder(tmp_path, Ts=1.0)


# -- from_gymnasium ------------------------------------------------------------------
class _Box:
    shape, dtype = (1,), np.float32

    def __init__(self):
        self.rng = np.random.default_rng()

    def seed(self, seed):
        self.rng = np.random.default_rng(seed)

    def sample(self):
        return self.rng.uniform(-1, 1, size=1).astype(np.float32)


class FakeEnv:
    """A Gymnasium-like integrator whose frame brightness is its state."""

    render_mode = "rgb_array"
    dt = 0.05

    def __init__(self, terminate_at=None):
        self.action_space = _Box()
        self.terminate_at = terminate_at

    def reset(self, seed=None):
        self.x, self.t = 100.0, 0
        return np.array([self.x]), {}

    def step(self, action):
        self.x += 10.0 * float(np.asarray(action).ravel()[0])
        self.t += 1
        done = self.terminate_at is not None and self.t >= self.terminate_at
        return np.array([self.x]), 0.0, done, self.t >= 50, {}

    def render(self):
        img = np.zeros((40, 60, 3), dtype=np.uint8)
        img[:] = int(round(np.clip(self.x, 0, 255)))
        return img


def test_from_gymnasium_fake_env_alignment_and_seed():
    d = sources.from_gymnasium(FakeEnv(), n_steps=60, size=(6, 6), seed=3)
    assert d.frames.shape == (60, 6, 6) and d.u.shape == (60, 1) and d.Ts == 0.05
    # frame t is taken before action t, so x[t] = 100 + 10 (u[0] + ... + u[t-1]); the
    # time limit (truncated from step 50 on) does not stop the record
    x = np.asarray(d.frames[:, 0, 0]) * 255
    state = 100 + 10 * np.concatenate([[0.0], np.cumsum(d.u[:-1, 0])])
    assert np.allclose(x, np.round(np.clip(state, 0, 255)), atol=1e-9)
    again = sources.from_gymnasium(FakeEnv(), n_steps=60, size=(6, 6), seed=3)
    assert np.array_equal(d.u, again.u) and np.array_equal(d.frames, again.frames)
    other = sources.from_gymnasium(FakeEnv(), n_steps=60, size=(6, 6), seed=4)
    assert not np.array_equal(d.u, other.u)


def test_from_gymnasium_policy_callable_and_actions():
    d = sources.from_gymnasium(FakeEnv(), policy=lambda obs: np.array([0.5]), n_steps=5, size=None)
    assert np.allclose(d.u, 0.5) and d.frames.shape == (5, 40, 60)
    assert np.allclose(d.frames[:, 0, 0] * 255, [100, 105, 110, 115, 120])
    acts = np.array([1.0, -1.0, 0.0])
    d2 = sources.from_gymnasium(FakeEnv(), policy=acts, n_steps=3, size=None)
    assert np.allclose(d2.u.ravel(), acts)
    assert np.allclose(d2.frames[:, 0, 0] * 255, [100, 110, 100])
    with pytest.raises(ValueError, match=r"policy must have shape \(N, nu\) with N=3, one row per frame, got "
                                         r"shape \(2,\)"):
        sources.from_gymnasium(FakeEnv(), policy=acts[:2], n_steps=3)


def test_from_gymnasium_termination_warns_and_stops():
    with pytest.warns(RuntimeWarning, match="terminated after 7"):
        d = sources.from_gymnasium(FakeEnv(terminate_at=7), n_steps=20, size=(4, 4))
    assert d.N == 7


def test_from_gymnasium_errors():
    env = FakeEnv()
    env.render_mode = "human"
    with pytest.raises(ValueError, match="render_mode='rgb_array'"):
        sources.from_gymnasium(env)
    with pytest.raises(TypeError, match="env must be a gymnasium.Env"):
        sources.from_gymnasium(object())
    with pytest.raises(ValueError, match="n_steps"):
        sources.from_gymnasium(FakeEnv(), n_steps=0)
    nodt = FakeEnv()
    nodt.dt = None
    with pytest.raises(ValueError, match="pass Ts"):
        sources.from_gymnasium(nodt, n_steps=3)
    assert sources.from_gymnasium(nodt, n_steps=3, Ts=0.1, size=(4, 4)).Ts == 0.1


def test_from_gymnasium_pendulum_renders_headless():
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("pygame")
    env = gym.make("Pendulum-v1", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = sources.from_gymnasium(env, n_steps=30, seed=0)
    env.close()
    assert d.frames.shape == (30, 51, 51) and d.u.shape == (30, 1)
    assert d.Ts == pytest.approx(0.05)
    assert 0 <= d.frames.min() < 0.5 < d.frames.max() <= 1  # a dark rod on a light background
    assert np.all(np.abs(d.u) <= 2.0)
    assert np.std(d.frames, axis=0).max() > 0.1  # the rod moves
