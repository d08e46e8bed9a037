"""Every method on every system of the suite: one FIT_p table, a figure per system, noise curves.

Usage::

    # CI-sized smoke run (short records, few iterations, one seed; numbers are not results)
    python validation/suite.py --quick --out /tmp/suite

    # the committed table and figures (docs/suite.md, docs/figures/suite_*.png)
    nice python validation/suite.py --seeds 5 --part table
    # the noise curves, two (system, seed) tasks at a time
    nice python validation/suite.py --seeds 3 --part noise --noise-systems ball --jobs 2

    # the table's rows recomputed with the code of now, set beside the committed ones
    nice python validation/suite.py --seeds 1 --part check --systems pendulum ball

    # add the records a run computes to the committed file (they replace those of the same part, system, seed)
    nice python validation/suite.py --seeds 2 --part horizon --records docs/figures/suite_records.json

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


def _cached(path, compute, reuse=True):
    """The record at ``path`` if it exists and ``reuse``, else ``compute()`` stored there."""
    if reuse and os.path.exists(path):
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
    tasks = []
    for seed in seeds:  # seed-major: an interrupted run leaves whole seeds of every system
        for name in systems:
            path = os.path.join(cache, f"table_{name}_{seed}.json")
            compute = functools.partial(_table_record, name, seed, quick)
            tasks += [(path, compute, f"table {name} seed {seed}", _fit_line)] if fits else []
            tasks.append((os.path.join(cache, f"floors_{name}_{seed}.json"),
                          lambda name=name, seed=seed: floors(name, seed, quick), f"floors {name} seed {seed}",
                          _floors_line))
    return tasks


def _table_record(name, seed, quick):
    """The table's record of (``name``, ``seed``): every method of ``TABLE_METHODS`` with the code's defaults."""
    methods = _methods(quick)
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


def run_check(systems, seeds, quick, cache):
    """Tasks recomputing the table's record with the code of now (``--part check``), to set beside the records.

    A check is never read back from the cache (:data:`NEVER_CACHED`): each run trains
    again, and its records carry the commit they ran at (the run's stamp). The page
    compares each with the rows it shows for the same system and seed (the current
    defaults' rows, :func:`table_rows`): bit-identical, or the largest difference.
    """
    return _tasks("check", systems, seeds, cache, lambda name, seed: _table_record(name, seed, quick))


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


def _level_tasks(kind, what, systems, seeds, cache, compute, line):
    """One task per (seed, system, noise level of :data:`NOISE_COMPONENT_LEVELS`), seed-major:
    ``compute(name, seed, level)``, cached as ``{kind}_{name}_{seed}_{level}.json`` and logged as ``what``."""
    return [(os.path.join(cache, f"{kind}_{name}_{seed}_{level:g}.json"), functools.partial(compute, name, seed, level),
             f"{what} {name} seed {seed} level {level:g}", line)
            for seed in seeds for name in systems for level in NOISE_COMPONENT_LEVELS]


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
    constant guess of an unpredictable frame). ``a_p`` is not clipped: outside [0, 1] the
    prediction moves away from ``m`` or past it (the page reports the range). ``a_0 = 0``:
    the reconstruction is left as it is. A measurement, not a model of the package.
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


#: --part shrink: the default's predictions shrunk towards the mean training frame (a candidate
#: remedy for the long horizons, no training beyond the default's): label of each shrunk row
SHRUNK = " shrunk to the mean frame"


def run_shrink(systems, seeds, quick, cache):
    """Tasks of the shrink study: the default and N4SID, each also shrunk to the mean frame by ``_mean_blend``.

    ``(1 - a_p) yhat_p + a_p m``, with ``m`` the mean training frame and ``a_p`` fitted by
    least squares on the training record's p-step errors (as the output disturbance
    coefficients are): what a general post-hoc shrink would give, measured on every
    system (it is no option of the package). The default model is the loss-horizon
    study's ``loss_horizon=4`` fit (the same settings), read from the cache's models.
    """
    methods = _methods(quick)
    method, deep, _ = methods["joint"]
    default = f"joint loss_horizon={HORIZON_GRID[0]}"

    def compute(name, seed):
        train, val, test = load_system(name, seed=seed, n_frames=_frames(name, quick))
        models, times = {}, {}
        models["joint"], times["joint"] = _fit(default, (method, {**deep, "loss_horizon": HORIZON_GRID[0]}, False),
                                               train, val, seed, models=(os.path.join(cache, "models"), f"{name}_{seed}"))
        for label in ("n4sid", "naive"):
            models[label], times[label] = _fit(label, methods[label], train, val, seed)
        fit, _ = score(models, test)
        t0 = max(m.first_defined(p) for m in models.values() for p in HORIZONS)
        weights = {}
        for label in ("joint", "n4sid"):
            fit[label + SHRUNK], weights[label] = _mean_blend(models[label], train, test, t0)
        return {"system": name, "seed": seed, "fit_percent": fit, "wall_time_s": times, "mean_weight": weights,
                "output_disturbance": models["joint"].output_disturbance}

    return _tasks("shrink", systems, seeds, cache, compute)


#: --part shrinkage: the package's option ``shrinkage="mean"`` on every model of the table: the
#: label of each shrunk row is the model's label and this
SHRUNK_OPTION = " shrinkage=mean"


def run_shrinkage(systems, seeds, quick, cache):
    """Tasks of the shrinkage study: every model of the table with and without ``shrinkage="mean"``.

    The table's models (the defaults of now: the deep models and N4SID with
    ``output_disturbance="persistent"``, naive), the deep ones read from the cache's
    ``models`` folder under the output disturbance study's keys (``--part disturbance``
    trains them), and each again with the package's option ``shrinkage="mean"`` (weights
    fitted on the training record by ``model.with_shrinkage(train)``, which is the fit with
    the setting bit for bit), so every family is scored
    with and without it on the same steps: like for like.
    """
    methods = _methods(quick)

    def compute(name, seed):
        train, val, test = load_system(name, seed=seed, n_frames=_frames(name, quick))
        models, times, weights = {}, {}, {}
        for label in DISTURBANCE_MODELS:
            method, opts, with_val = methods[label]
            models[label], times[label] = _fit(
                f"{label} persistent", (method, {**opts, "output_disturbance": "persistent"}, with_val), train, val,
                seed, models=(os.path.join(cache, "models"), f"{name}_{seed}") if method == "joint" else None)
        models["naive"], times["naive"] = _fit("naive", methods["naive"], train, val, seed)
        for label in list(models):
            t = time.perf_counter()
            shrunk = models[label + SHRUNK_OPTION] = models[label].with_shrinkage(train)
            times[f"{label} weights"] = time.perf_counter() - t
            times[label + SHRUNK_OPTION] = times[label] + times[f"{label} weights"]
            weights[label] = shrunk.shrinkage_coef_.tolist()
        fit, _ = score(models, test)
        return {"system": name, "seed": seed, "fit_percent": fit, "wall_time_s": times, "weights": weights,
                "output_disturbance": models["joint"].output_disturbance}

    return _tasks("shrinkage", systems, seeds, cache, compute)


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

    def compute(name, seed, level):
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

    return _level_tasks("noisecomp", "noise components", systems, seeds, cache, compute,
                        lambda r: ", ".join(f"{k} FIT_8 {v[8]:.1f}" for k, v in r["fit_clean"].items())
                        + f"; chose {r['chosen']}")


#: --part noise-remedies: what limits the relative degradation under pixel noise, measured on
#: the same noisy records at the two ends of the curve: label -> (options beside joint+val's,
#: the corruption of ``denoising`` in multiples of the frames' noise std)
NOISE_REMEDY_FITS = {
    "joint+val": ({}, 0),
    "denoising": ({}, 1),
    "denoising at twice the noise": ({}, 2),
    "joint+val pca_components=10": ({"pca_components": 10}, 0),
}
OBSERVER_OPTION = " observer=scalar"


#: the post-hoc variants of each fitted model scored beside it (a variant that returns None does not apply)
NOISE_REMEDY_VARIANTS = {" without the correction": lambda m, train: m.without_disturbance(),
                         SHRUNK_OPTION: lambda m, train: m.with_shrinkage(train),
                         OBSERVER_OPTION: lambda m, train: m.with_observer(train)
                         if isinstance(m, sd.DeepDynamicalModel) else None}


def run_noise_remedies(systems, seeds, quick, cache):
    """Tasks of the noise remedies: each of :data:`NOISE_REMEDY_FITS` and N4SID at the ends of the noise curve.

    Every model is fitted on the noisy training record (the deep ones with the noisy
    validation record), and scored against the clean and the noisy test frames as it is,
    without its output disturbance correction (which reads the residual of a noisy
    frame) and with ``shrinkage="mean"`` fitted on the noisy training record: the three
    suspects are the PCA (fewer components), the correction, and the denoiser's
    corruption level; and with the latent state observer (``observer="scalar"``, the
    deep models), whose predictions start from filtered features instead of the encoded
    last frames. Fitted models are stored under ``cache/models``.
    """
    method, deep, _ = _methods(quick)["joint+val"]

    def compute(name, seed, level):
        (train, val, test), (ntrain, nval, ntest), s = _noisy_records(name, seed, level, quick)
        models, times = {}, {}
        for label, (extra, corrupt) in NOISE_REMEDY_FITS.items():
            opts = {**deep, **extra, **({"denoising": corrupt * s} if corrupt else {})}
            models[label], times[label] = _fit(label, (method, opts, True), ntrain, nval, seed,
                                               models=(os.path.join(cache, "models"), f"{name}_{seed}_{level:g}"))
        models["n4sid"], times["n4sid"] = _fit("n4sid", _methods(quick)["n4sid"], ntrain, nval, seed)
        for label in list(models):
            for suffix, variant in NOISE_REMEDY_VARIANTS.items():
                t = time.perf_counter()
                model = variant(models[label], ntrain)
                if model is not None:
                    models[label + suffix], times[label + suffix] = model, time.perf_counter() - t
        noisy, clean = score(models, ntest, test)
        return {"system": name, "seed": seed, "level": level, "noise_std": s, "fit_noisy": noisy,
                "fit_clean": clean, "wall_time_s": times,
                "coef": {k: m.disturbance_coef_.tolist() for k, m in models.items()
                         if m.disturbance_coef_ is not None and m.shrinkage is None
                         and not k.endswith(OBSERVER_OPTION)},
                "observer_gain": {k: m.observer_gain_ for k, m in models.items()
                                  if getattr(m, "observer_gain_", None) is not None}}

    return _level_tasks("noiseremedy", "noise remedies", systems, seeds, cache, compute,
                        lambda r: ", ".join(f"{k} FIT_8 {v[8]:.1f}" for k, v in r["fit_clean"].items()
                                            if k in NOISE_REMEDY_FITS or k == "n4sid"))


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


#: kinds of records that are never read back from the cache: a check is the code of now, run again
NEVER_CACHED = ("check",)


def _task(path, compute, stamp):
    """The task's record, and whether this call computed it (False: read from the cache).

    A computed record carries ``stamp`` (:func:`_stamp`: its run, commit and scale);
    one of :data:`NEVER_CACHED` is computed whether or not the cache has it.
    """
    reuse = os.path.basename(path).split("_", 1)[0] not in NEVER_CACHED
    with threadpool_limits(limits=1, user_api="blas"):
        fresh = not (reuse and os.path.exists(path))
        return _cached(path, lambda: {**compute(), **stamp}, reuse), fresh


def _stamp(block, quick):
    """What every record a run computes carries: its run (``started``), the commit, a dirty tree, the scale."""
    return {"run": block["started"], "commit": block["commit"], "dirty": block["dirty"], "quick": quick}


def run(tasks, jobs, log, stamp):
    """Run ``(path, compute, label, line)`` tasks (cached ones are read back), ``jobs`` at a time.

    Each task is one (system, seed[, level]) and writes its own cache file, so tasks are
    independent: joblib runs them in worker processes (or on a dask cluster, under
    ``joblib.parallel_config(backend="dask")``), and the log follows the tasks' order.
    The records computed carry ``stamp`` (:func:`_stamp`). Returns how many records
    were computed (not read back).
    """
    from joblib import Parallel, delayed

    results = Parallel(n_jobs=jobs, return_as="generator")(delayed(_task)(path, compute, stamp)
                                                            for path, compute, _, _ in tasks)
    computed = 0
    for (_, _, label, line), (r, fresh) in zip(tasks, results):
        log(f"{label}: {line(r)}")
        computed += fresh
    return computed


def _frames(name, quick):
    return 100 if quick else None


#: the kinds of per-seed records: the prefix of their cache files (``table_pendulum_0.json``)
KINDS = ("table", "floors", "defaults", "select", "components", "noisecomp", "noiseremedy", "noise", "noisefloors",
         "disturbance",
         "fixes", "horizon", "check", "shrink", "shrinkage")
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


#: the current defaults' rows in the output disturbance study's records: the table's method ->
#: its label there (the deep models and N4SID fitted with ``output_disturbance="persistent"``)
CURRENT_ROWS = {"joint": "joint persistent", "joint+val": "joint+val persistent", "n4sid": "n4sid persistent",
                "naive": "naive"}


def table_rows(records):
    """``(current, before)``: the table's per-seed rows with the package's defaults of now, and the older ones.

    A table record holds the ``output_disturbance`` its models were fitted with (records
    of runs before the setting existed hold none). The table shows the current default's
    rows: table records with it and, for the (system, seed) they lack, the output
    disturbance study's corrected rows (:data:`CURRENT_ROWS`), which are the same
    ``identify`` calls with the setting given explicitly (same settings and seeds).
    ``before``: the table records of an older default.
    """
    setting = sd.DeepDynamicalModel().output_disturbance
    current, before = [], []
    for r in records.get("table", []):
        (current if r.get("output_disturbance") == setting else before).append(r)
    have = {(r["system"], r["seed"]) for r in current}
    if setting == "persistent" and sd.N4SID().output_disturbance == setting:
        for r in records.get("disturbance", []):
            if (r["system"], r["seed"]) not in have:
                current.append({"system": r["system"], "seed": r["seed"], "output_disturbance": setting,
                                "from": "disturbance",
                                "fit_percent": {k: r["fit_percent"][v] for k, v in CURRENT_ROWS.items()},
                                "wall_time_s": {k: r["wall_time_s"][v] for k, v in CURRENT_ROWS.items()
                                                if v in r["wall_time_s"]}})
    return current, before


def _before_agrees(before, disturbance):
    """``(equal, compared)``: how many older table records equal the disturbance study's uncorrected rows bit for bit.

    None when no (system, seed) has both.
    """
    by_key = {(r["system"], r["seed"]): r["fit_percent"] for r in disturbance}
    pairs = [(r["fit_percent"], by_key[(r["system"], r["seed"])]) for r in before if (r["system"], r["seed"]) in by_key]
    if not pairs:
        return None
    return sum(all(old[k] == new[k] for k in old) for old, new in pairs), len(pairs)


def check_against(checks, rows):
    """Each check record (:func:`run_check`) against the row of the same system and seed in ``rows``.

    Returns ``(compared, unmatched)``: ``compared`` is ``[{"system", "seed", "from",
    "commit", "max_diff": {method: float}}]``, the largest absolute FIT difference
    (p = 0..8) per method (0.0: bit-identical) and the commit the check ran at
    (:func:`_commit_text`); ``unmatched`` the ``(system, seed)`` of the checks without a
    row to compare with. Raises ``ValueError`` naming the check if it has no method in
    common with its row (nothing compared is not "bit for bit").
    """
    by_key = {(r["system"], r["seed"]): r for r in rows}
    compared, unmatched = [], []
    for c in checks:
        row = by_key.get((c["system"], c["seed"]))
        if row is None:
            unmatched.append((c["system"], c["seed"]))
            continue
        common = [k for k in c["fit_percent"] if k in row["fit_percent"]]
        if not common:
            raise ValueError(f"check record of {c['system']!r} seed {c['seed']}: no method in common with the "
                             f"table's row (check: {sorted(c['fit_percent'])}, row: {sorted(row['fit_percent'])})")
        compared.append({"system": c["system"], "seed": c["seed"], "from": row.get("from", "table"),
                         "commit": _commit_text(c.get("commit"), c.get("dirty")),
                         "max_diff": {k: float(np.max(np.abs(np.subtract(c["fit_percent"][k], row["fit_percent"][k]))))
                                      for k in common}})
    return compared, unmatched


def _per_level(records):
    """``{system: {"seeds", "levels": {level: {kind: {label: summary}}}}}`` of per-seed noise records."""
    acc = {}
    for r in records:
        n = acc.setdefault(r["system"], {"seeds": set(), "levels": {}})
        n["seeds"].add(r["seed"])
        for kind in ("fit_clean", "fit_noisy"):
            for k, v in r[kind].items():
                n["levels"].setdefault(r["level"], {}).setdefault(kind, {}).setdefault(k, []).append(v)
    return {name: {"seeds": sorted(acc[name]["seeds"]),
                   "levels": {lv: {kind: {k: _summary(v) for k, v in per.items()} for kind, per in by.items()}
                              for lv, by in sorted(acc[name]["levels"].items())}}
            for name in SYSTEMS if name in acc}


def noise_remedies_markdown(result):
    """The noise remedies: each suspect's relative degradation (RMS error ratio) between the two noise levels."""
    rows = ["## What limits the relative degradation under noise", "",
            "Each suspect measured on the same noisy records at the two ends of the curve (`--part noise-remedies`): "
            "`joint+val` as it is; the denoising option corrupting the (already noisy) inputs by the frames' noise "
            "std and by twice it; 10 PCA components instead of 50 (fewer components filter more of the noise); "
            "N4SID; each also without the output disturbance correction (which adds the residual of a noisy frame) "
            "and with `shrinkage=\"mean\"` fitted on the noisy training record; the deep models also with the latent "
            "state observer (`observer=\"scalar\"`: predictions start from features filtered along the record, not "
            "from the encoded last frames; its gain fitted on the noisy training record). Median FIT_p against the clean "
            "test frames; the ratio is the RMS error's between the two levels (FIT = 100 (1 - RMS error), the "
            "relative degradation the goal is stated in), at p = 8 and p = 1, and at p = 8 against the noisy "
            "frames.", ""]
    subnet = _anchor_ratio("SUBNET")
    for name, n in result["noise_remedies"].items():
        levels = list(n["levels"])
        lo, hi = n["levels"][levels[0]], n["levels"][levels[-1]]
        rows += [f"### `{name}` (seeds {', '.join(map(str, n['seeds']))})", "",
                 "| method | " + " | ".join(f"FIT_{p} @ {lv:g}" for p in (1, 8) for lv in levels)
                 + " | ratio p=8 | ratio p=1 | ratio p=8, noisy frames |", "| --- " * (2 * len(levels) + 4) + "|"]
        ratios = {}
        bases = [k for k in lo["fit_clean"] if not any(k.endswith(suf) for suf in NOISE_REMEDY_VARIANTS)]
        for k in [b + suf for b in bases for suf in ("", *NOISE_REMEDY_VARIANTS) if b + suf in lo["fit_clean"]]:
            ratios[k] = _error_ratio(lo["fit_clean"][k], hi["fit_clean"][k])
            cells = [f"{n['levels'][lv]['fit_clean'][k]['median'][p]:.2f}" for p in (1, 8) for lv in levels]
            rows.append(f"| {k} | " + " | ".join(cells) + f" | {ratios[k]:.2f} | "
                        f"{_error_ratio(lo['fit_clean'][k], hi['fit_clean'][k], 1):.2f} | "
                        f"{_error_ratio(lo['fit_noisy'][k], hi['fit_noisy'][k]):.2f} |")
        # N4SID's small ratio is a model that is poor at every level (its FIT_8 stays near the mean frame's)
        best = min((k for k in ratios if not k.startswith("n4sid")), key=ratios.get)
        base = ratios["joint+val"]
        c1 = {lv: float(np.median([r["coef"]["joint+val"][0] for r in result["_records"].get("noiseremedy", [])
                                   if r["system"] == name and r["level"] == lv])) for lv in (levels[0], levels[-1])}
        rows += ["", f"- `joint+val`: ratio {base:.2f} against SUBNET's {subnet:.2f}. The best of the deep models "
                 f"here: `{best}`, {ratios[best]:.2f} (" + ("at or below" if ratios[best] <= subnet else "still above")
                 + " SUBNET's), FIT_8 at the highest level "
                 f"{hi['fit_clean'][best]['median'][8]:.2f} against `joint+val`'s "
                 f"{hi['fit_clean']['joint+val']['median'][8]:.2f}.",
                 f"- The correction does not amplify the noise; its gain vanishes with it: `joint+val`'s c_1 (median) "
                 f"is {c1[levels[0]]:.2f} at {levels[0]:g} and {c1[levels[-1]]:.2f} at {levels[-1]:g} (the residual of "
                 "a noisy frame is mostly noise, so least squares gives it little weight), so FIT_1 goes "
                 f"{lo['fit_clean']['joint+val without the correction']['median'][1]:.2f} -> "
                 f"{lo['fit_clean']['joint+val']['median'][1]:.2f} with it at {levels[0]:g} and "
                 f"{hi['fit_clean']['joint+val without the correction']['median'][1]:.2f} -> "
                 f"{hi['fit_clean']['joint+val']['median'][1]:.2f} at {levels[-1]:g}: the p = 1 ratio is "
                 f"{_error_ratio(lo['fit_clean']['joint+val'], hi['fit_clean']['joint+val'], 1):.2f} with it and "
                 f"{_error_ratio(lo['fit_clean']['joint+val without the correction'], hi['fit_clean']['joint+val without the correction'], 1):.2f}"
                 " without." + (" At p = 8 its coefficients are 0 on every record and the ratio is the model's own."
                                if all(r["coef"]["joint+val"][7] == 0 for r in result["_records"]["noiseremedy"]
                                       if r["system"] == name) else "")]
        for suffix, what in ((" without the correction", "Without the output disturbance correction"),
                             (SHRUNK_OPTION, "With the shrinkage"), (OBSERVER_OPTION, "With the observer")):
            pairs = [(k, ratios[k + suffix], ratios[k]) for k in bases if k + suffix in ratios]
            rows.append(f"- {what}: " + "; ".join(f"`{k}` {r:.2f} (as it is {r0:.2f})" for k, r, r0 in pairs) + ".")
        rows.append("- The denoiser's corruption: " + "; ".join(
            f"`{k}` {ratios[k]:.2f}" for k in ("joint+val", "denoising", "denoising at twice the noise") if k in ratios)
            + "; fewer components: `joint+val pca_components=10` "
            + (f"{ratios['joint+val pca_components=10']:.2f}" if "joint+val pca_components=10" in ratios else "-")
            + ".")
        gains = {lv: [r["observer_gain"][k] for r in result["_records"].get("noiseremedy", [])
                      if r["system"] == name and r["level"] == lv for k in r.get("observer_gain", {})
                      if k == "joint+val" + OBSERVER_OPTION] for lv in (levels[0], levels[-1])}
        if all(gains.values()):
            rows.append(f"- The observer's gain (`joint+val`, median): {np.median(gains[levels[0]]):.2f} at "
                        f"{levels[0]:g} and {np.median(gains[levels[-1]]):.2f} at {levels[-1]:g} (1 trusts the "
                        "encoded frame, 0 the NARX's prediction of it).")
        rows.append("")
    return rows


