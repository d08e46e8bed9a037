"""Figures: what is drawn (axes, lines, images, labels, legends, the data), not the pixels."""

import sys
import warnings

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

import sysid_deep as sd  # noqa: E402
from sysid_deep import plot  # noqa: E402
from sysid_deep.metrics import nrmse_fit  # noqa: E402
from sysid_deep.paper import published_fit  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures(monkeypatch):
    # library code must never open a window
    monkeypatch.setattr(plt, "show", lambda *a, **k: pytest.fail("plt.show() called by library code"))
    yield
    plt.close("all")


def _fit(train, val=None, **kw):
    """A small, briefly trained deep model (its iteration limit is the point, not a warning)."""
    settings = {"pca_components": 6, "hidden": (4,), "max_iter": 10, "verbose": 0, "random_state": 0, **kw}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        return sd.DeepDynamicalModel(**settings).fit(train, validation_data=val)


@pytest.fixture(scope="module")
def separate(bar_data):
    return _fit(*bar_data, training="separate")


@pytest.fixture(scope="module")
def baselines(bar_data):
    train, _ = bar_data
    return {"naive": sd.identify(train, "naive")}


@pytest.fixture(scope="module")
def n4sid(bar_data):
    return sd.identify(bar_data[0], "n4sid", order=3)


@pytest.fixture(scope="module")
def signals():
    """Two-output, one-input data of a stable linear system, split in two."""
    rng = np.random.default_rng(3)
    N = 240
    u = rng.standard_normal(N)
    x = np.zeros(2)
    y = np.zeros((N, 2))
    for t in range(N):
        y[t] = [x[0], x[0] + 0.5 * x[1]]
        x = np.array([0.8 * x[0] + 0.3 * x[1], -0.2 * x[0] + 0.6 * x[1] + u[t]])
    y += 0.02 * rng.standard_normal(y.shape)
    return sd.IdData(y, u, Ts=0.5, y_names=["pos", "vel"]).split(0.6)


def _save(fig, tmp_path, name):
    # rendering must work too (layout engines, text), not only the artists' creation
    fig.savefig(tmp_path / f"{name}.png", dpi=40)


# -- fit_vs_horizon --------------------------------------------------------------------

def test_fit_vs_horizon_compare_result(bar_data, small_deep, baselines, n4sid, tmp_path):
    _, val = bar_data
    res = sd.compare(val, small_deep, baselines["naive"], n4sid, horizons=range(5))
    published = {"joint": [96, 95, 94, 93, 92, 91], "naive_previous_frame": [100, 93, 91, 90, 89, 88]}
    fig = plot.fit_vs_horizon(res, published=published, title="validation")
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.get_xlabel() == "Prediction horizon p" and ax.get_ylabel() == "Fit (%)"
    assert ax.get_title() == "validation"
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert list(lines) == ["joint", "naive", "n4sid", "joint (paper)", "naive (paper)"]
    for name in res.names:
        np.testing.assert_array_equal(lines[name].get_xdata(), res.horizons)
        np.testing.assert_array_equal(lines[name].get_ydata(), res.fit[name])
        assert lines[name].get_linestyle() == "-"
    for key, model in (("joint", "joint"), ("naive_previous_frame", "naive")):
        ln = lines[f"{model} (paper)"]
        assert ln.get_linestyle() == "--"
        assert to_rgba(ln.get_color()) == to_rgba(lines[model].get_color())
        np.testing.assert_array_equal(ln.get_xdata(), np.arange(6))
        np.testing.assert_array_equal(ln.get_ydata(), published[key])
    assert [t.get_text() for t in ax.get_legend().get_texts()] == list(lines)
    _save(fig, tmp_path, "fit")


