"""Every method on every system of the suite: one FIT_p table, a figure per system, noise curves.

Usage::

    # CI-sized smoke run (short records, few iterations, one seed; numbers are not results)
    python validation/suite.py --quick --out /tmp/suite

    # the committed table and figures (docs/suite.md, docs/figures/suite_*.png)
    nice python validation/suite.py --seeds 5 --part table
    # the noise curves, two (system, seed) tasks at a time
    nice python validation/suite.py --seeds 3 --part noise --noise-systems ball --jobs 2

Each (system, seed, method) result is stored under ``--cache`` as soon as it is
computed, and a rerun skips what is stored: the run can be stopped and resumed, and
the page is rebuilt from every stored seed (the number of seeds behind each entry is
in the table). Methods:

- ``joint``: ``identify(train, "joint", order=2)``, the plain defaults (no validation data);
- ``joint+val``: the same with ``validation_data=val`` (early stopping);
- ``n4sid``: ``identify(train, "n4sid")`` on the PCA scores, order from the singular values;
- ``naive``: the previous frame.

Every number is FIT_p on the test record (seed + 2000), all models scored by
``sysid_deep.compare`` on the same time steps. The deep models use ``random_state=seed``.

Noise: Gaussian pixel noise of 5, 20, 50 and 100 % of the training frames' standard
deviation (over all pixels and frames) is added to the training, validation and test
records (independent draws); the models see only noisy frames, and their test
predictions are scored against the noisy test frames and against the clean ones.
``denoising`` is ``joint+val`` with ``DeepDynamicalModel(denoising=s)``, ``s`` the
added noise's standard deviation (a user who knows the camera's noise).
"""

import argparse
import functools
import glob
import hashlib
import json
import os
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

import sysid_deep as sd  # noqa: E402
from sysid_deep.machine import describe  # noqa: E402
from sysid_deep.metrics import fit_percent  # noqa: E402
from sysid_deep.suite import SYSTEMS, load_system  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
HORIZONS = list(range(9))
NOISE_LEVELS = (0.05, 0.2, 0.5, 1.0)
TABLE_METHODS = ("joint", "joint+val", "n4sid", "naive")
NOISE_METHODS = ("joint+val", "denoising", "n4sid")


def _methods(quick):
    """label -> (identify method, options, uses validation data)."""
    deep = {"order": 2, "verbose": 0}
    if quick:
        deep.update(max_iter=40, patience=20)
    return {
        "joint": ("joint", deep, False),
        "joint+val": ("joint", deep, True),
        # the corruption's std is set to the frames' noise std in run_noise
        "denoising": ("joint", deep, True),
        "n4sid": ("n4sid", {}, False),
        "naive": ("naive", {}, False),
    }


def add_noise(data, std, seed):
    """``data`` with i.i.d. Gaussian pixel noise of standard deviation ``std`` (not clipped)."""
    rng = np.random.default_rng(seed)
    return sd.IdData(data.frames + std * rng.standard_normal(data.frames.shape), data.u, data.Ts,
                     u_names=data.u_names, name=data.name, unit_range=False)


def score(models, observed, truth=None):
    """FIT_p of every model on ``observed`` (and against ``truth``), on the same time steps.

    Returns ``{name: [FIT_0 .. FIT_8]}`` against the observed frames (``compare``), and,
    with ``truth``, the same predictions scored against the clean frames.
    """
    res = sd.compare(observed, *models.values(), horizons=HORIZONS, names=list(models))
    out = {k: v.tolist() for k, v in res.fit.items()}
    if truth is None:
        return out, None
    clean = {}
    for name, m in models.items():
        clean[name] = [fit_percent(truth.Y[res.t0:], m.predict(observed, p).reshape(observed.N, -1)[res.t0:])
                       for p in HORIZONS]
    return out, clean


def _fit(label, spec, train, val, seed, models=None):
    """``(model, seconds)``: ``identify`` with the spec's method and options (``random_state=seed`` for the deep ones).

    ``models``: ``(folder, key)`` of a fitted-model cache; a model stored under the
    key and these settings is loaded (bit for bit, its training time stored beside it)
    instead of trained again, and a trained one is stored there.
    """
    method, opts, with_val = spec
    if method in ("joint", "separate"):
        opts = {**opts, "random_state": seed}
    if models is not None:
        folder, key = models
        settings = json.dumps([method, sorted(opts.items()), with_val], sort_keys=True, default=str)
        stem = os.path.join(folder, f"{key}_{label.replace(' ', '-').replace('+', '-')}_"
                                    f"{hashlib.sha1(settings.encode()).hexdigest()[:10]}")
        if os.path.exists(stem + ".npz"):
            with open(stem + ".json") as fh:
                return sd.load(stem + ".npz"), json.load(fh)["wall_time_s"]
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        model = sd.identify(train, method, validation_data=val if with_val else None, **opts)
    elapsed = time.perf_counter() - t
    if models is not None:
        os.makedirs(folder, exist_ok=True)
        model.save(stem + ".npz")
        with open(stem + ".json", "w") as fh:
            json.dump({"settings": settings, "wall_time_s": elapsed}, fh)
    return model, elapsed


def _cached(path, compute):
    if os.path.exists(path):
        with open(path) as fh:
            return json.load(fh)
    value = compute()
    tmp = f"{path}.{os.getpid()}.tmp"  # runs sharing a cache each write their own, then replace
    with open(tmp, "w") as fh:
        json.dump(value, fh)
    os.replace(tmp, path)
    return value


def run_table(systems, seeds, quick, cache, fits=True):
    """Tasks of the table: every method on every (system, seed), and its floors (only those if not ``fits``)."""
    methods = _methods(quick)
    tasks = []
    for seed in seeds:  # seed-major: an interrupted run leaves whole seeds of every system
        for name in systems:
            path = os.path.join(cache, f"table_{name}_{seed}.json")

            def compute(name=name, seed=seed):
                train, val, test = load_system(name, seed=seed, n_frames=_frames(name, quick))
                models, times = {}, {}
                for label in TABLE_METHODS:
                    models[label], times[label] = _fit(label, methods[label], train, val, seed)
                fit, _ = score(models, test)
                return {"system": name, "seed": seed, "fit_percent": fit, "wall_time_s": times,
                        "iterations": {k: int(sum(r.nit for r in m.stage_results_))
                                       for k, m in models.items() if hasattr(m, "stage_results_")},
                        "n4sid_order": int(models["n4sid"].order_),
                        "output_disturbance": models["joint"].output_disturbance}

            tasks += [(path, compute, f"table {name} seed {seed}", _fit_line)] if fits else []
            tasks.append((os.path.join(cache, f"floors_{name}_{seed}.json"),
                          lambda name=name, seed=seed: floors(name, seed, quick), f"floors {name} seed {seed}",
                          _floors_line))
    return tasks


def floors(name, seed, quick):
    """What no model of the table can beat, and what a model must beat, on the table's test steps.

    ``pca``: FIT of the test frames' orthogonal projection on the training PCA's
    (affine) subspace, ``pca_components`` as the models' default: every prediction the
    deep models and N4SID make lies in that subspace, so this bounds their FIT_p at
    every p. ``mean_frame``: FIT of the constant prediction by the mean training frame
    (a model below it at a horizon predicts worse than no information). ``naive_1``: the
    previous frame, FIT_1. Scored from ``t0``, the first step ``compare`` scores in the
    table (N4SID's and the order-2 deep model's first defined 8-step predictions).
    """
    train, _, test = load_system(name, seed=seed, n_frames=_frames(name, quick))
    return {"system": name, "seed": seed, **_subspace_floors(train, test, test, quick)}


def _subspace_floors(train, test, observed, quick):
    """The floors of :func:`floors` for models trained on ``train`` and run on ``observed``.

    ``observed`` is ``test`` as the models see it (noisy frames in the noise study);
    FIT is against ``test``. ``pca_observed``: the projection of the observed frames,
    what the encoder is given.
    """
    from sysid_deep.preprocessing import PixelPCA, auto_pca

    components = sd.DeepDynamicalModel().pca_components
    order = _methods(quick)["joint"][1]["order"]
    t0 = max(sd.identify(train, "n4sid").first_defined(HORIZONS[-1]), HORIZONS[-1] + order - 1)
    pca = PixelPCA(components).fit(train.Y)
    Y, O = test.Y[t0:], observed.Y[t0:]

    def projection(Z):
        return pca.inverse_transform(pca.transform(Z))

    # the same bound for other numbers of components (PCA subspaces are nested, so one
    # fit of the largest gives every smaller one), and the training frames' criterion of
    # pca_components="auto": the PCA residual over the previous-frame error
    kmax = min(max(FLOOR_COMPONENTS), *train.Y.shape)
    big = PixelPCA(kmax).fit(train.Y)
    Tc = train.Y - big.mean_

    def proj_k(Z, k):
        V = big.components_[:k]
        return big.mean_ + ((Z - big.mean_) @ V.T) @ V

    prev = float(np.sum((train.Y[1:] - train.Y[:-1]) ** 2) / (train.N - 1))
    resid = {k: float(np.sum((Tc - (Tc @ big.components_[:k].T) @ big.components_[:k]) ** 2) / train.N)
             for k in FLOOR_COMPONENTS if k <= kmax}
    return {"t0": int(t0), "pca_components": components, "pca": fit_percent(Y, projection(Y)),
            "pca_observed": fit_percent(Y, projection(O)),
            "pca_k": {str(k): fit_percent(Y, proj_k(Y, k)) for k in FLOOR_COMPONENTS if k <= kmax},
            "pca_k_observed": {str(k): fit_percent(Y, proj_k(O, k)) for k in FLOOR_COMPONENTS if k <= kmax},
            "train_residual_over_previous": {str(k): r / prev for k, r in resid.items()},
            "auto_components": auto_pca(train).n_components,
            # the criterion at every k = 1..kmax, so the rule's k at any ratio can be read back
            "train_residual_over_previous_curve": (np.maximum(1.0 - np.cumsum(big.explained_variance_ratio_), 0.0)
                                                   * float(np.sum(Tc ** 2)) / train.N / prev).tolist(),
            "mean_frame": fit_percent(Y, np.broadcast_to(train.Y.mean(axis=0), Y.shape)),
            "naive_1": fit_percent(Y, observed.Y[t0 - 1:-1])}


#: numbers of PCA components whose projection bound the floors report
FLOOR_COMPONENTS = (10, 25, 50, 100, 200)


def run_noise(systems, seeds, quick, cache, fits=True):
    """Tasks of the noise curves: every level on every (system, seed), and its floors (only those if not ``fits``)."""
    methods = _methods(quick)
    tasks = []
    for seed in seeds:
        for name in systems:
            for level in NOISE_LEVELS:
                path = os.path.join(cache, f"noise_{name}_{seed}_{level:g}.json")

                def compute(name=name, seed=seed, level=level):
                    (train, val, test), (ntrain, nval, ntest), s = _noisy_records(name, seed, level, quick)
                    models, times = {}, {}
                    for label in NOISE_METHODS:
                        method, opts, with_val = methods[label]
                        if label == "denoising":
                            opts = {**opts, "denoising": s}
                        models[label], times[label] = _fit(label, (method, opts, with_val), ntrain, nval, seed)
                    noisy, clean = score(models, ntest, test)
                    return {"system": name, "seed": seed, "level": level, "noise_std": s,
                            "fit_noisy": noisy, "fit_clean": clean, "wall_time_s": times}

                def noise_floors(name=name, seed=seed, level=level):
                    (_, _, test), (ntrain, _, ntest), s = _noisy_records(name, seed, level, quick)
                    return {"system": name, "seed": seed, "level": level, "noise_std": s,
                            **_subspace_floors(ntrain, test, ntest, quick)}

                tasks += [(path, compute, f"noise {name} seed {seed} level {level:g}", _noise_line)] if fits else []
                tasks.append((os.path.join(cache, f"noisefloors_{name}_{seed}_{level:g}.json"), noise_floors,
                              f"noise floors {name} seed {seed} level {level:g}", _floors_line))
    return tasks