def aggregate(records, summaries=None):
    """The page's sections (medians and ranges over seeds) from per-seed ``records`` (:func:`load_cache`).

    ``summaries``: sections without per-seed records, ``{section: aggregated}`` (see
    :data:`SECTION_KINDS`).
    """
    current, before = table_rows(records)
    result = {"table": _per_system(current), "table_before": _per_system(before), "noise": {},
              "defaults": _per_system(records.get("defaults", []))}
    result["check"], result["check_unmatched"] = check_against(records.get("check", []), current)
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
    result["horizon"] = _per_system(records.get("horizon", []))
    result["shrink"] = _per_system(records.get("shrink", []))
    for name, d in result["shrink"].items():
        rows = [r["mean_weight"] for r in records["shrink"] if r["system"] == name]
        d["weight_median"] = {k: np.median([w[k] for w in rows], axis=0).tolist() for k in rows[0]}
    result["noise_remedies"] = _per_level(records.get("noiseremedy", []))
    result["shrinkage"] = _per_system(records.get("shrinkage", []))
    for name, d in result["shrinkage"].items():
        rows = [r["weights"] for r in records["shrinkage"] if r["system"] == name]
        d["weight_median"] = {k: np.median([w[k] for w in rows], axis=0).tolist() for k in rows[0]}
    for name, d in result["horizon"].items():
        rows = sorted((r for r in records["horizon"] if r["system"] == name), key=lambda r: r["seed"])
        d["chosen"] = {c: [r["chosen"][c] for r in rows] for c in HORIZON_CHOICES}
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
                 "holds them, less fields no section reads; each says its scale, `quick`, and those computed "
                 "since records were stamped also their run's start, `run`, its `commit` and whether its tree was "
                 "`dirty`), the runs that computed them (command, commit, "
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


