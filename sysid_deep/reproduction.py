"""Reproduce the paper's experiments: simulate, identify every method, score, write files.

``run("pendulum")`` is the paper's Exp. 1 and ``run("tile")`` its Exp. 2. For each
seed ``s`` three independent records are simulated: training (seed ``s``),
validation (``s + 1000``: early stopping and the choice among restarts) and test
(``s + 2000``: every reported number). The paper reports its curves on "validation
data", a record not used for fitting; our test record plays that role, and keeping a
third record means that choosing restarts on validation data never touches the
numbers reported.

Output, in ``out/<experiment>/``: ``metrics.json`` (every setting, seed, cost, FIT_p,
wall and CPU time, with the medians and ranges over seeds and the paper's numbers
beside them) and, when matplotlib is installed, the figures ``fit_vs_horizon.png``,
``latent.png``, ``latent_zoom.png`` and ``frames.png``.

Beside FIT_p, the state each predicted frame shows is read back
(:mod:`sysid_deep.readout`) and compared with the simulator's true state: the angle
error (pendulum, degrees) or position error (tile, pixels) per horizon, RMS and
median, with the predicted frames' peak intensity relative to the true frames', and
for the deep models the share of the true state's test variance a quadratic map of the
features, fitted on the training record, explains (``feature_r2``).
"""

import collections
import json
import os
import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

from . import experiments, readout
from .api import compare, costs, identify
from .exceptions import ConvergenceWarning, warn_external
from .machine import describe
from .paper import (DEEP_VARIANTS, EXPERIMENTS, HORIZONS, PAPER_TO_METHOD, SUBSPACE_VARIANTS, VARIANTS,
                    published_results)

__all__ = ["run"]

#: the state readout of each experiment (a factory of :mod:`sysid_deep.readout`)
READOUTS = {"pendulum": "pendulum_readout", "tile": "tile_readout"}
#: the order in which the identifications start: the baselines (a fraction of a second
#: each), then the deep models longest first (median CPU seconds per identification at
#: full scale, pendulum, 2 restarts, docs/figures/pendulum_metrics.json: joint 14,
#: separate 11, joint_paper 9, separate_paper 8.5), so that the last jobs are short, both workers stay busy to the
#: end and the seeds are scored meanwhile
ORDER = ("n4sid", "n4sid_paper", "naive", "joint", "separate", "joint_paper", "separate_paper")
#: restarts per deep model and seed. The pendulum, the README's first command, takes 2
#: to finish in under 3 minutes on 2 cores: measured at full scale (docs/reproduction.md,
#: "Budget"), 4 restarts double the deep models' CPU time for 0.2 FIT points of joint at
#: p = 8, and the plateau rule would save only a sixth of it (most trainings, the
#: paper's recipe above all, still improve late in the budget). The tile keeps 4: 2 were
#: not measured on it
RESTARTS = {"pendulum": 2, "tile": 4}


def _settings(experiment, quick, n_restarts, max_iter):
    cfg = EXPERIMENTS[experiment]
    # the paper's fixed budget: 3000 iterations, no stopping at the plateau
    training = {"max_iter": 3000, "n_restarts": RESTARTS[experiment], "patience": 500, "plateau_tol": None}
    n_frames = cfg["n_frames"]
    if quick:
        # CI smoke run: a few frames and iterations; the numbers are not the paper's
        training = {"max_iter": 60, "n_restarts": 1, "patience": 500, "plateau_tol": None}
        n_frames = 80
    if n_restarts is not None:
        training["n_restarts"] = int(n_restarts)
    if max_iter is not None:
        training["max_iter"] = int(max_iter)
    return cfg, n_frames, training


def _summary(values):
    a = np.asarray(values, dtype=float)
    return {"median": np.median(a, axis=0).tolist(), "min": a.min(axis=0).tolist(), "max": a.max(axis=0).tolist()}


