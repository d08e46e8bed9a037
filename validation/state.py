"""Is the state a predicted frame shows the true one? Measurements of issue 16.

FIT_p rewards a dim blur near the likely place. This script reads the state back from
every predicted frame (:mod:`sysid_deep.readout`: the pendulum's angle, the tile's
centre) and reports, per horizon, the RMS and median error against the simulator's
true state, the predicted frames' peak intensity relative to the true frames', FIT_p,
and for the deep models the R^2 on the test record of a quadratic map from the features
to the true state (``(cos, sin)`` of the angle for the pendulum), fitted on the
training record.

Protocol: for every seed ``s`` the training record is seed ``s``, validation
``s + 1000``, test ``s + 2000`` (every number); each deep model is
``identify(train, order=2, validation_data=val, random_state=s, **variant)``, the
library's defaults unless the variant says otherwise.

1. ``--floor``: the PCA reconstruction of each seed's test frames with ``k``
   components, no training, the basis fitted on the seed's training frames as the
   models' is (the copies' with ``--symmetry``; ``--variants`` with no name: the floor
   alone). A decoder's frames lie in the affine span of its last layer's ``w``
   columns (the output layer is linear, and so is the PCA), so the PCA reconstruction
   with ``k = min(w, pca_components)`` bounds what any decoder of that width can
   draw in the squared-error sense: its peak intensity and state error are the floor
   of the decoder's.
2. The models of ``--variants`` (names of :data:`VARIANTS`), N4SID and naive.
3. ``--narx`` (pendulum): is the angle error at long horizons the NARX's or the
   features'? A NARX of the paper's size (6-4-2) and a larger one (16-16), each fitted
   on the 1..8-step feature errors (``tradeoff.fit_narx``) of (a) the exact features
   ``0.8 (cos theta, sin theta)`` of the true angle and (b) the features of each
   variant's seed-0 model, its decoder and readout kept: the angle errors on the test
   record.

Usage::

    python validation/state.py --experiments pendulum tile --seeds 5 \\
        --variants joint refine wide --out docs/figures/state.json

Seeds can run side by side (``--seed-list 0 1 2`` in one process, ``--seed-list 3 4``
in another) and be merged: ``--merge a.json b.json --out both.json``.

Every number printed is written to ``--out`` (JSON). One seed of both experiments
with the default variants takes about 15 minutes on one idle core (the wide tile
decoder is most of it).
"""

import argparse
import json
import os
import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

import sysid_deep as sd
from sysid_deep import experiments
from sysid_deep.paper import EXPERIMENTS
from sysid_deep.preprocessing import PixelPCA
from sysid_deep.reproduction import _settings as reproduction_settings
from sysid_deep.readout import feature_r2, pendulum_readout, tile_readout, wrap_angle
from tradeoff import fit_narx  # validation/ is on the path of a script run from anywhere

#: experiment -> (simulator, readout factory)
SYSTEMS = {"pendulum": (experiments.pendulum, pendulum_readout), "tile": (experiments.moving_tile, tile_readout)}

#: variant name -> identify options beyond the defaults (per experiment where they differ)
#: the NARX given the ring's structure: linear plus u x z terms, L and B started by least squares
LBL = {"narx_linear": True, "narx_bilinear": True, "narx_init": "linear-first"}