def _record_key(kind, r):
    return kind, r["system"], r["seed"], r.get("level")


def _run_key(run):
    """What names a run block: its command, commit and start (the committed blocks may carry a hand-added note)."""
    return run["command"], run["commit"], run["started"]


def _of_run(r, run):
    """Whether record ``r`` was computed by ``run`` (its stamp, :func:`_stamp`, names the run's start and commit)."""
    return "run" in r and (r["run"], _commit_text(r["commit"], r["dirty"])) == (run["started"], run["commit"])


def merge_records(committed, cached, run):
    """``(records, runs, summaries)``: the committed records with those ``run`` computed added, these replacing.

    ``committed`` is :func:`read_records`' triple, ``cached`` the cache's ``(records,
    runs)`` and ``run`` the block of the run whose records are merged (None: it computed
    none). Only the records stamped with ``run`` are taken (:func:`_of_run`): an older
    record of the cache never replaces a committed one. Such a record replaces the
    committed one of the same kind, system, seed (and noise level); the committed
    records stay otherwise, so a run of one part adds to the committed file instead of
    replacing it. Runs: the committed ones, then ``run`` unless one of the same command,
    commit and start is among them. Raises ``ValueError`` if the merged records would mix
    the quick scale with the full one (every record says its scale, ``quick``).
    """
    (old, old_runs, summaries), (new, _) = committed, cached
    merged = {}
    for kind, rows in old.items():
        for r in rows:
            merged[_record_key(kind, r)] = r
    for kind, rows in new.items():
        for r in rows:
            if run is not None and _of_run(r, run):
                merged[_record_key(kind, r)] = r
    scales = {r.get("quick") for r in merged.values()}
    if len(scales) > 1:
        raise ValueError(f"records: the merged records would mix scales (quick: {sorted(map(str, scales))}); "
                         "a quick run's records go to a records file of quick runs only")
    records = {}
    for (kind, *_), r in merged.items():  # the committed order, the run's new records after it
        records.setdefault(kind, []).append(r)
    known = {_run_key(r) for r in old_runs}
    return records, list(old_runs) + ([run] if run is not None and _run_key(run) not in known else []), summaries


def read_records(path):
    """``(records, runs, summaries)`` of a file written by :func:`write_records`."""
    with open(path) as fh:
        d = json.load(fh)
    return d["records"], d["runs"], d.get("summaries")


#: FIT differences (points) smaller than this count as equal in every verdict of the page (they
#: print as 0.00: e.g. the last bits of a least-squares weight near zero, not a change)
EQUAL_TOL = 0.005
#: the page's statement of that rule
EQUAL_TEXT = f"differences under {EQUAL_TOL} points of FIT count as equal"


def _untied(d):
    """``d`` (FIT differences) with those under :data:`EQUAL_TOL` in size set to 0: the one rule of equality."""
    d = np.asarray(d, dtype=float)
    return np.where(np.abs(d) < EQUAL_TOL, 0.0, d)


def _beats(fit, method, rivals):
    """Horizons p >= 1 where ``method``'s median is below the best rival's median (:func:`_untied`), and the
    largest shortfall."""
    med = {k: np.asarray(v["median"]) for k, v in fit.items()}
    best_rival = np.max([med[r] for r in rivals if r in med], axis=0)
    short = _untied(best_rival[1:] - med[method][1:])
    return [p for p, d in zip(HORIZONS[1:], short) if d > 0], float(short.max())


def markdown(result, command):
    counts = {part: sorted({len(t["seeds"]) for t in result[part].values()}) for part in ("table", "defaults")}
    noise_seeds = sorted({v["n_seeds"] for n in result["noise"].values() for per in n["fit_clean"].values()
                          for v in per.values()})
    rows = [PAGE_HEAD.replace("DEEPSI_COMMANDS\n", "".join(_deepsi_command(b) + "\n" for b in result.get("deepsi", []))),
            "", f"Regenerate: `{command}`", "",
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
        rows += table_markdown(result)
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
        rows += ["", floors_text(result), ""]
    if result.get("floors") and any("pca_k" in f for f in result["floors"].values()):
        rows += components_markdown(result)
    if result.get("defaults"):
        rows += ["## Where the plain default lost before the correction, and candidate fixes", "",
                 "Measured before 0.3.0 (no output disturbance model, for the candidates and the plain rows alike). "
                 "Median FIT_p on the test records over the seeds named (the plain `joint` and "
                 "`joint+val` rows are the table of before, on the same seeds). Each candidate is the plain default "
                 "(no validation data) with one setting changed: `refine_decoder=True` (the decoder refit on "
                 "the one-step cost after training), `loss_horizon=8` (the multi-step loss over the 8 horizons "
                 "scored, not 4), `latent_dim=4` (four features).", ""]
        for name, d in result["defaults"].items():
            fits = _defaults_fits(result, name)
            times = dict(d["wall_time_s"])
            for k in ("joint", "joint+val"):
                if k in fits:  # the table's time unless the study timed its own run (a summary does)
                    times.setdefault(k, result["table_before"][name]["wall_time_s"][k])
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
        rows += [defaults_text(result), ""]
    if result.get("disturbance"):
        rows += disturbance_markdown(result)
    if result.get("fixes"):
        rows += fixes_markdown(result)
    if result.get("horizon"):
        rows += horizon_markdown(result)
    if result.get("shrink"):
        rows += shrink_markdown(result)
    if result.get("shrinkage"):
        rows += shrinkage_markdown(result)
    if result.get("deepsi"):
        rows += ["## deepSI side by side", "",
                 "`benchmarks/bench_deepsi.py` (commands in `benchmarks/README.md`), test record, FIT_p on "
                 "the same time steps for every model (deepSI has no p = 0), training time on this machine "
                 "(loaded: other jobs shared its 2 cores, so times are comparable within a run only).", ""]
        for bench in result["deepsi"]:
            rows += deepsi_markdown(bench)
        rows += [deepsi_text(result), ""]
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
                     + ", ".join(f"{k} {lo:.2f} % -> {hi:.2f} % (ratio {hi / lo:.2f})"
                                 for k, (lo, hi) in ANCHORS.items()) + ".", ""]
        rows += [noise_text(result), ""]
    if result.get("noise_remedies"):
        rows += noise_remedies_markdown(result)
    return "\n".join(rows) + "\n"


def _verdict(fit, method, rivals, against):
    """One line: where ``method``'s median trails the best of ``rivals`` (p = 1..8), or that it beats them all."""
    lost, worst = _beats(fit, method, rivals)
    # _beats compares with the best rival at each p: "trails the best of", not "trails each of"
    return f"`{method}` " + (f"trails the best of {against} (median) at p = {_span(lost)}, by up to {worst:.2f} points"
                             if lost else f"beats {against} (median) at every p = 1..8")


def _span(ps):
    """``[2, 3, 4, 8]`` -> ``"2-4, 8"``."""
    runs = []
    for p in ps:
        if runs and p == runs[-1][-1] + 1:
            runs[-1].append(p)
        else:
            runs.append([p])
    return ", ".join(f"{r[0]}-{r[-1]}" if len(r) > 2 else ", ".join(map(str, r)) for r in runs)


def failures(table, method, rivals=("n4sid", "naive")):
    """``{system: (horizons, largest shortfall)}`` where ``method``'s median trails the best rival's."""
    out = {}
    for name, t in table.items():
        lost, worst = _beats(t["fit_percent"], method, rivals)
        if lost:
            out[name] = (lost, worst)
    return out