def run(experiment="pendulum", *, seeds=5, quick=False, out="results", n_restarts=None, max_iter=None,
        figures=True, n_jobs=None, verbose=1):
    """Run one of the paper's experiments end to end.

    Parameters
    ----------
    experiment : {"pendulum", "tile"}
        The paper's experiment.
    seeds : int or sequence of int, default 5
        Number of seeds (``0 .. seeds-1``) or the seeds themselves.
    quick : bool, default False
        A small smoke run (80 frames, 60 iterations, one seed unless given) for CI.
    out : str or os.PathLike, default "results"
        Output folder; files go to ``out/<experiment>/``.
    n_restarts, max_iter : int, optional
        Override the training settings of the deep models.
    figures : bool, default True
        Also draw the figures (needs matplotlib).
    n_jobs : int, optional
        Number of worker processes (None: one per available core; 1 runs in this
        process). Each identification (seed x variant) is a job, started longest first,
        and each seed is scored as soon as its models are in, so every worker stays busy
        to the end. The results do not depend on it. Warnings raised in other workers
        (other than the ``ConvergenceWarning`` of a fixed training budget, which is
        recorded and silenced) are printed by the worker and do not reach the caller's
        warning filters.
    verbose : int, default 1
        0 silent; 1 a progress bar over the trainings of the run (seeds x deep
        variants x restarts), moved as each model is identified, so it moves within a
        seed and its estimate counts every worker; 2 also each training's own progress
        (printed by the worker).

    Returns
    -------
    dict
        The content of ``metrics.json``.

    Raises
    ------
    ValueError
        ``experiment`` is unknown, or ``seeds`` or ``n_jobs`` is out of range.
    """
    if experiment not in EXPERIMENTS:
        raise ValueError(f"experiment must be one of {sorted(EXPERIMENTS)}, got {experiment!r}")
    if n_jobs is not None and (isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)) or n_jobs < 1):
        raise ValueError(f"n_jobs must be None or an int >= 1, got {n_jobs!r}")
    # one BLAS thread for the whole run: at these sizes threads only contend (a fresh
    # environment without OPENBLAS_NUM_THREADS=1 ran a reproduction 4x slower)
    with threadpool_limits(limits=1, user_api="blas"):
        return _run(experiment, seeds, quick, out, n_restarts, max_iter, figures, n_jobs, verbose)


def _run(experiment, seeds, quick, out, n_restarts, max_iter, figures, n_jobs, verbose):
    if isinstance(seeds, (int, np.integer)):
        if seeds < 1:
            raise ValueError(f"seeds must be >= 1, got {seeds}")
        seeds = list(range(1 if quick and seeds == 5 else int(seeds)))
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must name at least one seed, got an empty sequence")
    if len(set(seeds)) < len(seeds):
        # the jobs and the scores are keyed by seed: a repeated one would be scored twice
        # or its models freed before its second copy comes in
        raise ValueError(f"seeds must be distinct, got {seeds}")
    cfg, n_frames, training = _settings(experiment, quick, n_restarts, max_iter)
    folder = os.path.join(os.fspath(out), experiment)
    os.makedirs(folder, exist_ok=True)
    paper = published_results(experiment)

    methods = tuple(VARIANTS)
    from joblib import cpu_count

    # the jobs are (seed, variant) identifications and one scoring per seed, so both
    # cores stay busy to the end (five seeds on two workers would leave one idle for a
    # seed); each job is deterministic, so the workers change nothing but the wall time
    fits = [(seed, label) for label in ORDER for seed in seeds]
    # joblib's count honours CPU affinity and container limits, os.cpu_count() does not
    n_jobs = min(len(fits), cpu_count()) if n_jobs is None else n_jobs
    weights = {label: (training["n_restarts"] if label in DEEP_VARIANTS else 0) for label in methods}
    queue = collections.deque((key, _fit, (experiment, n_frames, training, *key, verbose)) for key in fits)
    models, times, per_seed = {s: {} for s in seeds}, {s: {} for s in seeds}, {}
    wall0 = time.perf_counter()
    with _Progress(len(seeds) * sum(weights.values()), verbose) as progress:
        for key, result in _schedule(queue, n_jobs):
            if key[1] is None:  # a seed's scores
                per_seed[key[0]] = result | {"wall_time_s": {m: times[key[0]][m][0] for m in methods},
                                             "cpu_time_s": {m: times[key[0]][m][1] for m in methods}}
                continue
            seed, label = key
            models[seed][label], *times[seed][label] = result
            progress.update(f"seed {seed}: {label} {times[seed][label][0]:.0f} s", weights[label])
            if len(models[seed]) == len(methods):
                # first in line: the scores free the models, and no seed waits to the end
                ordered = {m: models[seed][m] for m in methods}
                queue.appendleft(((seed, None), _score, (experiment, n_frames, seed, ordered)))
                if seed != seeds[0]:
                    del models[seed]
    wall = time.perf_counter() - wall0
    per_seed = [per_seed[s] for s in seeds]
    cpu = sum(sum(r["cpu_time_s"].values()) + r["scoring_cpu_s"] for r in per_seed)

    fits = {m: _summary([r["fit_percent"][m] for r in per_seed]) for m in methods}
    table = {
        m: {f"{c}_{part}": _summary([r["costs"][m][part][c] for r in per_seed])
            for part in ("train", "test") for c in ("V_P", "V_R")}
        for m in DEEP_VARIANTS + SUBSPACE_VARIANTS
    }
    metrics = {
        "experiment": experiment,
        "quick": bool(quick),
        "seeds": seeds,
        "horizons": HORIZONS,
        "settings": {
            "n_frames": n_frames, "model": _jsonable(cfg["model"]), "training": training,
            "variants": {k: {"method": m, **o} for k, (m, o) in VARIANTS.items()},
            "records": "train seed s, validation seed s+1000 (early stopping, restarts), test seed s+2000 (scores)",
        },
        "fit_percent": fits,
        "state_error": {
            m: {stat: _summary([r["state_error"][m][stat] for r in per_seed]) for stat in ("rms", "median")}
            for m in methods},
        "state_unit": per_seed[0]["state_unit"],
        "peak_ratio": {m: _summary([r["peak_ratio"][m] for r in per_seed]) for m in methods},
        "feature_r2": {m: _summary([r["feature_r2"][m] for r in per_seed]) for m in DEEP_VARIANTS},
        "table1": table,
        "wall_time_s": _summary([[r["wall_time_s"][m] for m in methods] for r in per_seed]) | {"methods": list(methods)},
        "cpu_time_s": _summary([[r["cpu_time_s"][m] for m in methods] for r in per_seed]) | {"methods": list(methods)},
        # the jobs' CPU time (identifications and scores) beside the wall time they took,
        # with the machine and its load: on a shared machine the wall time says little alone
        "run": {"wall_s": wall, "cpu_s": cpu, "n_jobs": n_jobs, "machine": describe()},
        "per_seed": per_seed,
        "paper": paper,
    }
    with open(os.path.join(folder, "metrics.json"), "w") as fh:
        json.dump(metrics, fh, indent=1)
    if figures:
        seed = seeds[0]
        train, val, test = (_record(experiment, n_frames, seed, which) for which in ("train", "val", "test"))
        metrics["figures"] = _figures(folder, metrics, (seed, models[seed], train, val, test), paper)
        with open(os.path.join(folder, "metrics.json"), "w") as fh:
            json.dump(metrics, fh, indent=1)
    return metrics