def _noisy_records(name, seed, level, quick):
    """The clean records, the same with pixel noise of ``level`` times the training frames' std, and that std."""
    clean = load_system(name, seed=seed, n_frames=_frames(name, quick))
    s = level * float(clean[0].frames.std())
    return clean, tuple(add_noise(d, s, seed + k) for k, d in zip((11, 12, 13), clean)), s


#: the noise study's floors (``_subspace_floors`` of the noisy training record) as rows
NOISE_FLOORS = {"pca_observed": "PCA projection of the noisy frame", "pca": "bound: PCA subspace, clean frame"}


#: candidate fixes of the plain default (no validation data), measured by --part defaults:
#: label -> (options, validation split of the training record or None)
DEFAULT_FIXES = {
    "joint refine_decoder": ({"refine_decoder": True}, None),
    "joint loss_horizon=8": ({"loss_horizon": 8}, None),
    "joint latent_dim=4": ({"latent_dim": 4}, None),
}


def _with_baselines(name, seed, quick):
    """The records of (``name``, ``seed``) and N4SID and naive fitted on them: ``train, val, test, models, times``.

    The baselines are fitted again (cheap) by each study, so that every model of a
    study is scored on the same steps as its rivals.
    """
    train, val, test = load_system(name, seed=seed, n_frames=_frames(name, quick))
    methods, models, times = _methods(quick), {}, {}
    for label in ("n4sid", "naive"):
        models[label], times[label] = _fit(label, methods[label], train, val, seed)
    return train, val, test, models, times


def run_defaults(systems, seeds, quick, cache):
    """Tasks of the defaults study: candidate fixes, scored with the table's rivals, and their cost."""
    method, deep, _ = _methods(quick)["joint"]

    def compute(name, seed):
        # the plain defaults' numbers are the table's (same records, same seeds)
        train, val, test, models, times = _with_baselines(name, seed, quick)
        for label, (extra, split) in DEFAULT_FIXES.items():
            # a user without validation data: an internal split of the training record
            fit_on, check_on = train.split(split) if split else (train, None)
            models[label], times[label] = _fit(label, (method, {**deep, **extra}, split is not None),
                                               fit_on, check_on, seed)
        fit, _ = score(models, test)
        return {"system": name, "seed": seed, "fit_percent": fit, "wall_time_s": times}

    return _tasks("defaults", systems, seeds, cache, compute)


def _tasks(kind, systems, seeds, cache, compute, line=None):
    """One task per (seed, system), seed-major (an interrupted run leaves whole seeds): ``compute(name, seed)``,
    cached as ``{kind}_{name}_{seed}.json`` and logged by ``line`` (FIT_1 and FIT_8 of every model)."""
    return [(os.path.join(cache, f"{kind}_{name}_{seed}.json"), functools.partial(compute, name, seed),
             f"{kind} {name} seed {seed}", line or _fit_line) for seed in seeds for name in systems]


def run_select(systems, seeds, quick, cache):
    """Tasks choosing ``refine_decoder`` by validation FIT at p = 1..8 (``sd.select``), per (system, seed).

    The candidates are the table's ``joint`` and the defaults study's ``joint
    refine_decoder`` (same settings and seed: the same deterministic fits), so the
    chosen one's test FIT is read from those records and ``select`` needs no refit.
    """
    method, deep, _ = _methods(quick)["joint"]
    tasks = []
    for seed in seeds:
        for name in systems:
            def compute(name=name, seed=seed):
                train, val, _ = load_system(name, seed=seed, n_frames=_frames(name, quick))
                t = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", sd.ConvergenceWarning)
                    sel = sd.select(train, val, method, SELECT_GRID, horizons=HORIZONS[1:], refit=False, n_jobs=1,
                                    random_state=seed, **deep)
                return {"system": name, "seed": seed, "candidates": sel.candidates, "fit_val": sel.fit.tolist(),
                        "chosen": sel.best_index, "wall_time_s": time.perf_counter() - t}

            tasks.append((os.path.join(cache, f"select_{name}_{seed}.json"), compute, f"select {name} seed {seed}",
                          lambda r: f"chose {r['candidates'][r['chosen']]}"))
    return tasks


#: the models of the output disturbance study, each fitted once with
#: ``output_disturbance="persistent"`` and scored with and without its coefficients
DISTURBANCE_MODELS = ("joint", "joint+val", "n4sid")


def run_disturbance(systems, seeds, quick, cache):
    """Tasks of the output disturbance study: the table's models with and without ``output_disturbance``.

    The plain default (``joint``), the default with validation data (``joint+val``)
    and N4SID are each fitted once with ``output_disturbance="persistent"`` (same
    settings and seed as the table): the same model with its coefficients removed is
    the table's model, so every model is scored with and without the correction on the
    same steps, N4SID given the same correction as the deep models (a like-for-like
    comparison). The deep models are kept in the cache's ``models`` folder, so a rerun
    (or the study of another horizon) does not train them again.
    """
    methods = _methods(quick)

    def compute(name, seed):
        train, val, test = load_system(name, seed=seed, n_frames=_frames(name, quick))
        models, times, coef = {"naive": _fit("naive", methods["naive"], train, val, seed)[0]}, {}, {}
        for label in DISTURBANCE_MODELS:
            method, opts, with_val = methods[label]
            corrected = f"{label} persistent"
            models[corrected], times[corrected] = _fit(
                corrected, (method, {**opts, "output_disturbance": "persistent"}, with_val), train, val, seed,
                models=(os.path.join(cache, "models"), f"{name}_{seed}") if method == "joint" else None)
            models[label] = models[corrected].without_disturbance()
            coef[label] = models[corrected].disturbance_coef_.tolist()
            t = time.perf_counter()
            models[corrected]._disturbance_coefficients(train)  # again, to time it apart from training
            times[f"{label} coefficients"] = time.perf_counter() - t
        fit, _ = score(models, test)
        return {"system": name, "seed": seed, "fit_percent": fit, "wall_time_s": times, "coef": coef}

    return _tasks("disturbance", systems, seeds, cache, compute)


#: candidate fixes for the systems where the corrected default loses (--part fixes): each is
#: the plain default with ``output_disturbance="persistent"`` and these settings, the first
#: the corrected default itself; the candidates are in select's order (simplest first)
PERSISTENT_FIXES = {
    "joint persistent": {},
    "joint persistent loss_horizon=8": {"loss_horizon": 8},
    "joint persistent latent_dim=4": {"latent_dim": 4},
    "joint persistent latent_dim=4 loss_horizon=8": {"latent_dim": 4, "loss_horizon": 8},
    "joint persistent n_restarts=4": {"n_restarts": 4},
}


def _mean_blend(model, train, test, t0):
    """``(FIT_p, a_p)`` of ``(1 - a_p) yhat + a_p m`` on the test record's steps ``t0..``, p = 0..8.

    ``m`` is the mean training frame and ``a_p`` the least-squares weight of ``m - yhat``
    in the p-step error over the training record: how much of a model's loss at long
    horizons is the FIT criterion's charge on sharp frames (the mean frame is the best
    constant guess of an unpredictable frame). A measurement, not a model of the package.
    """
    mean, fits, weights = train.Y.mean(axis=0), [], []
    t_train = max(model.first_defined(p) for p in HORIZONS)
    for p, (P, Q) in enumerate(zip(model._predictions(train, HORIZONS), model._predictions(test, HORIZONS))):
        P, Q = P.reshape(train.N, -1)[t_train:], Q.reshape(test.N, -1)[t0:]
        d = mean - P
        a = float(np.sum((train.Y[t_train:] - P) * d) / np.sum(d * d)) if p else 0.0
        fits.append(fit_percent(test.Y[t0:], Q + a * (mean - Q)))
        weights.append(a)
    return fits, weights


def run_fixes(systems, seeds, quick, cache):
    """Tasks of the fixes study: candidates with the correction on, N4SID with it as the rival, and the choice.

    Every candidate is fitted on the training record without validation data (the
    plain default's user). *chosen on validation*: the candidate of ``latent_dim`` x
    ``loss_horizon`` that ``sd.select``'s rule (``sysid_deep.selection.choose``: the
    first within 0.1 of the best mean validation FIT at p = 1..8) picks, scored on the
    test record: what ``select`` over that grid gives a user with validation data, read
    from the same deterministic fits (no refit).
    """
    from sysid_deep.selection import choose

    methods = _methods(quick)
    method, deep, _ = methods["joint"]

    def compute(name, seed):
        train, val, test = load_system(name, seed=seed, n_frames=_frames(name, quick))
        models, times = {}, {}
        for label, extra in PERSISTENT_FIXES.items():
            models[label], times[label] = _fit(
                label, (method, {**deep, "output_disturbance": "persistent", **extra}, False), train, val, seed,
                models=(os.path.join(cache, "models"), f"{name}_{seed}"))
        n4 = _fit("n4sid persistent", ("n4sid", {"output_disturbance": "persistent"}, False), train, val, seed)
        models["n4sid persistent"], times["n4sid persistent"] = n4
        models["n4sid"] = n4[0].without_disturbance()
        models["naive"] = _fit("naive", methods["naive"], train, val, seed)[0]
        blend, coef = {}, {}
        t0 = max(m.first_defined(p) for m in models.values() for p in HORIZONS)
        for label in ("joint persistent", "n4sid persistent"):
            models_blend = _mean_blend(models[label], train, test, t0)
            blend[f"{label}, shrunk to the mean frame"], coef[label] = models_blend
        grid = [k for k in PERSISTENT_FIXES if "restarts" not in k]
        val_fit = sd.compare(val, *(models[k] for k in grid), horizons=HORIZONS[1:], names=grid).fit
        chosen = grid[choose([np.mean(val_fit[k]) for k in grid])]
        fit, _ = score(models, test)
        fit["chosen on validation"] = fit[chosen]
        fit.update(blend)
        times["chosen on validation"] = sum(times[k] for k in grid)
        return {"system": name, "seed": seed, "fit_percent": fit, "wall_time_s": times, "chosen": chosen,
                "fit_val": {k: v.tolist() for k, v in val_fit.items()}, "mean_weight": coef}

    return _tasks("fixes", systems, seeds, cache, compute)


#: --part horizon: the loss horizon chosen from the data (a candidate remedy for the corrected
#: default's long horizons), the candidates simplest first (select's order)
HORIZON_GRID = (4, 8)
#: the first part of the training record the split choice fits on; the rest scores the candidates
HORIZON_SPLIT = 0.8
HORIZON_CHOICES = ("chosen on validation", "chosen on a split of the training record")