def table_markdown(result):
    """The main table: the package's defaults of now against N4SID (its default, corrected) and naive."""
    table, before = result["table"], result.get("table_before", {})
    sources = {r.get("from", "table") for r in result.get("_current_rows", [])}
    rows = ["## FIT_p on the test records", "",
            "The package's defaults of now (version " + sd.__version__ + "): `identify(train, \"joint\", order=2)` "
            "(`joint`; `joint+val` with `validation_data=val`) and `identify(train, \"n4sid\")`, both with "
            "`output_disturbance=\"persistent\"` (the default since 0.3.0: N4SID is corrected as the deep models "
            "are), and `naive`. Median over seeds (min - max in brackets); FIT in percent, p = 0..8."
            + (" These rows are the output disturbance study's corrected models (its `persistent` rows below: the "
               "same `identify` calls with the setting given explicitly, same seeds); their time is that study's "
               "training time (naive's was not timed)." if sources == {"disturbance"} else ""), ""]
    checks, unmatched = result.get("check", []), result.get("check_unmatched", [])
    if checks or unmatched:
        same = [c for c in checks if not any(c["max_diff"].values())]
        differ = [c for c in checks if any(c["max_diff"].values())]
        parts = ([", ".join(f"`{c['system']}` seed {c['seed']} (commit {c['commit']})" for c in same)
                  + " give these rows bit for bit"] if same else [])
        parts += [f"`{c['system']}` seed {c['seed']} (commit {c['commit']}) differs by up to "
                  + ", ".join(f"{v:.2g} ({k})" for k, v in c["max_diff"].items() if v) for c in differ]
        parts += [f"`{n}` seed {seed} has no row of the table to compare with" for n, seed in unmatched]
        rows += ["Recomputed (`--part check`: trained again by its run, never read back from a cache; the runs "
                 "are among those above): " + "; ".join(parts) + ".", ""]
    rows += ["**Verdict** (medians over seeds, p = 1..8, against the best of N4SID and naive at each p; here and in "
             f"every verdict below, {EQUAL_TEXT}):", ""]
    for method in ("joint", "joint+val"):
        lost = failures(table, method)
        wins = [n for n in table if n not in lost]
        rows.append(f"- `{method}` beats both at every p on " + (", ".join(f"`{n}`" for n in wins) or "no system")
                    + ("" if not lost else "; it trails on " + "; ".join(
                        f"`{n}` at p = {_span(ps)} (by up to {w:.2f})" for n, (ps, w) in lost.items())) + ".")
    studies = [title for key, title in (("horizon", "A loss horizon chosen from the data"),
                                        ("shrink", "Shrinking to the mean frame at long horizons")) if result.get(key)]
    if any(failures(table, m) for m in ("joint", "joint+val")):
        rows.append("- Where they trail, \"Why the defaults trail: the floors\" below says why"
                    + (", and " + " and ".join(f"\"{t}\"" for t in studies) + " measure general candidate remedies"
                       if studies else "") + ".")
    rows.append("")
    if before:
        agree = result.get("_before_agrees")
        old = {m: failures(before, m) for m in ("joint", "joint+val")}
        rows += ["Before 0.3.0 the defaults had no output disturbance model. That table (the records' `table` part, "
                 f"{'/'.join(sorted({str(len(t['seeds'])) for t in before.values()}))} seeds a system) is the "
                 "uncorrected `joint`, `joint+val` and `n4sid` rows of \"An output disturbance model\" below"
                 + (f", bit for bit on all {agree[1]} (system, seed)" if agree and agree[0] == agree[1] else
                    f" ({agree[0]} of {agree[1]} (system, seed) bit for bit)" if agree else "")
                 + ", so it is not repeated here. Against the uncorrected N4SID and naive:", ""]
        rows += [f"- `{m}` trailed " + ("; ".join(f"on `{n}` at p = {_span(ps)} (by up to {w:.2f})"
                                                  for n, (ps, w) in old[m].items()) or "nowhere") + "."
                 for m in old] + [""]
    for name, t in table.items():
        rows += [f"### `{name}` ({len(t['seeds'])} seeds: {', '.join(map(str, t['seeds']))})", "",
                 "| method | " + " | ".join(f"p={p}" for p in HORIZONS) + " | time (s) |",
                 "| --- " * (len(HORIZONS) + 2) + "|"]
        for k, s in t["fit_percent"].items():
            cells = [f"{m:.1f} ({lo:.1f} - {hi:.1f})" for m, lo, hi in zip(s["median"], s["min"], s["max"])]
            time_s = t["wall_time_s"].get(k)
            rows.append(f"| {k} | " + " | ".join(cells) + f" | {'-' if time_s is None else f'{time_s:.1f}'} |")
        rows.append("")
        rows += ["- " + _verdict(t["fit_percent"], m, ("n4sid", "naive"), "N4SID and naive")
                 for m in ("joint", "joint+val")]
        rows += ["", f"![{name}](figures/suite_{name}.png)", ""]
    return rows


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
    rows += [components_text(result), ""]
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
            against = "N4SID (with and without the correction) and naive" if len(rivals) == 3 else "N4SID and naive"
            rows.append("- " + _verdict(fits, method, rivals, against))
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
        rows += ["- " + _verdict(fits, k, ("n4sid persistent", "n4sid", "naive"),
                                 "N4SID (with and without the correction) and naive")
                 for k in list(PERSISTENT_FIXES) + ["chosen on validation"]]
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


#: the paper's two experiments among the suite's systems (a default changes only when it is
#: better on these and not worse on the others)
PAPER_SYSTEMS = ("pendulum", "tile")


def horizon_markdown(result):
    """The loss-horizon study: the corrected default at each loss horizon and the two choices between them."""
    grid = [f"joint loss_horizon={h}" for h in HORIZON_GRID]
    rows = ["## A loss horizon chosen from the data", "",
            f"A candidate remedy for the long horizons the default of now loses: the default (`loss_horizon="
            f"{HORIZON_GRID[0]}`, with the correction) beside `loss_horizon={HORIZON_GRID[-1]}`, and two choices "
            "between them by `sd.select`'s rule (the first within 0.1 of the best mean FIT_1..8): *" + HORIZON_CHOICES[0]
            + "* (both fitted on the training record, scored on the validation record: a user with validation "
            "data) and *" + HORIZON_CHOICES[1] + f"* (both fitted on its first {HORIZON_SPLIT:.0%}, scored on the "
            "rest, the chosen one fitted again on the whole record: what a default could do without validation "
            "data; its time is the three fits'). N4SID with the correction and naive are the rivals. Median FIT_p on "
            "the test records; times are medians of a loaded machine.", ""]
    current = {(r["system"], r["seed"]): r["fit_percent"] for r in result.get("_current_rows", [])}
    pairs = [(r["fit_percent"], current[(r["system"], r["seed"])]) for r in result.get("_records", {}).get("horizon", [])
             if (r["system"], r["seed"]) in current]
    if pairs:
        same = sum(mine[grid[0]] == row["joint"] and mine["n4sid"] == row["n4sid"] for mine, row in pairs)
        rows += [f"Its `loss_horizon={HORIZON_GRID[0]}` and N4SID rows are the table's bit for bit on {same} of "
                 f"{len(pairs)} (system, seed): fitted again by this study's run, the default of now gives the table.",
                 ""]
    study = result["horizon"]
    for name, d in study.items():
        fits, times = d["fit_percent"], d["wall_time_s"]
        rows += _study_head(name, d["seeds"], time_column=True)
        for k in grid + list(HORIZON_CHOICES) + ["n4sid", "naive"]:
            t = times.get(k)
            rows.append(f"| {k} | " + " | ".join(f"{m:.2f}" for m in fits[k]["median"][1:])
                        + f" | {'-' if t is None or k == 'naive' else f'{t:.0f}'} |")
        rows += [""] + ["- " + _verdict(fits, k, ("n4sid", "naive"), "N4SID and naive")
                        for k in grid + list(HORIZON_CHOICES)]
        rows += [f"- {c}: " + ", ".join(f"`{x.split('=')[-1]}`" for x in d["chosen"][c]) + " (seed by seed)"
                 for c in HORIZON_CHOICES] + [""]
    rows += [horizon_text(result), ""]
    return rows


def horizon_text(result):
    """What the loss-horizon study shows against the rule for a default change, read from its records."""
    study, default = result["horizon"], f"joint loss_horizon={HORIZON_GRID[0]}"
    labels = [f"joint loss_horizon={h}" for h in HORIZON_GRID[1:]] + list(HORIZON_CHOICES)
    return "\n".join([f"What it shows (against the default at each p = 1..8, medians; {EQUAL_TEXT}):", ""]
                     + _against_default(study, default, labels)[0])


def _against_default(study, default, labels, rivals=("n4sid", "naive")):
    """``(lines, meets)``: per candidate, where it beats ``rivals``, where it is worse than ``default``, and the
    rule's verdict (``meets[label]``: whether it meets the rule on these medians).

    The rule (TEAM): a default changes only when it is better on the paper's two
    experiments (:data:`PAPER_SYSTEMS`, or equal and cheaper) and not worse on the others;
    differences under :data:`EQUAL_TOL` count as equal (:func:`_untied`).
    """
    own = [n for n in study if not _beats(study[n]["fit_percent"], default, rivals)[0]]
    rows = [f"- the default (`{default}`) beats N4SID and naive at every p on {_names(own) if own else 'no system'} "
            f"({'/'.join(map(str, sorted({len(s['seeds']) for s in study.values()})))} seeds a system)."]
    meets_rule = {}
    for k in labels:
        d = {n: _untied(np.subtract(s["fit_percent"][k]["median"][1:], s["fit_percent"][default]["median"][1:]))
             for n, s in study.items()}
        worse = {n: v for n, v in d.items() if v.min() < 0}
        wins = [n for n in study if not _beats(study[n]["fit_percent"], k, rivals)[0]]
        paper = [n for n in PAPER_SYSTEMS if n in d]
        on_paper = ("better than the default on" if paper and all(d[n].min() >= 0 and d[n].max() > 0 for n in paper)
                    else "equal to the default on" if paper and all(not d[n].any() for n in paper)
                    else "not better than the default on")
        others = [n for n in worse if n not in PAPER_SYSTEMS]
        times = [(study[n]["wall_time_s"].get(k), study[n]["wall_time_s"].get(default)) for n in study]
        cost = [t / t0 for t, t0 in times if t is not None and t0]
        meets = meets_rule[k] = on_paper.startswith("better") and not others
        rows.append(
            f"- `{k}`: beats N4SID and naive at every p on {_names(wins) if wins else 'no system'}; "
            + ("not worse than the default anywhere" if not worse else "worse than the default on " + "; ".join(
                f"{n} (by up to {-v.min():.2f}, p = {int(np.argmin(v)) + 1})" for n, v in worse.items()))
            + (f"; {min(cost):.1f}-{max(cost):.1f} times the default's training time" if cost else "") + ". It "
            + ("meets" if meets else "fails") + " the rule for a default change: " + on_paper + " "
            + " and ".join(f"`{n}`" for n in paper) + " (the paper's experiments"
            + (", at a higher cost)" if on_paper.startswith("equal") else ")")
            + (f", worse on {_names(others)}" if others else ", not worse on the other systems") + ".")
    return rows, meets_rule


#: why the shrinkage stays off by default where the page says it meets the rule (design.md, Decisions)
SHRINKAGE_STAYS_OFF = (
    "- The option stays off by default although it meets the rule on these medians, for the reasons "
    "docs/design.md gives (Decisions): it moves the frames towards the mean frame rather than making the "
    "dynamics better (the decoded state of the paper's experiments does not improve with it), given to N4SID "
    "and naive as well it lifts them too (the like-for-like lines here), and as a default it would move every "
    "number of the reproduction.")


def shrink_markdown(result):
    """The shrink study: the default and N4SID with and without the shrink to the mean frame."""
    rows = ["## Shrinking to the mean frame at long horizons", "",
            "A second candidate remedy, with no training beyond the default's: each p-step prediction of the default "
            "(with its correction) moved along the line to the mean training frame m, (1 - a_p) yhat_p + a_p m, with "
            "a_p fitted by least squares on the training record's p-step errors (as the output disturbance "
            "coefficients are; a_0 = 0, the reconstruction is left as it is); N4SID given the same. The study "
            "before the option (the next section), with weights not limited to [0, 1]. Median FIT_p on the test records; *a_p*: the "
            "weights' medians.", "", _weights_text(result), ""]
    order = ["joint", "joint" + SHRUNK, "n4sid", "n4sid" + SHRUNK, "naive"]
    for name, d in result["shrink"].items():
        fits = d["fit_percent"]
        rows += _study_head(name, d["seeds"], time_column=False)
        rows += [f"| {k} | " + " | ".join(f"{m:.2f}" for m in fits[k]["median"][1:]) + " |" for k in order]
        rows += ["", "- " + _verdict(fits, "joint" + SHRUNK, ("n4sid", "naive"), "N4SID and naive"),
                 "- " + _verdict(fits, "joint" + SHRUNK, ("n4sid", "n4sid" + SHRUNK, "naive"),
                                 "N4SID (shrunk or not) and naive")]
        rows += [f"- `{m}`: a_1 .. a_8 " + ", ".join(f"{a:.2f}" for a in d["weight_median"][m][1:]) for m in
                 d["weight_median"]] + [""]
    rows += [f"What it shows (against the default at each p = 1..8, medians; {EQUAL_TEXT}):", ""]
    lines, meets = _against_default(result["shrink"], "joint", ["joint" + SHRUNK])
    rows += lines + [_paired_text(result, "shrink", "joint" + SHRUNK, "joint")]
    if any(meets.values()):
        rows.append(SHRINKAGE_STAYS_OFF)
    lost = failures(result["shrink"], "joint" + SHRUNK, ("n4sid", "n4sid" + SHRUNK, "naive"))
    rows += ["- Like for like (N4SID shrunk as well, as it is given the output disturbance model): "
             + ("it beats N4SID and naive at every p on every system" if not lost else "it trails on " + "; ".join(
                 f"`{n}` at p = {_span(ps)} (by up to {w:.2f})" for n, (ps, w) in lost.items()))
             + ".",
             "- This study's weights are not limited to [0, 1]; the package's option `shrinkage=\"mean\"` (the next "
             "section) limits them, and measures it on every model of the table."]
    return rows + [""]


