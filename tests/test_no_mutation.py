"""No public function changes the arrays it is given (nor a model's fitted arrays).

Every call gets writeable arrays, including a Fortran-ordered and a strided one where a
conversion might otherwise alias them; each is compared bit for bit with a copy taken
before the call.
"""

import warnings

import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import experiments

TINY_DEEP = dict(pca_components=4, hidden=(3,), narx_hidden=(3,), max_iter=3, verbose=0, random_state=0)


class Guard:
    """Snapshots of arrays; ``check()`` asserts each is bit-identical and still writeable."""

    def __init__(self, *arrays):
        self.arrays = arrays
        self.copies = [(a.copy(order="K"), a.flags.writeable) for a in arrays]

    def check(self):
        for a, (c, w) in zip(self.arrays, self.copies):
            assert a.dtype == c.dtype and a.shape == c.shape and a.flags.writeable == w
            assert a.tobytes() == c.tobytes()


def _user_arrays(N=60, H=4, W=4, seed=0):
    rng = np.random.default_rng(seed)
    theta = np.cumsum(0.3 * rng.standard_normal(N))
    frames = np.asfortranarray(experiments.render_pendulum(theta, size=H, length=1.5, width=1.0))
    frames *= 0.99  # room for the noise below within [0, 1] (frames off it warn)
    frames += 0.01 * rng.random(frames.shape)  # keep every pixel varying
    wide = rng.standard_normal((N, 3))
    u = wide[:, ::3]  # a strided, non-contiguous view
    assert not u.flags.c_contiguous and frames.flags.f_contiguous and frames.flags.writeable
    return frames, u


def _fitted_arrays(model):
    arrs = [v for k, v in vars(model).items() if k.endswith("_") and isinstance(v, np.ndarray)]
    pca = getattr(model, "pca_", None)
    if pca is not None:
        arrs += [pca.mean_, pca.components_]
    return arrs