def run_horizon(systems, seeds, quick, cache):
    """Tasks of the loss-horizon study: the default (corrected) at each ``HORIZON_GRID`` value, and two choices.

    *chosen on validation*: the candidate (fitted on the whole training record) whose
    mean validation FIT_1..8 ``sd.select``'s rule picks (a user with validation data).
    *chosen on a split of the training record*: each candidate fitted on the first
    ``HORIZON_SPLIT`` of the training record and scored (mean FIT_1..8) on the rest,
    the rule picks one, and that one fitted on the whole record is the result (a default
    without validation data could do this; its time is the two split fits and the
    chosen full fit). N4SID (corrected) and naive are the rivals.
    """
    from sysid_deep.selection import choose

    methods = _methods(quick)
    method, deep, _ = methods["joint"]

    def pick(models, data):
        fit = sd.compare(data, *models.values(), horizons=HORIZONS[1:], names=list(models)).fit
        return list(models)[choose([np.mean(fit[k]) for k in models])], {k: v.tolist() for k, v in fit.items()}

    def compute(name, seed):
        train, val, test = load_system(name, seed=seed, n_frames=_frames(name, quick))
        head, tail = train.split(HORIZON_SPLIT)
        models, times, inner, inner_times = {}, {}, {}, {}
        for h in HORIZON_GRID:
            label, opts = f"joint loss_horizon={h}", (method, {**deep, "loss_horizon": h}, False)
            models[label], times[label] = _fit(label, opts, train, val, seed,
                                               models=(os.path.join(cache, "models"), f"{name}_{seed}"))
            inner[label], inner_times[label] = _fit(label, opts, head, None, seed)
        for label in ("n4sid", "naive"):
            models[label], times[label] = _fit(label, methods[label], train, val, seed)
        grid = [f"joint loss_horizon={h}" for h in HORIZON_GRID]
        on_val, fit_val = pick({k: models[k] for k in grid}, val)
        on_split, fit_split = pick(inner, tail)
        fit, _ = score(models, test)
        fit[HORIZON_CHOICES[0]], fit[HORIZON_CHOICES[1]] = fit[on_val], fit[on_split]
        times[HORIZON_CHOICES[0]] = sum(times[k] for k in grid)
        times[HORIZON_CHOICES[1]] = sum(inner_times.values()) + times[on_split]
        return {"system": name, "seed": seed, "fit_percent": fit, "wall_time_s": times,
                "chosen": {HORIZON_CHOICES[0]: on_val, HORIZON_CHOICES[1]: on_split},
                "fit_val": fit_val, "fit_split": fit_split, "output_disturbance": models[grid[0]].output_disturbance}

    return _tasks("horizon", systems, seeds, cache, compute)


#: numbers of PCA components measured by --part components (the plain default, no
#: validation data, with only ``pca_components`` changed; 50 is the default itself)
COMPONENT_GRID = (50, 100)


def run_components(systems, seeds, quick, cache):
    """Tasks of the components study: the plain default at every ``COMPONENT_GRID`` size, its cost and FIT_0..8.

    FIT_0 is the auto-encoder's reconstruction, the ceiling of its FIT_1 (the one-step
    frame is decoded from features that encode it); the floors give the PCA
    projection's FIT at the same sizes, the ceiling of any model through that PCA.
    """
    method, deep, _ = _methods(quick)["joint"]

    def compute(name, seed):
        train, val, test, models, times = _with_baselines(name, seed, quick)
        its = {}
        for k in COMPONENT_GRID:
            label = f"joint pca_components={k}"
            models[label], times[label] = _fit(label, (method, {**deep, "pca_components": k}, False),
                                               train, None, seed)
            its[label] = int(sum(r.nit for r in models[label].stage_results_))
        fit, _ = score(models, test)
        return {"system": name, "seed": seed, "fit_percent": fit, "wall_time_s": times, "iterations": its}

    return _tasks("components", systems, seeds, cache, compute)


#: the noise study's lever, measured by --part noise-components: ``joint+val`` with fewer
#: PCA components (which filter more of the pixel noise), chosen by validation FIT
NOISE_COMPONENT_GRID = (10, 25, 50)
NOISE_COMPONENT_LEVELS = (0.05, 1.0)
NOISE_CHOSEN = "joint+val, pca_components chosen on validation"


def run_noise_components(systems, seeds, quick, cache):
    """Tasks of the noise study's components lever: every ``NOISE_COMPONENT_GRID`` size at two noise levels.

    Each candidate is ``joint+val`` with ``pca_components=k`` on the noisy records; the
    chosen one is the first within 0.1 of the best mean FIT_1..8 on the noisy
    validation record (:func:`sysid_deep.selection.choose`, the rule of ``select``).
    """
    from sysid_deep.selection import choose

    method, deep, _ = _methods(quick)["joint+val"]
    tasks = []
    for seed in seeds:
        for name in systems:
            for level in NOISE_COMPONENT_LEVELS:
                def compute(name=name, seed=seed, level=level):
                    (train, val, test), (ntrain, nval, ntest), s = _noisy_records(name, seed, level, quick)
                    models, times = {}, {}
                    for k in NOISE_COMPONENT_GRID:
                        label = f"joint+val pca_components={k}"
                        models[label], times[label] = _fit(label, (method, {**deep, "pca_components": k}, True),
                                                           ntrain, nval, seed)
                    noisy, clean = score(models, ntest, test)
                    on_val, _ = score(models, nval)
                    val_score = [float(np.mean(on_val[k][1:])) for k in models]
                    return {"system": name, "seed": seed, "level": level, "noise_std": s, "fit_noisy": noisy,
                            "fit_clean": clean, "fit_val": on_val, "chosen": list(models)[choose(val_score)],
                            "wall_time_s": times}

                tasks.append((os.path.join(cache, f"noisecomp_{name}_{seed}_{level:g}.json"), compute,
                              f"noise components {name} seed {seed} level {level:g}",
                              lambda r: ", ".join(f"{k} FIT_8 {v[8]:.1f}" for k, v in r["fit_clean"].items())
                              + f"; chose {r['chosen']}"))
    return tasks


#: the selection measured by --part select, and the rows of the table and defaults
#: study that hold its candidates' test FIT
SELECT_GRID = {"refine_decoder": [False, True]}
SELECT_ROWS = ("joint", "joint refine_decoder")
SELECT_LABEL = "joint, refine_decoder chosen on validation"


def _selected_rows(records):
    """(system, seed, chosen label, test FIT_p) of every select task whose candidates' records exist."""
    fits = {(r["system"], r["seed"], k): v for kind in ("table", "defaults") for r in records.get(kind, [])
            for k, v in r["fit_percent"].items()}
    out = []
    for r in records.get("select", []):
        label = SELECT_ROWS[r["chosen"]]
        if (r["system"], r["seed"], label) in fits:
            out.append((r["system"], r["seed"], label, fits[(r["system"], r["seed"], label)]))
    return out


def _fit_line(r):
    return ", ".join(f"{k} FIT_1 {v[1]:.1f} FIT_8 {v[8]:.1f}" for k, v in r["fit_percent"].items())


def _floors_line(r):
    return (f"PCA projection {r['pca']:.2f} (of the frames as seen {r['pca_observed']:.2f}), mean frame "
            f"{r['mean_frame']:.2f}, naive FIT_1 {r['naive_1']:.2f}")


def _noise_line(r):
    return ", ".join(f"{k} FIT_1 {r['fit_clean'][k][1]:.1f}" for k in NOISE_METHODS)


def _task(path, compute):
    """The task's record, and whether this call computed it (False: read from the cache)."""
    with threadpool_limits(limits=1, user_api="blas"):
        fresh = not os.path.exists(path)
        return _cached(path, compute), fresh


def run(tasks, jobs, log):
    """Run ``(path, compute, label, line)`` tasks (cached ones are read back), ``jobs`` at a time.

    Each task is one (system, seed[, level]) and writes its own cache file, so tasks are
    independent: joblib runs them in worker processes (or on a dask cluster, under
    ``joblib.parallel_config(backend="dask")``), and the log follows the tasks' order.
    Returns how many records were computed (not read back).
    """
    from joblib import Parallel, delayed

    results = Parallel(n_jobs=jobs, return_as="generator")(delayed(_task)(path, compute)
                                                            for path, compute, _, _ in tasks)
    computed = 0
    for (_, _, label, line), (r, fresh) in zip(tasks, results):
        log(f"{label}: {line(r)}")
        computed += fresh
    return computed


def _frames(name, quick):
    return 100 if quick else None


#: the kinds of per-seed records: the prefix of their cache files (``table_pendulum_0.json``)
KINDS = ("table", "floors", "defaults", "select", "components", "noisecomp", "noise", "noisefloors", "disturbance",
         "fixes", "horizon")
#: fields of a cache record that no section of the page reads: kept in the cache (tests read
#: them there), left out of the committed records
UNREAD = ("train_residual_over_previous_curve",)


def load_cache(cache):
    """``{kind: [record, ...]}``: every per-seed record in the cache folder, in file-name order."""
    out = {}
    for f in sorted(os.listdir(cache)):
        kind = f.split("_", 1)[0]
        if kind in KINDS and f.endswith(".json"):
            with open(os.path.join(cache, f)) as fh:
                out.setdefault(kind, []).append(json.load(fh))
    return out


def _summary(rows):
    a = np.asarray(rows, dtype=float)
    return {"median": np.median(a, axis=0).tolist(), "min": a.min(axis=0).tolist(),
            "max": a.max(axis=0).tolist(), "n_seeds": int(a.shape[0])}


def _per_system(records):
    """``{system: {"seeds", "fit_percent" (summaries), "wall_time_s" (medians)}}`` of per-seed records."""
    acc = {}
    for r in records:
        t = acc.setdefault(r["system"], {"seeds": [], "fit": {}, "time": {}})
        t["seeds"].append(r["seed"])
        for k, v in r["fit_percent"].items():
            t["fit"].setdefault(k, []).append(v)
        for k, v in r["wall_time_s"].items():
            t["time"].setdefault(k, []).append(v)
    return {name: {"seeds": sorted(acc[name]["seeds"]),
                   "fit_percent": {k: _summary(v) for k, v in acc[name]["fit"].items()},
                   "wall_time_s": {k: float(np.median(v)) for k, v in acc[name]["time"].items()}}
            for name in SYSTEMS if name in acc}


