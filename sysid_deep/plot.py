"""Figures of the paper and of MATLAB's ``compare``, from fitted models and results.

Every function returns a :class:`matplotlib.figure.Figure` and never calls
``plt.show()``, so it works the same in scripts, notebooks and tests. Functions that
draw on one set of axes take ``ax=``; the multi-panel ones take ``fig=``.

========================  ===========================================================
:func:`fit_vs_horizon`    FIT_p against the horizon p (the paper's Fig. "prediction")
:func:`frames`            true and predicted frames t .. t+8 (the paper's Fig. "results")
:func:`latent`            decoded feature space with the data's features (Fig. "latent")
:func:`singular_values`   N4SID singular values with the chosen order
:func:`history`           training cost, V_P, V_R and validation FIT_1 per iteration
:func:`compare`           MATLAB's ``compare`` for signal (non-image) outputs
:func:`closed_loop`       a closed loop: frames beside the target, angle and input
:func:`learning_curve`    cost and time in the goal per learning episode
========================  ===========================================================

matplotlib is imported only when a function is called, so the rest of the package
works without it (``pip install sysid_deep[plot]``).
"""

import numbers
import re
from collections.abc import Mapping

import numpy as np

from .checks import check_labels
from .paper import PAPER_TO_METHOD, published_fit

__all__ = ["fit_vs_horizon", "frames", "latent", "singular_values", "history", "compare", "closed_loop",
           "learning_curve"]

# The paper's colours (joint blue, separate red, const. pred. brown, subspace ID
# black with stars), so our figures read like its Fig. "prediction".
_STYLE = {
    "joint": {"color": "C0", "marker": "o"},
    "separate": {"color": "C3", "marker": "s"},
    "naive": {"color": "C5", "marker": "^"},
    "n4sid": {"color": "k", "marker": "*"},
}


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "sysid_deep.plot needs matplotlib; install it with: pip install sysid_deep[plot]"
        ) from exc
    return plt


def _new_ax(ax, figsize=(6.4, 4.2)):
    if ax is not None:
        return ax
    return _pyplot().figure(figsize=figsize, layout="constrained").add_subplot()


def _base_name(name):
    """Method part of a label: ``"joint#2"`` -> ``"joint"``."""
    return re.sub(r"#\d+$", "", str(name))


def _colours(names):
    """A (colour, marker) per name: the paper's for known methods, the cycle otherwise."""
    taken = {_STYLE[_base_name(n)]["color"] for n in names if _base_name(n) in _STYLE}
    spare = (c for c in (f"C{i}" for i in range(10)) if c not in taken)
    out = {}
    for n in names:
        base = _base_name(n)
        if base in _STYLE and _STYLE[base]["color"] not in out.values():
            out[n] = (_STYLE[base]["color"], _STYLE[base]["marker"])
        else:
            out[n] = (next(spare, "0.4"), "o")
    return out


# -- FIT against horizon ---------------------------------------------------------------

def _vector(values, what):
    v = np.asarray(values, dtype=float)
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"{what} must be a non-empty 1-D sequence over horizons, got shape {v.shape}")
    return v


def _fit_series(result, horizons):
    """``{name: (horizons, centre, low, high)}`` from any accepted form of ``result``."""
    if hasattr(result, "fit") and hasattr(result, "horizons"):  # a CompareResult
        h = np.asarray(result.horizons)
        return {n: (h, _vector(v, f"fit[{n!r}]"), None, None) for n, v in result.fit.items()}
    if not isinstance(result, Mapping) or not result:
        raise TypeError(
            "result must be a CompareResult or a non-empty dict {name: values} or "
            f"{{name: {{'median', 'min', 'max'}}}}, got {type(result).__name__}"
        )
    if isinstance(result.get("fit_percent"), Mapping):
        # the dict of reproduction.run or CompareResult.to_dict()
        if horizons is None:
            horizons = result.get("horizons")
        result = result["fit_percent"]
    out = {}
    for name, vals in result.items():
        if isinstance(vals, Mapping):
            if "median" not in vals:
                raise ValueError(f"result[{name!r}] must hold 'median' (and optionally 'min', 'max'), got {sorted(vals)}")
            mid = _vector(vals["median"], f"result[{name!r}]['median']")
            lo = hi = None
            if "min" in vals and "max" in vals:
                lo = _vector(vals["min"], f"result[{name!r}]['min']")
                hi = _vector(vals["max"], f"result[{name!r}]['max']")
                if lo.shape != mid.shape or hi.shape != mid.shape:
                    raise ValueError(f"result[{name!r}]: median, min and max must have the same length")
        else:
            mid, lo, hi = _vector(vals, f"result[{name!r}]"), None, None
        h = np.arange(mid.size) if horizons is None else np.asarray(list(horizons))
        if h.shape != mid.shape:
            raise ValueError(f"result[{name!r}] has {mid.size} values but horizons has {h.size}")
        out[str(name)] = (h, mid, lo, hi)
    return out