@pytest.fixture(scope="module")
def fitted():
    frames, u = _user_arrays()
    data = sd.IdData(frames, u, Ts=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return data, {
            "naive": sd.identify(data, "naive"),
            "n4sid": sd.identify(data, "n4sid", pca_components=4, order=2),
            "joint": sd.identify(data, "joint", **TINY_DEEP),
        }


def test_iddata_copies_and_leaves_the_inputs_alone():
    frames, u = _user_arrays()
    g = Guard(frames, u)
    d = sd.IdData(frames, u, Ts=0.1)
    g.check()
    assert not np.shares_memory(d.y, frames) and not np.shares_memory(d.u, u)
    d2 = d.with_outputs(frames.reshape(len(frames), -1))
    g.check()
    assert not np.shares_memory(d2.y, frames)
    a, b = d.split(0.5)
    d[::2]
    g.check()


@pytest.mark.parametrize("method", ["naive", "n4sid", "joint", "separate"])
def test_identify_leaves_data_and_arrays_alone(method):
    frames, u = _user_arrays()
    vframes, vu = _user_arrays(seed=1)
    g = Guard(frames, u, vframes, vu)
    data, val = sd.IdData(frames, u, Ts=0.1), sd.IdData(vframes, vu, Ts=0.1)
    gd = Guard(data.y, data.u, val.y, val.u)
    opts = {"naive": {}, "n4sid": dict(pca_components=4, order=2),
            "joint": TINY_DEEP, "separate": TINY_DEEP}[method]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sd.identify(data, method, validation_data=val, **opts)
    g.check()
    gd.check()


@pytest.mark.parametrize("kind", ["naive", "n4sid", "joint"])
def test_predict_simulate_compare_costs_leave_arrays_alone(fitted, kind):
    data, models = fitted
    m = models[kind]
    frames, u = _user_arrays(seed=2)
    test = sd.IdData(frames, u, Ts=0.1)
    g = Guard(frames, u, test.y, test.u, *_fitted_arrays(m))
    for p in (0, 1, 3):
        sd.predict(m, test, p)
    u_future = np.asfortranarray(np.random.default_rng(3).standard_normal((8, 1)))
    gu = Guard(u_future)
    sd.simulate(m, u_future, initial=test[:5])
    sd.simulate(m, u_future[:, 0], initial=test[:5])  # 1-D inputs are reshaped, not mutated
    sd.compare(test, m, horizons=range(4))
    sd.costs(m, test)
    g.check()
    gu.check()


def test_deep_model_methods_leave_arrays_alone(fitted):
    data, models = fitted
    m = models["joint"]
    g = Guard(data.y, data.u, *_fitted_arrays(m))
    Z = np.asfortranarray(np.random.default_rng(4).standard_normal((5, m.latent_dim)))
    z0 = np.zeros(m.latent_dim)
    u0 = np.array([0.3])
    gz = Guard(Z, z0, u0)
    m.encode(data)
    m.decode(Z)
    m.linearize(z0, u0)
    m.linearize(z0, u0, output="outputs")
    m.casadi_functions()
    g.check()
    gz.check()


@pytest.mark.parametrize("f", [sd.fit_percent, sd.nrmse_fit, sd.log_mse])
def test_metrics_leave_arrays_alone(f):
    rng = np.random.default_rng(5)
    y = np.asfortranarray(rng.random((20, 3)))
    yhat = rng.random((20, 6))[:, ::2]
    g = Guard(y, yhat)
    f(y, yhat)
    f(y.reshape(20, 3, 1), np.ascontiguousarray(yhat).reshape(20, 3, 1))
    g.check()


def test_pixel_pca_leaves_arrays_alone():
    rng = np.random.default_rng(6)
    Y = np.asfortranarray(rng.random((30, 12)))
    g = Guard(Y)
    pca = sd.PixelPCA(4).fit(Y)
    X = pca.transform(Y)
    gx = Guard(X, pca.mean_, pca.components_)
    pca.inverse_transform(X)
    pca.residual(Y)
    mean, comp = pca.mean_.copy(), pca.components_.copy()
    gm = Guard(mean, comp)
    rebuilt = sd.PixelPCA.from_arrays(mean, comp)
    rebuilt.transform(Y)
    assert not np.shares_memory(rebuilt.mean_, mean)
    g.check()
    gx.check()
    gm.check()


def test_experiment_renderers_leave_arrays_alone():
    rng = np.random.default_rng(7)
    angles = rng.uniform(-4, 4, 10)
    positions = np.asfortranarray(rng.uniform(0, 50, (10, 2)))
    g = Guard(angles, positions)
    experiments.render_pendulum(angles)
    experiments.render_tile(positions)
    g.check()


def test_saving_leaves_arrays_alone(fitted, tmp_path):
    data, models = fitted
    for kind, m in models.items():
        g = Guard(*_fitted_arrays(m))
        sd.load(m.save(tmp_path / f"{kind}.npz"))
        g.check()
    g = Guard(data.y, data.u)
    sd.IdData.load(data.save(tmp_path / "d.npz"))
    g.check()


@pytest.mark.parametrize("kwargs", [{}, {"value_range": (0, 1)}, {"value_range": (0, 1), "crop": (0, 0, 3, 3)}])
def test_from_frames_leaves_the_frames_alone(kwargs):
    # value_range=(0, 1) on frames above 1 clipped the caller's own array in place (a crop: its corner)
    from sysid_deep import sources

    frames, u = _user_arrays()
    frames = frames * 1.5
    guard = Guard(frames, u)
    d = sources.from_frames(frames, u, 0.1, **kwargs)
    guard.check()
    top = frames[:, :3, :3] if "crop" in kwargs else frames
    # float frames off [0, 1] are mapped from their own range by default
    np.testing.assert_array_equal(d.y, np.clip(top, 0, 1) if kwargs else (top - top.min()) / np.ptp(top))
    assert sources.prepare_frames(frames, **kwargs).max() <= 1.0
    guard.check()


def test_from_frames_takes_read_only_frames():
    # an IdData's own frames (read-only) failed with "output array is read-only"
    from sysid_deep import sources

    data = experiments.pendulum(20, seed=0)
    again = sources.from_frames(data.frames, data.u, data.Ts)
    assert not data.frames.flags.writeable and np.array_equal(again.y, data.y)