def shrinkage_markdown(result):
    """The shrinkage study: every model of the table with and without the option ``shrinkage="mean"``."""
    study = result["shrinkage"]
    S = SHRUNK_OPTION
    rows = ["## Shrinkage towards the mean frame (the option)", "",
            "The package's option `shrinkage=\"mean\"` (a setting of the deep models, N4SID and naive; the mechanism "
            "is `DynamicModel`'s, the same for all): each p-step prediction, with its output disturbance correction, "
            "becomes (1 - a_p) yhat_p + a_p m, m the mean training frame, a_p the least-squares weight on the "
            "training record constrained to [0, 1] (p = 1..10, a_10 beyond; not the reconstruction, not `simulate`). "
            "Unlike the study above, whose weights were not limited, a weight is never negative nor above 1, so "
            "every prediction moves towards the mean frame. Every model of the table is scored with and without it "
            "(the same fitted model: training does not see the weights), so each family gets it: like for like. "
            f"Median FIT_p on the test records; *a_p*: the weights' medians; time: training and weights ({EQUAL_TEXT}).",
            ""]
    order = [k for m in TABLE_METHODS for k in (m, m + S)]
    plain, shrunk_rivals = ("n4sid", "naive"), ("n4sid" + S, "naive")
    every = ("n4sid", "n4sid" + S, "naive", "naive" + S)
    for name, d in study.items():
        fits = d["fit_percent"]
        rows += _study_head(name, d["seeds"], time_column=True)
        rows += [f"| {k} | " + " | ".join(f"{m:.2f}" for m in fits[k]["median"][1:])
                 + f" | {d['wall_time_s'][k]:.1f} |" for k in order]
        rows.append("")
        for m in ("joint", "joint+val"):
            rows += ["- " + _verdict(fits, m + S, plain, "N4SID and naive"),
                     "- " + _verdict(fits, m + S, shrunk_rivals, "N4SID shrunk and naive"),
                     "- " + _verdict(fits, m + S, every, "N4SID and naive, shrunk or not")]
        rows += [f"- `{m}`: a_1 .. a_8 " + ", ".join(f"{a:.2f}" for a in d["weight_median"][m][:8])
                 for m in d["weight_median"]] + [""]
    rows += [f"What it shows (medians, p = 1..8; {EQUAL_TEXT}):", ""]
    meets_any = False
    for m in ("joint", "joint+val"):
        lines, meets = _against_default(study, m, [m + S])
        meets_any |= any(meets.values())
        rows += lines[1:] + [_paired_text(result, "shrinkage", m + S, m)]
    if meets_any:
        rows.append(SHRINKAGE_STAYS_OFF)
    for rivals, what in ((plain, "N4SID and naive as they are"), (shrunk_rivals, "N4SID shrunk as well, naive as it is"),
                         (every, "N4SID and naive each shrunk or not, the best at each p")):
        for m in ("joint", "joint+val"):
            lost = failures(study, m + S, rivals)
            rows.append(f"- `{m}{S}` against {what}: " + (
                "beats them at every p on every system" if not lost else "trails on " + "; ".join(
                    f"`{n}` at p = {_span(ps)} (by up to {w:.2f})" for n, (ps, w) in lost.items())) + ".")
    for m in ("joint", "joint+val"):
        lost = failures(study, m, ("n4sid", "naive"))
        rows.append(f"- For comparison, neither shrunk: `{m}` against N4SID and naive " + (
            "beats them at every p on every system" if not lost else "trails on " + "; ".join(
                f"`{n}` at p = {_span(ps)} (by up to {w:.2f})" for n, (ps, w) in lost.items())) + ".")
    return rows + [""]


def _weights_text(result):
    """The range of the shrink's weights a_p (p = 1..8) over every seed and system, per model, and what it means."""
    records = result.get("_records", {}).get("shrink", [])
    models = list(records[0]["mean_weight"]) if records else []
    span = {m: (min(min(r["mean_weight"][m][1:]) for r in records), max(max(r["mean_weight"][m][1:]) for r in records))
            for m in models}
    med = {m: max((max(d["weight_median"][m][1:]), n) for n, d in result["shrink"].items()) for m in models}
    outside = [m for m, (lo, hi) in span.items() if lo < 0 or hi > 1]
    return ("The weights are not limited to [0, 1]; over every seed, system and p = 1..8 they range "
            + ", ".join(f"from {lo:.2f} to {hi:.2f} for `{m}` (median at most {med[m][0]:.2f}, on {med[m][1]})"
                        for m, (lo, hi) in span.items())
            + (". A negative a_p moves the prediction away from the mean frame and one above 1 past it, so \"towards "
               "the mean frame\" holds only where 0 <= a_p <= 1: not everywhere for " + _names(outside)
               if outside else ": every prediction is moved towards the mean frame") + ".")


def _paired_text(result, kind, label, default):
    """One line: per system, on how many seeds ``label`` is better than ``default`` (at some p = 1..8 and worse at
    none), worse (at some p) or equal, paired seed by seed in ``kind``'s records (:func:`_untied`)."""
    counts = {}
    for r in result.get("_records", {}).get(kind, []):
        d = _untied(np.subtract(r["fit_percent"][label][1:], r["fit_percent"][default][1:]))
        c = counts.setdefault(r["system"], [0, 0, 0])
        c[0 if d.min() >= 0 and d.max() > 0 else 1 if d.min() < 0 else 2] += 1
    return (f"- Seed by seed (`{label}` against `{default}` on the same seed, p = 1..8): better (at some p, worse at "
            "none) / worse (at some p) / equal on " + ", ".join(f"{n} {b}/{w}/{e}" for n, (b, w, e) in counts.items())
            + " seeds.")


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
                f"{n} (p = {_span(lost)}, by up to {worst:.2f})" for n, (lost, worst) in loses.items())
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
    """(seed, FIT_p) of one method on one system, from the per-seed table records of the older default."""
    return [(r["seed"], r["fit_percent"][method]) for r in result.get("_before_rows", [])
            if r["system"] == name and method in r["fit_percent"]]


def deepsi_files(folder):
    """The deepSI result files of ``folder`` the page shows, in name order: every ``deepsi_*.json``, so a new run's
    file is on the page when it is committed, with no edit here."""
    return sorted(glob.glob(os.path.join(folder, "deepsi_*.json")))


def _deepsi_command(bench):
    """The command that recomputes a deepSI result file, from the settings the file holds (its niceness is not kept).

    Every setting the file holds is written out (the file holds them all, ``vars`` of the
    benchmark's arguments), so a run with any setting off its default is recomputed as
    it ran; ``None`` and an unset flag are the benchmark's defaults, left out.
    """
    st = dict(bench["settings"], out=bench.get("_file", bench["settings"]["out"]))
    opts = []
    for key, value in st.items():
        flag = "--" + key.replace("_", "-")
        if value is None or value is False:
            continue
        opts.append(flag if value is True else f"{flag} {' '.join(map(str, value))}" if isinstance(value, list)
                    else f"{flag} {value:g}" if isinstance(value, float) else f"{flag} {value}")
    return "python benchmarks/bench_deepsi.py " + " ".join(opts)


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


def _names(names):
    """``["a", "b", "c"]`` -> "`a`, `b` and `c`"."""
    names = [f"`{n}`" for n in names]
    return " and ".join([", ".join(names[:-1]), names[-1]]) if len(names) > 1 else "".join(names)


def _med(section, name, method, p):
    """The median FIT_p of ``method`` on ``name`` in a section of :func:`aggregate`."""
    return section[name]["fit_percent"][method]["median"][p]


def _residual_cap(fit0, pca):
    """``(error within the subspace, FIT_0 cap)``: FIT_0 with the PCA residual removed, the rest kept.

    FIT = 100 (1 - |e| / |y - mean|) and the reconstruction's error is the PCA residual
    (orthogonal to the subspace) plus an error within it, so in FIT points
    ``(100 - FIT_0)^2 = (100 - PCA)^2 + w^2``: a decoder exact on every further component
    that kept the error ``w`` would reach ``100 - w``.
    """
    w = float(np.sqrt(max((100 - fit0) ** 2 - (100 - pca) ** 2, 0.0)))
    return w, 100 - w


def _trailed_naive_at_1(before, floors):
    """The systems where the uncorrected ``joint`` trailed the previous frame at p = 1 (the p = 1 floor's cases)."""
    return [n for n, (ps, _) in failures(before, "joint", ("naive",)).items() if 1 in ps and n in floors]


def _seeds(n):
    return f"{n} seed" + ("" if n == 1 else "s")


def _seed_list(seeds):
    return ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(map(str, seeds))


def floors_text(result):
    """What the floors show, every number read from the records (the floors, the table of now and of before)."""
    floors, table, before = result["floors"], result["table"], result.get("table_before", {})
    names = [n for n in floors if n in table]
    rows = ["What they show:", ""]
    trailed_1 = _trailed_naive_at_1(before, floors)
    if trailed_1:
        gap = [floors[n]["pca"] - _med(before, n, "joint", 0) for n in trailed_1]
        now_1 = [n for n, (ps, _) in failures(table, "joint").items() if 1 in ps]
        rows.append(
            "- **p = 1.** Without the correction (the defaults before 0.3.0) the deep model's one-step FIT is its "
            "reconstruction's (`joint` FIT_1 - FIT_0, medians: " + ", ".join(
                f"{n} {_med(before, n, 'joint', 1) - _med(before, n, 'joint', 0):+.2f}" for n in before)
            + "), and the reconstruction through the two-feature auto-encoder is below what the previous frame "
            f"gets at p = 1 when consecutive frames differ little: it trailed at p = 1 on {_names(trailed_1)}. The "
            f"PCA subspace is not what limits it (its projection is {min(gap):.1f}-{max(gap):.1f} points above "
            "FIT_0 there; more components do not help, next section); the 50-25-12-6-2 auto-encoder trained on "
            "the multi-step loss is. No change of the dynamics (the NARX, the loss horizon, restarts) can lift "
            "FIT_1 above FIT_0; a sharper decoder can (`refine_decoder=True`, below), at the price of long "
            "horizons where the future is uncertain, and so does the model of the residual the features leave, "
            "kept from the last measured frame (`output_disturbance=\"persistent\"`, the default now), at no price "
            "at long horizons: `joint` FIT_1 " + "; ".join(
                f"{n} {_med(before, n, 'joint', 1):.1f} -> {_med(table, n, 'joint', 1):.1f} (naive "
                f"{_med(table, n, 'naive', 1):.1f})" for n in trailed_1)
            + (". With it the defaults trail at p = 1 nowhere." if not now_1
               else f". With it they still trail at p = 1 on {_names(now_1)}."))
    lost = failures(table, "joint")
    if lost:
        rows.append(
            f"- **Long horizons ({_names(lost)}).** At p = 8 N4SID's prediction sits near the mean frame's FIT ("
            + "; ".join(f"{n}: N4SID {_med(table, n, 'n4sid', 8):.2f}, mean frame {floors[n]['mean_frame']:.2f}"
                        for n in lost if n in floors)
            + "): a stable linear model's prediction decays towards the mean, which is the best constant guess "
            "under a squared error. The deep model draws a sharp frame and is charged "
            "twice for every misplaced one, once where it is drawn and once where it is missing, so at p = 8 it "
            "scores " + "; ".join(f"{_med(table, n, 'joint', 8):.2f} ({n})" for n in lost)
            + ": FIT rewards the blur there (issue 16 has the decoded-state view, in which the sharp prediction "
            "is the useful one). A longer loss horizon teaches the model that blur (`loss_horizon=8`, below).")
    rows += ["", "**The floor, per system where the table's goal is not met** (`joint`, the 5-seed medians of the "
             "table above):", ""] if lost else []
    for n, (ps, w) in lost.items():
        f0, nv = _med(table, n, "joint", 0), floors[n]["naive_1"]
        rows.append(
            f"- `{n}`, p = {_span(ps)} (by up to {w:.2f} short of the best of N4SID and naive): at p = 8 N4SID "
            f"{_med(table, n, 'n4sid', 8):.2f} and `joint` {_med(table, n, 'joint', 8):.2f} against the mean "
            f"frame's {floors[n]['mean_frame']:.2f}; its reconstruction (FIT_0 {f0:.2f}) is "
            + ("level with" if abs(f0 - nv) < 0.05 else "above" if f0 > nv else "below")
            + f" the previous frame's FIT_1 ({nv:.2f})"
            + (", and it wins at p = 1: what it loses is the long horizons' blur, not the encoding." if 1 not in ps
               else "."))
    return "\n".join(rows)