def fit_vs_horizon(result, published=None, ax=None, title=None, *, horizons=None, match=None):
    """FIT_p against the prediction horizon p for every model (the paper's Fig. "prediction").

    Parameters
    ----------
    result : CompareResult or dict
        A :class:`~sysid_deep.CompareResult`; or ``{name: values}`` with one FIT (%)
        per horizon; or ``{name: {"median": [...], "min": [...], "max": [...]}}``
        (several seeds: the median is drawn with a shaded min-max band); or a dict
        holding one of these under ``"fit_percent"`` (the output of
        ``sysid_deep.reproduction.run`` or ``CompareResult.to_dict()``).
    published : dict or {"pendulum", "tile"}, optional
        Published curves ``{name: values for p = 0, 1, ...}``, drawn dashed in the
        colour of the matching model with the legend entry ``"<name> (paper)"``. A
        string loads the paper's values for that experiment.
    ax : matplotlib Axes, optional
        Drawn into; a new figure by default.
    title : str, optional
        The axes' title.
    horizons : sequence of int, optional
        The horizons of the values when ``result`` is a dict (default ``0, 1, ...``).
    match : dict, optional
        Published name -> model name, for names that do not match on their own. By
        default the paper's keys map to ours (:data:`PAPER_TO_METHOD`:
        ``naive_previous_frame`` -> ``naive``, ``linear_subspace_id`` -> ``n4sid``)
        and ``"joint#2"`` matches ``"joint"``.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn into.

    Raises
    ------
    TypeError
        ``result`` or ``published`` is not one of the forms above.

    Examples
    --------
    >>> res = sysid_deep.compare(val, joint, naive)                # doctest: +SKIP
    >>> fig = fit_vs_horizon(res, published="pendulum")           # doctest: +SKIP
    >>> fig.savefig("fit.png")                                    # doctest: +SKIP
    """
    from matplotlib.ticker import MaxNLocator

    series = _fit_series(result, horizons)
    if isinstance(published, str):
        published = published_fit(published)
    if published is not None and not isinstance(published, Mapping):
        raise TypeError(f"published must be a dict {{name: values}} or 'pendulum'/'tile', got {type(published).__name__}")
    published = dict(published or {})
    alias = {**PAPER_TO_METHOD, **(match or {})}

    def model_for(pub_name):
        target = alias.get(pub_name, pub_name)
        for n in series:
            if n == target or _base_name(n) == target:
                return n
        return None

    owners = {k: model_for(k) for k in published}
    # unmatched published curves get colours of their own, after the models'
    style = _colours(list(series) + [alias.get(k, k) for k, v in owners.items() if v is None])
    ax = _new_ax(ax)
    for name, (h, mid, lo, hi) in series.items():
        colour, marker = style[name]
        ax.plot(h, mid, color=colour, marker=marker, markersize=5, label=name)
        if lo is not None:
            ax.fill_between(h, lo, hi, color=colour, alpha=0.2, linewidth=0)
    for key, vals in published.items():
        vals = _vector(vals, f"published[{key!r}]")
        owner = owners[key]
        colour, marker = style[owner if owner is not None else alias.get(key, key)]
        label = f"{owner if owner is not None else alias.get(key, key)} (paper)"
        ax.plot(np.arange(vals.size), vals, color=colour, linestyle="--", marker=marker,
                markersize=4, markerfacecolor="none", alpha=0.8, label=label)
    ax.set_xlabel("Prediction horizon p")
    ax.set_ylabel("Fit (%)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", ncol=2 if len(series) + len(published) > 5 else 1)
    if title is not None:
        ax.set_title(title)
    return ax.figure


# -- frames --------------------------------------------------------------------------

def _on_dark(colour):
    """A colour that shows on a dark frame: N4SID's black becomes gold."""
    return "gold" if colour == "k" else colour