def test_fit_vs_horizon_median_band_and_horizons(tmp_path):
    band = {
        "joint": {"median": [95.0, 94.0, 93.0], "min": [94.0, 92.5, 91.0], "max": [96.0, 95.0, 94.5]},
        "naive#1": {"median": [100.0, 90.0, 88.0], "min": [100.0, 89.0, 87.0], "max": [100.0, 91.0, 89.0]},
    }
    fig = plot.fit_vs_horizon(band, horizons=[0, 2, 4], published="pendulum")
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    np.testing.assert_array_equal(lines["joint"].get_xdata(), [0, 2, 4])
    np.testing.assert_array_equal(lines["joint"].get_ydata(), band["joint"]["median"])
    # one shaded band per model, spanning exactly min..max
    assert len(ax.collections) == 2
    for coll, name in zip(ax.collections, band):
        verts = coll.get_paths()[0].vertices
        assert verts[:, 1].min() == pytest.approx(min(band[name]["min"]))
        assert verts[:, 1].max() == pytest.approx(max(band[name]["max"]))
        assert verts[:, 0].min() == 0 and verts[:, 0].max() == 4
        assert np.allclose(coll.get_facecolor()[0][:3], to_rgba(lines[name].get_color())[:3])
    # the paper's curves: matched by the mapping, labelled with our method names
    paper = published_fit("pendulum")
    assert {"joint (paper)", "naive#1 (paper)", "separate (paper)", "n4sid_paper (paper)"} <= set(lines)
    np.testing.assert_array_equal(lines["n4sid_paper (paper)"].get_ydata(), paper["linear_subspace_id"])
    assert to_rgba(lines["naive#1 (paper)"].get_color()) == to_rgba(lines["naive#1"].get_color())
    _save(fig, tmp_path, "band")


def test_fit_vs_horizon_plain_dict_reproduction_dict_and_match():
    fig = plot.fit_vs_horizon({"mine": [90.0, 80.0]}, published={"theirs": [91.0, 81.0]}, match={"theirs": "mine"})
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    np.testing.assert_array_equal(lines["mine"].get_xdata(), [0, 1])
    assert to_rgba(lines["mine (paper)"].get_color()) == to_rgba(lines["mine"].get_color())
    metrics = {"horizons": [1, 2], "fit_percent": {"joint": {"median": [1.0, 2.0], "min": [0.5, 1.5], "max": [1.5, 2.5]}}}
    ax = plot.fit_vs_horizon(metrics).axes[0]
    np.testing.assert_array_equal(ax.get_lines()[0].get_xdata(), [1, 2])


def test_fit_vs_horizon_bad_input(bar_data):
    with pytest.raises(ValueError, match="horizons"):
        plot.fit_vs_horizon({"a": [1.0, 2.0]}, horizons=[0, 1, 2])
    with pytest.raises(TypeError, match="CompareResult"):
        plot.fit_vs_horizon([1.0, 2.0])
    with pytest.raises(ValueError, match="median"):
        plot.fit_vs_horizon({"a": {"min": [1.0]}})
    with pytest.raises(ValueError, match="pendulum"):
        plot.fit_vs_horizon({"a": [1.0]}, published="cartpole")


def test_draws_into_given_axes():
    fig, (a1, a2) = plt.subplots(1, 2)
    assert plot.fit_vs_horizon({"a": [1.0, 2.0]}, ax=a2) is fig
    assert len(a1.get_lines()) == 0 and len(a2.get_lines()) == 1


# -- frames ----------------------------------------------------------------------------

def test_frames_rows_are_truth_and_predictions(bar_data, small_deep, baselines, tmp_path):
    _, val = bar_data
    hz, t = [0, 1, 3], 5
    models = {"joint": small_deep, "naive": baselines["naive"]}
    fig = plot.frames(val, models, t, horizons=hz)
    axes = np.array(fig.axes).reshape(3, len(hz))
    for j, p in enumerate(hz):
        np.testing.assert_array_equal(axes[0, j].get_images()[0].get_array(), val.frames[t + p])
        for i, m in enumerate(models.values(), start=1):
            np.testing.assert_allclose(axes[i, j].get_images()[0].get_array(), m.predict(val, p)[t + p])
        assert axes[0, j].get_title() == f"t+{p}"
    for ax in axes.ravel():
        (im,) = ax.get_images()
        assert im.get_cmap().name == "gray" and im.get_clim() == (0.0, 1.0)
        assert len(ax.get_xticks()) == 0 and len(ax.get_yticks()) == 0
    assert [axes[i, 0].get_ylabel() for i in range(3)] == ["true", "joint", "naive"]
    # the naive prediction p steps ahead is the frame p steps back
    np.testing.assert_array_equal(axes[2, 2].get_images()[0].get_array(), val.frames[t])
    _save(fig, tmp_path, "frames")