def aggregate(records, summaries=None):
    """The page's sections (medians and ranges over seeds) from per-seed ``records`` (:func:`load_cache`).

    ``summaries``: sections without per-seed records, ``{section: aggregated}`` (see
    :data:`SECTION_KINDS`).
    """
    result = {"table": _per_system(records.get("table", [])), "noise": {},
              "defaults": _per_system(records.get("defaults", []))}
    times = {(r["system"], r["seed"]): r["wall_time_s"] for r in records.get("select", [])}
    for name, seed, label, fit in _selected_rows(records):
        t = result.setdefault("select", {}).setdefault(name, {"seeds": [], "chosen": [], "fit": [], "time": []})
        t["seeds"].append(seed)
        t["chosen"].append(label)
        t["fit"].append(fit)
        t["time"].append(times[(name, seed)])
    for t in result.get("select", {}).values():
        t["fit_percent"] = _summary(t.pop("fit"))
        t["wall_time_s"] = float(np.median(t.pop("time")))
    for r in records.get("floors", []):
        f = result.setdefault("floors", {}).setdefault(r["system"], {"seeds": []})
        f["seeds"].append(r["seed"])
        for k in ("pca", "mean_frame", "naive_1"):
            f.setdefault(k, []).append(r[k])
        for k, v in r.get("pca_k", {}).items():
            f.setdefault("pca_k", {}).setdefault(k, []).append(v)
        for k, v in r.get("train_residual_over_previous", {}).items():
            f.setdefault("train_residual_over_previous", {}).setdefault(k, []).append(v)
        if "auto_components" in r:
            f.setdefault("auto_components", []).append(r["auto_components"])
    for f in result.get("floors", {}).values():
        f.update({k: float(np.median(f[k])) for k in ("pca", "mean_frame", "naive_1")})
        for key in ("pca_k", "train_residual_over_previous"):
            if key in f:
                f[key] = {k: float(np.median(v)) for k, v in f[key].items()}
    result["components"] = _per_system(records.get("components", []))
    result["disturbance"] = _per_system(records.get("disturbance", []))
    result["fixes"] = _per_system(records.get("fixes", []))
    for name, d in result["fixes"].items():
        d["chosen"] = [r["chosen"] for r in records["fixes"] if r["system"] == name]
        # the mean frame's FIT on the same seeds (the floors' records), the level of a blur
        means = [r["mean_frame"] for r in records.get("floors", []) if r["system"] == name and r["seed"] in d["seeds"]]
        d["mean_frame"] = float(np.median(means)) if len(means) == len(d["seeds"]) else None
    for name, d in result["disturbance"].items():
        rows = [r["coef"] for r in records["disturbance"] if r["system"] == name]
        d["coef_median"] = {k: np.median([c[k] for c in rows], axis=0).tolist() for k in rows[0]}
    nc = {}
    for r in records.get("noisecomp", []):
        n = nc.setdefault(r["system"], {}).setdefault(f"{r['level']:g}", {"seeds": [], "chosen": []})
        n["seeds"].append(r["seed"])
        n["chosen"].append(r["chosen"])
        n.setdefault("chosen_fit_clean", []).append(r["fit_clean"][r["chosen"]])
        for kind in ("fit_clean", "fit_noisy", "fit_val"):
            for k, v in r[kind].items():
                n.setdefault(kind, {}).setdefault(k, []).append(v)
    for by_level in nc.values():
        for n in by_level.values():
            for kind in ("fit_clean", "fit_noisy", "fit_val"):
                n[kind] = {k: _summary(v) for k, v in n[kind].items()}
            n["fit_clean"][NOISE_CHOSEN] = _summary(n.pop("chosen_fit_clean"))
    result["noise_components"] = nc
    noise = {}
    for r in records.get("noise", []):
        n = noise.setdefault(r["system"], {})
        for kind in ("fit_noisy", "fit_clean"):
            for k, v in r[kind].items():
                n.setdefault(kind, {}).setdefault(k, {}).setdefault(r["level"], {})[r["seed"]] = v
    for r in records.get("noisefloors", []):  # horizon-free references, beside the models against clean frames
        by_level = noise.setdefault(r["system"], {}).setdefault("fit_clean", {})
        for k, label in NOISE_FLOORS.items():
            by_level.setdefault(label, {}).setdefault(r["level"], {})[r["seed"]] = [r[k]] * len(HORIZONS)
    for name, n in noise.items():
        result["noise"][name] = {
            kind: {k: {f"{lvl:g}": _summary(list(by_seed.values())) for lvl, by_seed in sorted(levels.items())}
                   for k, levels in methods.items()}
            for kind, methods in n.items()
        }
    for section, summary in (summaries or {}).items():
        if not records.get(SECTION_KINDS[section]):
            result[section] = summary
            result.setdefault("_summaries", []).append(section)
    return result


#: sections of the page built from one kind of per-seed record each (besides the table and its
#: floors); a section without records of its kind is taken from the records file's
#: summaries, where it has them (sections whose per-seed records were not kept)
SECTION_KINDS = {"defaults": "defaults", "select": "select", "components": "components",
                 "noise_components": "noisecomp", "noise": "noise"}
#: how the page names the sections of SECTION_KINDS
SUMMARY_TITLES = {"defaults": "the candidate fixes of the defaults", "select": "the choice on validation",
                  "components": "the plain default at 50 and 100 components",
                  "noise_components": "fewer components against pixel noise", "noise": "the noise curves"}
#: the committed records, from which docs/suite.md and its figures are rebuilt
RECORDS = os.path.join(ROOT, "docs", "figures", "suite_records.json")
RECORDS_ABOUT = ("Per-seed records of validation/suite.py (one record per system, seed and part, as its cache "
                 "holds them, less fields no section reads), the runs that computed them (command, commit, "
                 "machine), and summaries (medians over seeds) of the sections whose per-seed records were not "
                 "kept. `python validation/suite.py --from-records` rebuilds docs/suite.md and its figures from "
                 "this file and docs/figures/deepsi_*.json, without training.")


def write_records(path, records, runs, summaries=None):
    """Write ``records`` (compacted), ``runs`` and ``summaries`` to ``path``, one record a line.

    ``summaries``: ``{"source": str, "sections": {section: aggregated}}`` for sections
    without per-seed records (:data:`SECTION_KINDS`); sections the records now cover
    are dropped from it.
    """
    sections = {k: v for k, v in (summaries or {}).get("sections", {}).items()
                if not records.get(SECTION_KINDS[k])}
    lines = ["{" + f'"about": {json.dumps(RECORDS_ABOUT)},',
             ' "runs": [' + ",\n  ".join(json.dumps(r) for r in runs) + "],"]
    if sections:
        lines.append(f' "summaries": {json.dumps({"source": summaries["source"], "sections": sections})},')
    kinds = [f' "{kind}": [\n  ' + ",\n  ".join(json.dumps({k: v for k, v in r.items() if k not in UNREAD})
                                                for r in records[kind]) + "]"
             for kind in KINDS if records.get(kind)]
    lines.append(' "records": {\n' + ",\n".join(kinds) + "}}")
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    os.replace(tmp, path)


def read_records(path):
    """``(records, runs, summaries)`` of a file written by :func:`write_records`."""
    with open(path) as fh:
        d = json.load(fh)
    return d["records"], d["runs"], d.get("summaries")


def _beats(fit, method, rivals):
    """Horizons p >= 1 where ``method``'s median is below a rival's median, and the largest shortfall."""
    med = {k: np.asarray(v["median"]) for k, v in fit.items()}
    best_rival = np.max([med[r] for r in rivals if r in med], axis=0)
    short = best_rival[1:] - med[method][1:]
    return [p for p, d in zip(HORIZONS[1:], short) if d > 0], float(short.max())


def markdown(result, command):
    counts = {part: sorted({len(t["seeds"]) for t in result[part].values()}) for part in ("table", "defaults")}
    noise_seeds = sorted({v["n_seeds"] for n in result["noise"].values() for per in n["fit_clean"].values()
                          for v in per.values()})
    rows = [PAGE_HEAD, "", f"Regenerate: `{command}`", "",
            f"Seeds behind this page: the table {'/'.join(map(str, counts['table'])) or 'none'} per system "
            f"(the issue asks for 5), the noise curves {'/'.join(map(str, noise_seeds)) or 'none'}, the candidate "
            f"fixes of the defaults {'/'.join(map(str, counts['defaults'])) or 'none'}; each section names its seeds.", ""]
    if result.get("_runs"):
        rows += ["Runs behind these numbers (UTC; the load is the 1-minute load average of the machine, "
                 "whose other jobs share its cores: times compare within one run only):", ""]
        rows += [f"- {r['started']} - {r['finished']}, commit {r['commit']}, {r['computed']} records: "
                 f"`{r['command']}` ({r['machine']['cores']} cores, {r['machine']['cpu']}, "
                 + (f"load {r['machine']['load']} at the start, {r['load_at_end']} at the end"
                    if r["machine"]["load"] is not None else "load not read")
                 + (f"; {r['note']}" if r.get("note") else "") + ")" for r in result["_runs"]]
        rows.append("")
    if result.get("_summaries"):
        rows += [f"Sections without per-seed records ({', '.join(SUMMARY_TITLES[k] for k in result['_summaries'])}) "
                 f"are the medians of {result['_summaries_source']}.", ""]
    if result["table"]:
        # records of runs before the correction was the default hold no output_disturbance
        settings = sorted({str(r.get("output_disturbance")) for r in result.get("_table_rows", [])})
        rows += ["## FIT_p on the test records", "",
                 "Median over seeds (min - max in brackets); FIT in percent, p = 0..8. The deep models' and "
                 f"N4SID's `output_disturbance` in these records: {', '.join(settings)}"
                 + (" (computed before `\"persistent\"` became the default; the defaults of now are the "
                    "`persistent` rows of \"An output disturbance model\" below, on the seeds named there)"
                    if settings == ["None"] else "") + ".", ""]
        for name, t in result["table"].items():
            rows += [f"### `{name}` ({len(t['seeds'])} seeds: {', '.join(map(str, t['seeds']))})", "",
                     "| method | " + " | ".join(f"p={p}" for p in HORIZONS) + " | time (s) |",
                     "| --- " * (len(HORIZONS) + 2) + "|"]
            for k, s in t["fit_percent"].items():
                cells = [f"{m:.1f} ({lo:.1f} - {hi:.1f})" for m, lo, hi in zip(s["median"], s["min"], s["max"])]
                rows.append(f"| {k} | " + " | ".join(cells) + f" | {t['wall_time_s'][k]:.1f} |")
            rows.append("")
            for method in ("joint", "joint+val"):
                lost, worst = _beats(t["fit_percent"], method, ("n4sid", "naive"))
                rows.append(f"- `{method}` " + (f"trails N4SID or naive (median) at p = {', '.join(map(str, lost))}, "
                                                f"by up to {worst:.2f} points" if lost
                                                else "beats N4SID and naive (median) at every p = 1..8"))
            rows += ["", f"![{name}](figures/suite_{name}.png)", ""]
    if result.get("floors"):
        rows += ["## Why the defaults trail: the floors", "",
                 "Medians over seeds, on the table's test steps. *PCA projection*: FIT of the test frames' "
                 "projection on the training PCA subspace (50 components); every prediction of the deep models "
                 "and of N4SID lies in it, so no p beats it. *joint p=0*: the auto-encoder's reconstruction. "
                 "*mean frame*: the constant mean training frame, which knows nothing of the state; it is the "
                 "level a blurred prediction of an unpredictable frame reaches.", "",
                 "| system | seeds | PCA projection | joint p=0 | naive p=1 | joint p=1 | mean frame "
                 "| n4sid p=8 | joint p=8 |", "| --- " * 9 + "|"]
        for name, f in result["floors"].items():
            t = result["table"].get(name, {}).get("fit_percent", {})

            def med(k, p, t=t):
                return f"{t[k]['median'][p]:.1f}" if k in t else "-"

            rows.append(f"| `{name}` | {len(f['seeds'])} | {f['pca']:.1f} | {med('joint', 0)} | {f['naive_1']:.1f} "
                        f"| {med('joint', 1)} | {f['mean_frame']:.1f} | {med('n4sid', 8)} | {med('joint', 8)} |")
        rows += ["", FLOORS_TEXT, ""]
    if result.get("floors") and any("pca_k" in f for f in result["floors"].values()):
        rows += components_markdown(result)
    if result.get("defaults"):
        rows += ["## Where the plain default loses, and candidate fixes", "",
                 "Median FIT_p on the test records over the seeds named (the plain `joint` and "
                 "`joint+val` rows are the table's, on the same seeds). Each candidate is the plain default "
                 "(no validation data) with one setting changed: `refine_decoder=True` (the decoder refit on "
                 "the one-step cost after training), `loss_horizon=8` (the multi-step loss over the 8 horizons "
                 "scored, not 4), `latent_dim=4` (four features).", ""]
        for name, d in result["defaults"].items():
            fits = dict(d["fit_percent"])
            times = dict(d["wall_time_s"])
            if name in result["table"]:
                seeds = set(d["seeds"])
                for k in ("joint", "joint+val"):
                    per = [r for r in _load_rows(result, name, k) if r[0] in seeds]
                    if per:
                        fits[k] = _summary([v for _, v in per])
                        # the table's time unless the study timed its own run (a summary does)
                        times.setdefault(k, result["table"][name]["wall_time_s"][k])
            rows += [f"### `{name}` (seeds {', '.join(map(str, d['seeds']))})", "",
                     "| method | " + " | ".join(f"p={p}" for p in HORIZONS[1:]) + " | time (s) |",
                     "| --- " * (len(HORIZONS) + 1) + "|"]
            for k in sorted(fits, key=lambda k: (k not in ("joint", "joint+val"), k)):
                rows.append(f"| {k} | " + " | ".join(f"{m:.1f}" for m in fits[k]["median"][1:])
                            + f" | {times.get(k, float('nan')):.1f} |")
            sel = result.get("select", {}).get(name)
            if sel:
                rows.append(f"| {SELECT_LABEL} (seeds {', '.join(map(str, sel['seeds']))}) | "
                            + " | ".join(f"{m:.1f}" for m in sel["fit_percent"]["median"][1:])
                            + f" | {sel['wall_time_s']:.1f} |")
                rows += ["", f"Chosen on validation (seeds {', '.join(map(str, sel['seeds']))}): "
                         + ", ".join(f"`{c}`" for c in sel["chosen"]) + "."]
            rows.append("")
        rows += [DEFAULTS_TEXT, ""]
    if result.get("disturbance"):
        rows += disturbance_markdown(result)
    if result.get("fixes"):
        rows += fixes_markdown(result)
    if result.get("deepsi"):
        rows += ["## deepSI side by side", "",
                 "`benchmarks/bench_deepsi.py` (commands in `benchmarks/README.md`), test record, FIT_p on "
                 "the same time steps for every model (deepSI has no p = 0), training time on this machine "
                 "(loaded: other jobs shared its 2 cores, so times are comparable within a run only).", ""]
        for bench in result["deepsi"]:
            rows += deepsi_markdown(bench)
        rows += [DEEPSI_TEXT, ""]
    if result["noise"]:
        rows += ["## Noisy frames", "",
                 "FIT_1 and FIT_8 (median over seeds) against the noise level (fraction of the frames' "
                 "standard deviation); scored against the clean test frames and against the noisy ones.", ""]
        for name, n in result["noise"].items():
            for kind, label in (("fit_clean", "against clean frames"), ("fit_noisy", "against noisy frames")):
                if kind not in n or not any(k in NOISE_METHODS for k in n[kind]):
                    continue  # only the floors are stored (--part floors): no curve to draw
                levels = list(next(iter(n[kind].values())))
                rows += [f"### `{name}`, {label}", "",
                         "| method | " + " | ".join(f"FIT_1 @ {lv}" for lv in levels) + " | "
                         + " | ".join(f"FIT_8 @ {lv}" for lv in levels)
                         + f" | RMS error ratio p=8, {levels[-1]} / {levels[0]} | seeds |",
                         "| --- " * (2 * len(levels) + 3) + "|"]
                for k, per in n[kind].items():
                    f1 = [f"{per[lv]['median'][1]:.1f}" for lv in levels]
                    f8 = [f"{per[lv]['median'][8]:.1f}" for lv in levels]
                    # FIT = 100 (1 - RMS error): the ratio of errors is the relative degradation
                    ratio = (100 - per[levels[-1]]["median"][8]) / (100 - per[levels[0]]["median"][8])
                    rows.append(f"| {k} | " + " | ".join(f1 + f8) + f" | {ratio:.2f} | {per[levels[0]]['n_seeds']} |")
                rows.append("")
            rows += [f"![{name} noise](figures/suite_noise_{name}.png)", "",
                     "Anchor (Beintema et al. 2021, ball in a box, simulation NRMS from 5 % to 100 % noise): "
                     "SUBNET 7.08 % -> 9.27 % (ratio 1.31), a Wahlström-style auto-encoder 7.77 % -> "
                     "13.10 % (ratio 1.69).", ""]
        rows += [NOISE_TEXT, ""]
    return "\n".join(rows) + "\n"


