import numpy as np
import pytest

import sysid_deep as sd
from sysid_deep import DataError, IdData


def test_shapes_and_views():
    y = np.arange(24.0).reshape(4, 2, 3)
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
        ({"y": np.zeros((5, 2)), "u": np.zeros((4, 1))}, DataError, "u must have as many samples"),
        ({"y": np.array([[np.nan], [1.0]])}, DataError, "y contains 1 NaN or inf"),
        ({"y": np.zeros((3, 1)), "u": np.array([1.0, np.inf, 0.0])}, DataError, "u contains 1 NaN"),
        ({"y": np.zeros((2, 2, 2, 2))}, DataError, "y must have 1 or 2 or 3 dimensions"),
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
    with pytest.raises(DataError, match="cannot read"):
        IdData.load(tmp_path / "bad.npz")
