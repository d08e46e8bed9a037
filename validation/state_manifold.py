"""Does a manifold-learning pre-training unfold the features? (issue 16)

The default's tile features fold from the layer-wise pre-training on (docs/state.md).
``pretraining="isomap"`` regresses the encoder onto a 2-D Isomap embedding of the
training frames over the graph of the frames that overlap
(:func:`sysid_deep.manifold.manifold_embedding`) and the decoder back from it
(:func:`sysid_deep.pretraining.fit_to_embedding`). This script measures, per seed:

- **after the pre-training** (``identify(..., max_iter=0)``): the test R^2 of the
  quadratic map from the features to the state (fitted on the training record), the
  share of test frames whose state, estimated by the 5 nearest training features, is
  more than 5 px (tile) or 10 degrees (pendulum) off (the fold, as
  ``state_unfold.py`` measures it), and the pre-training's time;
- the same for the embedding itself (in sample: each training frame by its 5 nearest
  other frames' embedding), which bounds what an encoder regressed onto it can reach;
- ``oracle``: the encoder regressed onto the true state itself (the tile's centre,
  the pendulum's ``(cos, sin)``, scaled as an embedding): what an embedding that does
  not fold would give; a measurement device, not a method (it uses the state);
- with ``--train``, the trained models' scores (``state.py``'s ``one_seed``: state
  error per horizon, peak, FIT_p, R^2), the oracle's included.

``--embedding-iter N`` sets the iterations of the two regressions onto the embedding
(session 10: 1000 against 4000, the tile fold).

Usage::

    python validation/state_manifold.py --experiments tile --seeds 0 1 2 [--train] \\
        [--options '{"hidden": [100, 25, 8], "pca_components": 100, "refine_decoder": true}']
"""

import argparse
import contextlib
import functools
import json
import os
import time
import warnings
from unittest import mock

import numpy as np

import sysid_deep as sd
from sysid_deep import experiments, manifold, pretraining
from sysid_deep.readout import feature_r2
from state import SYSTEMS, VARIANTS, one_seed  # validation/ is on the path
from state_decompose import knn_map

FAR = {"tile": 5.0, "pendulum": 10.0}
METHODS = ("slow", "isomap", "oracle")


@contextlib.contextmanager
def oracle_embedding(target):
    """Every manifold embedding inside replaced by ``target`` scaled as an embedding is."""
    T = np.asarray(target, dtype=float)

    def embed(Y, n_components, overlap=manifold.OVERLAP, **_):  # the rest: progress settings
        if len(Y) != len(T):
            raise ValueError("the oracle's target does not match the training frames")
        Tc = T - T.mean(axis=0)
        return manifold.EMBEDDING_SCALE * Tc / np.max(np.abs(Tc))

    with mock.patch("sysid_deep.deep.manifold_embedding", embed):
        yield


def fold(experiment, reader, Z, target, Zq, state_q):
    """Share of query frames whose state from the 5 nearest training features is far off."""
    est = knn_map(Z, target, Zq)
    if experiment == "pendulum":
        est = np.arctan2(est[:, 1], est[:, 0])[:, None]
    return float(np.mean(reader.error(est, reader.from_state(state_q)) > FAR[experiment]))