def components_markdown(result):
    """The p = 1 floor: PCA projections at several sizes, the auto-encoder's reconstruction, the cost."""
    floors = {n: f for n, f in result["floors"].items() if "pca_k" in f}
    sizes = list(next(iter(floors.values()))["pca_k"])
    rows = ["## The p = 1 floor: PCA components and the auto-encoder", "",
            "Every one-step frame of the deep model is decoded from features and mapped back "
            "through the PCA, so its FIT_1 is bounded by the FIT of the PCA projection of the "
            "true frame, and in practice by the auto-encoder's reconstruction (FIT_0); the naive "
            "predictor's FIT_1 is the previous frame. Medians over seeds on the table's test steps. "
            "*PCA-k*: the test frames' projection on the training PCA's k components. *residual / "
            "change at 50*: the training frames' mean squared PCA-50 residual over their mean squared "
            "frame-to-frame change (the criterion of `pca_components=\"auto\"`, which takes the "
            "fewest components bringing it to 0.1: *auto k*, min - max over seeds).", "",
            "| system | seeds | naive FIT_1 | " + " | ".join(f"PCA-{k}" for k in sizes)
            + " | residual / change at 50 | auto k |", "| --- " * (len(sizes) + 5) + "|"]
    for name, f in floors.items():
        auto = f.get("auto_components", [])
        rows.append(f"| `{name}` | {len(f['seeds'])} | {f['naive_1']:.2f} | "
                    + " | ".join(f"{f['pca_k'][k]:.2f}" for k in sizes)
                    + f" | {f['train_residual_over_previous'].get('50', float('nan')):.3f} | "
                    + (f"{min(auto)} - {max(auto)}" if auto else "-") + " |")
    rows.append("")
    if result.get("components"):
        rows += ["The plain default (`identify(train, \"joint\", order=2)`, no validation data) with only "
                 "`pca_components` changed, on the test record: FIT_0 is the auto-encoder's reconstruction, "
                 "the ceiling of its FIT_1. Median over the seeds named; time is the median wall time of one "
                 "identification on the loaded machine.", "",
                 "| system | seeds | model | FIT_0 | FIT_1 | FIT_2 | FIT_4 | FIT_8 | time (s) |",
                 "| --- " * 9 + "|"]
        for name, c in result["components"].items():
            for k, s in c["fit_percent"].items():
                m = s["median"]
                f0 = f"{m[0]:.2f}" if k != "naive" else "-"
                rows.append(f"| `{name}` | {len(c['seeds'])} | {k} | {f0} | {m[1]:.2f} | {m[2]:.2f} | {m[4]:.2f} "
                            f"| {m[8]:.2f} | {c['wall_time_s'][k]:.1f} |")
        rows.append("")
    for name, by_level in result.get("noise_components", {}).items():
        rows += [f"### `{name}`: fewer components against pixel noise", "",
                 "`joint+val` on the noisy records with `pca_components` = k, FIT against the clean test frames; "
                 "*chosen*: the first k within 0.1 of the best mean FIT_1..8 on the noisy validation record "
                 "(`select`'s rule).", "",
                 "| noise | seeds | model | FIT_1 | FIT_8 | validation FIT_1..8 (mean) | chosen |", "| --- " * 7 + "|"]
        for level, n in by_level.items():
            for k, s in n["fit_clean"].items():
                val = f"{np.mean(n['fit_val'][k]['median'][1:]):.2f}" if k in n["fit_val"] else "-"
                chosen = f"{n['chosen'].count(k)} of {len(n['seeds'])}" if k in n["fit_val"] else "-"
                rows.append(f"| {level} | {len(n['seeds'])} | {k} | {s['median'][1]:.2f} | {s['median'][8]:.2f} "
                            f"| {val} | {chosen} |")
        levels = list(by_level)
        if len(levels) >= 2:
            lo, hi = by_level[levels[0]]["fit_clean"], by_level[levels[-1]]["fit_clean"]
            rows += [""] + [f"- {k}: 8-step RMS error ratio {levels[-1]} / {levels[0]} = "
                            f"{(100 - hi[k]['median'][8]) / (100 - lo[k]['median'][8]):.2f}" for k in lo if k in hi]
        rows.append("")
    rows += [COMPONENTS_TEXT, ""]
    return rows


def _study_head(name, seeds, time_column):
    """A study's system heading and its FIT_p table head, p = 1..8 (and a time column)."""
    extra = " time (s) |" if time_column else ""
    return [f"### `{name}` (seeds {', '.join(map(str, seeds))})", "",
            "| method | " + " | ".join(f"p={p}" for p in HORIZONS[1:]) + " |" + extra,
            "| --- " * (len(HORIZONS) + time_column) + "|"]


def disturbance_markdown(result):
    """The output disturbance study: FIT_p of each model with and without it, its coefficients and their cost."""
    rows = ["## An output disturbance model", "",
            "`output_disturbance=\"persistent\"` on the table's models: the p-step prediction adds c_p times the "
            "residual of the measured frame at t - p (the frame minus the model's reconstruction of it), c_p fitted "
            "by least squares on the training record (`DynamicModel`'s Notes). Each model is fitted once with it; "
            "the same model without its coefficients is the table's (same settings and seed), so every row is "
            "scored on the same test steps, and N4SID gets the same correction as the deep models. Median FIT_p on "
            "the test records; *c_1 .. c_4*: the coefficients' medians; *time*: median seconds to fit the "
            "coefficients beside the median training time.", ""]
    for name, d in result["disturbance"].items():
        fits, times = d["fit_percent"], d["wall_time_s"]
        rows += _study_head(name, d["seeds"], time_column=False)
        order = [k for m in DISTURBANCE_MODELS for k in (m, f"{m} persistent")] + ["naive"]
        for k in order:
            rows.append(f"| {k} | " + " | ".join(f"{m:.1f}" for m in fits[k]["median"][1:]) + " |")
        rows.append("")
        for method, rivals in (("joint", ("n4sid", "naive")), ("joint+val", ("n4sid", "naive")),
                               ("joint persistent", ("n4sid persistent", "n4sid", "naive")),
                               ("joint+val persistent", ("n4sid persistent", "n4sid", "naive"))):
            lost, worst = _beats(fits, method, rivals)
            against = "N4SID (with and without the correction) and naive" if len(rivals) == 3 else "N4SID and naive"
            # _beats compares with the best rival at each p: "trails the best of", not "trails each of"
            rows.append(f"- `{method}` " + (f"trails the best of {against} (median) at p = {', '.join(map(str, lost))}, "
                                            f"by up to {worst:.2f} points" if lost
                                            else f"beats {against} (median) at every p = 1..8"))
        for m in DISTURBANCE_MODELS:
            rows.append(f"- `{m}`: c_1 .. c_4 {', '.join(f'{c:.2f}' for c in d['coef_median'][m][:4])}, fitted in "
                        f"{times[f'{m} coefficients']:.1f} s beside {times[f'{m} persistent']:.1f} s of training")
        rows.append("")
    return rows + [disturbance_text(result), ""]


def fixes_markdown(result):
    """The fixes study: candidates with the correction on, on the systems where the corrected default loses."""
    rows = ["## Where the corrected default loses: candidate fixes", "",
            "Each candidate is the plain default with `output_disturbance=\"persistent\"` and one change "
            "(the first row is the corrected default itself), trained without validation data; N4SID is shown "
            "with and without the same correction. *chosen on validation*: the candidate of `latent_dim` x "
            "`loss_horizon` (rows 1-4) that `sd.select`'s rule picks on the validation record (the first within "
            "0.1 of the best mean FIT_1..8), scored on the test record; its time is the four fits'. Median FIT_p "
            "on the test records.", ""]
    for name, d in result["fixes"].items():
        fits, times = d["fit_percent"], d["wall_time_s"]
        rows += _study_head(name, d["seeds"], time_column=True)
        for k in list(PERSISTENT_FIXES) + ["chosen on validation", "n4sid persistent", "n4sid", "naive"] + [
                k for k in fits if k.endswith("shrunk to the mean frame")]:
            t = times.get(k)
            rows.append(f"| {k} | " + " | ".join(f"{m:.2f}" for m in fits[k]["median"][1:]) +
                        f" | {'-' if t is None else f'{t:.0f}'} |")
        rows.append("")
        for k in list(PERSISTENT_FIXES) + ["chosen on validation"]:
            lost, worst = _beats(fits, k, ("n4sid persistent", "n4sid", "naive"))
            rows.append(f"- `{k}` " + (f"trails N4SID or naive (median) at p = {', '.join(map(str, lost))}, "
                                       f"by up to {worst:.2f} points" if lost
                                       else "beats N4SID (with and without the correction) and naive (median) at "
                                            "every p = 1..8"))
        rows.append(f"- chosen on validation: {', '.join(f'`{c}`' for c in d['chosen'])}")
        best = max(PERSISTENT_FIXES, key=lambda k: fits[k]["median"][8])
        shrunk = fits.get("joint persistent, shrunk to the mean frame")
        rows += [f"- p = 8: the best candidate `{best}` {fits[best]['median'][8]:.2f}, N4SID with the correction "
                 f"{fits['n4sid persistent']['median'][8]:.2f}"
                 + (f", the mean training frame {d['mean_frame']:.2f}" if d.get("mean_frame") is not None else "")
                 + (f", the corrected default shrunk to the mean frame {shrunk['median'][8]:.2f}" if shrunk else "")
                 + "; per seed, FIT_0 (the reconstruction) of the corrected default: "
                 + ", ".join(f"{v:.2f}" for v in _seed_values(result, "fixes", name, "joint persistent", 0)), ""]
    return rows