VARIANTS = {
    "joint": {},
    "refine": {"refine_decoder": True},
    # a last hidden layer of 100 instead of 25 and 100 PCA components: the frames the
    # decoder can draw span 100 dimensions instead of 25 (see --floor)
    "wide": {"hidden": (100, 25, 8), "pca_components": 100},
    "wide_refine": {"hidden": (100, 25, 8), "pca_components": 100, "refine_decoder": True},
    "wide50": {"hidden": (50, 25, 8)},
    "pca100": {"pca_components": 100},
    "pca200": {"pca_components": 200},
    "narx_linear": {"narx_linear": True},
    "narx16": {"narx_hidden": (16, 16)},
    "narx16_refine": {"narx_hidden": (16, 16), "refine_decoder": True},
    "restarts4": {"n_restarts": 4},
    # issue 16, session 4: the candidates measured against the targets (docs/state.md)
    "h6": {"loss_horizon": 6},
    "h8": {"loss_horizon": 8},
    "latent3": {"latent_dim": 3},
    "order3": {"order": 3},
    "budget": {"plateau_tol": None},
    "order3_budget": {"order": 3, "plateau_tol": None},
    # session 5: the NARX refitted alone on the 8-step V_P after training
    "rnarx8": {"refine_narx": 8},
    "rnarx8_order3": {"refine_narx": 8, "order": 3},
    "rnarx8_refine": {"refine_narx": 8, "refine_decoder": True},
    # session 6: the NARX given the pendulum's structure on the ring (linear plus u x z terms)
    "bilinear": {"narx_bilinear": True},
    "linear_bilinear": {"narx_linear": True, "narx_bilinear": True},
    "linear_bilinear_rnarx8": {"narx_linear": True, "narx_bilinear": True, "refine_narx": 8},
    "linear_bilinear_budget": {"narx_linear": True, "narx_bilinear": True, "plateau_tol": None},
    "linear_bilinear_order3": {"narx_linear": True, "narx_bilinear": True, "order": 3},
    # L and B started from their least-squares fit on the pre-trained features
    "linear_bilinear_lsinit": LBL,
    # session 9: the manifold-learning pre-training (Isomap over the frames' overlap graph)
    "isomap": {"pretraining": "isomap"},
    "isomap_budget": {"pretraining": "isomap", "plateau_tol": None},
    "isomap_linear": {"pretraining": "isomap", "narx_linear": True},
    "isomap_wide_refine": {"pretraining": "isomap", "hidden": (100, 25, 8), "pca_components": 100,
                           "refine_decoder": True},
    "isomap_linear_wide_refine": {"pretraining": "isomap", "narx_linear": True, "hidden": (100, 25, 8),
                                  "pca_components": 100, "refine_decoder": True},
    # the recipe with the reproduction's tile restarts (4, chosen on the validation record)
    "isomap_linear_wide_refine_restarts4": {"pretraining": "isomap", "narx_linear": True, "hidden": (100, 25, 8),
                                            "pca_components": 100, "refine_decoder": True, "n_restarts": 4},
    "isomap_linear_wide200_refine": {"pretraining": "isomap", "narx_linear": True, "hidden": (200, 25, 8),
                                     "pca_components": 200, "refine_decoder": True},
    # session 6: capacity, horizon and restarts on top of it ("lbl": linear + bilinear, linear-first)
    **{f"lbl{suffix}": {**LBL, **extra} for suffix, extra in {
        "_n8": {"narx_hidden": (8,)},
        "_n16": {"narx_hidden": (16,)},
        "_n16x16": {"narx_hidden": (16, 16)},
        "_rnarx8": {"refine_narx": 8},
        "_n16_rnarx8": {"narx_hidden": (16,), "refine_narx": 8},
        "_h8": {"loss_horizon": 8},
        "_n16_h8": {"narx_hidden": (16,), "loss_horizon": 8},
        "_restarts4": {"n_restarts": 4},
        # restarts compared on the refit's validation V_F (8 steps, feature space)
        "_rnarx8_restarts4": {"refine_narx": 8, "n_restarts": 4},
        "_order3": {"order": 3},
        "_h8_rnarx8": {"loss_horizon": 8, "refine_narx": 8},
    }.items()},
}

HORIZONS = list(range(9))


#: number of symmetric copies -> their indices in ``experiments.SYMMETRIES``: all 8; the 4
#: of the mirrors' group (the record, its two mirrors and its half turn); the record and its half turn
COPIES = {8: tuple(range(8)), 4: (0, 2, 4, 6), 2: (0, 2)}


def training_set(experiment, seed, train_frames=None, symmetry=False):
    """The training data of a seed and its true state, as the models of :func:`one_seed` see them.

    ``train_frames``: the record's length (None: the experiment's own). ``symmetry``:
    False, or the record's copies under the symmetries of the square
    (``experiments.symmetric_copies``): True or 8 for all 8, 4 or 2 for those of
    :data:`COPIES`, the records of one multi-experiment set, their states end to end.
    """
    simulate, _ = SYSTEMS[experiment]
    if symmetry and (8 if symmetry is True else symmetry) not in COPIES:
        raise ValueError(f"symmetry must be False, True or one of {sorted(COPIES)} copies, got {symmetry!r}")
    length = {} if train_frames is None else {"n_frames": train_frames}
    train, state = simulate(seed=seed, return_state=True, **length)
    if symmetry:
        keep = COPIES[8 if symmetry is True else symmetry]
        copies, states = experiments.symmetric_copies(train, experiment, state)
        train = sd.MultiExperiment([copies.experiments[i] for i in keep])
        state = np.concatenate([states[i] for i in keep])
    return train, state


