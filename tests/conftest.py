"""Shared fixtures. BLAS is pinned to one thread: on 2 cores threading makes numpy slower."""

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

import sysid_deep as sd

_limits = threadpool_limits(limits=1)


def rotating_bar(n_frames, size=15, seed=0):
    """A small stand-in for the pendulum: a bar rotating under a random input.

    Independent of ``sysid_deep.experiments`` so the model tests do not depend on
    the simulators' defaults.
    """
    rng = np.random.default_rng(seed)
    u = np.zeros(n_frames)
    th = np.zeros(n_frames)
    om = 0.0
    for t in range(n_frames - 1):
        u[t + 1] = 0.8 * u[t] + 0.3 * rng.standard_normal()
        om = 0.7 * om + 0.2 * u[t]
        th[t + 1] = th[t] + om
    c = (size - 1) / 2
    yy, xx = np.mgrid[0:size, 0:size] - c
    ex, ey = np.cos(th)[:, None, None], np.sin(th)[:, None, None]
    s = np.clip(xx * ex + yy * ey, 0, c)
    d = np.hypot(xx - s * ex, yy - s * ey)
    return sd.IdData(np.clip(1.8 - d, 0, 1), u[:, None], Ts=0.1)


@pytest.fixture(scope="session")
def bar_data():
    return rotating_bar(120, seed=0), rotating_bar(80, seed=1)


@pytest.fixture(scope="session")
def small_deep(bar_data):
    """A briefly trained small deep model (fast; for interface tests, not quality)."""
    train, val = bar_data
    model = sd.DeepDynamicalModel(
        pca_components=8, hidden=(6, 4), narx_hidden=(4,), max_iter=40, random_state=0, verbose=0
    )
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        model.fit(train, validation_data=val)
    return model