def test_frames_keeps_no_predicted_record_alive(bar_data, small_deep, n4sid):
    # each shown frame was a view of its model's whole predicted record, so drawing nine
    # horizons held nine records per model (show on a 3000-frame record: 860 MB RSS)
    import weakref

    _, val = bar_data
    made = []
    for m in (small_deep, n4sid):
        predict_horizons = m._predict_horizons

        def watched(*args, _inner=predict_horizons):
            for P in _inner(*args):
                made.append(weakref.ref(P if P.base is None else P.base))
                yield P

        m._predict_horizons = watched
    try:
        fig = plot.frames(val, {"joint": small_deep, "n4sid": n4sid}, 8, horizons=[0, 1, 4])
    finally:
        del small_deep._predict_horizons, n4sid._predict_horizons
    assert len(made) == 6 and all(r() is None for r in made)
    np.testing.assert_array_equal(np.array(fig.axes).reshape(3, 3)[2, 2].get_images()[0].get_array(),
                                  n4sid.predict(val, 4)[12])


def test_frames_read_back_row(tmp_path):
    from sysid_deep.experiments import moving_tile
    from sysid_deep.readout import tile_readout

    data = moving_tile(n_frames=100, seed=0)
    models = {"naive": sd.identify(data, "naive"), "n4sid": sd.identify(data, "n4sid", order=4)}
    hz = [0, 1, 2]
    fig = plot.frames(data, models, 10, horizons=hz, readout=tile_readout())
    axes = np.array(fig.axes).reshape(4, len(hz))
    assert axes[3, 0].get_ylabel() == "position read back"
    for j, p in enumerate(hz):
        # the true frame, dimmed, under one outline per model
        np.testing.assert_allclose(axes[3, j].get_images()[0].get_array(), 0.4 * data.frames[10 + p])
        assert len(axes[3, j].collections) == len(models)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["naive", "n4sid"]
    _save(fig, tmp_path, "frames_read_back")
    with pytest.raises(TypeError, match="render"):
        plot.frames(data, models, 10, horizons=hz, readout=object())


def test_frames_titles_defaults_and_errors(bar_data, small_deep, signals):
    _, val = bar_data
    fig = plot.frames(val, [small_deep], 3, titles=["measured", "deep"])
    assert len(fig.axes) == 2 * 9
    assert [fig.axes[0].get_ylabel(), fig.axes[9].get_ylabel()] == ["measured", "deep"]
    with pytest.raises(ValueError, match="past the end"):
        plot.frames(val, {"j": small_deep}, val.N - 3)
    # one range, the one that works (it said 0..N-1 for a t past the last that works)
    for t in (val.N - 3, val.N, -1, 2.0):
        with pytest.raises(ValueError, match=rf"t must be an int in 0\.\.{val.N - 9} with horizons up to 8, got"):
            plot.frames(val, {"j": small_deep}, t)
    with pytest.raises(ValueError, match=r"too short for horizons up to 8"):
        plot.frames(val[:8], {}, 0)
    with pytest.raises(ValueError, match="start at t"):
        plot.frames(val, {"j": small_deep}, 0, horizons=[1])  # order 2: needs one frame of history
    with pytest.raises(ValueError, match="compare"):
        plot.frames(signals[1], {}, 0)
    with pytest.raises(ValueError, match="row labels"):
        plot.frames(val, {"j": small_deep}, 3, titles=["only one"])


# -- latent ----------------------------------------------------------------------------

