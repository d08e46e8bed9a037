"""The ``sysid-deep`` command: simulate, identify, compare, show and reproduce.

Examples
--------
Three records of one system (training, validation for early stopping and the choice
among restarts, test for the numbers you report), three models, one comparison; the
same lines close ``sysid-deep --help``:

.. code-block:: console

    $ sysid-deep simulate pendulum -o train.npz --seed 0
    $ sysid-deep simulate pendulum -o val.npz --seed 1000
    $ sysid-deep simulate pendulum -o test.npz --seed 2000 --video test.gif
    $ sysid-deep identify train.npz --validation val.npz -o joint.npz --seed 0 --restarts 4
    $ sysid-deep identify train.npz --method n4sid --order 1:10 --validation val.npz -o n4sid.npz
    $ sysid-deep identify train.npz --method naive -o naive.npz
    $ sysid-deep compare test.npz joint.npz n4sid.npz naive.npz --plot fit.png
    $ sysid-deep show test.npz joint.npz -o joint.png --t 100
    $ sysid-deep reproduce pendulum --quick

``--order 1:10`` (MATLAB's ``n4sid(data, 1:10)``) trains every order, with the
validation record for early stopping and the choice among restarts as a single
``identify --validation`` would, and keeps the one best on that record
(:func:`sysid_deep.select_order`), printing the table;
``--pca-components N|auto|none`` sets the output map and ``--output-disturbance none``
leaves the output disturbance model out (the paper's predictor). ``compare`` and ``show`` take
the data file first, then the models (MATLAB's ``compare(data, sys)``); each file says
what it is, so the other order works too.

Errors in the input (a missing file, an unknown method, data that do not fit the
model) are reported as one line ``sysid-deep: error: <message>`` with exit status 2.
"""

import argparse
import importlib
import importlib.util
import inspect
import os
import secrets
import sys
import warnings

__all__ = ["main", "parse_horizons"]

PROG = "sysid-deep"
EXIT_ERROR = 2
_VIDEO_FFMPEG = (".mp4", ".avi", ".mov", ".mkv", ".webm")
_MEDIA = (".gif", ".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff") + _VIDEO_FFMPEG
_FILE_BACKENDS = ("agg", "pdf", "ps", "svg", "pgf", "cairo", "template")