def _seed_values(result, kind, name, method, p):
    """FIT_p of ``method`` on ``name`` in each per-seed record of ``kind``, in seed order."""
    return [r["fit_percent"][method][p] for r in sorted(result.get("_records", {}).get(kind, []), key=lambda r: r["seed"])
            if r["system"] == name]


def disturbance_text(result):
    """What the output disturbance study shows, every number read from its records (nothing typed by hand)."""
    d = result["disturbance"]
    seeds = sorted({len(v["seeds"]) for v in d.values()})

    def med(name, k, p):
        return d[name]["fit_percent"][k]["median"][p]

    wins = [n for n in d if not _beats(d[n]["fit_percent"], "joint persistent", ("n4sid persistent", "n4sid", "naive"))[0]]
    loses = {n: _beats(d[n]["fit_percent"], "joint persistent", ("n4sid persistent", "n4sid", "naive"))
             for n in d if n not in wins}
    # the largest median loss the correction causes anywhere (p = 1..8), per model
    harm = {m: max((med(n, m, p) - med(n, f"{m} persistent", p), n, p) for n in d for p in HORIZONS[1:])
            for m in DISTURBANCE_MODELS}
    first_zero = {n: next((p + 1 for p, c in enumerate(d[n]["coef_median"]["joint"]) if c < 0.01), None) for n in d}
    coef_t = [d[n]["wall_time_s"][f"{m} coefficients"] for n in d for m in DISTURBANCE_MODELS]
    train_t = [d[n]["wall_time_s"][f"{m} persistent"] for n in d for m in ("joint", "joint+val")]
    rows = [f"What it shows ({'/'.join(map(str, seeds))} seeds a system; read from the records above):", "",
            "- **p = 1.** The residual the features leave is mostly the same in consecutive frames (c_1 of "
            "`joint`: " + ", ".join(f"{n} {d[n]['coef_median']['joint'][0]:.2f}" for n in d) + "), so the "
            "one-step prediction keeps it from the last frame: FIT_1 of `joint` without and with it, against "
            "naive's and corrected N4SID's: " + "; ".join(
                f"{n} {med(n, 'joint', 1):.1f} -> {med(n, 'joint persistent', 1):.1f} (naive {med(n, 'naive', 1):.1f}, "
                f"N4SID {med(n, 'n4sid persistent', 1):.1f})" for n in d) + ".",
            "- **Against N4SID given the same correction**, the corrected default beats it and naive at every "
            f"p = 1..8 on {', '.join(wins) or 'no system'}" + ("; not on " + "; ".join(
                f"{n} (p = {', '.join(map(str, lost))}, by up to {worst:.2f})" for n, (lost, worst) in loses.items())
                if loses else "") + ".",
            "- **It fades by the long horizons.** The coefficients of `joint` fall below 0.01 by p = " + ", ".join(
                f"{first_zero[n] or '>10'} ({n})" for n in d) + ". The largest median loss it causes at any "
            "p = 1..8: " + "; ".join(f"`{m}` {h:.2f} ({n}, p = {p})" if h > 0 else f"`{m}` none"
                                     for m, (h, n, p) in harm.items()) + ".",
            f"- **It costs {min(coef_t):.1f}-{max(coef_t):.1f} s a fit** (the least squares over the training "
            f"record), beside {min(train_t):.0f}-{max(train_t):.0f} s of deep training, on this loaded machine.",
            "- **The default since it was measured** (it was an option before): better on the paper's two "
            "experiments (`validation/disturbance_paper.py`, docs/figures/disturbance_paper.json) and on these systems, for the deep "
            "models and N4SID alike, so a comparison of the defaults stays like for like. The paper's recipe "
            "(`joint_paper`, `separate_paper`) pins it off: the paper's method has none, and it carries Table 1."]
    return "\n".join(rows)


def _load_rows(result, name, method):
    """(seed, FIT_p) of one method on one system, from the per-seed table records."""
    return [(r["seed"], r["fit_percent"][method]) for r in result.get("_table_rows", [])
            if r["system"] == name and method in r["fit_percent"]]


def deepsi_markdown(bench):
    st = bench["settings"]
    rows = []
    for name, r in bench["systems"].items():
        rows += [f"### `{name}`, seed {st['seed']}: deepSI {', '.join(st['models'])}, PCA {st['pca']}, "
                 f"budget {st['budget_minutes']:g} min, patience {st['patience']} x {st['val_freq']} iterations", "", "| model | " + " | ".join(f"p={p}" for p in r["horizons"])
                 + " | training time (s) |", "| --- " * (len(r["horizons"]) + 2) + "|"]
        for k, v in r["fit_percent"].items():
            rows.append(f"| {k} | " + " | ".join(f"{x:.1f}" for x in v) + f" | {r['train_time_s'][k]:.0f} |")
        rows.append("")
        for k, d in r["deepsi"].items():
            rows.append(f"- {k}: {d['iterations']} iterations (batch {d['batch_size']}, T = {d['T']}), "
                        f"stopped: {d['stopped']}; best validation NRMS {min(d['val_nrms']):.4f}.")
        rows.append("")
    return rows


def figures(result, folder):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from sysid_deep import plot
    except ImportError:
        print("matplotlib is not installed: no figures", file=sys.stderr)
        return
    for name, t in result["table"].items():
        fig = plot.fit_vs_horizon(t["fit_percent"], horizons=HORIZONS,
                                  title=f"{name}: FIT_p on test data ({len(t['seeds'])} seeds, median and range)")
        fig.savefig(os.path.join(folder, f"suite_{name}.png"), dpi=100, bbox_inches="tight")
        plt.close(fig)
    for name, n in result["noise"].items():
        if "fit_noisy" not in n:  # floors only (--part floors)
            continue
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for ax, p in zip(axes, (1, 8)):
            for kind, style in (("fit_clean", "-"), ("fit_noisy", ":")):
                for i, (k, per) in enumerate(n[kind].items()):
                    lv = list(per)
                    ax.plot([float(x) for x in lv], [per[x]["median"][p] for x in lv], style, marker="o",
                            color=f"C{i}", label=f"{k} ({'clean' if kind == 'fit_clean' else 'noisy'} target)")
            ax.set_xscale("log")
            ax.set_xlabel("noise std / frame std")
            ax.set_ylabel(f"FIT_{p} (%)")
            ax.set_title(f"{name}: FIT_{p} against the noise level")
            ax.grid(alpha=0.3)
        axes[1].legend(fontsize=7)
        fig.savefig(os.path.join(folder, f"suite_noise_{name}.png"), dpi=100, bbox_inches="tight")
        plt.close(fig)


#: what the floors show (written from the measurements; the numbers are in the table above it)
FLOORS_TEXT = """What they show:

- **p = 1 (pendulum, mountain car, ball).** The deep model's
  one-step FIT is its reconstruction's (joint p=1 is within 0.2 of p=0), and the
  reconstruction through the two-feature auto-encoder is below what the previous frame
  gets at p = 1 when consecutive frames differ little. The PCA subspace is not what
  limits it (its projection is 1.8-3.8 points higher; more components do not help,
  next section); the 50-25-12-6-2 auto-encoder
  trained on the multi-step loss is. No change of the dynamics (the NARX, the loss
  horizon, restarts) can lift FIT_1 above FIT_0; a sharper decoder can
  (`refine_decoder=True`, below), at the price of long horizons where the future is
  uncertain, and so can a model of the residual the features leave, kept from the
  last measured frame (`output_disturbance="persistent"`, "An output disturbance
  model" below), at no price at long horizons.
- **Long horizons (acrobot; gym-pendulum on some seeds).** N4SID's 8-step prediction sits near the
  mean frame's FIT: a stable linear model's prediction decays towards the mean, which
  is the best constant guess under a squared error. The deep model draws a sharp thin
  rod (gym-pendulum, spinning fast) or a chaotic two-link arm (acrobot) and is charged
  twice for every misplaced one, once where it is drawn and once where it is missing,
  so at p = 8 it falls below the mean frame: FIT rewards the blur there (issue 16 has
  the decoded-state view, in which the sharp prediction is the useful one). A longer
  loss horizon teaches the model that blur (`loss_horizon=8`, below)."""