def test_latent_mosaic_and_features(bar_data, small_deep, tmp_path):
    train, val = bar_data
    grid = 5
    fig = plot.latent(small_deep, train, val, grid=grid, zoom=((-0.5, 0.2), (-0.3, 0.1)))
    ax = fig.axes[0]
    (im,) = ax.get_images()
    H, W = train.frame_shape
    mosaic = np.asarray(im.get_array())
    assert mosaic.shape == (grid * H, grid * W)
    assert tuple(im.get_extent()) == (-1.0, 1.0, -1.0, 1.0)
    assert im.get_cmap().name == "gray" and im.get_clim() == (0.0, 1.0)
    # top-left tile: smallest z_1, largest z_2, at the cell centre; bottom-right the opposite
    c = 2.0 / grid
    np.testing.assert_allclose(mosaic[:H, :W], small_deep.decode([[-1 + c / 2, 1 - c / 2]])[0])
    np.testing.assert_allclose(mosaic[-H:, -W:], small_deep.decode([[1 - c / 2, -1 + c / 2]])[0])
    dots = [col for col in ax.collections if col.get_label() in ("training", "validation")]
    assert [d.get_label() for d in dots] == ["training", "validation"]
    np.testing.assert_allclose(dots[0].get_offsets(), small_deep.encode(train))
    np.testing.assert_allclose(dots[1].get_offsets(), small_deep.encode(val))
    assert np.allclose(dots[0].get_facecolor()[0], to_rgba("red"))
    assert np.allclose(dots[1].get_facecolor()[0], to_rgba("yellow"))
    (rect,) = [p for p in ax.patches if isinstance(p, Rectangle) and p.get_label() == "zoom"]
    assert rect.get_xy() == (-0.5, -0.3)
    assert rect.get_width() == pytest.approx(0.7) and rect.get_height() == pytest.approx(0.4)
    assert np.allclose(rect.get_edgecolor(), to_rgba("lime"))
    assert ax.get_xlim() == (-1.0, 1.0) and ax.get_ylim() == (-1.0, 1.0)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["training", "validation", "zoom"]
    _save(fig, tmp_path, "latent")


def test_latent_zoomed_view(bar_data, small_deep, tmp_path):
    train, _ = bar_data
    box = ((-0.35, 0.35), (-0.25, 0.25))
    fig = plot.latent(small_deep, train, lim=box, grid=3)
    ax = fig.axes[0]
    (im,) = ax.get_images()
    assert tuple(im.get_extent()) == (-0.35, 0.35, -0.25, 0.25)
    assert ax.get_xlim() == (-0.35, 0.35) and ax.get_ylim() == (-0.25, 0.25)
    H, W = train.frame_shape
    centre = np.asarray(im.get_array())[H : 2 * H, W : 2 * W]
    np.testing.assert_allclose(centre, small_deep.decode([[0.0, 0.0]])[0], atol=1e-12)
    assert len([c for c in ax.collections if c.get_label() == "validation"]) == 0
    _save(fig, tmp_path, "latent_zoom")


def test_latent_rejects_other_models(bar_data, baselines):
    train, val = bar_data
    m3 = _fit(train, latent_dim=3, max_iter=2)
    with pytest.raises(ValueError, match="latent_dim=3"):
        plot.latent(m3, train)
    with pytest.raises(TypeError, match="DeepDynamicalModel"):
        plot.latent(baselines["naive"], train)


# -- singular values -------------------------------------------------------------------

def test_singular_values(baselines, n4sid, tmp_path):
    m = n4sid
    fig = plot.singular_values(m)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    all_sv, kept, marker = ax.get_lines()
    np.testing.assert_array_equal(all_sv.get_ydata(), m.singular_values_)
    np.testing.assert_array_equal(all_sv.get_xdata(), np.arange(1, m.singular_values_.size + 1))
    np.testing.assert_array_equal(kept.get_xdata(), np.arange(1, m.order_ + 1))
    np.testing.assert_array_equal(kept.get_ydata(), m.singular_values_[: m.order_])
    assert marker.get_xdata()[0] == m.order_ + 0.5
    assert f"order {m.order_}" in [t.get_text() for t in ax.get_legend().get_texts()][1]
    _save(fig, tmp_path, "sv")
    with pytest.raises(TypeError, match="N4SID"):
        plot.singular_values(baselines["naive"])