# Exceptions that mean "bad input" rather than a bug: reported in one line, no
# traceback. The package's own errors subclass these (DataError and
# ModelFormatError are ValueErrors, TrainingError a FloatingPointError).
_USER_ERRORS = (ValueError, TypeError, OSError, ImportError, FloatingPointError)


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors in the same one-line form as every other error."""

    def error(self, message):
        _print_error(f"{message} (see '{self.prog} --help')")
        raise SystemExit(EXIT_ERROR)


def _print_error(message):
    # one line whatever the exception text holds, so scripts can grep it
    print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    print(f"{PROG}: warning: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


def parse_horizons(text):
    """Parse a horizon list: ``"0-8"``, ``"1,2,5"``, MATLAB's ``"0:8"`` or a mix such as ``"0-3,8"``.

    Parameters
    ----------
    text : str
        The command-line value.

    Returns
    -------
    list of int
        In the order given, without repeats.

    Raises
    ------
    argparse.ArgumentTypeError
        For anything else (negative numbers, empty parts, reversed ranges).
    """
    return _int_list(text, "horizons", 0)


def _int_list(text, what, low):
    """Integers ``>= low`` from ``"0-8"``, ``"1,2,5"``, MATLAB's ``"1:4"`` and ``"0:2:8"``, or a mix.

    One grammar for every list of the command line, so ``--horizons`` and ``--order``
    read alike; in the order given, without repeats.
    """
    out = []
    for part in str(text).replace(" ", "").split(","):
        bounds = part.split(":") if ":" in part else part.split("-", 1) if "-" in part else [part]
        if len(bounds) > 3 or not all(b.isdigit() for b in bounds):
            raise argparse.ArgumentTypeError(
                f"invalid {what} {text!r}: use a range such as {low}-8 or {low}:8 (MATLAB's, also "
                f"{low}:2:8 with a step), a list such as {low + 1},{low + 2},5, or a mix "
                f"({'non-negative' if low == 0 else 'positive'} integers)"
            )
        a, b = int(bounds[0]), int(bounds[-1])
        step = int(bounds[1]) if len(bounds) == 3 else 1
        if step == 0 or b < a:
            raise argparse.ArgumentTypeError(
                f"invalid {what} {text!r}: range {part} " + ("has a zero step" if step == 0 else "runs backwards"))
        if a < low:
            raise argparse.ArgumentTypeError(f"invalid {what} {text!r}: {what} start at {low}, got {a}")
        out.extend(range(a, b + 1, step))
    return list(dict.fromkeys(out))  # in order, once each (a set test per item, not a list scan)


def _orders(text):
    """``--order``: one order, or the candidates of an order selection."""
    return _int_list(text, "orders", 1)


def _pca_components(text):
    """``--pca-components``: a positive int, ``auto`` or ``none`` (checked as the estimators check it)."""
    word = text.strip().lower()
    if word in ("auto", "none"):
        return None if word == "none" else "auto"
    try:
        return _positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, 'auto' or 'none', got {text!r}") from None


def _word_or_none(value):
    """A parser of a flag whose setting has two values: ``value``, or ``none`` (None)."""
    def parse(text):
        word = text.strip().lower()
        if word not in (value, "none"):
            raise argparse.ArgumentTypeError(f"expected {value!r} or 'none', got {text!r}")
        return None if word == "none" else word

    return parse


_output_disturbance = _word_or_none("persistent")
_shrinkage = _word_or_none("mean")
_observer = _word_or_none("scalar")


def _int_at_least(low, what):
    """An argparse type: an int >= ``low``, with a message naming what was expected."""
    from .checks import check_int

    def parse(text):
        try:
            return check_int(int(text), "value", low)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {what} integer, got {text!r}") from None

    return parse


_positive_int = _int_at_least(1, "positive")
_nonnegative_int = _int_at_least(0, "non-negative")


# -- helpers ---------------------------------------------------------------------------

def _refuse_by_name(path, kind):
    """Refuse, before opening it, a missing file of ``kind`` or a video given as data.

    Anything else (a folder, an unreadable file) is left to the reader, which says which.
    """
    if not os.path.exists(path):
        raise FileNotFoundError(f"no such {kind} file: {path}")
    if kind == "data" and os.path.splitext(path)[1].lower() in _MEDIA:
        raise ValueError(
            f"{path} is a video or image file; the command line reads .npz data. Convert it in Python "
            f"with sysid_deep.sources, e.g. sources.from_video({os.path.basename(path)!r}, u, Ts=...)"
            ".save('data.npz') with u the input of every frame (from_image_folder for images)"
        )


def _load_data(path):
    from .data import IdData

    _refuse_by_name(path, "data")
    return IdData.load(path)


def _load_records(paths):
    """One data file, or several merged as records of one system (their files named in a refusal)."""
    from .data import merge

    records = [_load_data(p) for p in paths]
    if len(records) == 1:
        return records[0]
    try:
        return merge(*records)
    except ValueError as exc:  # records[k] in the message is the k-th file
        raise ValueError(f"{exc} (records[k] is the k-th data file: "
                         f"{', '.join(f'[{k}] {p}' for k, p in enumerate(paths))})") from None


def _load_model(path):
    from .io import load

    _refuse_by_name(path, "model")
    return load(path)


def _pyplot(interactive=False):
    try:
        import matplotlib
    except ImportError:
        raise ImportError("plotting needs matplotlib: pip install sysid_deep[plot]") from None
    if not interactive:
        # files only: no display needed (and none on a server or in CI)
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _simulator(name):
    from . import experiments

    return {"pendulum": experiments.pendulum, "tile": experiments.moving_tile}[name]


def _write_video(frames, path, Ts):
    import numpy as np

    ext = os.path.splitext(path)[1].lower()
    try:
        import imageio.v3 as iio
    except ImportError:
        raise ImportError("writing a video needs imageio: pip install sysid_deep[video]") from None
    fps = float(np.clip(1.0 / Ts, 2.0, 50.0))
    # 51 x 51 frames are a thumbnail at 1:1; nearest-neighbour upscaling keeps the pixels crisp
    k = max(1, 256 // max(frames.shape[1:]))
    img = np.kron(np.clip(frames, 0.0, 1.0), np.ones((1, k, k)))
    img = np.round(255 * img).astype(np.uint8)
    if ext == ".gif":
        iio.imwrite(path, img, duration=1000.0 / fps, loop=0)
    else:
        # codecs want even sizes
        img = img[:, : img.shape[1] // 2 * 2, : img.shape[2] // 2 * 2]
        iio.imwrite(path, img, fps=fps)


def _check_video_path(path):
    ext = os.path.splitext(path)[1].lower()
    if ext == ".gif":
        need = ("imageio", "PIL")
        hint = "pip install sysid_deep[video]"
    elif ext in _VIDEO_FFMPEG:
        if importlib.util.find_spec("imageio") is None:
            raise ImportError("writing a video needs imageio: pip install sysid_deep[video]")
        if importlib.util.find_spec("imageio_ffmpeg") is None and importlib.util.find_spec("av") is None:
            raise ImportError(
                f"writing {ext} needs an FFMPEG backend: pip install imageio[ffmpeg] (or write a .gif)"
            )
        return
    else:
        raise ValueError(f"--video must end in .gif or one of {', '.join(_VIDEO_FFMPEG)}, got {path!r}")
    missing = [m for m in need if importlib.util.find_spec(m) is None]
    if missing:
        raise ImportError(f"writing a GIF needs {' and '.join(missing)}: {hint}")


def _table(fits, horizons, title, min_width=12):
    """Rows of a FIT table: ``fits`` is ``{name: values}``."""
    from .api import fit_table_rows

    return fit_table_rows(fits, horizons, title, min_width=min_width)


# -- commands --------------------------------------------------------------------------

def _cmd_reproduce(args):
    # looked up at call time (not imported at the top) so the CLI starts fast
    reproduction = importlib.import_module("sysid_deep.reproduction")
    kwargs = {"quick": args.quick, "out": args.out, "verbose": 0 if args.quiet else 1}
    if args.seeds is not None:
        kwargs["seeds"] = args.seeds
    if args.max_iter is not None:
        kwargs["max_iter"] = args.max_iter
    if args.jobs is not None:
        kwargs["n_jobs"] = args.jobs
    if args.restarts is not None:
        kwargs["n_restarts"] = args.restarts
    metrics = reproduction.run(args.experiment, **kwargs)

    from .paper import VARIANT_NOTES

    print("\n".join(_summary(metrics, VARIANT_NOTES)))
    folder = os.path.join(args.out, args.experiment)
    lines = [f"results written to {folder}{os.sep}"]
    if os.path.isdir(folder):
        lines += [f"  {name}" for name in sorted(os.listdir(folder))]
    print("\n".join(lines))
    return 0


def _summary(metrics, notes=None):
    """Lines of the summary of a ``reproduction.run`` result: the FIT table with the paper's
    curves, what each row is (``notes``: label -> text), and Table 1 beside the paper's."""
    fits = metrics.get("fit_percent") or {}
    if not fits:
        return ["(no FIT values in the result)"]
    horizons = list(metrics.get("horizons") or range(len(next(iter(fits.values()))["median"])))
    seeds = metrics.get("seeds")
    n_seeds = len(seeds) if isinstance(seeds, (list, tuple)) else seeds
    over = f", median over {n_seeds} seed{'s' if n_seeds != 1 else ''}" if n_seeds else ""
    paper = metrics.get("paper") or {}
    curves = paper.get("fit_percent_by_horizon_p0_to_p8") or {}
    rows = {}
    if curves and all(p < min(len(v) for v in curves.values()) for p in horizons):
        from .paper import PAPER_TO_METHOD

        rows = {f"{PAPER_TO_METHOD.get(k, k)} (paper)": [v[p] for p in horizons] for k, v in curves.items()}
    # one width for our rows and the paper's, so the columns line up
    width = max(12, *(len(n) for n in [*fits, *rows]))
    lines = [f"FIT_p (%) on test data{over}"] + _table({name: v["median"] for name, v in fits.items()}, horizons,
                                                        "method", width)
    if rows:
        lines += _table(rows, horizons, "method", width)[2:]
    if notes:
        lines.append("rows:")
        lines += [f"  {name}: {notes[name]}" for name in fits if name in notes]
        if curves:
            lines.append("  ... (paper): the numbers published in the paper (read off its figure), not run here")
    if n_seeds and n_seeds > 1:
        lines.append("min..max over seeds")
        for name, v in fits.items():
            lines.append(f"  {name}: " + ", ".join(
                f"p={p} {lo:.1f}..{hi:.1f}" for p, lo, hi in zip(horizons, v["min"], v["max"])))
    for stat in ("median", "rms"):
        errors = {name: v[stat]["median"] for name, v in (metrics.get("state_error") or {}).items()}
        if errors:
            lines += ["", f"state read back from the predicted frames: {stat} error ({metrics['state_unit']})"]
            lines += _table(errors, horizons, "method")
    lines += _table1(metrics.get("table1") or {}, paper.get("table1") or {}, over)
    run = metrics.get("run")
    if run:
        # the CPU time is the work; on a machine shared with other jobs the wall time is not
        load = (run.get("machine") or {}).get("load")
        load = "" if load is None else f", load average {load:.1f}"
        lines += ["", f"time: {run['wall_s'] / 60:.1f} min wall on {run['n_jobs']} worker(s), "
                      f"{run['cpu_s'] / 60:.1f} CPU-minutes of identification and scoring{load}"]
    return lines