def _one_record(data):
    """The frames of ``data`` as one record (the copies end to end), for what works frame by frame."""
    return data.joined() if isinstance(data, sd.MultiExperiment) else data


def pca_floor(experiment, seed=0, components=(12, 25, 50, 100, 200), train_frames=None, symmetry=False):
    """FIT_0, peak ratio and state error of the PCA reconstruction of a seed's test record.

    The basis is fitted on every frame of :func:`training_set` (the copies too under
    ``symmetry``), as a model's ``pca_`` is: it is the floor of the models of that seed.
    """
    simulate, make = SYSTEMS[experiment]
    reader = make()
    train, _ = training_set(experiment, seed, train_frames, symmetry)
    frames = _one_record(train)
    test, state = simulate(seed=seed + experiments.TEST_SEED_OFFSET, return_state=True)
    out = {}
    for k in components:
        pca = PixelPCA(k).fit(frames.Y)
        R = pca.inverse_transform(pca.transform(test.Y)).reshape(test.frames.shape)
        e = reader.error(reader(R), reader.from_state(state))
        out[str(k)] = {"fit_0": sd.fit_percent(test.frames, R),
                       "peak_ratio": float(R.max(axis=(1, 2)).mean() / test.frames.max(axis=(1, 2)).mean()),
                       "rms": float(np.sqrt(np.mean(e**2))), "median": float(np.median(e))}
    return out


def settings(experiment, scale):
    """The options every variant starts from: the issue's protocol or the reproduction's.

    ``"issue"``: the library's defaults with ``order=2``, one restart (the issue's
    measurement). ``"reproduction"``: the reproduction's networks of the experiment
    (``sysid_deep.paper.EXPERIMENTS``) and its training (3000 iterations, patience 500,
    no plateau rule, 2 restarts on the pendulum and 4 on the tile), so that the
    ``joint`` variant is the reproduction's ``joint`` model bit for bit.
    """
    if scale == "issue":
        return {"order": 2}
    return {**EXPERIMENTS[experiment]["model"], **reproduction_settings(experiment, False, None, None)[2]}


def to_naive(test, model, reader, t0, horizons=range(1, 9)):
    """Median and RMS distance (readout units) between a model's read-back state and naive's, per horizon.

    Naive's ``p``-step prediction is the frame ``t - p`` itself: a small distance says the
    model's prediction shows, wherever it is, what the frame ``p`` steps back shows.
    """
    out = {"median": [], "rms": []}
    for p in horizons:
        P = np.asarray(model.predict(test, p))[t0:]
        d = reader.error(reader(P), reader(test.frames[t0 - p:test.N - p]))
        out["median"].append(float(np.median(d)))
        out["rms"].append(float(np.sqrt(np.mean(d**2))))
    return out