#: Beintema et al. (2021), ball in a box: simulation NRMS (%) at 5 % and 100 % pixel noise
ANCHORS = {"SUBNET": (7.08, 9.27), "a Wahlström-style auto-encoder": (7.77, 13.10)}


def _anchor_ratio(name):
    lo, hi = ANCHORS[name]
    return hi / lo


def _error_ratio(lo, hi, p=8):
    """The relative degradation: RMS error ratio at horizon ``p`` (FIT = 100 (1 - RMS error))."""
    return (100 - hi["median"][p]) / (100 - lo["median"][p])


def components_text(result):
    """What the components study shows, every number read from the records."""
    floors = {n: f for n, f in result["floors"].items() if "pca_k" in f}
    before, table, comps = result.get("table_before", {}), result["table"], result.get("components", {})
    rows = ["What it shows:", ""]
    above = {n: f["pca_k"]["50"] - f["naive_1"] for n, f in floors.items()}
    lo, hi = min(above, key=above.get), max(above, key=above.get)
    sizes = next(iter(floors.values()))["pca_k"]
    below = {k: [n for n, f in floors.items() if f["pca_k"][k] < f["naive_1"]] for k in sizes}
    trailed_1 = _trailed_naive_at_1(before, floors)
    rows.append(
        ("- **The PCA is not the p = 1 floor on any system of the suite.** With 50 components the projection of "
         f"the true frame is above the previous frame's FIT_1 everywhere, by {above[lo]:.1f} ({lo}) to "
         f"{above[hi]:.1f} points ({hi})" if above[lo] > 0 else
         "- **With 50 components the projection of the true frame is below the previous frame's FIT_1 on "
         + _names([n for n in above if above[n] <= 0]) + "**")
        + "; fewer components fall below naive: " + "; ".join(
            f"{k} on {_names(ns)}" for k, ns in below.items() if ns) + "."
        + (f" So no choice of the number of components lifts FIT_1 over naive where the uncorrected defaults "
           f"trailed at p = 1 ({_names(trailed_1)}): the PCA-50 projection is already "
           + ", ".join(f"{above[n]:.1f} ({n})" for n in trailed_1) + " points above naive." if trailed_1 else ""))
    # the reconstruction (p = 0) is the same with and without the output disturbance model
    f0 = {n: _med(table, n, "joint", 0) for n in floors if n in table}
    gap = {n: floors[n]["pca"] - v for n, v in f0.items()}
    parts = []
    for n, c in comps.items():
        fp, k50, k100 = c["fit_percent"], "joint pca_components=50", "joint pca_components=100"
        if k50 not in fp or k100 not in fp or n not in floors or "100" not in floors[n]["pca_k"]:
            continue
        d = np.subtract(fp[k100]["median"], fp[k50]["median"])
        parts.append(f"{n}: the PCA-100 projection {floors[n]['pca_k']['100'] - floors[n]['pca_k']['50']:+.2f} "
                     f"({_seeds(len(floors[n]['seeds']))}), FIT_0 {d[0]:+.2f} and FIT_1..8 {d[1:].min():+.2f} to "
                     f"{d[1:].max():+.2f} ({_seeds(len(c['seeds']))}), wall time "
                     f"{c['wall_time_s'][k100] / c['wall_time_s'][k50]:.1f} x")
    caps = {n: _residual_cap(f0[n], floors[n]["pca"]) for n in trailed_1 if n in f0}
    levers = result.get("defaults", {})
    rows.append(
        "- **The auto-encoder is the floor.**"
        + (f" FIT_0 sits {min(gap.values()):.1f}-{max(gap.values()):.1f} points below the PCA-50 projection (the "
           "table's medians)." if gap else "")
        + (" Twice the components (100 against 50; the components study above, the floors' projections; wall times "
           "of a loaded machine): " + "; ".join(parts) + "." if parts else "")
        + " The two features and the decoder's 25-unit last layer bound the reconstruction, "
        "not the PCA (as `docs/state.md` found on the tile)."
        + (" The reconstruction's squared error is the PCA residual plus the error within the 50 components ("
           + ", ".join(f"{w:.1f} RMS points on {n}" for n, (w, _) in caps.items())
           + "); a decoder that reproduced every further component exactly and kept that error would reach FIT_0 "
           + ", ".join(f"{cap:.1f} on {n} (naive {floors[n]['naive_1']:.1f})" for n, (_, cap) in caps.items())
           + ". Where the uncorrected defaults trailed at p = 1, that error within the PCA subspace is the floor; "
           "the levers are the decoder (`refine_decoder=True`, below: FIT_1 "
           + ", ".join(f"{_med(levers, n, 'joint refine_decoder', 1):.1f} on {n}" for n in caps if n in levers)
           + ", at the price of long horizons) and the residual's own predictor (`output_disturbance=\"persistent\"`, "
           "the default now: FIT_1 " + ", ".join(f"{_med(table, n, 'joint', 1):.1f} on {n}" for n in caps)
           + ", the long horizons unchanged), not the PCA." if caps else ""))
    auto = {n: f["auto_components"] for n, f in floors.items() if f.get("auto_components")}
    if auto:
        fewer = [n for n, a in auto.items() if max(a) < 50]
        tile = comps.get("tile", {}).get("fit_percent", {})
        tile_diff = (np.max(np.abs(np.subtract(tile["joint pca_components=100"]["median"],
                                                tile["joint pca_components=50"]["median"])))
                     if "joint pca_components=100" in tile else None)
        rows.append(
            "- **`pca_components=\"auto\"`** (the fewest components whose mean residual on the training frames is "
            "a tenth of their mean squared frame-to-frame change) picks " + ", ".join(
                f"{min(a)}-{max(a)} ({n})" for n, a in auto.items())
            + " components; training then costs what its number of components does. It stays an option, not the "
            "default: it changes the paper's tile to " + (f"{min(auto['tile'])}-{max(auto['tile'])}" if "tile" in auto
                                                          else "more") + " components"
            + (f", and at 100 the tile is equal to the default to {tile_diff:.2f} at every p ("
               f"{_seed_list(comps['tile']['seeds'])}, above) at a higher cost" if tile_diff is not None else "")
            + ", so it fails the rule for a default change (better, or equal and cheaper, on both paper "
            "experiments); and on the systems where it takes fewer components (" + _names(fewer)
            + ") the PCA is not the floor either way. The paper's recipe (`paper.py`) keeps 50 components.")
    for name, by_level in result.get("noise_components", {}).items():
        levels = list(by_level)
        lo_l, hi_l = by_level[levels[0]], by_level[levels[-1]]
        grid = [k for k in hi_l["fit_val"]]
        fixed = next(k for k in grid if k.endswith("=50"))
        best = max(grid, key=lambda k: hi_l["fit_clean"][k]["median"][8])
        chosen = {lv: {k.split("=")[-1]: n["chosen"].count(k) for k in grid if n["chosen"].count(k)}
                  for lv, n in by_level.items()}
        r_fixed = _error_ratio(lo_l["fit_clean"][fixed], hi_l["fit_clean"][fixed])
        r_chosen = _error_ratio(lo_l["fit_clean"][NOISE_CHOSEN], hi_l["fit_clean"][NOISE_CHOSEN])
        ae = _anchor_ratio("a Wahlström-style auto-encoder")
        rows.append(
            f"- **Under pixel noise the components are the lever.** Fewer components filter the noise: with "
            f"{float(levels[-1]):.0%} noise the {name}'s FIT_8 is {hi_l['fit_clean'][fixed]['median'][8]:.1f} with 50 "
            f"components and {hi_l['fit_clean'][best]['median'][8]:.1f} with {best.split('=')[-1]}, and `select`'s "
            "rule on the noisy validation record picks " + "; ".join(
                f"{' or '.join(c)} at {float(lv):.0%} noise ({' and '.join(map(str, c.values()))} of "
                f"{len(by_level[lv]['seeds'])} seeds)" for lv, c in chosen.items())
            + f". Chosen so, the 8-step error ratio from {float(levels[0]):.0%} to {float(levels[-1]):.0%} noise is "
            f"{r_chosen:.2f} against {r_fixed:.2f} with 50 components fixed: "
            + ("better than" if r_chosen < ae else "not better than")
            + f" the Wahlström-style auto-encoder of Beintema et al. ({ae:.2f}), "
            + ("and SUBNET's" if r_chosen <= _anchor_ratio("SUBNET") else "not yet SUBNET's")
            + f" {_anchor_ratio('SUBNET'):.2f}.")
    return "\n".join(rows)


#: why each candidate fix of the plain default moves the numbers as it does (the numbers are generated)
DEFAULT_FIXES_WHY = {
    "joint refine_decoder": "the decoder refit on the one-step cost is sharp, and a sharp frame at an uncertain "
                            "horizon loses FIT",
    "joint loss_horizon=8": "the multi-step loss over 8 steps teaches the blur that FIT rewards where the frame 8 "
                            "steps ahead is unpredictable, and gives up sharpness where it is predictable",
    "joint latent_dim=4": "four features for a plant with two degrees of freedom (gym-pendulum's frames also show "
                          "the torque arrow)",
}


def _defaults_fits(result, name):
    """The defaults study's FIT summaries of ``name`` with the plain rows of the table of its time, same seeds."""
    d = result["defaults"][name]
    fits = dict(d["fit_percent"])
    seeds = set(d["seeds"])
    for k in ("joint", "joint+val"):
        per = [v for seed, v in _load_rows(result, name, k) if seed in seeds]
        if per:
            fits[k] = _summary(per)
    return fits


def defaults_text(result):
    """What the candidate fixes of the plain default show, every number read from the records."""
    fits = {n: _defaults_fits(result, n) for n in result["defaults"]}
    cands = [k for k in DEFAULT_FIXES if all(k in f for f in fits.values())]
    diff = {k: {n: np.subtract(f[k]["median"][1:], f["joint"]["median"][1:]) for n, f in fits.items() if "joint" in f}
            for k in cands}
    everywhere = [k for k in cands if all(np.all(d >= 0) for d in diff[k].values())]
    rows = [("No candidate is better everywhere, so the defaults stay" if not everywhere else
             f"{_names(everywhere)} is at least as good as the plain default at every p on every system measured")
            + " (the rule of the team: a default changes only when it is better or equal on the paper's two "
            "experiments and not worse on the other systems). FIT_1 / FIT_8 of each candidate minus the plain "
            "default's (medians, the seeds of the tables above), and the largest loss at any p = 1..8:", ""]
    for k in cands:
        worst = {n: (float(d.min()), int(np.argmin(d)) + 1) for n, d in diff[k].items()}
        rows.append(f"- `{k.split(' ', 1)[1]}`: " + "; ".join(
            f"{n} {d[0]:+.1f} / {d[-1]:+.1f}" + (f" (at worst {worst[n][0]:+.1f}, p = {worst[n][1]})"
                                                  if worst[n][0] < 0 else " (no loss)")
            for n, d in diff[k].items()) + f": {DEFAULT_FIXES_WHY[k]}.")
    rows += ["", "With validation data a user can choose per system instead of per package: "
             "`sd.select(train, val, \"joint\", {\"refine_decoder\": [False, True]}, horizons=range(1, 9))` "
             "(the last row of each table, where measured)."]
    return "\n".join(rows)