def _table1(ours, published, over):
    """The paper's Table 1 (V_P, V_R: log MSE, lower is better) of our run beside the paper's."""
    if not ours:
        return []
    cols = [("V_P_train", "V_P train"), ("V_R_train", "V_R train"), ("V_P_test", "V_P test"), ("V_R_test", "V_R test")]
    width = max(14, *(len(n) for n in ours))
    head = "method".ljust(width) + "".join(f"{t:>11}" for _, t in cols) + f"{'paper V_P':>11}{'paper V_R':>11}"
    lines = ["", f"Table 1: costs V_P (one-step prediction) and V_R (reconstruction), log MSE{over}",
             head, "-" * len(head)]
    for name, row in ours.items():
        # the paper's joint and separate rows stand beside both of our versions of them
        ref = published.get(name.replace("_paper", ""), {})
        paper_cells = "".join(f"{ref[c]:11.2f}" if c in ref else " " * 11 for c in ("V_P", "V_R"))
        lines.append(name.ljust(width) + "".join(f"{row[k]['median']:11.2f}" for k, _ in cols) + paper_cells)
    if published:
        lines.append("the paper's are the costs of its training criteria: compare the train columns, and "
                     "joint_paper with its joint (the defaults give up V_R for long horizons: docs/reproduction.md)")
    return lines