def one_seed(experiment, seed, variants, max_iter=None, train_frames=None, symmetry=False, scale="issue",
             plain=False, observer=False, verbose=0):
    """Fit every variant, N4SID and naive on one seed; their scores on its test record.

    ``train_frames``: the length of the training record (None: the experiment's own);
    the validation and test records keep theirs. ``symmetry``: train on the record's
    copies under the symmetries of the square (:func:`training_set`: 8, 4 or 2 of them),
    as records (no window spans two). ``scale``: the options of :func:`settings`.
    ``plain``: each variant is also scored without its output disturbance correction
    (``model.without_disturbance()``, as ``<variant>_plain``), and every variant's
    read-back state is compared with naive's (:func:`to_naive`). ``observer``: each
    variant is also scored with the latent state observer (``model.with_observer(train)``,
    as ``<variant>_observer``: the fit with ``observer="scalar"``, bit for bit).
    ``verbose``: the training's progress lines (``identify(..., verbose=verbose)``).
    """
    simulate, make = SYSTEMS[experiment]
    reader = make()
    train, train_state = training_set(experiment, seed, train_frames, symmetry)
    val = simulate(seed=seed + experiments.VALIDATION_SEED_OFFSET)
    test, state = simulate(seed=seed + experiments.TEST_SEED_OFFSET, return_state=True)
    models, times = {}, {}
    for name in variants:
        t0 = time.perf_counter()
        budget = {} if max_iter is None else {"max_iter": max_iter}
        models[name] = sd.identify(train, validation_data=val, random_state=seed, verbose=verbose,
                                   **(settings(experiment, scale) | VARIANTS[name] | budget))
        times[name] = time.perf_counter() - t0
        if plain:
            models[f"{name}_plain"] = models[name].without_disturbance()
        if observer:
            t0 = time.perf_counter()
            models[f"{name}_observer"] = models[name].with_observer(train)
            times[f"{name}_observer"] = time.perf_counter() - t0
    models["n4sid"], models["naive"] = sd.identify(train, "n4sid"), sd.identify(train, "naive")
    cmp = sd.compare(test, *models.values(), horizons=HORIZONS, names=list(models), state=state, readout=reader)
    res = cmp.to_dict()
    row = {"seed": seed, "wall_time_s": times}
    target = reader.structure_target(state)
    for name, m in models.items():
        row[name] = {"fit_percent": res["fit_percent"][name], "rms": res["state_error"][name]["rms"],
                     "median": res["state_error"][name]["median"], "peak_ratio": res["peak_ratio"][name]}
        if plain and name not in ("n4sid", "naive"):
            row[name]["to_naive"] = to_naive(test, m, reader, cmp.t0)
            if name in variants and m.disturbance_coef_ is not None:
                row[name]["disturbance_coef"] = m.disturbance_coef_.tolist()
        if getattr(m, "observer_gain_", None) is not None:
            row[name]["observer_gain"] = m.observer_gain_
        if name in variants:  # the quadratic map fitted on the training record, scored on the test record
            frames = _one_record(train)  # encoded frame by frame
            row[name]["feature_r2"] = feature_r2(m.encode(test), target, train_features=m.encode(frames),
                                                 train_target=reader.structure_target(train_state))
    return row, {k: models[k] for k in variants}


def narx_on_features(models, seed=0, hidden=((4,), (16, 16))):
    """Angle error RMS / median (degrees) at p = 1..8 of NARXs refitted on exact or learned features."""
    train, state = experiments.pendulum(seed=seed, return_state=True)
    test, state_t = experiments.pendulum(seed=seed + experiments.TEST_SEED_OFFSET, return_state=True)
    reader = pendulum_readout()
    mean, scale = train.u.mean(), train.u.std()
    U, Ut = (train.u.T - mean) / scale, (test.u.T - mean) / scale

    def circle(th):
        return 0.8 * np.vstack([np.cos(th), np.sin(th)])

    sources = {"exact features": (circle(state[:, 0]), circle(state_t[:, 0]),
                                  lambda z: np.arctan2(z[1], z[0]))}
    for name, m in models.items():
        sources[f"{name} features"] = (m.encode(train).T, m.encode(test).T,
                                       lambda z, m=m: reader(m.decode(z.T))[:, 0])
    out = {}
    for name, (Z, Zt, angle) in sources.items():
        for h in hidden:
            predict = fit_narx(Z, U, h, seed)
            err = [np.degrees(np.abs(wrap_angle(angle(z) - state_t[1 + p:, 0])))
                   for p, z in enumerate(predict(Zt, Ut), start=1)]
            out[f"{name}, narx {h}"] = {"rms": [float(np.sqrt(np.mean(e**2))) for e in err],
                                        "median": [float(np.median(e)) for e in err]}
            print(f"  {name + ', narx ' + str(h):40s}" + "".join(
                f"{r:6.1f} /{md:5.1f}" for r, md in zip(out[f"{name}, narx {h}"]["rms"], out[f"{name}, narx {h}"]["median"])),
                flush=True)
    return out