def _record(experiment, n_frames, seed, which, **options):
    """Record ``which`` ("train", "val" or "test") of ``seed``: the simulator's output."""
    offset = {"train": 0, "val": experiments.VALIDATION_SEED_OFFSET, "test": experiments.TEST_SEED_OFFSET}[which]
    return getattr(experiments, EXPERIMENTS[experiment]["simulator"])(n_frames=n_frames, seed=seed + offset, **options)


def _fit(experiment, n_frames, training, seed, label, verbose):
    """Identify variant ``label`` on the training record of ``seed``.

    Returns the model and the wall and CPU seconds of its identification.
    """
    method, extra = VARIANTS[label]
    deep = label in DEEP_VARIANTS
    with threadpool_limits(limits=1, user_api="blas"):
        train = _record(experiment, n_frames, seed, "train")
        opts, fit_kw = dict(extra), {}
        if deep:
            opts = {**EXPERIMENTS[experiment]["model"], **training, "random_state": seed,
                    "verbose": max(verbose - 1, 0), **extra}
            fit_kw = {"validation_data": _record(experiment, n_frames, seed, "val")}
        t0, c0 = time.perf_counter(), time.process_time()
        with warnings.catch_warnings():
            # hitting max_iter is expected in a fixed-budget reproduction; it is recorded
            warnings.simplefilter("ignore", ConvergenceWarning)
            model = identify(train, method, **fit_kw, **opts)
        return model, time.perf_counter() - t0, time.process_time() - c0


def _score(experiment, n_frames, seed, models):
    """The record of one seed for ``metrics.json``: every model scored on its test record."""
    c0 = time.process_time()
    with threadpool_limits(limits=1, user_api="blas"):
        train, train_state = _record(experiment, n_frames, seed, "train", return_state=True)
        test, state = _record(experiment, n_frames, seed, "test", return_state=True)
        reader = getattr(readout, READOUTS[experiment])()
        cmp = compare(test, *models.values(), horizons=HORIZONS, names=list(models), state=state, readout=reader)
        scores = cmp.to_dict()
        record = {
            "seed": seed, "fit_percent": scores["fit_percent"],
            "state_error": scores["state_error"], "state_unit": scores["state_unit"],
            "peak_ratio": scores["peak_ratio"],
            # the quadratic map is fitted on the training record and scored on the test record
            "feature_r2": {k: readout.feature_r2(models[k].encode(test), reader.structure_target(state),
                                                 train_features=models[k].encode(train),
                                                 train_target=reader.structure_target(train_state))
                           for k in DEEP_VARIANTS},
            "scored_t0": cmp.t0, "n_scored": cmp.n_scored,
            "costs": {},
        }
        for name in DEEP_VARIANTS + SUBSPACE_VARIANTS:
            m = models[name]
            record["costs"][name] = {"train": costs(m, train), "test": costs(m, test)}
            if hasattr(m, "training_result_"):
                record["costs"][name]["iterations"] = int(sum(r.nit for r in m.stage_results_))
                record["costs"][name]["restart_scores"] = m.restart_scores_.tolist()
    return record | {"scoring_cpu_s": time.process_time() - c0}