def _cmd_simulate(args):
    if args.video:
        _check_video_path(args.video)
    kwargs = {}
    if args.frames is not None:
        kwargs["n_frames"] = args.frames
    # no seed given: a fresh one, so two records simulated without --seed differ (a
    # validation file that repeats the training file would validate nothing)
    seed = secrets.randbelow(1_000_000) if args.seed is None else args.seed
    data = _simulator(args.experiment)(seed=seed, **kwargs)
    path = data.save(args.output)
    print(f"wrote {path}: {data!r}, seed {seed}" + ("" if args.seed is not None else f" (--seed {seed} repeats it)"))
    if args.video:
        _write_video(data.frames, args.video, data.Ts)
        print(f"wrote {args.video}")
    return 0


#: identify's flags that are settings of the estimator: (flag, setting)
_SETTINGS = (("max_iter", "max_iter"), ("seed", "random_state"), ("latent_dim", "latent_dim"),
             ("restarts", "n_restarts"), ("pca_components", "pca_components"),
             ("output_disturbance", "output_disturbance"), ("shrinkage", "shrinkage"), ("observer", "observer"))


def _cmd_identify(args):
    from .api import identify
    from .checks import check_save_path
    from .registry import DEFAULT, accepts

    check_save_path(args.output, "the model ")  # before the training, which may take minutes
    given = vars(args)  # the method's settings are absent when not given (the method's default)
    orders = given.get("order", [])
    selecting = len(orders) > 1
    if selecting and not args.validation:
        raise ValueError(f"--order with {len(orders)} candidates ({_int_text(orders)}) chooses one by its FIT on "
                         "validation data: give --validation VAL.npz (an independent record)")
    for flag, value in (("jobs", args.jobs), ("select_horizon", args.select_horizon)):
        if value is not None and not selecting:
            raise ValueError(f"--{flag.replace('_', '-')} applies to an order selection: give --order a range "
                             "such as 1:4")
    for flag, name in (("order", "order"), *_SETTINGS):
        if flag in given and not accepts(args.method, name):
            raise ValueError(f"--{flag.replace('_', '-')} does not apply to --method {args.method}")
    data = _load_records(args.data)
    val = _load_data(args.validation) if args.validation else None
    options = {name: given[flag] for flag, name in _SETTINGS if flag in given}
    if accepts(args.method, "verbose"):
        options["verbose"] = 0 if args.quiet else 1
    facts = []
    if selecting:
        from .selection import select_order

        # every candidate trains as the single identify below would, VAL for early
        # stopping and the choice among restarts; VAL also scores them
        if not args.quiet:  # the table comes when every candidate is done, minutes later for a long record
            print(f"fitting {len(orders)} {args.method} models (orders {_int_text(orders)}) on {', '.join(args.data)} "
                  f"and scoring them on {args.validation} (FIT_{args.select_horizon or 1}); then the chosen "
                  "order is fitted again", flush=True)
        sel = select_order(data, val, args.method, orders, horizon=args.select_horizon or 1, n_jobs=args.jobs,
                           fit_validation_data=val, **options)
        print(sel)
        model = sel.model
        facts.append(f"order {sel.best_order} chosen by validation FIT_{sel.horizon}")
    else:
        model = identify(data, args.method, orders[0] if orders else DEFAULT, validation_data=val, **options)
    path = model.save(args.output)
    if hasattr(model, "V_P_"):
        facts.append(f"training V_P {model.V_P_:.3f}, V_R {model.V_R_:.3f}")
    if hasattr(model, "order_") and not selecting:
        facts.append(f"order {model.order_}")
    if val is not None:
        facts.append(f"validation FIT_1 {model.score(val, 1):.2f}%")
    print(f"{args.method} model saved to {path}" + (f" ({'; '.join(facts)})" if facts else ""))
    return 0


def _int_text(values):
    """``[1, 2, 3, 4]`` as ``1:4``, other lists as ``1,2,5``."""
    if len(values) > 2 and values == list(range(values[0], values[-1] + 1)):
        return f"{values[0]}:{values[-1]}"
    return ",".join(map(str, values))


def _label(model):
    from .api import model_label

    return model_label(model)