#: what the components study shows (written from the measurements above it)
COMPONENTS_TEXT = """What it shows:

- **The PCA is not the p = 1 floor on any system of the suite.** With 50 components
  the projection of the true frame is above the previous frame's FIT_1 everywhere, by
  1.2 (mountain car) to 6.1 points (the tile); it falls below naive only with 10
  components (pendulum, mountain car, ball). So no choice of the number of components
  lifts FIT_1 over naive where the defaults trail at p = 1 (pendulum, mountain car,
  ball): the PCA-50 projection is already 3.8 (pendulum), 1.2 (mountain car) and 2.0
  (ball) points above naive.
- **The auto-encoder is the floor.** The deep model's FIT_1 is its reconstruction's
  FIT_0 to within 0.1 (0.4 on the tile, 0.5 on the acrobot; the table's medians), and
  FIT_0 sits 1.4-3.8 points below the PCA-50
  projection. Twice the components raise the PCA-100 projection by 0.4 (ball), 0.25
  (mountain car) and 2.1 points (pendulum; 5 seeds) but FIT_0 by 0.15, 0.04 and 0.01 (3 seeds)
  and the tile's by 0.00 (seed 0), at 1.45-1.55 times the CPU time per iteration
  (300-iteration fits interleaved three times, ball and pendulum; the wall times in the
  table are of a loaded machine and not comparable); they lift the ball by 0.15-0.26
  at every p but cost the pendulum 0.5 at p = 8. The two features and the decoder's
  25-unit last layer bound the reconstruction, not the PCA (as `docs/state.md` found on
  the tile: 100 and 200 components move its FIT_1 by -0.05 and
  -0.11; on the acrobot and gym-pendulum, seed 0, FIT_0 moves by +0.05 and -0.04). The reconstruction's squared error is the PCA residual plus the error within
  the 50 components (the table's medians: 4.4 RMS points on the ball, 2.6 on mountain
  car, 6.1 on the pendulum); a decoder that reproduced every further component
  exactly and kept that error would reach FIT_0 95.6 on the ball and 97.4 on mountain
  car, still below naive (95.8 and 97.8), and 93.9 on the pendulum (naive 93.2). Where
  the defaults trail at p = 1, that error within the PCA subspace is the floor; the
  levers are the decoder (`refine_decoder=True`, below, lifts the ball's FIT_1 to 96.7
  and the pendulum's to 94.4 at the price of long horizons) and the residual's own
  predictor (`output_disturbance="persistent"`: 97.8 and 94.4, the long horizons
  unchanged), not the PCA.
- **`pca_components="auto"`** (the fewest components whose mean residual on the
  training frames is a tenth of their mean squared frame-to-frame change) picks 25-73
  components on the paper's pendulum and the four other systems and 77-87 on the tile,
  for about 1.1 times a 50-component PCA's time (0.70 s against 0.66 s and 0.87 s
  against 0.76 s in two interleaved runs on the pendulum's 400 frames; the PCA is under
  1 % of an identification); training then costs what its number of components does
  (CPU time per iteration 0.83 times the default's on the ball at 32 components, 1.07
  times on the pendulum at 56). It stays an option, not the default: it changes the paper's
  tile to about 80 components, and at 100 the tile is equal to the default to 0.09 at
  every p (seed 0, above; `docs/state.md`: FIT_1 91.14 against 91.19) for about 1.5
  times the CPU per iteration, so it fails the rule for a default change (better, or
  equal and cheaper, on both paper experiments); and on the systems where
  it takes fewer components (ball, mountain car, gym-pendulum) the PCA is not the floor
  either way. The paper's recipe (`paper.py`) keeps 50 components.
- **Under pixel noise the components are the lever.** Fewer components filter the
  noise: with 100 % noise the ball's FIT_8 is 90.0 with 50 components and 91.3 with
  25, and `select`'s rule on the noisy validation record picks 25 at 5 % noise (3 of 3
  seeds) and 10 or 25 at 100 % (2 and 1 of 3). Chosen so, the 8-step error ratio from
  5 % to 100 % noise is 1.60 against 1.81 with 50 components fixed: better than the
  Wahlström-style auto-encoder of Beintema et al. (1.69), not yet SUBNET's 1.31.

**The floor, per system where the table's goal is not met** (the table's 5-seed medians):

- `pendulum`, p = 1: FIT_0 93.2 equals naive's 93.2 (joint FIT_1 93.1, 0.07 short);
  within the PCA-50 subspace the reconstruction errs by 6.1 RMS points, which alone
  caps FIT_0 at 93.9 however many components. p = 7-8 (0.2 short of N4SID): N4SID's
  prediction decays towards the mean frame (91.4; N4SID 90.6, joint 90.4).
- `mountain-car`, p = 1: FIT_0 97.2 against naive 97.8; the error within PCA-50
  (2.6) caps FIT_0 at 97.4, below naive.
- `acrobot`, p = 1-8 (at most 0.33 short of N4SID): N4SID sits at the mean frame's
  level (94.6 at p = 8, mean frame 94.7); the deep model's sharp chaotic arm scores
  below it, while its FIT_0 (95.3) is above naive's FIT_1 (93.8).
- `ball`, p = 1: FIT_0 95.1 against naive 95.8; the error within PCA-50 (4.4) caps
  FIT_0 at 95.6, below naive."""

#: what the candidate fixes show (the numbers are the tables above it)
DEFAULTS_TEXT = """No candidate is better everywhere, so the defaults stay (the rule of the team: a
default changes only when it is better or equal on the paper's two experiments and not
worse on the other systems):

- `refine_decoder=True` lifts the ball at every horizon (p = 1: 96.7, above the previous
  frame's 95.8) and the pendulum's p = 1 (94.4, above naive's 93.2), but costs the
  pendulum 2.7 points at p = 8, gym-pendulum 1.1 and the acrobot 0.3: the decoder refit
  on the one-step cost is sharp, and a sharp frame at an uncertain horizon loses FIT.
- `loss_horizon=8` gives gym-pendulum and the acrobot their long horizons (FIT_8 94.6 and
  94.7 against 93.8 and 93.9), and costs the ball 0.5-0.9 points at every p and the
  pendulum 0.4 at p = 8.
- `latent_dim=4` helps gym-pendulum (whose frames also show the torque arrow) and the
  acrobot by about 0.5 at p = 8, and costs the pendulum 2.2 points there and the ball 0.5.

With validation data a user can choose per system instead of per package:
`sd.select(train, val, "joint", {"refine_decoder": [False, True]}, horizons=range(1, 9))`
(the last row of each table, where measured)."""

#: what the peer comparison shows
DEEPSI_TEXT = """Where the goal is not met: **on the ball, CNN_SUBNET given a fair budget beats ours at
every horizon**, by 0.4 points at p = 1 to 2.0 at p = 8 (95.4-96.3 against 95.0-94.3),
after 110 minutes of training against our 10 seconds (about 680 times as long). That
run (seed 0, its documented settings: batch 64, T = 20, state dimension 4, encoder
window 5; validation every 50 iterations; its result file is
`docs/figures/deepsi_cnn_ball_seed0.json`) ran at `nice -n 5` beside three helpers'
jobs (load 5-10 on the 2 cores): 1.0-1.9 s an iteration (0.66 s in a 2-minute probe on
the idle machine), 5000 iterations in the 110-minute cap. Its validation NRMS fell from 1.02 to 0.30 in the first 500
iterations and then slowly (0.27 after 1500, 0.23 after 3000, 0.213 at 5000, its best
at the last check), so the cap ended it near, not at, its plateau; more time would
widen its lead. Why it wins: our one-step FIT is capped by the auto-encoder's
reconstruction through 50 PCA components and a 2-feature bottleneck (FIT_0 95.1
against the PCA projection's 97.7, the floors section above), while CNN_SUBNET decodes
pixels from a 4-dimensional state with a convolutional decoder and no PCA, trained on
20-step simulation errors (its FIT rises with p up to p = 6: its encoder reads a
window of past frames, and its one-step prediction is its least accurate). The 88-minute run of the previous session
bought only 150 iterations at load 25-31 (FIT_8 84.5) and is replaced by this one.
CNN_SUBNET was not run on the other five systems: at 51 x 51 pixels an iteration costs
about 1.3 s idle, and a run of this length per system and seed is hours of machine
time. SUBNET on PCA scores trains faster per iteration, but its validation NRMS, a
free-run simulation over the 600-step validation record, first rises while the training
NRMS falls (50 scores: 1.01 to 1.18 over 1900 iterations; 10 scores: above 1 for 400
iterations, then falling to 0.73 after 1300, when its 25 minutes ended) and needs
thousands of iterations to come down: the previous session's 12-minute run on 10
scores (10 325 iterations) reached 0.55 and FIT_8 91.3 against our 94.4, still
improving.

**CNN_SUBNET on the paper's pendulum** (seed 0, the same settings and patience, a
70-minute cap; run from commit ff8ba1e at load 2-10 beside other jobs, 2.5 s an
iteration; `docs/figures/deepsi_cnn_pendulum_seed0.json`): it stopped on its own
patience after 1100 iterations (71 minutes). Its validation NRMS was best at iteration
100 (0.956) and stayed at 0.96-1.18 after, while its training loss fell from 0.95 to
about 0.53. Its predictions are the mean image at every horizon (test FIT 91.44 at
p = 1, 91.39 from p = 2 on): ours (joint+val) beats it at p = 1..7 (93.18 to 91.46)
and trails it at p = 8 (91.21 against 91.39), where the mean frame itself is ahead of
our model on this seed. This is not yet what CNN_SUBNET can do here: the ball's run
left the mean image after about 500 iterations, this one had not after 1100, and a
fair run needs a longer patience than these 20 checks and hours of machine time. An
earlier attempt at load 10-18 (7 s an iteration) was stopped after 300 iterations.

**SUBNET on 10 PCA scores of all six systems** (seed 0, 10 minutes each, two runs beside
four other agents' jobs, load average 10-18; the last tables of this section): it wins
where the mean frame wins, and only there. Its validation NRMS, a free-run simulation of
the validation record, was lowest at its first check (after 100 iterations) on all but
the ball and rose after it, so the model it keeps predicts little more than the mean
frame: its FIT_p is flat in p and within 0.1 of the mean training frame's FIT on the
pendulum (91.4), gym-pendulum (94.8), mountain car (95.5) and acrobot (94.4), 0.4 below
it on the tile. That level beats our sharp predictions on the acrobot at every p (by 0.4
at p = 1 to 1.0, as N4SID does: the long-horizon floor above), on gym-pendulum at
p = 5-8 (by 0.1 to 1.1) and on the pendulum at p = 8 (by 0.2); ours
wins at every other horizon and on the tile and mountain car throughout, in 1-2.5
minutes of training against its 10. On the ball SUBNET did learn the dynamics (its
validation NRMS fell from 1.01 to 0.53 over 13 900 iterations, still falling at the
cap; FIT_p 92.6 at p = 1 to 91.2 at p = 8, far above the mean frame's 81.5) and ours
wins at every p (95.0 to 94.4). Like the runs above, these show deepSI's first
minutes, not its best."""

#: what the noise study shows
NOISE_TEXT = """Where the goal is not met: **the relative degradation on the ball is 1.81 (denoising 1.76),
not SUBNET's 1.31** (the 8-step RMS error ratio between 100 % and 5 % noise, against clean
frames; Beintema et al.'s Wahlström-style auto-encoder: 1.69), and the denoising option
does not change it. The floors show where it comes from. Every prediction lies in the
PCA subspace fitted to the noisy training frames; that subspace still holds a point
close to each clean frame (the bound row loses 2.7 points at 100 % noise), but what
the encoder is given is the projection of the *noisy* frame, which loses 5.4 points
(PCA projection row), and the model's FIT_1 at 100 % noise sits at that projection's
level: the camera noise that survives the 50 components reaches the features. The
denoising option corrupts inputs that are already noisy and keeps those noisy frames as
its targets (a user has no clean ones), so it teaches robustness to more noise, not the
removal of the noise there is. Fewer components filter more (seed 0, 100 % noise: the
projection on 10 components keeps 93.0 against 50 components' 92.1, but at 5 % noise
94.2 against 97.7), so `pca_components` chosen on validation data is the lever, and it
is measured above ("fewer components against pixel noise"): chosen by `select`'s rule on
the noisy validation record, the ratio is 1.60 (3 seeds) instead of 1.81, below the
Wahlström-style auto-encoder's 1.69 and still above SUBNET's 1.31. The measures differ (their simulation NRMS over long records, our
FIT_8 on 600-frame records), so the ratio is the comparison, not the levels."""