def test_singular_values_known_order():
    from sysid_deep import N4SID
    rng = np.random.default_rng(0)
    u = rng.standard_normal(400)
    x, y = np.zeros(2), np.zeros(400)
    for t in range(400):
        y[t] = x[0]
        x = np.array([0.9 * x[0] + 0.2 * x[1], 0.5 * x[1] + u[t]])
    m = N4SID().fit(sd.IdData(y, u))
    assert m.order_ == 2
    assert plot.singular_values(m).axes[0].get_lines()[1].get_xdata().tolist() == [1, 2]


# -- history ---------------------------------------------------------------------------

def test_history_joint(small_deep, tmp_path):
    h = small_deep.training_result_.history
    fig = plot.history(small_deep)
    assert len(fig.axes) == 2  # costs, and validation FIT_1 on a twin axis
    ax, ax2 = fig.axes
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert set(lines) == {"cost", "$V_P$", "$V_R$"}
    for label, key in (("cost", "cost"), ("$V_P$", "V_P"), ("$V_R$", "V_R")):
        np.testing.assert_array_equal(lines[label].get_xdata(), h["iteration"])
        np.testing.assert_array_equal(lines[label].get_ydata(), h[key])
    (fit1,) = ax2.get_lines()
    np.testing.assert_array_equal(fit1.get_ydata(), h["validation_fit1"])
    assert ax.get_xlabel() == "Iteration" and "FIT_1" in ax2.get_ylabel()
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["cost", "$V_P$", "$V_R$", "validation $FIT_1$"]
    _save(fig, tmp_path, "history")


def test_history_stages_follow_each_other(separate, tmp_path):
    h1, h2 = (r.history for r in separate.stage_results_)
    fig = plot.history(separate)
    ax = fig.axes[0]
    cost = [ln for ln in ax.get_lines() if ln.get_label() == "cost"][0]
    x, y = np.asarray(cost.get_xdata()), np.asarray(cost.get_ydata())
    n1 = len(h1["iteration"])
    np.testing.assert_array_equal(x[:n1], h1["iteration"])
    assert np.isnan(x[n1]) and np.isnan(y[n1])  # no line joins the two stages
    np.testing.assert_array_equal(x[n1 + 1 :], np.asarray(h2["iteration"]) + h1["iteration"][-1])
    np.testing.assert_array_equal(y[n1 + 1 :], h2["cost"])
    boundary = [ln for ln in ax.get_lines() if ln.get_label().startswith("_")]
    assert len(boundary) == 1 and boundary[0].get_xdata()[0] == h1["iteration"][-1]
    assert {t.get_text() for t in ax.texts} == {"reconstruction", "prediction"}
    _save(fig, tmp_path, "history_separate")


def test_history_names_the_decoder_refit(bar_data):
    m = _fit(*bar_data, refine_decoder=True)
    ax = plot.history(m).axes[0]
    assert [t.get_text() for t in ax.texts] == ["joint", "refine"]
    boundary = [ln for ln in ax.get_lines() if ln.get_label().startswith("_")]
    assert len(boundary) == 1 and boundary[0].get_xdata()[0] == m.stage_results_[0].history["iteration"][-1]


def test_history_of_a_result_without_validation(bar_data):
    train, _ = bar_data
    m = _fit(train)
    fig = plot.history(m.training_result_)
    assert len(fig.axes) == 1  # nothing was monitored: no FIT_1 axis
    with pytest.raises(TypeError, match="TrainingResult"):
        plot.history("model.npz")


# -- compare ---------------------------------------------------------------------------

def test_compare_signals(signals, tmp_path):
    train, val = signals
    n4, naive = sd.identify(train, "n4sid"), sd.identify(train, "naive")
    fig = plot.compare(val, n4, naive, horizon=2)
    assert len(fig.axes) == 2
    t0 = max(n4.first_defined(2), naive.first_defined(2))
    for c, ax in enumerate(fig.axes):
        measured, p_n4, p_naive = ax.get_lines()
        np.testing.assert_array_equal(measured.get_xdata(), val.time)
        np.testing.assert_array_equal(measured.get_ydata(), val.y[:, c])
        np.testing.assert_array_equal(p_n4.get_ydata(), n4.predict(val, 2)[:, c])
        np.testing.assert_array_equal(p_naive.get_ydata(), naive.predict(val, 2)[:, c])
        f_n4 = nrmse_fit(val.y[t0:], n4.predict(val, 2)[t0:])[c]
        f_nv = nrmse_fit(val.y[t0:], naive.predict(val, 2)[t0:])[c]
        assert [t.get_text() for t in ax.get_legend().get_texts()] == [
            "measured", f"n4sid: {f_n4:.1f}%", f"naive: {f_nv:.1f}%"]
        assert ax.get_ylabel() == val.y_names[c]
    assert fig.axes[-1].get_xlabel() == "Time (s)"
    _save(fig, tmp_path, "compare")