def _data_and_models(command, paths, n_models):
    """The data file and the model files among ``paths``, in whatever order they were given.

    Each file is read once (:func:`~sysid_deep.data.read_npz`) and says what it is
    (:func:`~sysid_deep.data.npz_kind`), so ``compare`` and ``show`` take the data file
    and the model files in either order; the data and models are built from those
    arrays. ``n_models`` is the number of models the command takes (None: one or more).
    Returns the data, the models, and the paths of both.
    """
    from .data import IdData, npz_kind, read_npz
    from .exceptions import ModelFormatError
    from .io import from_npz

    read_ = {}
    for p in paths:
        try:
            read_[p] = read_npz(p, "data or model", ModelFormatError)
        except _USER_ERRORS as exc:  # missing or not an archive: given the role still open below
            read_[p] = exc
    # a file that reads but does not load keeps the kind its arrays say
    kinds = [npz_kind(read_[p]) if isinstance(read_[p], dict) else None for p in paths]
    for i, kind in enumerate(kinds):
        if kind is None:
            kinds[i] = "model" if "data" in kinds else "data"
    data = [p for p, k in zip(paths, kinds) if k == "data"]
    models = [p for p, k in zip(paths, kinds) if k == "model"]
    wanted = "one data file and one model file" if n_models == 1 else "one data file and one or more model files"
    usage = f"sysid-deep {command} DATA.npz MODEL.npz{' [MODEL.npz ...]' if n_models is None else ''}"
    problems = [f"{' and '.join(ps)} are {kind} files" for kind, ps, most in
                (("data", data, 1), ("model", models, n_models)) if most is not None and len(ps) > most]
    problems += [f"none is a {kind} file" for kind, ps in (("data", data), ("model", models)) if not ps]
    if problems:
        raise ValueError(f"{command} takes {wanted} ({usage}): {'; '.join(problems)}")

    def built(path, kind):
        arrays = read_[path]
        if isinstance(arrays, Exception):  # its role names a missing file; else the reader's error says why
            _refuse_by_name(path, kind)
            raise arrays
        return IdData.from_npz(arrays, path) if kind == "data" else from_npz(arrays, path)

    return built(data[0], "data"), [built(p, "model") for p in models], data[0], models


def _cmd_compare(args):
    from .api import compare, model_labels

    data, models, data_path, model_paths = _data_and_models("compare", [args.data, *args.models], None)
    if args.names is not None:
        names = [s.strip() for s in args.names.split(",")]
        if len(names) != len(models):
            raise ValueError(f"--names must give one label per model file ({len(models)}), got {len(names)}: "
                             f"{args.names!r}")
    else:
        # two models of one method are told apart by their files' names
        names = model_labels(models, [os.path.splitext(os.path.basename(p))[0] for p in model_paths])
    res = compare(data, *models, horizons=args.horizons, names=names)
    print(res)
    if args.json:
        import json

        with open(args.json, "w") as fh:
            json.dump(res.to_dict(), fh, indent=1, allow_nan=False)
        print(f"wrote {args.json}")
    if args.plot:
        from . import plot

        plt = _pyplot()
        fig = plot.fit_vs_horizon(res, published=args.published,
                                  title=f"FIT_p on {os.path.basename(data_path)}")
        fig.savefig(args.plot, dpi=120)
        plt.close(fig)
        print(f"wrote {args.plot}")
    return 0


def _cmd_show(args):
    from . import plot
    from .registry import is_deep

    files = [args.data] + ([args.model] if args.model is not None else [])
    data, (model,), data_path, (model_path,) = _data_and_models("show", files, 1)
    plt = _pyplot(interactive=args.output is None)
    if args.output is None and plt.get_backend().lower() in _FILE_BACKENDS:
        raise ValueError(f"no display to show the figure on (matplotlib backend {plt.get_backend()!r}); "
                         "write it to a file with -o out.png")
    name = _label(model)
    if data.is_image:
        H, W = data.frame_shape
        deep = is_deep(model) and model.latent_dim == 2
        width = 10.0
        # two rows of nine frames plus the margins frames() leaves for titles
        strip_h = 0.7 + 2 * (width - 0.45) / 9 * H / W
        if deep:
            fig = plt.figure(figsize=(width, strip_h + 5.6))
            top, bottom = fig.subfigures(2, 1, height_ratios=[strip_h, 5.6])
        else:
            fig = top = plt.figure(figsize=(width, strip_h))
        plot.frames(data, {name: model}, args.t, fig=top)
        if deep:
            ax = bottom.subplots()
            plot.latent(model, data, ax=ax, labels=(os.path.basename(data_path), None),
                        title=f"feature space of {os.path.basename(model_path)}")
    else:
        fig = plot.compare(data, model, horizon=1)
    if args.output is None:
        plt.show()
    else:
        fig.savefig(args.output, dpi=110)
        plt.close(fig)
        print(f"wrote {args.output}")
    return 0


# -- the parser ------------------------------------------------------------------------

def _epilog():
    """The worked example of the module docstring, as the ``--help`` epilog."""
    lines = [line.strip()[2:] for line in __doc__.splitlines() if line.strip().startswith("$ ")]
    return ("example: training, validation and test records, three models, one comparison\n  "
            + "\n  ".join(lines)
            + "\n\n--order 1:10 chooses the order by validation FIT (select_order); compare and show take "
              "DATA.npz first, then the models (either order works)"
            + "\n\nyour own video or images: read them with sysid_deep.sources (from_video, "
              "from_image_folder) and save the IdData"
            + "\n\ncontrol from pixels, and the closed-loop record identified again beside the training record:\n  "
              "sysid-deep control pendulum --quick --record loop.npz\n  "
              "sysid-deep identify train.npz loop.npz --validation val.npz -o again.npz")


def _default_frames():
    from . import experiments

    return {name: inspect.signature(getattr(experiments, sim)).parameters["n_frames"].default
            for name, sim in (("pendulum", "pendulum"), ("tile", "moving_tile"))}