PAGE_HEAD = """# A suite of image systems

`sysid_deep.suite.load_system(name, seed=0, n_frames=None)` returns the training,
validation and test records (`IdData`, seeds `seed`, `seed + 1000`, `seed + 2000`) of
six systems seen through a camera. `sysid_deep.suite.SYSTEMS[name]` states each one's
record length, frame shape, inputs, sample time and excitation.

| name | plant | frames | input | excitation |
| --- | --- | --- | --- | --- |
| `pendulum` | the paper's Exp. 1 (arm in the horizontal plane) | 400 x 51 x 51 | torque | multilevel with a drift (`experiments.pendulum`) |
| `tile` | the paper's Exp. 2 (moving tile) | 601 x 51 x 51 | increments `dx, dy` | random walk pulled to the centre |
| `gym-pendulum` | Gymnasium `Pendulum-v1` (gravity) | 600 x 51 x 51 | torque in [-2, 2] | multilevel, uniform levels, mean hold 10 samples |
| `mountain-car` | Gymnasium `MountainCarContinuous-v0` | 600 x 51 x 51 | force in [-1, 1] | multilevel, uniform levels, mean hold 20 samples |
| `acrobot` | Gymnasium `Acrobot-v1` | 600 x 51 x 51 | elbow torque in {-1, 0, 1} | multilevel over the three torques, mean hold 5 samples |
| `ball` | ball in a box (Beintema, Tóth, Schoukens 2021) | 600 x 25 x 25 | force `ux, uy` in [-1, 1] | white, uniform |

Decisions where the sources are silent:

- **Gymnasium frames** are rendered by the environment, converted to gray, area-averaged
  to 51 x 51 and inverted (`1 - gray`), so the background is 0 and the plant bright as in
  the paper's frames. Mountain car's frames are 400 x 600, so they are squeezed
  horizontally. The pendulum's renderer draws an arrow for the last torque: it stays,
  as a camera would see it.
- **Acrobot's discrete actions** (0, 1, 2) are recorded as the torque they apply,
  `u = action - 1`: one physical input column rather than a three-column one-hot code,
  whose columns sum to one (collinear for N4SID and the input scaling).
- **Episodes** do not end a record: the mountain car passing its flag or the acrobot's
  tip rising above the bar would terminate an episode; the plant goes on.
- **Excitation**: white inputs barely move the Gymnasium plants (mountain car is
  underpowered, the pendulum and the acrobot average a white torque out), so they
  get held random levels. The ball keeps the white input of Beintema et al. (deepSI's
  `action_space.sample()`).
- **The ball in a box** is reimplemented from their description and deepSI's
  `Ball_in_box` system: unit mass in the unit square, wall potential
  `1/(200 x) + 1/(200 (1 - x))` per axis, viscous friction
  `gamma = F_max Ts / 0.1`, `F_max = 0.25`, `Ts = 2 pi / 20`, ZOH input integrated by
  10 Runge-Kutta steps per sample (checked against `scipy.integrate.solve_ivp` in
  `tests/test_suite.py`), drawn as a paraboloid blob of radius 0.22. 600 frames per
  record, where they used longer records.

Methods (`validation/suite.py`): `joint` is `identify(train, "joint", order=2)` with
the package defaults and no validation data, `joint+val` the same with
`validation_data=val`, `n4sid` N4SID on the PCA scores with its order from the
singular values, `naive` the previous frame; deep models use `random_state=seed`.
Every FIT_p is on the test record, every model scored by `compare` on the same time
steps.

The page is built from committed data: `docs/figures/suite_records.json` holds one
record per system, seed and part (FIT_p of every method, wall times, iterations; the
floors), the runs that computed them (command, commit, machine and load), and the
medians of the sections whose per-seed records were not kept; each deepSI run is its
own `docs/figures/deepsi_*.json`. `python validation/suite.py --from-records` rebuilds
this page and its figures from them without training (`tests/test_suite.py` checks that
the committed page is what they give). The commands that recompute them (each run's
own command, commit, times and load are in the records' `runs`):

```bash
R=docs/figures/suite_records.json
nice -n 10 python validation/suite.py --seeds 5 --part table --records $R
nice -n 10 python validation/suite.py --seeds 2 --part disturbance --records $R
nice python validation/suite.py --seeds 3 --part defaults --systems pendulum ball gym-pendulum acrobot --jobs 2 --records $R
nice python validation/suite.py --seeds 3 --part noise --noise-systems ball --jobs 2 --records $R
nice -n 10 python validation/suite.py --seeds 3 --part floors --noise-systems ball --jobs 2 --records $R
nice -n 10 python validation/suite.py --seeds 3 --part components --systems ball mountain-car pendulum --jobs 2 --records $R
nice -n 10 python validation/suite.py --seeds 1 --part components --systems tile --records $R
nice -n 10 python validation/suite.py --seeds 3 --part noise-components --noise-systems ball --jobs 2 --records $R
nice -n 5 python benchmarks/bench_deepsi.py --systems ball --models cnn --budget-minutes 110 --val-freq 50 \
    --patience 20 --out docs/figures/deepsi_cnn_ball_seed0.json
nice -n 15 python benchmarks/bench_deepsi.py --systems ball --models subnet --pca 50 --budget-minutes 30 \
    --val-freq 100 --patience 40 --out docs/figures/deepsi_subnet_ball_pca50_seed0.json
nice -n 15 python benchmarks/bench_deepsi.py --systems ball --models subnet --pca 10 --budget-minutes 25 \
    --val-freq 100 --patience 40 --out docs/figures/deepsi_subnet_ball_pca10_seed0.json
nice -n 10 python benchmarks/bench_deepsi.py --systems pendulum tile gym-pendulum --models subnet --pca 10 \
    --budget-minutes 10 --val-freq 100 --patience 40 --out docs/figures/deepsi_subnet_six_pca10_part1_seed0.json
nice -n 10 python benchmarks/bench_deepsi.py --systems mountain-car acrobot ball --models subnet --pca 10 \
    --budget-minutes 10 --val-freq 100 --patience 40 --out docs/figures/deepsi_subnet_six_pca10_part2_seed0.json
python validation/suite.py --from-records
```

Every part reads and extends the per-seed cache (`results/suite/cache`, not committed;
one file per system, seed and part), so the same commands with more seeds complete
the records, `--records` writes the cache's records to the committed file, and
`--jobs` runs the (system, seed) tasks in parallel through joblib (a dask cluster
takes them under `joblib.parallel_config(backend="dask")`)."""


def _commit():
    """The checkout's commit (with ``+dirty`` when tracked files differ from it), or None outside git."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("+dirty" if dirty else "")


def _read_runs(cache):
    path = os.path.join(cache, "runs.json")
    if not os.path.exists(path):
        return []
    with open(path) as fh:
        return json.load(fh)


def run_logged(tasks, jobs, log, cache, command):
    """:func:`run` the tasks, and add a run block to ``cache/runs.json`` if any record was computed.

    The block says what computed the new records: the command, the commit, the start
    and end (UTC), how many records were computed, and the machine at the start
    (:func:`sysid_deep.machine.describe`, with its load) and its load at the end.
    """
    block = {"command": command, "commit": _commit(), "started": time.strftime("%Y-%m-%d %H:%M", time.gmtime()),
             "machine": describe()}
    computed = run(tasks, jobs, log)  # by this run: other runs may add to the same cache meanwhile
    if computed:
        block.update(finished=time.strftime("%Y-%m-%d %H:%M", time.gmtime()), computed=computed,
                     load_at_end=round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None)
        runs = _read_runs(cache) + [block]
        with open(os.path.join(cache, "runs.json"), "w") as fh:
            json.dump(runs, fh, indent=1)


def page(records, runs, summaries, deepsi, command, out, machine=None):
    """Write ``suite.md`` and its figures (``out/figures``) from per-seed records; return the sections.

    ``deepsi``: paths of ``benchmarks/bench_deepsi.py`` results, in page order (those
    that exist). ``machine``: when given, the sections are also written to
    ``out/suite.json`` with it (a run from the cache; the committed records carry
    their runs' machines themselves).
    """
    result = aggregate(records, (summaries or {}).get("sections"))
    result["_table_rows"] = records.get("table", [])
    result["_records"] = records
    result["_runs"] = runs
    result["_summaries_source"] = (summaries or {}).get("source")
    result["deepsi"] = []
    for path in deepsi:
        if os.path.exists(path):
            with open(path) as fh:
                result["deepsi"].append(json.load(fh))
    text = markdown(result, command)
    for k in ("_table_rows", "_records", "_runs", "_summaries_source", "_summaries"):
        result.pop(k, None)
    figs = os.path.join(out, "figures")
    os.makedirs(figs, exist_ok=True)
    if machine is not None:
        result["machine"] = machine
        with open(os.path.join(out, "suite.json"), "w") as fh:
            json.dump(result, fh, indent=1)
    with open(os.path.join(out, "suite.md"), "w") as fh:
        fh.write(text)
    figures(result, figs)
    return result


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="CI-sized smoke run")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--systems", nargs="+", default=list(SYSTEMS), choices=list(SYSTEMS))
    p.add_argument("--part", choices=("table", "noise", "all", "defaults", "select", "components", "noise-components", "floors",
                                       "disturbance", "fixes", "horizon", "page"), default="all",
                   help="what to compute before writing the page (page: only rebuild it from the cache)")
    p.add_argument("--noise-systems", nargs="+", default=["ball", "pendulum"], choices=list(SYSTEMS))
    p.add_argument("--out", default=None, help="folder of suite.md (and, from the cache, suite.json; default "
                   "docs/, results/suite_quick/ with --quick)")
    p.add_argument("--deepsi", nargs="+", default=None,
                   help="results of benchmarks/bench_deepsi.py to put on the page, in order (files that exist; "
                   "default: docs/figures/deepsi_*.json in name order)")
    p.add_argument("--jobs", type=int, default=1, help="(system, seed) runs at a time, through joblib "
                   "(-1: one per core)")
    p.add_argument("--cache", default=None, help="per-run results (default results/suite[_quick]/cache)")
    p.add_argument("--records", default=None, metavar="PATH",
                   help="after the run, write the cache's per-seed records and runs to PATH (the committed ones: "
                   "docs/figures/suite_records.json), keeping PATH's summaries of sections the cache lacks")
    p.add_argument("--from-records", nargs="?", const=RECORDS, default=None, metavar="PATH",
                   help="rebuild the page and its figures from committed records (default "
                   "docs/figures/suite_records.json), without training or the cache")
    a = p.parse_args(argv)
    if a.quick and a.seeds == 5:
        a.seeds = 1
    run_dir = os.path.join(ROOT, "results", "suite" + ("_quick" if a.quick else ""))
    a.out = a.out or (run_dir if a.quick else os.path.join(ROOT, "docs"))
    deepsi = a.deepsi if a.deepsi is not None else sorted(glob.glob(os.path.join(ROOT, "docs", "figures",
                                                                                  "deepsi_*.json")))
    if a.from_records:
        records, runs, summaries = read_records(a.from_records)
        # the command that rebuilds the committed page, whatever folder this one is written to
        command = "python validation/suite.py --from-records " + os.path.relpath(os.path.abspath(a.from_records), ROOT)
        return page(records, runs, summaries, deepsi, command, a.out)
    cache = a.cache or os.path.join(run_dir, "cache")
    os.makedirs(cache, exist_ok=True)
    seeds = range(a.first_seed, a.first_seed + a.seeds)

    def log(msg):
        print(time.strftime("%H:%M:%S"), msg, flush=True)

    tasks = []
    if a.part in ("table", "all"):
        tasks += run_table(a.systems, seeds, a.quick, cache)
    if a.part == "defaults":
        tasks += run_defaults(a.systems, seeds, a.quick, cache)
    if a.part == "select":
        tasks += run_select(a.systems, seeds, a.quick, cache)
    if a.part == "components":
        tasks += run_components(a.systems, seeds, a.quick, cache)
    if a.part == "disturbance":
        tasks += run_disturbance(a.systems, seeds, a.quick, cache)
    if a.part == "fixes":
        tasks += run_fixes(a.systems, seeds, a.quick, cache)
    if a.part == "horizon":
        tasks += run_horizon(a.systems, seeds, a.quick, cache)
    if a.part == "noise-components":
        tasks += run_noise_components(a.noise_systems, seeds, a.quick, cache)
    if a.part == "floors":  # the references alone (no training): seconds per task
        tasks += run_table(a.systems, seeds, a.quick, cache, fits=False)
        tasks += run_noise(a.noise_systems, seeds, a.quick, cache, fits=False)
    if a.part in ("noise", "all"):
        tasks += run_noise([s for s in a.noise_systems if s in a.systems] if a.part == "all" else a.noise_systems,
                           seeds, a.quick, cache)
    command = ("python validation/suite.py " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    run_logged(tasks, a.jobs, log, cache, command)
    records, runs, summaries = load_cache(cache), _read_runs(cache), None
    if a.records:
        summaries = read_records(a.records)[2] if os.path.exists(a.records) else None
        write_records(a.records, records, runs, summaries)
        summaries = read_records(a.records)[2]
    return page(records, runs, summaries, deepsi, command, a.out, machine=describe() | {"quick": a.quick})


if __name__ == "__main__":
    main()