def test_compare_outputs_names_and_images(signals, bar_data, small_deep):
    train, val = signals
    n4 = sd.identify(train, "n4sid")
    fig = plot.compare(val, n4, outputs=["vel"], names=["linear"])
    (ax,) = fig.axes
    assert ax.get_ylabel() == "vel"
    np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), val.y[:, 1])
    assert ax.get_legend().get_texts()[1].get_text().startswith("linear: ")
    with pytest.raises(ValueError, match="frames"):
        plot.compare(bar_data[1], small_deep)
    with pytest.raises(ValueError, match="no output named"):
        plot.compare(val, n4, outputs=["acc"])
    # the same check as sysid_deep.compare's (one mechanism): a DataError, a ValueError
    for bad, want in ((["a", "b"], "names must be a list of 1 label, got"), ("linear", "1 label")):
        with pytest.raises(sd.DataError, match=want):
            plot.compare(val, n4, names=bad)


def test_missing_matplotlib_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)
    with pytest.raises(ImportError, match=r"pip install sysid_deep\[plot\]"):
        plot.fit_vs_horizon({"a": [1.0]})


# -- control from pixels -------------------------------------------------------------------

def test_closed_loop_figure(tmp_path):
    from sysid_deep.closedloop import closed_loop
    from sysid_deep.experiments import render_pendulum
    from sysid_deep.plants import PendulumPlant

    rec, info = closed_loop(PendulumPlant(), lambda obs, info: [0.5], 20, options={"state": [0.0, 0.0]},
                            return_info=True)
    fig = plot.closed_loop(rec, render_pendulum([1.0])[0], angles=info["state"][:, 0], target_angle=1.0,
                           n_strip=5)
    images = [ax for sub in fig.subfigs for ax in sub.axes if ax.images]
    assert len(images) == 6 and images[-1].get_title() == "target"
    angle = [ax for sub in fig.subfigs for ax in sub.axes if ax.get_ylabel() == "angle (deg)"][0]
    np.testing.assert_allclose(angle.lines[0].get_ydata(), np.rad2deg(info["state"][:, 0]), atol=1e-9)
    _save(fig, tmp_path, "closed_loop")
    with pytest.raises(TypeError, match="IdData of frames"):
        plot.closed_loop(rec.frames)


def test_learning_curve(tmp_path):
    eps = [{"frames": 600, "cost": 900.0, "goal_fraction": 0.1}, {"frames": 800, "cost": 500.0, "goal_fraction": 0.5}]
    fig = plot.learning_curve(eps, oracle_goal_fraction=0.7)
    ax = fig.axes[0]
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), [600, 800])
    np.testing.assert_array_equal(fig.axes[1].lines[0].get_ydata(), [10.0, 50.0])
    _save(fig, tmp_path, "learning")
    with pytest.raises(ValueError, match="no episodes"):
        plot.learning_curve([])


def test_frames_draws_a_model_of_ones_own(bar_data, n4sid):
    """Anything with ``predict`` and ``first_defined`` is a model to ``plot.frames`` (as to ``compare``)."""
    _, val = bar_data

    class Delegate:
        def predict(self, data, horizon):
            return n4sid.predict(data, horizon)

        def first_defined(self, horizon):
            return n4sid.first_defined(horizon)

    fig = plot.frames(val, {"own": Delegate(), "n4sid": n4sid}, 8, horizons=[0, 1])
    images = np.array(fig.axes).reshape(3, 2)
    for p in (0, 1):
        np.testing.assert_array_equal(images[1, p].get_images()[0].get_array(), images[2, p].get_images()[0].get_array())