def _mean_frame(result, name, seed):
    """The mean training frame's FIT on (``name``, ``seed``) from the floors' per-seed record, or None."""
    return next((r["mean_frame"] for r in result.get("_records", {}).get("floors", [])
                 if r["system"] == name and r["seed"] == seed), None)


def _ahead(d, horizons):
    """Where ``d`` (theirs - ours) is positive and where negative, as text."""
    d = np.asarray(d)
    parts = []
    for who, mask in (("deepSI", d > 0), ("ours", d < 0)):
        if mask.any():
            ps = [p for p, m in zip(horizons, mask) if m]
            lo, hi = f"{np.abs(d[mask]).min():.1f}", f"{np.abs(d[mask]).max():.1f}"
            parts.append(f"{who} ahead at p = {_span(ps)} (by {lo if lo == hi else f'{lo}-{hi}'})")
    return "; ".join(parts) or "equal at every p"


#: the version of the package whose ``joint+val`` a deepSI result file holds as "ours", for
#: the files written before benchmarks/bench_deepsi.py recorded it (``sysid_deep_version``):
#: the committed runs of sessions 6-7 (before 0.3.0, so without the output disturbance
#: default), and the lead's CNN_SUBNET run on gym-pendulum, started at 17:58 on 2026-12-15
#: from a copy of main at 0.4.0
DEEPSI_VERSIONS = {"deepsi_cnn_ball_seed0.json": "0.1.0", "deepsi_cnn_pendulum_seed0.json": "0.1.0",
                   "deepsi_subnet_ball_pca10_seed0.json": "0.1.0", "deepsi_subnet_ball_pca50_seed0.json": "0.1.0",
                   "deepsi_subnet_six_pca10_part1_seed0.json": "0.1.0",
                   "deepsi_subnet_six_pca10_part2_seed0.json": "0.1.0", "deepsi_cnn_gym-pendulum_seed0.json": "0.4.0"}
#: a deepSI run has left the mean frame (learned the dynamics: a fair run, given its budget) when
#: its best validation NRMS is below this fraction of its first
DEEPSI_LEARNED = 0.8


def _ours_version(bench):
    """The package version whose ``joint+val`` is the file's "ours", or None when unknown."""
    return bench.get("sysid_deep_version") or DEEPSI_VERSIONS.get(os.path.basename(bench.get("_file", "")))


def _ours_text(version):
    if version is None:
        return "its file does not name the version"
    corrected = tuple(map(int, version.split("."))) >= (0, 3, 0)
    return f"version {version}, " + ("with" if corrected else "before") + " the output disturbance default"


def deepsi_text(result):
    """What the peer comparison shows: every run's numbers read from its result file, the reasons as prose."""
    runs = []
    for bench in result.get("deepsi", []):
        seed = bench["settings"]["seed"]
        for name, r in bench["systems"].items():
            for label, d in r["deepsi"].items():
                runs.append((name, seed, label, d, r, bench.get("_file", ""), _ours_version(bench)))
    rows = ["Each run, read from its result file (`ours` is `joint+val` as the benchmark trained it at the run, "
            "its version in brackets; *mean frame*: the mean training frame's FIT on the table's steps, the same "
            "seed):", ""]
    for name, seed, label, d, r, path, version in runs:
        v, vf, its, t = d["val_nrms"], d["val_freq"], d["iterations"], d["train_time_s"]
        best = int(np.argmin(v))
        diff = np.subtract(r["fit_percent"][label], r["fit_percent"]["ours joint+val"])
        mean = _mean_frame(result, name, seed)
        rows.append(
            f"- `{name}`, seed {seed}, {label} (`{path}`): {its} iterations (batch {d['batch_size']}, T = {d['T']}) in "
            f"{t / 60:.0f} min, {t / its:.2f} s an iteration on its loaded machine; stopped: {d['stopped']}. Validation "
            f"NRMS {v[0]:.2f} at the start, "
            + (f"its best, {v[-1]:.2f} at the end" if best == 0 else f"best {v[best]:.3f} after {best * vf} iterations"
               + (" (its last check)" if best == len(v) - 1 else f", {v[-1]:.2f} at the end")) + ". Against ours "
            f"({_ours_text(version)}; {r['train_time_s']['ours joint+val']:.0f} s of training): "
            f"{_ahead(diff, r['horizons'])}"
            + (f"; its FIT_p {min(r['fit_percent'][label]):.1f}-{max(r['fit_percent'][label]):.1f}, the mean frame "
               f"{mean:.1f}" if mean is not None else "") + ".")
    rows.append("")
    # a CNN_SUBNET run that left the mean frame: its budget let it learn the dynamics
    fair = [(n, s, lb, d, r, ver) for n, s, lb, d, r, _, ver in runs if "CNN" in lb
            and min(d["val_nrms"]) < DEEPSI_LEARNED * d["val_nrms"][0]]
    current = {(c["system"], c["seed"]): c for c in result.get("_current_rows", [])}
    for name, seed, label, d, r, version in fair:
        theirs, ours = np.asarray(r["fit_percent"][label]), np.asarray(r["fit_percent"]["ours joint+val"])
        ps, t_ours, model = r["horizons"], r["train_time_s"]["ours joint+val"], label.split()[-1]
        ended = ("the cap, not its patience, ended it" if d["stopped"].startswith("wall-time") else
                 "its patience ended it") + (", at its best validation NRMS so far: more time would widen its lead"
                                             if int(np.argmin(d["val_nrms"])) == len(d["val_nrms"]) - 1 else "")
        cost = (f"after {d['train_time_s'] / 60:.0f} minutes of training against our {t_ours:.0f} seconds (about "
                f"{d['train_time_s'] / t_ours:.0f} times as long), with its documented settings (state dimension "
                f"{d['nx']}, encoder window {d['na']}); {ended}")
        ahead = theirs - ours > 0
        if ahead.all():
            text = (f"Where the goal is not met: **on the {name}, {model} given a fair budget beats ours "
                    f"({_ours_text(version)}) at every horizon**, by {theirs[0] - ours[0]:.1f} points at p = {ps[0]} "
                    f"to {theirs[-1] - ours[-1]:.1f} at p = {ps[-1]}, " + cost + ".")
        elif ahead.any():
            text = (f"Where the goal is not met: **on the {name}, {model} given a fair budget is ahead of ours "
                    f"({_ours_text(version)}) at some horizons**: {_ahead(theirs - ours, ps)}; " + cost + ".")
        else:
            text = (f"**On the {name}, ours ({_ours_text(version)}) is at least as good as {model} given a fair "
                    f"budget at every horizon** ({_ahead(theirs - ours, ps)}), " + cost + ".")
        now = current.get((name, seed))
        if now is not None and (version is None or tuple(map(int, version.split("."))) < (0, 3, 0)):
            mine = np.asarray(now["fit_percent"]["joint+val"])[ps]
            text += (" The default of now (`joint+val` with the correction, the table's seed-" f"{seed} record, scored "
                     "from the table's first step, not the same steps) reaches " + ", ".join(f"{x:.1f}" for x in mine)
                     + f" at p = {ps[0]}..{ps[-1]}: " + _ahead(theirs - mine, ps).replace("ours", "the default of now")
                     + ".")
        fl = result.get("floors", {}).get(name)
        tb = result.get("table", {}).get(name)
        if ahead.any():
            text += (" Why it wins: our one-step FIT is capped by the auto-encoder's reconstruction through 50 PCA "
                     "components and a 2-feature bottleneck"
                     + (f" (FIT_0 {tb['fit_percent']['joint']['median'][0]:.1f} against the PCA projection's "
                        f"{fl['pca']:.1f}, the floors above)" if fl and tb else "")
                     + ", and the correction lifts only the first horizons; CNN_SUBNET decodes pixels from a "
                     f"{d['nx']}-dimensional state with a convolutional decoder and no PCA, trained on {d['T']}-step "
                     "simulation errors (its encoder reads a window of past frames, so its one-step prediction is its "
                     "least accurate and its FIT rises with p).")
        rows += [text, ""]
    subnet = [(n, d) for n, _, lb, d, _, _, _ in runs if "SUBNET/PCA" in lb]
    first = [n for n, d in subnet if int(np.argmin(d["val_nrms"])) == 0]
    if subnet:
        learned = [(n, d) for n, d in subnet if int(np.argmin(d["val_nrms"])) == len(d["val_nrms"]) - 1 or
                   min(d["val_nrms"]) < 0.6]
        rows += ["SUBNET on PCA scores trains faster per iteration, but its validation NRMS, a free-run simulation "
                 "of the validation record, first rises while its training loss falls, and needs thousands of "
                 "iterations to come down: it was best at its first check on " + _names(sorted(set(first)))
                 + ", so the model it keeps predicts little more than the mean frame there (the bullets)"
                 + ("; it learned the dynamics only on " + _names(sorted({n for n, _ in learned})) + " ("
                    + ", ".join(f"{d['iterations']} iterations to {min(d['val_nrms']):.2f}" for _, d in learned) + ")"
                    if learned else "") + ". Like the runs above, these show deepSI's first minutes, not its best.", ""]
    cnn = {n for n, _, lb, _, _, _, _ in runs if "CNN" in lb}
    done = {f[0] for f in fair}
    rows.append("**Missing for the peer goal:** CNN_SUBNET with a fair budget on "
                + _names([n for n in SYSTEMS if n not in done])
                # the rule reads the validation NRMS only: a run it does not count may still predict
                # well above the mean frame (the bullets give each run's FIT against the mean frame's)
                + ((f" (the {_names(sorted(cnn - done))} run stopped with its best validation NRMS not below "
                    f"{DEEPSI_LEARNED:g} of its first: not a fair run by this rule, whatever its FIT, in the "
                    "bullets)" if len(cnn - done) == 1
                    else f" (the {_names(sorted(cnn - done))} runs stopped with their best validation NRMS not below "
                    f"{DEEPSI_LEARNED:g} of their first: not fair runs by this rule, whatever their FIT, in the "
                    "bullets)") if cnn - done else "")
                + ", on 5 seeds, scored on the defaults of now. Each run is hours of an idle machine (the issue "
                "measured about 1.3 s an iteration at batch 64 and T = 20 on 51 x 51 frames, and the ball's fair run "
                "was still improving at its cap).")
    return "\n".join(rows)