def _build_parser():
    from . import __version__

    parser = _Parser(
        prog=PROG,
        description="System identification from image pixels (Wahlström, Schön and Deisenroth): "
                    "deep dynamical models beside N4SID and the naive predictor.",
        epilog=_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    experiment_help = "the paper's Exp. 1 (pendulum: a rotating arm, one torque input) or Exp. 2 (tile: two inputs)"

    p = sub.add_parser("reproduce", help="run one of the paper's experiments end to end",
                       description="Simulate, identify every method for several seeds, score on test data, "
                                   "and write metrics.json and figures to OUT/EXPERIMENT/.")
    p.add_argument("experiment", choices=["pendulum", "tile"], help=experiment_help)
    p.add_argument("--quick", action="store_true",
                   help="a smoke run in seconds (80 frames, 60 iterations, 1 seed): the pipeline, not the numbers")
    p.add_argument("--seeds", type=_positive_int, metavar="N", help="number of seeds (default: 5, 1 with --quick)")
    p.add_argument("--restarts", type=_positive_int, metavar="N",
                   help="trainings per deep model and seed, the best on validation data kept "
                        "(default: 2 for the pendulum, 4 for the tile, 1 with --quick)")
    p.add_argument("--max-iter", type=_nonnegative_int, metavar="N",
                   help="training iterations per stage (default: 3000, 60 with --quick)")
    p.add_argument("--jobs", type=_positive_int, metavar="N",
                   help="worker processes, one identification each at a time (default: one per core; "
                        "results do not depend on it)")
    p.add_argument("--out", default="results", metavar="DIR", help="output folder (default: results)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_reproduce)

    frames = _default_frames()
    p = sub.add_parser("simulate", help="simulate an experiment's frames and inputs to a .npz file",
                       description="Simulate the pendulum or the moving tile and save the IdData (.npz).")
    p.add_argument("experiment", choices=["pendulum", "tile"], help=experiment_help)
    p.add_argument("-o", "--output", required=True, metavar="DATA.npz", help="the data file to write")
    p.add_argument("--frames", type=_positive_int, metavar="N",
                   help="number of frames (default: the paper's, " + ", ".join(f"{v} for {k}" for k, v in frames.items()) + ")")
    p.add_argument("--seed", type=_nonnegative_int, metavar="S",
                   help="random seed of the input signal (default: a fresh one, printed); give training, "
                        "validation and test records different seeds, e.g. 0, 1000, 2000")
    p.add_argument("--video", metavar="OUT.gif|OUT.mp4", help="also write the frames as a video (needs imageio)")
    p.set_defaults(func=_cmd_simulate)

    from .registry import METHODS

    p = sub.add_parser("identify", help="identify a model from data and save it",
                       description="Identify a model (sysid_deep.identify) and save it as .npz.")
    p.add_argument("data", metavar="DATA.npz", nargs="+",
                   help="training data (from simulate or IdData.save); several files are records of one "
                        "system, trained on without joining them (sysid_deep.merge), e.g. a record and a "
                        "closed-loop record (control pendulum --record)")
    p.add_argument("--method", default="joint", choices=sorted(METHODS),
                   help="joint or separate: the paper's deep model, trained jointly or in two stages; "
                        "n4sid: linear subspace identification; naive: the previous frame (default: joint)")
    p.add_argument("--order", type=_orders, default=argparse.SUPPRESS, metavar="N|LIST",
                   help="NARX order (deep models, default 2) or state dimension (n4sid, default: from the "
                        "singular values); several, e.g. 1:4 or 1,2,5 (as --horizons), choose one by "
                        "validation FIT (select_order: each candidate trained on DATA with VAL for early "
                        "stopping and the choice among restarts, as one identify; the smallest order within "
                        "0.1 points of the best kept and retrained), which needs --validation")
    p.add_argument("-o", "--output", required=True, metavar="MODEL.npz", help="the model file to write")
    p.add_argument("--validation", metavar="VAL.npz",
                   help="validation data: an independent record for early stopping and the choice among "
                        "restarts (without it a deep model trains until its training cost levels off, or "
                        "--max-iter, and keeps the restart best on the training cost)")
    p.add_argument("--max-iter", type=_nonnegative_int, default=argparse.SUPPRESS, metavar="N",
                   help="training iterations per stage (deep models, default 3000)")
    p.add_argument("--seed", type=_nonnegative_int, default=argparse.SUPPRESS, metavar="S",
                   help="random_state of the deep models (default: none, so two runs differ; give one to repeat a run)")
    p.add_argument("--restarts", type=_positive_int, default=argparse.SUPPRESS, metavar="N",
                   help="trainings from different initialisations, the best on validation data kept "
                        "(deep models, default 1; single trainings differ, the reproduction keeps the best of 2)")
    p.add_argument("--latent-dim", type=_positive_int, default=argparse.SUPPRESS, metavar="M", help="feature dimension (deep models, default 2)")
    p.add_argument("--pca-components", type=_pca_components, default=argparse.SUPPRESS, metavar="N|auto|none",
                   help="principal components the frames are reduced to before the model (deep models: "
                        "default 50, auto chooses from the frames' motion; n4sid: default 10); none keeps "
                        "every pixel")
    p.add_argument("--output-disturbance", type=_output_disturbance, default=argparse.SUPPRESS,
                   metavar="persistent|none",
                   help="the output disturbance model (deep models and n4sid, default persistent): the "
                        "p-step prediction adds c_p times the residual of the frame measured at t - p; none "
                        "gives the model's own predictions, as the paper's")
    p.add_argument("--shrinkage", type=_shrinkage, default=argparse.SUPPRESS, metavar="mean|none",
                   help="mean: each p-step prediction moved part of the way to the mean training frame, by "
                        "least-squares weights in [0, 1] (every method; default none)")
    p.add_argument("--observer", type=_observer, default=argparse.SUPPRESS, metavar="scalar|none",
                   help="deep models: start the p-step predictions from features filtered along the record "
                        "(a predictor-corrector with the NARX, a scalar gain fitted on the training record) "
                        "instead of the encoded last frames; for noisy frames (default none)")
    p.add_argument("--select-horizon", type=_positive_int, metavar="P",
                   help="with several --order values: the horizon p of the validation FIT_p that chooses (default 1)")
    p.add_argument("--jobs", type=_positive_int, metavar="N",
                   help="with several --order values: candidates trained at once, in worker processes (default 1)")
    p.add_argument("-q", "--quiet", action="store_true", help="no training progress")
    p.set_defaults(func=_cmd_identify)

    either = " The data and model files may come in either order: each file says what it is."
    # the files' usage as the command takes them (argparse would show the models optional)
    p = sub.add_parser("compare", help="FIT_p of models on data (MATLAB's compare)",
                       usage="%(prog)s [-h] [options] DATA.npz MODEL.npz [MODEL.npz ...]",
                       description="Print the paper's FIT_p of every model at every horizon, scored on the "
                                   "same time steps; optionally plot it." + either)
    p.add_argument("data", metavar="DATA.npz", help="data to score on (a test record, not used in training)")
    # one file or more: a lone file is then named for what it is (a model given without
    # the data said only "the following arguments are required: MODEL.npz"); show's too
    p.add_argument("models", nargs="*", metavar="MODEL.npz", help="model files from identify")
    p.add_argument("--horizons", type=parse_horizons, default=list(range(9)),
                   help="e.g. 0-8 (default), MATLAB's 0:8, or 1,2,5")
    p.add_argument("--names", help="comma-separated labels of the models, one per model file (default: their methods; "
                   "two of one method are told apart by their file names)")
    p.add_argument("--plot", metavar="FIT.png", help="write the FIT-against-horizon figure")
    p.add_argument("--published", choices=["pendulum", "tile"], help="add the paper's curves to the plot")
    p.add_argument("--json", metavar="FIT.json", help="write the numbers as JSON")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("show", help="predicted frames (and the feature space) of a model",
                       usage="%(prog)s [-h] [-o OUT.png] [--t T] DATA.npz MODEL.npz",
                       description="Draw the true and predicted frames t..t+8 and, for a deep model with "
                                   "2 features, its decoded feature space; signal data get MATLAB's compare "
                                   "plot." + either)
    p.add_argument("data", metavar="DATA.npz", help="the data whose frames are predicted")
    p.add_argument("model", nargs="?", metavar="MODEL.npz", help="a model file from identify")
    p.add_argument("-o", "--output", metavar="OUT.png", help="write to a file (default: open a window)")
    p.add_argument("--t", type=_nonnegative_int, default=10, metavar="T",
                   help="the last frame the predictions may use: column p shows frame T+p and its p-step "
                        "prediction from the frames up to T (default 10)")
    p.set_defaults(func=_cmd_show)
    _add_control_parser(sub)
    return parser


def main(argv=None):
    """Run the ``sysid-deep`` command line.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0 on success, 2 on an error in the input (reported in one line
        on stderr), 130 when interrupted.
    """
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error already reported
        return exc.code if isinstance(exc.code, int) else EXIT_ERROR
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            return args.func(args)
        except _USER_ERRORS as exc:
            _print_error(str(exc) or type(exc).__name__)
            return EXIT_ERROR
        except KeyboardInterrupt:
            print(f"{PROG}: interrupted", file=sys.stderr)
            return 130


# -- control from pixels (issue 11) ----------------------------------------------------

def _add_control_parser(sub):
    p = sub.add_parser("control", help="control a plant from pixels with MPC on a learnt model",
                       description="pendulum: identify the paper's pendulum from frames, servo it to target "
                                   "images with MPC (oracle, N4SID and LQR beside); gym: learn to swing up "
                                   "Gymnasium's Pendulum-v1 from frames (needs the gym extra). Writes "
                                   "OUT/control_TASK.json and a figure.")
    p.add_argument("task", choices=["pendulum", "gym"],
                   help="pendulum: servo the paper's pendulum to target images; gym: swing up Pendulum-v1")
    p.add_argument("--quick", action="store_true", help="a small smoke run")
    p.add_argument("--pairs", type=_positive_int, metavar="N", help="servo start/target pairs (default 20)")
    p.add_argument("--servo-rounds", type=_nonnegative_int, metavar="R",
                   help="pendulum: rounds of re-identification on the servo's own closed-loop records before "
                        "the measurement (default 2; 0 with --quick)")
    p.add_argument("--servo-targets", choices=["spread", "random", "error"], default="spread",
                   help="pendulum: where the re-identification rounds' episodes end: evenly spaced round the "
                        "circle (spread, the default), uniform at random, or where the model predicts worst (error)")
    p.add_argument("--seed", type=_nonnegative_int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--out", default="results", metavar="DIR", help="output folder (default: results)")
    p.add_argument("--record", metavar="REC.npz",
                   help="pendulum: also write the figure's closed-loop record (frames and torques, an IdData), "
                        "to identify on beside other records: identify train.npz REC.npz")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_control)


def _cmd_control(args):
    import json

    import numpy as np

    if args.record:
        if args.task != "pendulum":
            raise ValueError("--record writes the closed-loop record of control pendulum (the servo), "
                             f"not of control {args.task}")
        from .checks import check_save_path

        check_save_path(args.record, "the closed-loop record ")  # before minutes of training
    tasks = importlib.import_module("sysid_deep.control_tasks")
    os.makedirs(args.out, exist_ok=True)
    verbose = 0 if args.quiet else 1
    if args.task == "pendulum":
        result, figure = _control_pendulum(tasks, args, verbose)
    else:
        settings = (dict(horizon=15, n_episodes=2, episode_steps=40, excitation_steps=150, validation_steps=60,
                         identify_options={"max_iter": 60}) if args.quick else {})
        result = tasks.gym_swing_up(args.seed, verbose=verbose, **settings)
        figure = importlib.import_module("sysid_deep.plot").learning_curve(result["episodes"],
                                                                           result["oracle_goal_fraction"])
        for i, e in enumerate(result["episodes"]):
            print(f"episode {i + 1}: {e['frames']} frames, FIT_1 {e['fit'][0]:.1f}, cost {e['cost']:.1f}, "
                  f"time in goal {100 * e['goal_fraction']:.0f}% (oracle {100 * result['oracle_goal_fraction']:.0f}%)")
    path = os.path.join(args.out, f"control_{args.task}.json")
    with open(path, "w") as fh:
        json.dump(result, fh, indent=1, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else float(o))
    png = os.path.join(args.out, f"control_{args.task}.png")
    figure.savefig(png, dpi=110)
    print(f"results written to {path} and {png}")
    return 0


def _control_pendulum(tasks, args, verbose):
    import numpy as np

    from sysid_deep.closedloop import closed_loop
    from sysid_deep.experiments import render_pendulum
    from sysid_deep.mpc import MPC
    from sysid_deep.plants import PendulumPlant

    opts = {"n_frames": 300, "max_iter": 100, "narx_hidden": (8,)} if args.quick else {}
    pairs = args.pairs or (3 if args.quick else 20)
    rounds = args.servo_rounds if args.servo_rounds is not None else (0 if args.quick else 2)
    # with rounds, N4SID is fitted on the data of the last round
    deep, lin, train = tasks.identify_servo_model(seed=args.seed, verbose=verbose, n4sid=not rounds, **opts)
    if rounds:
        deep, train, _ = tasks.servo_learning(deep, train, rounds=rounds, pairs=2 if args.quick else 10,
                                              seed=args.seed, verbose=verbose, targets=args.servo_targets,
                                              **{k: v for k, v in opts.items() if k != "n_frames"})
        lin = importlib.import_module("sysid_deep.api").identify(train, method="n4sid")
    result = tasks.pendulum_servo(deep, lin, data=train, n_pairs=pairs, n_steps=40 if args.quick else 60,
                                  seed=args.seed, verbose=verbose)
    for k, v in result["success"].items():
        print(f"{k}: {v} of {pairs} pairs within 5 deg and 1.5x the oracle's settling time")
    if args.quick:
        # a student reading "0 of 3" should not take it for the servo's measurement
        print("--quick: models trained for seconds (300 frames, 100 iterations), so the counts say nothing of the "
              "method; docs/control.md has the measured ones (without --quick: 2000 frames, 2 rounds of "
              "re-identification, 20 pairs)")
    t = result["solve_ms"]
    print(f"MPC solve per step: median {t['deep_median']:.1f} ms, worst {t['deep_max']:.1f} ms "
          f"(oracle {t['oracle_median']:.1f} ms; ratio {t['ratio_median']:.2f}); sample time {t['sample_ms']:.0f} ms")
    case = result["cases"][0]
    th0, tgt = np.deg2rad(case["start_deg"]), np.deg2rad(case["target_deg"])
    target = render_pendulum([tgt])[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        rec, info = closed_loop(PendulumPlant(max_torque=2.0), MPC(deep, target, 15, bounds=(-2, 2), data=train,
                                                                  disturbance_gain=0.5),
                                40 if args.quick else 60, options={"state": [th0, 0.0]}, return_info=True)
    fig = importlib.import_module("sysid_deep.plot").closed_loop(rec, target, angles=info["state"][:, 0],
                                                                 target_angle=tgt)
    if args.record:
        print(f"wrote the closed-loop record {rec!r} to {rec.save(args.record)}")
    return result, fig


if __name__ == "__main__":
    sys.exit(main())