def _as_named_models(models):
    from .api import model_labels

    if isinstance(models, Mapping):
        named = {str(k): m for k, m in models.items()}
    else:
        seq = [models] if hasattr(models, "predict") else list(models)
        named = dict(zip(model_labels(seq), seq))
    for name, m in named.items():
        if not hasattr(m, "predict"):
            raise TypeError(f"models[{name!r}] must be a fitted sysid_deep model, got {type(m).__name__}")
    return named


def _check_image(data, func):
    from .data import IdData

    if not isinstance(data, IdData):
        raise TypeError(f"data must be a sysid_deep.IdData, got {type(data).__name__}")
    if not data.is_image:
        raise ValueError(f"{func} shows image frames, but data holds signals; use sysid_deep.plot.compare")


def frames(data, models, t, horizons=range(9), titles=None, *, fig=None, readout=None):
    """True frames and every model's predictions from time ``t`` (the paper's Fig. "results").

    Column ``p`` shows ``y[t + p]`` in the top row and, in the row of each model, its
    prediction ``yhat(t + p | t) = model.predict(data, p)[t + p]``: ``p`` steps ahead
    from the frames up to ``t``, with the inputs known (``p = 0`` is the
    reconstruction).

    Parameters
    ----------
    data : IdData
        Image data (validation data, as in the paper).
    models : dict of str -> model, or a model or sequence of models
        Fitted models, one row each (a sequence is labelled by method).
    t : int
        Time of the last frame the predictions may use.
    horizons : iterable of int, default ``range(9)``
        The prediction horizons ``p``, one column each.
    titles : sequence of str, optional
        Row labels: ``1 + len(models)`` of them (default ``"true"`` and the model names).
    fig : matplotlib Figure or SubFigure, optional
        Drawn into; a new figure by default.
    readout : sysid_deep.readout.StateReadout, optional
        Adds a last row, "read back": the true frame, dimmed, with the state read
        back from each model's predicted frame outlined in the model's colour (the
        readout's ``render`` of it, contoured at half intensity), so a prediction in
        the wrong place shows as an outline away from the bar or tile.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn into (or the SubFigure given).

    Raises
    ------
    TypeError
        ``data`` is not an :class:`~sysid_deep.IdData`, or a model is not a fitted
        model of the package.
    ValueError
        ``data`` holds signals, a horizon is negative, ``t`` is out of range or too
        early for a model, or ``titles`` has the wrong length.
    """
    _check_image(data, "frames")
    if readout is not None and not callable(getattr(readout, "render", None)):
        raise TypeError("readout must be a sysid_deep.readout.StateReadout with a render function")
    named = _as_named_models(models)
    hz = [int(p) for p in horizons]
    if not hz or any(p < 0 for p in hz):
        raise ValueError(f"horizons must be non-negative ints, got {hz}")
    last = data.N - 1 - max(hz)  # frame t + max(horizons) is shown, so t stops there
    if last < 0:
        raise ValueError(f"the data (N={data.N}) end before frame {max(hz)}: too short for horizons up to {max(hz)}")
    if isinstance(t, bool) or not isinstance(t, numbers.Integral) or not 0 <= t <= last:
        past = f"t + max(horizons) = {t + max(hz)} is past the end of the data (N={data.N}); " if (
            isinstance(t, numbers.Integral) and t > last) else ""
        raise ValueError(f"{past}t must be an int in 0..{last} with horizons up to {max(hz)}, got {t!r}")
    labels = ["true", *named] if titles is None else [str(s) for s in titles]
    if len(labels) != 1 + len(named):
        raise ValueError(f"titles must hold {1 + len(named)} row labels (true frames and each model), got {len(labels)}")
    rows = [[data.frames[t + p] for p in hz]]
    for name, m in named.items():
        row = []
        # one pass over the horizons (the features once); each frame copied out, since a view
        # keeps its whole predicted record alive (nine horizons: nine records held at once)
        # a model of one's own (anything with predict and first_defined) is asked a horizon at a time
        stream = m._predict_horizons(data, hz) if hasattr(m, "_predict_horizons") else (m.predict(data, p) for p in hz)
        for p, predicted in zip(hz, stream):
            frame = np.array(predicted[t + p])
            if not np.all(np.isfinite(frame)):
                raise ValueError(
                    f"model {name!r} has no {p}-step prediction of frame {t + p}: its "
                    f"{p}-step predictions start at t = {m.first_defined(p)}; use a larger t"
                )
            row.append(frame)
        rows.append(row)
    if readout is not None:
        labels.append(f"{readout.name} read back")
        # one outline frame per model and column: rows[1 + i][j] is model i at horizon j
        outlines = [readout.render(readout(np.array(r))) for r in rows[1:]]
        rows.append([0.4 * f for f in rows[0]])

    H, W = data.frame_shape
    # margins in inches: labels and titles (and the legend of the read-back row)
    left, right, top, bottom = 0.35, 0.1, 0.6, (0.4 if readout is not None else 0.1)
    if fig is None:
        # one inch a frame, so the frames fill the figure
        fig = _pyplot().figure(figsize=(left + right + len(hz) * W / H, top + bottom + len(rows)))
    width, height = fig.bbox.width / fig.dpi, fig.bbox.height / fig.dpi
    axes = fig.subplots(len(rows), len(hz), squeeze=False, gridspec_kw={
        "left": left / width, "right": 1 - right / width, "bottom": bottom / height,
        "top": 1 - top / height, "wspace": 0.06, "hspace": 0.06})
    for i, row in enumerate(rows):
        for j, (p, img) in enumerate(zip(hz, row)):
            ax = axes[i, j]
            ax.imshow(img, cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(f"t+{p}", fontsize="small")
            if j == 0:
                ax.set_ylabel(labels[i], fontsize="small")
    if readout is not None:
        colours = _colours(list(named))
        for j in range(len(hz)):
            for k, name in enumerate(named):
                axes[-1, j].contour(outlines[k][j], levels=[0.5], colors=[_on_dark(colours[name][0])], linewidths=0.8)
        handles = [_pyplot().Line2D([], [], color=_on_dark(colours[n][0]), label=n) for n in named]
        fig.legend(handles=handles, loc="lower center", ncol=len(named), fontsize="small", frameon=False,
                   bbox_to_anchor=(0.5, 0.0))
    fig.suptitle(f"Predictions from frame t = {t}", fontsize="medium")
    return fig


# -- feature space ---------------------------------------------------------------------

def _box(lim, name):
    try:
        (x0, x1), (y0, y1) = lim
        x0, x1, y0, y1 = (float(v) for v in (x0, x1, y0, y1))
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be ((x0, x1), (y0, y1)), got {lim!r}") from None
    if not (x0 < x1 and y0 < y1) or not np.all(np.isfinite([x0, x1, y0, y1])):
        raise ValueError(f"{name} must have x0 < x1 and y0 < y1, got {lim!r}")
    return (x0, x1), (y0, y1)


def latent(model, train, validation=None, grid=9, lim=None, zoom=None, ax=None, *,
           title=None, labels=("training", "validation")):
    """The decoded feature space with the data's features (the paper's Fig. "latent").

    The box is divided into ``grid x grid`` cells; each shows the frame decoded from
    the feature at its centre, ``model.decode(z)``, so the mosaic is one image whose
    ``extent`` is the box. On top, the features ``model.encode(...)`` of the
    training data (red) and validation data (yellow).

    Parameters
    ----------
    model : DeepDynamicalModel
        A fitted model with ``latent_dim == 2`` and image outputs.
    train : IdData
        Its training data.
    validation : IdData, optional
        Validation data, whose features are drawn too.
    grid : int, default 9
        Cells per side (the paper's 9 x 9).
    lim : ((x0, x1), (y0, y1)), optional
        The box (default ``[-1, 1]^2``, the range of the ``tanh`` features). To draw
        the zoomed-in view of a ``zoom`` rectangle, call again with ``lim=zoom``.
    zoom : ((x0, x1), (y0, y1)), optional
        Drawn as a green rectangle.
    ax : matplotlib Axes, optional
        Drawn into; a new figure by default.
    title : str, optional
        The axes' title.
    labels : (str, str), default ("training", "validation")
        Legend entries of the two feature sets.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn into.

    Raises
    ------
    TypeError
        ``model`` is not a deep dynamical model.
    ValueError
        ``latent_dim`` is not 2, the model was fitted on signals, ``grid`` is not a
        positive int, or a box is not ``((x0, x1), (y0, y1))`` with ``x0 < x1`` and
        ``y0 < y1``.

    Examples
    --------
    >>> box = ((-0.35, 0.35), (-0.25, 0.25))                         # doctest: +SKIP
    >>> latent(model, train, val, zoom=box).savefig("latent.png")    # doctest: +SKIP
    >>> latent(model, train, val, lim=box).savefig("zoom.png")       # doctest: +SKIP
    """
    from matplotlib.patches import Rectangle
    from sklearn.utils.validation import check_is_fitted

    if not (hasattr(model, "encode") and hasattr(model, "decode")):
        raise TypeError(f"latent needs a DeepDynamicalModel (with encode and decode), got {type(model).__name__}")
    check_is_fitted(model)
    m = model.net_.latent_dim
    if m != 2:
        raise ValueError(f"latent draws a 2-D feature space, but this model has latent_dim={m}")
    if model.frame_shape_ is None:
        raise ValueError("latent shows decoded frames, but this model was fitted on signals, not images")
    if isinstance(grid, bool) or not isinstance(grid, numbers.Integral) or grid < 1:
        raise ValueError(f"grid must be a positive int, got {grid!r}")
    (x0, x1), (y0, y1) = _box(((-1.0, 1.0), (-1.0, 1.0)) if lim is None else lim, "lim")
    H, W = model.frame_shape_
    xs = x0 + (np.arange(grid) + 0.5) * (x1 - x0) / grid
    ys = y0 + (np.arange(grid) + 0.5) * (y1 - y0) / grid
    # mosaic rows run top to bottom, so the highest z_2 comes first
    zx, zy = np.meshgrid(xs, ys[::-1])
    tiles = np.asarray(model.decode(np.column_stack([zx.ravel(), zy.ravel()])))
    mosaic = tiles.reshape(grid, grid, H, W).transpose(0, 2, 1, 3).reshape(grid * H, grid * W)

    ax = _new_ax(ax, figsize=(5.6, 0.2 + 5.4 * H / W))
    ax.imshow(mosaic, cmap="gray", vmin=0.0, vmax=1.0, extent=(x0, x1, y0, y1), origin="upper",
              interpolation="nearest")
    # frames have dark backgrounds that run into each other without a border
    edges_x, edges_y = np.linspace(x0, x1, grid + 1)[1:-1], np.linspace(y0, y1, grid + 1)[1:-1]
    ax.vlines(edges_x, y0, y1, colors="0.55", linewidths=0.5, zorder=2)
    ax.hlines(edges_y, x0, x1, colors="0.55", linewidths=0.5, zorder=2)
    # square pixels whatever the box (a zoom box is rarely square)
    ax.set_aspect((H / W) * (x1 - x0) / (y1 - y0))
    Z = np.asarray(model.encode(train))
    ax.scatter(Z[:, 0], Z[:, 1], s=9, color="red", edgecolors="none", label=labels[0], zorder=3)
    if validation is not None:
        Zv = np.asarray(model.encode(validation))
        ax.scatter(Zv[:, 0], Zv[:, 1], s=9, color="yellow", edgecolors="0.2", linewidths=0.3,
                   label=labels[1], zorder=4)
    if zoom is not None:
        (a0, a1), (b0, b1) = _box(zoom, "zoom")
        ax.add_patch(Rectangle((a0, b0), a1 - a0, b1 - b0, fill=False, edgecolor="lime",
                               linewidth=1.8, label="zoom", zorder=5))
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xlabel("feature $z_1$")
    ax.set_ylabel("feature $z_2$")
    ax.legend(loc="upper right", fontsize="small", framealpha=0.85, markerscale=2)
    if title is not None:
        ax.set_title(title)
    return ax.figure


# -- N4SID -----------------------------------------------------------------------------

def singular_values(model, ax=None):
    """N4SID singular values on a log scale, with the chosen order marked.

    Parameters
    ----------
    model : N4SID
        A fitted subspace model (``singular_values_``, ``order_``).
    ax : matplotlib Axes, optional
        Drawn into; a new figure by default.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn into.

    Raises
    ------
    TypeError
        ``model`` is not a fitted N4SID model.
    """
    from matplotlib.ticker import MaxNLocator

    sv = getattr(model, "singular_values_", None)
    n = getattr(model, "order_", None)
    if sv is None or n is None:
        raise TypeError(
            f"singular_values needs a fitted N4SID model (with singular_values_ and order_), got {type(model).__name__}"
        )
    sv = np.asarray(sv, dtype=float)
    k = np.arange(1, sv.size + 1)
    ax = _new_ax(ax)
    ax.semilogy(k, sv, "o-", color="0.45", markersize=4, label="singular values")
    ax.semilogy(k[:n], sv[:n], "o", color="C3", markersize=6, label=f"kept: order {n}")
    ax.axvline(n + 0.5, color="C3", linestyle="--", linewidth=1)
    ax.set_xlabel("Index k")
    ax.set_ylabel(r"Singular value $\sigma_k$")
    ax.set_title("N4SID singular values")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return ax.figure


# -- training history --------------------------------------------------------------------

def _stages(obj):
    """``[(stage name, history dict), ...]`` of a model, a result or a list of results."""
    if hasattr(obj, "stage_results_"):
        results = list(obj.stage_results_)
        names = [r.stage.name for r in results]
    elif isinstance(obj, Mapping) and "history" in obj:
        results, names = [obj], []
    elif isinstance(obj, (list, tuple)) and obj and all(isinstance(r, Mapping) and "history" in r for r in obj):
        results, names = list(obj), []
    else:
        raise TypeError(
            "history needs a fitted DeepDynamicalModel, a TrainingResult or a list of them, "
            f"got {type(obj).__name__}"
        )
    if len(names) != len(results):
        names = [f"stage {i + 1}" for i in range(len(results))] if len(results) > 1 else [""]
    return [(nm, r["history"]) for nm, r in zip(names, results)]


def history(model_or_result, ax=None):
    """Training cost, V_P, V_R and validation FIT_1 against iteration, for every stage.

    The stages of a training (separate training's reconstruction and prediction, and
    the decoder refit of ``refine_decoder=True``) follow one another on the iteration
    axis, split by a dotted line. Validation FIT_1 is drawn
    on a second y axis when validation data was monitored.

    Parameters
    ----------
    model_or_result : DeepDynamicalModel, TrainingResult or list of TrainingResult
        A fitted deep model (its ``stage_results_``), or training results.
    ax : matplotlib Axes, optional
        Drawn into; a new figure by default.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn into.

    Raises
    ------
    TypeError
        ``model_or_result`` is none of the above.
    ValueError
        A history has another number of entries than iterations.
    """
    stages = _stages(model_or_result)
    keys = ("cost", "V_P", "V_R", "validation_fit1")
    series = {k: [] for k in ("iteration", *keys)}
    bounds, offset = [], 0.0
    for i, (_, h) in enumerate(stages):
        it = np.asarray(h.get("iteration", []), dtype=float)
        if i:
            # NaN breaks the lines so separate stages' costs are not joined
            for k in series:
                series[k].append([np.nan])
        series["iteration"].append(it + offset)
        for k in keys:
            v = np.asarray(h.get(k, np.full(it.size, np.nan)), dtype=float)
            if v.size != it.size:
                raise ValueError(f"history[{k!r}] has {v.size} entries for {it.size} iterations")
            series[k].append(v)
        bounds.append((offset, offset + (it.max() if it.size else 0.0)))
        offset = bounds[-1][1]
    s = {k: np.concatenate(v) if v else np.zeros(0) for k, v in series.items()}
    ax = _new_ax(ax)
    x = s["iteration"]
    # wide and pale: the cost coincides with V_R, then V_P, in separate training
    ax.plot(x, s["cost"], color="k", linewidth=3.5, alpha=0.3, label="cost")
    ax.plot(x, s["V_P"], color="C0", label="$V_P$")
    ax.plot(x, s["V_R"], color="C2", label="$V_R$")
    ax.set_xlabel("Iteration")
    ax.set_ylabel("Cost (log mean squared error)")
    ax.grid(True, alpha=0.3)
    if len(stages) > 1:
        for (name, _), (b0, _) in zip(stages[1:], bounds[1:]):
            ax.axvline(b0, color="0.5", linestyle=":", linewidth=1)
        for (name, _), (b0, b1) in zip(stages, bounds):
            ax.annotate(name, xy=((b0 + b1) / 2, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(0, 2), textcoords="offset points", ha="center", va="bottom",
                        fontsize="small", color="0.35")
    handles, labels = ax.get_legend_handles_labels()
    if np.any(np.isfinite(s["validation_fit1"])):
        ax2 = ax.twinx()
        ax2.plot(x, s["validation_fit1"], color="C3", linestyle="--", label="validation $FIT_1$")
        ax2.set_ylabel("Validation $FIT_1$ (%)", color="C3")
        ax2.tick_params(axis="y", colors="C3")
        h2, l2 = ax2.get_legend_handles_labels()
        handles, labels = handles + h2, labels + l2
    # below the axes: inside, the curves of both y axes leave no free corner
    ax.legend(handles, labels, fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.14),
              ncol=len(labels), frameon=False)
    return ax.figure


# -- MATLAB's compare ------------------------------------------------------------------

def compare(data, *models, horizon=1, names=None, outputs=None, fig=None):
    """Measured and predicted outputs over time, with the fit in the legend (MATLAB's ``compare``).

    One subplot per output channel. The fit is MATLAB's NRMSE fit
    ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` (:func:`sysid_deep.metrics.nrmse_fit`),
    scored for every model on the same time steps: from the latest time at which
    every model's prediction is defined.

    Parameters
    ----------
    data : IdData
        Signal (non-image) data; for frames use :func:`frames` and :func:`fit_vs_horizon`.
    *models : DynamicModel
        Fitted models.
    horizon : int, default 1
        Prediction horizon ``p`` (``0`` is the filtered / reconstructed output).
    names : sequence of str, optional
        Legend labels (default: each model's method).
    outputs : sequence of int or str, optional
        Output channels to show, by index or name (default all).
    fig : matplotlib Figure or SubFigure, optional
        Drawn into; a new figure by default.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn into (or the SubFigure given).

    Raises
    ------
    TypeError
        ``data`` is not an :class:`~sysid_deep.IdData`, or no model is given.
    ValueError
        ``data`` holds frames, ``names`` are not one distinct label per model, an
        output is unknown, or ``data`` is too short for ``horizon``.
    """
    from .checks import check_horizon
    from .data import IdData
    from .metrics import nrmse_fit

    if not isinstance(data, IdData):
        raise TypeError(f"data must be a sysid_deep.IdData, got {type(data).__name__}")
    if data.is_image:
        raise ValueError(
            "compare plots signal outputs, but data holds image frames: use "
            "sysid_deep.plot.frames for predicted frames and fit_vs_horizon for FIT_p"
        )
    if not models:
        raise TypeError("compare needs at least one model")
    horizon = check_horizon(horizon)
    named = _as_named_models(list(models))
    if names is not None:
        named = dict(zip(check_labels(names, len(models)), models))
    if outputs is None:
        chans = list(range(data.ny))
    else:
        chans = []
        for o in ([outputs] if isinstance(outputs, (str, numbers.Integral)) else outputs):
            if isinstance(o, str):
                if o not in data.y_names:
                    raise ValueError(f"no output named {o!r}; the outputs are {list(data.y_names)}")
                chans.append(data.y_names.index(o))
            elif isinstance(o, numbers.Integral) and -data.ny <= o < data.ny:
                chans.append(int(o) % data.ny)
            else:
                raise ValueError(f"outputs must be indices in 0..{data.ny - 1} or names, got {o!r}")
    t0 = max(m.first_defined(horizon) for m in named.values())
    if t0 >= data.N:
        raise ValueError(f"data has N={data.N} samples; the {horizon}-step predictions start at t={t0}")
    preds = {n: np.asarray(m.predict(data, horizon)).reshape(data.N, -1) for n, m in named.items()}
    Y = data.Y
    fits = {n: nrmse_fit(Y[t0:], P[t0:]) for n, P in preds.items()}

    if fig is None:
        fig = _pyplot().figure(figsize=(7.5, 1.2 + 2.2 * len(chans)), layout="constrained")
    axes = fig.subplots(len(chans), 1, sharex=True, squeeze=False)[:, 0]
    # the cycle, not the paper's colours: n4sid's black would be the measured line's
    style = {n: f"C{i % 10}" for i, n in enumerate(named)}
    t = data.time
    for ax, c in zip(axes, chans):
        ax.plot(t, Y[:, c], color="0.2", linewidth=1.2, label="measured")
        for n, P in preds.items():
            ax.plot(t, P[:, c], color=style[n], linewidth=1.0, alpha=0.9, label=f"{n}: {fits[n][c]:.1f}%")
        ax.set_ylabel(data.y_names[c])
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small", loc="upper right")
    axes[-1].set_xlabel("Time (s)")
    what = "Filtered" if horizon == 0 else f"{horizon}-step-ahead predicted"
    axes[0].set_title(f"{what} output (fit = NRMSE fit over t \u2265 {t[t0]:g} s)", fontsize="medium")
    return fig


# -- control from pixels ----------------------------------------------------------------

def closed_loop(record, target=None, *, angles=None, target_angle=None, n_strip=8, fig=None):
    """A closed loop: a strip of its frames beside the target, the angle and the input over time.

    Parameters
    ----------
    record : IdData
        A closed-loop record (:func:`sysid_deep.closedloop.closed_loop`).
    target : array_like, optional
        The target image, drawn at the end of the strip.
    angles : array_like, shape (N,), optional
        The true angle at every frame (radians); drawn in degrees.
    target_angle : float, optional
        Drawn as a line beside ``angles``.
    n_strip : int, default 8
        Frames in the strip, evenly spaced over the record.
    fig : matplotlib Figure or SubFigure, optional
        Drawn into; a new figure by default.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn into (or the SubFigure given).

    Raises
    ------
    TypeError
        ``record`` is not an :class:`~sysid_deep.IdData` of frames.
    ValueError
        ``n_strip`` is not an int >= 1.
    """
    from .data import IdData

    if not isinstance(record, IdData) or not record.is_image:
        raise TypeError("record must be an IdData of frames (from closedloop.closed_loop)")
    if isinstance(n_strip, bool) or not isinstance(n_strip, numbers.Integral) or n_strip < 1:
        raise ValueError(f"n_strip must be an int >= 1, got {n_strip!r}")
    if fig is None:
        fig = _pyplot().figure(figsize=(9.0, 5.4), layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=[1.0, 1.6])
    idx = np.unique(np.linspace(0, record.N - 1, int(n_strip)).round().astype(int))
    cells = top.subplots(1, len(idx) + (target is not None), squeeze=False)[0]
    for ax, k in zip(cells, idx):
        ax.imshow(record.frames[k], cmap="gray", vmin=0, vmax=1)
        ax.set_title(f"t={record.time[k]:.1f}s", fontsize="small")
    if target is not None:
        cells[-1].imshow(np.asarray(target, dtype=float).reshape(record.frame_shape), cmap="gray", vmin=0, vmax=1)
        cells[-1].set_title("target", fontsize="small", color="C3")
    for ax in cells:
        ax.set_xticks([])
        ax.set_yticks([])
    axes = bottom.subplots(2 if angles is not None else 1, 1, sharex=True, squeeze=False)[:, 0]
    if angles is not None:
        a = np.asarray(angles, dtype=float).reshape(-1)
        if target_angle is not None:  # on the target's branch, so the error reads off directly
            a = target_angle + np.mod(a - target_angle + np.pi, 2 * np.pi) - np.pi
        a = np.rad2deg(a)
        axes[0].plot(record.time[: a.size], a, color="C0", label="angle")
        if target_angle is not None:
            axes[0].axhline(np.rad2deg(target_angle), color="C3", linestyle="--", label="target")
        axes[0].set_ylabel("angle (deg)")
        axes[0].legend(fontsize="small", loc="best")
        axes[0].grid(True, alpha=0.3)
    for j in range(record.nu):
        axes[-1].step(record.time, record.u[:, j], where="post", label=record.u_names[j])
    axes[-1].set_ylabel("input")
    axes[-1].set_xlabel("Time (s)")
    axes[-1].grid(True, alpha=0.3)
    return fig


def learning_curve(result, oracle_goal_fraction=None, ax=None):
    """Closed-loop cost and time in the goal per episode of a learning loop.

    Parameters
    ----------
    result : LearningResult or sequence of dict
        From :func:`sysid_deep.closedloop.learn_to_control`, or its episodes as dicts
        with ``"frames"``, ``"cost"`` and ``"goal_fraction"``.
    oracle_goal_fraction : float, optional
        Drawn as a reference line.
    ax : matplotlib Axes, optional
        Drawn into; a new figure by default.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn into.

    Raises
    ------
    ValueError
        ``result`` holds no episodes.
    """
    eps = getattr(result, "episodes", result)
    rows = [e if isinstance(e, Mapping) else {"frames": e.n_frames, "cost": e.cost, "goal_fraction": e.goal_fraction}
            for e in eps]
    if not rows:
        raise ValueError("result holds no episodes")
    ax = _new_ax(ax)
    frames = [r["frames"] for r in rows]
    ax.plot(frames, [r["cost"] for r in rows], "o-", color="C0", label="closed-loop cost")
    ax.set_xlabel("frames of interaction used by the model")
    ax.set_ylabel("cost (-sum of rewards)", color="C0")
    ax.grid(True, alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(frames, [100 * r["goal_fraction"] for r in rows], "s--", color="C3", label="time in goal")
    if oracle_goal_fraction is not None:
        ax2.axhline(100 * oracle_goal_fraction, color="C3", linestyle=":", label="oracle")
    ax2.set_ylabel("time in goal (%)", color="C3")
    ax2.set_ylim(0, 100)
    ax.set_title("Learning to control from pixels", fontsize="medium")
    return ax.figure