def noise_text(result):
    """What the noise curves show, every number read from the records (the curves, their floors, the lever)."""
    rows = []
    for name, n in result["noise"].items():
        clean = n.get("fit_clean", {})
        if "joint+val" not in clean:
            continue
        levels = list(clean["joint+val"])
        lo, hi = levels[0], levels[-1]

        def ratio(k):
            return _error_ratio(clean[k][lo], clean[k][hi])

        bound, proj = clean.get(NOISE_FLOORS["pca"]), clean.get(NOISE_FLOORS["pca_observed"])
        subnet, ae = _anchor_ratio("SUBNET"), _anchor_ratio("a Wahlström-style auto-encoder")
        met = ratio("joint+val") <= subnet
        text = ((f"The goal is met on the {name}: " if met else f"Where the goal is not met: **the relative "
                 f"degradation on the {name} is ")
                + f"{ratio('joint+val'):.2f}" + (f" (denoising {ratio('denoising'):.2f})" if "denoising" in clean else "")
                + ("" if met else f", not SUBNET's {subnet:.2f}**")
                + f" (the 8-step RMS error ratio between {float(hi):.0%} and {float(lo):.0%} noise, against clean "
                f"frames; Beintema et al.'s Wahlström-style auto-encoder: {ae:.2f})")
        if "denoising" in clean:
            text += (", and the denoising option does not change it" if abs(ratio("denoising") - ratio("joint+val"))
                     < 0.1 else f", and the denoising option moves it to {ratio('denoising'):.2f}")
        text += "."
        if bound and proj:
            text += (
                " The floors show where it comes from. Every prediction lies in the PCA subspace fitted to the noisy "
                "training frames; that subspace still holds a point close to each clean frame (the bound row loses "
                f"{bound[lo]['median'][1] - bound[hi]['median'][1]:.1f} points at {float(hi):.0%} noise), but what "
                f"the encoder is given is the projection of the *noisy* frame, which loses "
                f"{proj[lo]['median'][1] - proj[hi]['median'][1]:.1f} points (PCA projection row), and the model's "
                f"FIT_1 at {float(hi):.0%} noise ({clean['joint+val'][hi]['median'][1]:.1f}) sits at that "
                f"projection's level ({proj[hi]['median'][1]:.1f}): the camera noise that survives the 50 components "
                "reaches the features.")
        text += (" The denoising option corrupts inputs that are already noisy and keeps those noisy frames as its "
                 "targets (a user has no clean ones), so it teaches robustness to more noise, not the removal of the "
                 "noise there is.")
        nc = result.get("noise_components", {}).get(name)
        if nc:
            nlv = list(nc)
            chosen = _error_ratio(nc[nlv[0]]["fit_clean"][NOISE_CHOSEN], nc[nlv[-1]]["fit_clean"][NOISE_CHOSEN])
            text += (" Fewer components filter more, so `pca_components` chosen on validation data is the lever, "
                     "measured above (\"fewer components against pixel noise\"): chosen by `select`'s rule on the "
                     f"noisy validation record, the ratio is {chosen:.2f} ({_seeds(len(nc[nlv[-1]]['seeds']))}) "
                     f"instead of {ratio('joint+val'):.2f}, "
                     + ("below" if chosen < ae else "not below") + f" the Wahlström-style auto-encoder's {ae:.2f} "
                     "and " + ("at or below" if chosen <= subnet else "still above") + f" SUBNET's {subnet:.2f}.")
        nr = result.get("noise_remedies", {}).get(name)
        if nr and "joint+val" + OBSERVER_OPTION in nr["levels"][list(nr["levels"])[0]]["fit_clean"]:
            rlv = list(nr["levels"])
            lo_r, hi_r = nr["levels"][rlv[0]]["fit_clean"], nr["levels"][rlv[-1]]["fit_clean"]
            obs = {k: _error_ratio(lo_r[k + OBSERVER_OPTION], hi_r[k + OBSERVER_OPTION]) for k in
                   ("joint+val", "joint+val pca_components=10") if k + OBSERVER_OPTION in lo_r}
            text += (" The latent state observer (`observer=\"scalar\"`: predictions start from features filtered "
                     "along the record by the NARX, not from the encoded last frames) is the other lever, measured "
                     "below (\"What limits the relative degradation under noise\"): the ratio is "
                     f"{obs['joint+val']:.2f} ({_seeds(len(nr['seeds']))}) instead of "
                     f"{_error_ratio(lo_r['joint+val'], hi_r['joint+val']):.2f}"
                     + (f", {obs['joint+val pca_components=10']:.2f} with 10 components (instead of "
                        f"{_error_ratio(lo_r['joint+val pca_components=10'], hi_r['joint+val pca_components=10']):.2f})"
                        if "joint+val pca_components=10" in obs else "")
                     + ", " + ("at or below" if min(obs.values()) <= subnet else "still above") + f" SUBNET's "
                     f"{subnet:.2f}.")
        text += (" The measures differ (their simulation NRMS over long records, our FIT_8 on 600-frame records), "
                 "so the ratio is the comparison, not the levels.")
        rows.append(text)
    return "\n\n".join(rows)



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
nice -n 10 python validation/suite.py --seeds 1 --part check --systems pendulum ball --records $R
nice -n 10 python validation/suite.py --seeds 2 --part horizon --records $R
nice python validation/suite.py --seeds 3 --part defaults --systems pendulum ball gym-pendulum acrobot --jobs 2 --records $R
nice python validation/suite.py --seeds 3 --part noise --noise-systems ball --jobs 2 --records $R
nice -n 10 python validation/suite.py --seeds 3 --part floors --noise-systems ball --jobs 2 --records $R
nice -n 10 python validation/suite.py --seeds 3 --part components --systems ball mountain-car pendulum --jobs 2 --records $R
nice -n 10 python validation/suite.py --seeds 1 --part components --systems tile --records $R
nice -n 10 python validation/suite.py --seeds 3 --part noise-components --noise-systems ball --jobs 2 --records $R
nice -n 10 python validation/suite.py --seeds 5 --part shrinkage --records $R
nice -n 10 python validation/suite.py --seeds 3 --part noise-remedies --noise-systems ball --records $R
DEEPSI_COMMANDS
python validation/suite.py --from-records
```

Every part reads and extends the per-seed cache (`results/suite/cache`, not committed;
one file per system, seed and part; a check is never read back from it), so the same
commands with more seeds complete the records, `--records` adds the records the run
computed (each stamped with its run, commit and scale) to the committed file (they
replace the committed ones of the same part, system and seed; the others stay; quick and
full-scale records are never mixed), and
`--jobs` runs the (system, seed) tasks in parallel through joblib (a dask cluster
takes them under `joblib.parallel_config(backend="dask")`)."""


def _checkout():
    """``(commit, dirty)``: the checkout's short commit and whether tracked files differ from it; ``(None, None)``
    outside git."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None, None
    return head, bool(dirty)


def _commit_text(commit, dirty):
    """``"abc1234"``, ``"abc1234+dirty"`` (tracked files differed from it), or ``"unknown"``."""
    return "unknown" if commit is None else commit + ("+dirty" if dirty else "")


def _read_runs(cache):
    path = os.path.join(cache, "runs.json")
    if not os.path.exists(path):
        return []
    with open(path) as fh:
        return json.load(fh)


def run_logged(tasks, jobs, log, cache, command, quick):
    """:func:`run` the tasks, and add a run block to ``cache/runs.json`` if any record was computed.

    The block says what computed the new records: the command, the commit, the start
    and end (UTC), how many records were computed, and the machine at the start
    (:func:`sysid_deep.machine.describe`, with its load) and its load at the end. The
    records it computed carry its stamp (:func:`_stamp`). Returns the block, None if
    nothing was computed.
    """
    head, dirty = _checkout()
    block = {"command": command, "commit": _commit_text(head, dirty),
             "started": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "machine": describe()}
    # by this run: other runs may add to the same cache meanwhile
    computed = run(tasks, jobs, log, _stamp({**block, "commit": head, "dirty": dirty}, quick))
    if computed:
        block.update(finished=time.strftime("%Y-%m-%d %H:%M", time.gmtime()), computed=computed,
                     load_at_end=round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None)
        runs = _read_runs(cache) + [block]
        with open(os.path.join(cache, "runs.json"), "w") as fh:
            json.dump(runs, fh, indent=1)
        return block
    return None


def page(records, runs, summaries, deepsi, command, out, machine=None):
    """Write ``suite.md`` and its figures (``out/figures``) from per-seed records; return the sections.

    ``deepsi``: paths of ``benchmarks/bench_deepsi.py`` results, in page order (those
    that exist). ``machine``: when given, the sections are also written to
    ``out/suite.json`` with it (a run from the cache; the committed records carry
    their runs' machines themselves).
    """
    result = aggregate(records, (summaries or {}).get("sections"))
    current, before = table_rows(records)
    # the defaults study's plain rows are the table's of its time (before the correction)
    result["_before_rows"], result["_current_rows"] = before, current
    result["_before_agrees"] = _before_agrees(before, records.get("disturbance", []))
    result["_records"] = records
    result["_runs"] = runs
    result["_summaries_source"] = (summaries or {}).get("source")
    result["deepsi"] = []
    for path in deepsi:
        if os.path.exists(path):
            with open(path) as fh:
                result["deepsi"].append({**json.load(fh), "_file": os.path.relpath(os.path.abspath(path), ROOT)})
    text = markdown(result, command)
    for k in ("_before_rows", "_current_rows", "_before_agrees", "_records", "_runs", "_summaries_source",
              "_summaries"):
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


#: the parts run on ``--systems``, one task per (system, seed): --part name -> its tasks
SYSTEM_PARTS = {"defaults": run_defaults, "select": run_select, "components": run_components,
                "disturbance": run_disturbance, "fixes": run_fixes, "horizon": run_horizon, "check": run_check,
                "shrink": run_shrink, "shrinkage": run_shrinkage}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="CI-sized smoke run")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--systems", nargs="+", default=list(SYSTEMS), choices=list(SYSTEMS))
    p.add_argument("--part", choices=("table", "noise", "all", "defaults", "select", "components", "noise-components", "floors",
                                       "disturbance", "fixes", "horizon", "check", "shrink", "shrinkage",
                                       "noise-remedies", "page"),
                   default="all",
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
                   help="after the run, add the per-seed records this run computed and its run to PATH (the "
                   "committed ones: docs/figures/suite_records.json), replacing those of the same part, system "
                   "and seed; the scales (--quick or not) are never mixed")
    p.add_argument("--from-records", nargs="?", const=RECORDS, default=None, metavar="PATH",
                   help="rebuild the page and its figures from committed records (default "
                   "docs/figures/suite_records.json), without training or the cache")
    a = p.parse_args(argv)
    if a.quick and a.seeds == 5:
        a.seeds = 1
    run_dir = os.path.join(ROOT, "results", "suite" + ("_quick" if a.quick else ""))
    a.out = a.out or (run_dir if a.quick else os.path.join(ROOT, "docs"))
    deepsi = a.deepsi if a.deepsi is not None else deepsi_files(os.path.join(ROOT, "docs", "figures"))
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
    if a.part in SYSTEM_PARTS:
        tasks += SYSTEM_PARTS[a.part](a.systems, seeds, a.quick, cache)
    if a.part == "noise-components":
        tasks += run_noise_components(a.noise_systems, seeds, a.quick, cache)
    if a.part == "noise-remedies":
        tasks += run_noise_remedies(a.noise_systems, seeds, a.quick, cache)
    if a.part == "floors":  # the references alone (no training): seconds per task
        tasks += run_table(a.systems, seeds, a.quick, cache, fits=False)
        tasks += run_noise(a.noise_systems, seeds, a.quick, cache, fits=False)
    if a.part in ("noise", "all"):
        tasks += run_noise([s for s in a.noise_systems if s in a.systems] if a.part == "all" else a.noise_systems,
                           seeds, a.quick, cache)
    command = ("python validation/suite.py " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    block = run_logged(tasks, a.jobs, log, cache, command, a.quick)
    records, runs, summaries = load_cache(cache), _read_runs(cache), None
    if a.records:
        committed = read_records(a.records) if os.path.exists(a.records) else ({}, [], None)
        records, runs, summaries = merge_records(committed, (records, runs), block)
        write_records(a.records, records, runs, summaries)
        summaries = read_records(a.records)[2]
    return page(records, runs, summaries, deepsi, command, a.out, machine=describe() | {"quick": a.quick})


if __name__ == "__main__":
    main()