def frames_figure(experiment, seed, models, folder):
    """True and predicted frames of the test record with the read-back row, every model a row."""
    import matplotlib

    matplotlib.use("Agg")
    from sysid_deep import plot

    simulate, make = SYSTEMS[experiment]
    train = simulate(seed=seed)
    test = simulate(seed=seed + experiments.TEST_SEED_OFFSET)
    rows = {**models, "n4sid": sd.identify(train, "n4sid"), "naive": sd.identify(train, "naive")}
    fig = plot.frames(test, rows, test.N // 3, readout=make())
    os.makedirs(folder, exist_ok=True)
    fig.savefig(os.path.join(folder, f"{experiment}_frames_state.png"), dpi=90, bbox_inches="tight")


def _median(rows, name, key):
    return np.median(np.array([r[name][key] for r in rows], dtype=float), axis=0)


def report(experiment, rows, unit):
    """Printed tables: state error RMS / median, peak ratio, FIT, feature R^2 (medians over seeds).

    A model missing on some seeds (a merge of partial runs) is the median over the
    seeds it has, which its ``seeds`` entry lists.
    """
    names = list(dict.fromkeys(k for r in rows for k in r if k not in ("seed", "wall_time_s")))
    shown = [0, 1, 2, 4, 8]
    print(f"\n{experiment}, median over seeds {[r['seed'] for r in rows]}: state error RMS / median ({unit}), "
          "peak / true peak, FIT_p (%)")
    print(f"{'model':14s}" + "".join(f"{f'p={p}':>13s}" for p in shown) + f"{'peak p=8':>10s}{'FIT_1':>7s}"
          f"{'FIT_8':>7s}{'R^2':>7s}")
    summary = {}
    for name in names:
        have = [r for r in rows if name in r]
        rms, med = _median(have, name, "rms"), _median(have, name, "median")
        peak, fit = _median(have, name, "peak_ratio"), _median(have, name, "fit_percent")
        r2 = float(np.median([r[name]["feature_r2"] for r in have])) if "feature_r2" in have[0][name] else None
        summary[name] = {"rms": rms.tolist(), "median": med.tolist(), "peak_ratio": peak.tolist(),
                         "fit_percent": fit.tolist(), "feature_r2": r2, "seeds": [r["seed"] for r in have]}
        print(f"{name:14s}" + "".join(f"{rms[p]:6.1f} /{med[p]:5.1f}" for p in shown)
              + f"{peak[8]:10.2f}{fit[1]:7.2f}{fit[8]:7.2f}" + (f"{r2:7.3f}" if r2 is not None else "")
              + ("" if len(have) == len(rows) else f"  (seeds {summary[name]['seeds']})"))
    near = [n for n in names if "to_naive" in rows[0].get(n, {})]
    if near:
        print(f"distance of the read-back state to naive's, median over seeds of the median / RMS over frames ({unit})")
        print(f"{'model':14s}" + "".join(f"{f'p={p}':>13s}" for p in shown[1:]))
        for name in near:
            have = [r for r in rows if name in r]
            med = np.median([r[name]["to_naive"]["median"] for r in have], axis=0)
            rms = np.median([r[name]["to_naive"]["rms"] for r in have], axis=0)
            summary[name]["to_naive"] = {"median": med.tolist(), "rms": rms.tolist()}
            print(f"{name:14s}" + "".join(f"{rms[p - 1]:6.1f} /{med[p - 1]:5.1f}" for p in shown[1:]))
    return summary


def _write(out, path, quiet=False):
    folder = os.path.dirname(path)
    if folder:
        os.makedirs(folder, exist_ok=True)
    with open(path, "w") as fh:
        json.dump(out, fh, indent=1, allow_nan=False)
    if not quiet:
        print(f"written to {path}")
    return 0


#: the settings that make a run's numbers another recipe's: runs that differ in one are not merged
RECIPE = ("symmetry", "train_frames", "scale", "max_iter")


def _recipe(settings):
    """The recipe of a run's settings (files before session 11 wrote ``symmetry`` as a bool, and no ``scale``)."""
    if "recipe" in settings:  # a merged file: its runs' recipe
        return dict(settings["recipe"])
    if "merged" in settings:
        raise SystemExit(f"--merge: a file merged before session 11 ({settings['merged']}) does not say its runs' "
                         "recipe: merge its input files instead")
    out = {k: settings.get(k) for k in RECIPE}
    out["symmetry"] = {True: 8, False: 0, None: 0}.get(out["symmetry"], out["symmetry"])
    out["scale"] = out["scale"] or "issue"
    return out


def _same(a, b):
    """Whether two rows' values agree: equal, numbers to 1e-9 relative (two machines' BLAS round differently)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return bool(np.isclose(a, b, rtol=1e-9, atol=0.0, equal_nan=True))
    return a == b


def merge(paths, path):
    """One file and report from runs on different seeds, or of other variants on the same seeds, of one recipe.

    Runs whose :data:`RECIPE` settings differ (the copies, the record's length, the scale,
    the budget) are refused, as is a seed's variant or floor in two runs: a median over
    them would mix what the numbers are of. Each run's settings are kept.
    """
    runs = [json.load(open(f)) for f in paths]
    recipes = [_recipe(run.get("settings", {})) for run in runs]
    for f, r in zip(paths[1:], recipes[1:]):
        if r != recipes[0]:
            diff = ", ".join(f"{k} {recipes[0][k]!r} against {r[k]!r}" for k in RECIPE if r[k] != recipes[0][k])
            raise SystemExit(f"--merge: {paths[0]} and {f} are runs of different recipes ({diff}): merge runs of one")
    out = {"settings": {"merged": list(paths), "recipe": recipes[0], "runs": [run.get("settings") for run in runs]},
           "horizons": HORIZONS, "variants": {}}
    seen = set()
    for f, run in zip(paths, runs):
        out["variants"] |= run["variants"]
        for exp in SYSTEMS:
            if exp in run:
                res = out.setdefault(exp, {"unit": run[exp]["unit"], "per_seed": {}})
                for row in run[exp]["per_seed"]:
                    for name in run["variants"]:
                        if (exp, row["seed"], name) in seen:
                            raise SystemExit(f"--merge: {exp} seed {row['seed']} has {name} in two runs ({f} "
                                             "and an earlier one): merge each seed's variant once")
                        seen.add((exp, row["seed"], name))
                    # runs of other variants on the same seed add their models to its row
                    merged = res["per_seed"].setdefault(row["seed"], {"seed": row["seed"], "wall_time_s": {}})
                    merged["wall_time_s"] |= row["wall_time_s"]
                    for k, v in row.items():  # the baselines are in every run: the same, or not one recipe
                        if k not in ("seed", "wall_time_s") and k in merged and not _same(merged[k], v):
                            raise SystemExit(f"--merge: {exp} seed {row['seed']}'s {k} differs between {f} and an "
                                             "earlier run: not runs of one recipe")
                    merged |= {k: v for k, v in row.items() if k not in ("seed", "wall_time_s")}
                for key in ("pca_floor", "narx_on_features"):  # pca_floor: seed 0's, in files before session 11
                    if key in run[exp]:
                        res[key] = run[exp][key]
                for seed, floor in run[exp].get("pca_floor_by_seed", {}).items():
                    floors = res.setdefault("pca_floor_by_seed", {})
                    if seed in floors:
                        raise SystemExit(f"--merge: {exp} seed {seed}'s floor is in two runs ({f} and an earlier one)")
                    floors[seed] = floor
    for exp in SYSTEMS:
        if exp in out:
            out[exp]["per_seed"] = [out[exp]["per_seed"][k] for k in sorted(out[exp]["per_seed"])]
            if out[exp]["per_seed"]:
                out[exp]["median"] = report(exp, out[exp]["per_seed"], out[exp]["unit"])
    return _write(out, path)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--experiments", nargs="+", default=["pendulum", "tile"], choices=sorted(SYSTEMS))
    p.add_argument("--seeds", type=int, default=1, help="seeds 0..N-1 (default 1: seed 0)")
    p.add_argument("--seed-list", type=int, nargs="+", help="these seeds instead of --seeds")
    p.add_argument("--variants", nargs="*", default=["joint", "refine", "wide"], choices=sorted(VARIANTS),
                   help="the deep models (none: no training, with --floor the floor alone)")
    p.add_argument("--floor", action="store_true",
                   help="also the PCA reconstruction floor of each seed (no training), basis fitted on the training "
                        "data as the models' (the copies too with --symmetry)")
    p.add_argument("--narx", action="store_true", help="pendulum: also NARXs refitted on exact and learned features")
    p.add_argument("--figures", metavar="DIR",
                   help="draw <experiment>_frames_state.png of the first seed's models into DIR")
    p.add_argument("--max-iter", type=int, default=None, help="training budget (default: the library's)")
    p.add_argument("--train-frames", type=int, default=None,
                   help="length of the training records (default: the experiment's, 400 / 601)")
    p.add_argument("--symmetry", type=int, nargs="?", const=8, default=0, choices=sorted(COPIES),
                   help="train on the record's 8 turned and mirrored copies (8 records, no joins); 4: the "
                        "record, its two mirrors and its half turn; 2: the record and its half turn")
    p.add_argument("--scale", choices=("issue", "reproduction"), default="issue",
                   help="issue: the library's defaults, order 2, one restart; reproduction: the reproduction's "
                        "networks and training (3000 iterations, 2 or 4 restarts)")
    p.add_argument("--plain", action="store_true",
                   help="also score each variant without its output disturbance correction (<variant>_plain), "
                        "and every variant's read-back state against naive's")
    p.add_argument("--observer", action="store_true",
                   help="also score each variant with the latent state observer (<variant>_observer, its gain "
                        "fitted on the training record: the fit with observer='scalar')")
    p.add_argument("--save-models", metavar="DIR",
                   help="save each variant's model as DIR/<experiment>_<variant>_<seed>.npz (for state_decompose.py)")
    p.add_argument("--verbose", type=int, default=0, help="the training's progress lines (identify's verbose)")
    p.add_argument("--merge", nargs="+", metavar="JSON",
                   help="no training: merge the per-seed rows of earlier runs' files and report them")
    p.add_argument("--out", default="results/state.json", help="JSON file of every number printed")
    a = p.parse_args(argv)
    seeds = a.seed_list or list(range(a.seeds))
    out = {"settings": vars(a) | {"seeds": seeds}, "horizons": HORIZONS, "variants": {
        k: {o: list(v) if isinstance(v, tuple) else v for o, v in VARIANTS[k].items()} for k in a.variants}}
    if a.merge:
        return merge(a.merge, a.out)
    with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        for exp in a.experiments:
            unit = SYSTEMS[exp][1]().unit
            res = out[exp] = {"unit": unit}
            res["per_seed"] = []
            for seed in seeds:
                if a.floor:
                    floor = res.setdefault("pca_floor_by_seed", {})[str(seed)] = pca_floor(
                        exp, seed, train_frames=a.train_frames, symmetry=a.symmetry)
                    _write(out, a.out, quiet=True)
                    print(f"\n{exp} seed {seed}: PCA reconstruction of the test record, basis fitted on the "
                          f"training {'copies' if a.symmetry else 'record'} (the floor of a decoder of that width)")
                    for k, v in floor.items():
                        print(f"  k = {k:>3s}: FIT_0 {v['fit_0']:.2f}, peak {v['peak_ratio']:.2f}, "
                              f"error RMS {v['rms']:.2f} / median {v['median']:.2f} {unit}")
                if not a.variants:
                    continue  # the floor alone
                row, models = one_seed(exp, seed, a.variants, a.max_iter, a.train_frames, a.symmetry, a.scale,
                                       a.plain, a.observer, a.verbose)
                res["per_seed"].append(row)
                _write(out, a.out, quiet=True)  # what is done survives an interrupted run
                if a.save_models:
                    os.makedirs(a.save_models, exist_ok=True)
                    for name, m in models.items():
                        m.save(os.path.join(a.save_models, f"{exp}_{name}_{seed}.npz"))
                if a.figures and seed == seeds[0]:
                    frames_figure(exp, seed, models, a.figures)
                if a.narx and exp == "pendulum" and seed == seeds[0]:
                    print(f"pendulum seed {seed}: NARX refitted on features, angle error RMS / median (deg), p = 1..8")
                    res["narx_on_features"] = narx_on_features(models, seed)
                print(f"{exp} seed {seed} done ({', '.join(f'{k} {v:.0f} s' for k, v in res['per_seed'][-1]['wall_time_s'].items())})",
                      flush=True)
            if res["per_seed"]:
                res["median"] = report(exp, res["per_seed"], unit)
    return _write(out, a.out)


if __name__ == "__main__":
    raise SystemExit(main())