def _schedule(queue, n_jobs):
    """Run the jobs ``(key, function, args)`` of ``queue`` on ``n_jobs`` processes, in order.

    Yields ``(key, result)`` as each job ends; the caller may put new jobs on the queue
    meanwhile (at its front to run them next). With ``n_jobs=1`` the jobs run here, in
    this process, one after the other.
    """
    if n_jobs == 1:
        while queue:
            key, function, args = queue.popleft()
            yield key, function(*args)
        return
    from concurrent.futures import FIRST_COMPLETED, wait

    # loky: joblib's process pool, which reuses its workers and their imports
    from joblib.externals.loky import get_reusable_executor

    executor = get_reusable_executor(max_workers=n_jobs)
    running = {}
    try:
        while queue or running:
            while queue and len(running) < n_jobs:
                key, function, args = queue.popleft()
                running[executor.submit(function, *args)] = key
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                yield running.pop(future), future.result()
    except BaseException:
        # a failed job, Ctrl-C or a caller that stops early: the other jobs' work is lost
        # anyway, so the workers stop now rather than finish it
        executor.shutdown(wait=False, kill_workers=True)
        raise


def _jsonable(d):
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


class _Progress:
    """A progress bar over the trainings of a run (deep variants times restarts).

    Each identification is its own job, so the bar moves within a seed: by
    ``n_restarts`` trainings when a deep model is done, and its estimate is the rate of
    finished trainings over every worker. Without tqdm, one line per identification.
    """

    def __init__(self, total, verbose):
        self.total, self.verbose, self._bar = total, verbose, None

    def __enter__(self):
        if self.verbose:
            try:
                from tqdm.auto import tqdm
            except ImportError:  # pragma: no cover - tqdm is an optional extra
                tqdm = None
            if tqdm is not None:
                self._bar = tqdm(total=self.total, unit="training")
        return self

    def update(self, message, n):
        if not self.verbose:
            return
        if self._bar is None:
            print(message, flush=True)
        else:
            self._bar.set_postfix_str(message, refresh=False)
            self._bar.update(n)

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.close()
        return False


def _figures(folder, metrics, kept, paper):
    """Draw the paper's figures for the first seed; returns the files written."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        from . import plot
    except ImportError:
        warn_external("matplotlib is not installed: no figures (pip install sysid_deep[plot])")
        return []
    import matplotlib.pyplot as plt

    seed, models, train, val, test = kept
    published = {PAPER_TO_METHOD[k]: v for k, v in paper["fit_percent_by_horizon_p0_to_p8"].items()}
    files = []

    def save(fig, name):
        path = os.path.join(folder, name)
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        files.append(name)

    save(plot.fit_vs_horizon(metrics["fit_percent"], horizons=metrics["horizons"], published=published,
                             title=f"{metrics['experiment']}: FIT_p on test data (median and range over seeds)"),
         "fit_vs_horizon.png")
    deep = {k: models[k] for k in ("joint", "separate", "joint_paper")}
    fig, axes = plt.subplots(1, 3, figsize=(18, 6))
    for ax, (name, m) in zip(axes, deep.items()):
        plot.latent(m, train, validation=val, ax=ax)
        ax.set_title(f"{name} training (seed {seed})")
    save(fig, "latent.png")
    fig, axes = plt.subplots(1, 3, figsize=(18, 6))
    for ax, (name, m) in zip(axes, deep.items()):
        Z = m.encode(train)
        c, h = Z.mean(axis=0), 0.25 * (Z.max(axis=0) - Z.min(axis=0))
        plot.latent(m, train, validation=val, lim=((c[0] - h[0], c[0] + h[0]), (c[1] - h[1], c[1] + h[1])), ax=ax)
        ax.set_title(f"{name}: zoom around the feature centre")
    save(fig, "latent_zoom.png")
    rows = {**deep, "n4sid": models["n4sid"], "naive": models["naive"]}
    reader = getattr(readout, READOUTS[metrics["experiment"]])()
    n = test.N
    for i, t in enumerate((n // 3, (2 * n) // 3)):
        save(plot.frames(test, rows, t, readout=reader), f"frames_{i + 1}.png")
    return files