def pretrained(experiment, seed, methods=METHODS, extra=None):
    simulate, make = SYSTEMS[experiment]
    reader = make()
    train, st = simulate(seed=seed, return_state=True)
    test, stt = simulate(seed=seed + experiments.TEST_SEED_OFFSET, return_state=True)
    target, target_t = reader.structure_target(st), reader.structure_target(stt)
    rows = {}
    for method in methods:
        ctx = oracle_embedding(target) if method == "oracle" else contextlib.nullcontext()
        t0 = time.perf_counter()
        with ctx:
            model = sd.identify(train, order=2, random_state=seed, verbose=0, **(extra or {}) | {
                "max_iter": 0, "pretraining": "isomap" if method == "oracle" else method})
        wall = time.perf_counter() - t0
        Z, Zt = model.encode(train), model.encode(test)
        row = {"r2": feature_r2(Zt, target_t, train_features=Z, train_target=target),
               "fold_share": fold(experiment, reader, Z, target, Zt, stt), "wall_time_s": wall}
        if method in pretraining.MANIFOLDS:
            E = manifold.manifold_embedding(train.Y, 2)
            # in sample, leave one out: each frame's 5 nearest other frames in the embedding
            d = ((E[:, None] - E[None]) ** 2).sum(axis=2)
            np.fill_diagonal(d, np.inf)
            est = target[np.argsort(d, axis=1)[:, :5]].mean(axis=1)
            if experiment == "pendulum":
                est = np.arctan2(est[:, 1], est[:, 0])[:, None]
            row["embedding_r2_in_sample"] = feature_r2(E, target)
            row["embedding_fold_share"] = float(np.mean(reader.error(est, reader.from_state(st)) > FAR[experiment]))
        rows[method] = row
        print(f"{experiment} seed {seed} {method:9s}: pre-trained R^2 {row['r2']:.3f}, fold "
              f"{100 * row['fold_share']:.1f} %, {wall:.1f} s" + (
                  f" | embedding R^2 {row['embedding_r2_in_sample']:.3f} (in sample), fold "
                  f"{100 * row['embedding_fold_share']:.1f} %" if "embedding_r2_in_sample" in row else ""), flush=True)
    return rows


def trained(experiment, seed, methods, extra=None):
    """``state.one_seed`` for the pre-trainings of ``methods`` (the oracle's under its patch),
    each with the options ``extra`` on top of the defaults."""
    simulate, make = SYSTEMS[experiment]
    _, st = simulate(seed=seed, return_state=True)
    names = [m for m in methods if m != "oracle"]
    for m in names:
        VARIANTS[m] = {"pretraining": m} | (extra or {})
    row, _ = one_seed(experiment, seed, names)
    if "oracle" in methods:
        VARIANTS["oracle"] = {"pretraining": "isomap"} | (extra or {})
        with oracle_embedding(make().structure_target(st)):
            orow, _ = one_seed(experiment, seed, ["oracle"])
        row["oracle"], row["wall_time_s"]["oracle"] = orow["oracle"], orow["wall_time_s"]["oracle"]
    for m in methods:
        r = row[m]
        print(f"{experiment} seed {seed} trained {m:9s}: p=8 {r['rms'][8]:.2f} / {r['median'][8]:.2f}, "
              f"p=0 {r['rms'][0]:.2f} / {r['median'][0]:.2f}, peak {r['peak_ratio'][8]:.2f}, FIT_1 "
              f"{r['fit_percent'][1]:.2f} FIT_8 {r['fit_percent'][8]:.2f}, R^2 {r['feature_r2']:.3f}, "
              f"{row['wall_time_s'][m]:.0f} s", flush=True)
    return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--experiments", nargs="+", default=["tile"], choices=sorted(SYSTEMS))
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    p.add_argument("--train", action="store_true", help="also train (the defaults but pretraining) and score")
    p.add_argument("--options", type=json.loads, default={},
                   help='identify options on top of the defaults, as JSON (e.g. \'{"pca_components": 200}\')')
    p.add_argument("--embedding-iter", type=int, default=None,
                   help="L-BFGS iterations of each regression onto the embedding (default: fit_to_embedding's 1000)")
    p.add_argument("--out", default="results/state_manifold.json")
    a = p.parse_args(argv)
    out = {"settings": vars(a)}
    budget = contextlib.nullcontext() if a.embedding_iter is None else mock.patch(
        "sysid_deep.deep.fit_to_embedding", functools.partial(pretraining.fit_to_embedding, max_iter=a.embedding_iter))
    with warnings.catch_warnings(), budget:
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        for exp in a.experiments:
            out[exp] = {}
            for seed in a.seeds:
                out[exp][seed] = {"pretrained": pretrained(exp, seed, a.methods, a.options)}
                if a.train:
                    out[exp][seed]["trained"] = trained(exp, seed, a.methods, a.options)
                os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
                with open(a.out, "w") as fh:
                    json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
