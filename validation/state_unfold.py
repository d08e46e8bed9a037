"""Can the pre-training choose features that do not fold? (issue 16)

The slow-feature pre-training (``pretraining="slow"``, the default) takes the two
slowest directions of the encoder's last hidden layer (6 units) as the features. On
some seeds those two are folded: frames far apart in state get nearly the same
features, and the training does not unfold them (tile, pendulum seeds 3 and 4:
docs/state.md). This script asks whether another pair of the layer's 6 slow
directions is unfolded, and whether a criterion that needs no state can tell which:

- **candidates**: every pair ``(i, j)`` of the 6 slow directions (15; ``(0, 1)`` is
  the default), scaled and squashed as the pre-training does;
- **criterion** (no state): the one-step prediction error of the candidate features on
  the validation record by the least-squares fit, on the training record, of the next
  features on the NARX's regressors, their input products and a constant (the
  ``narx_linear + narx_bilinear`` start of ``narx_init="linear-first"``), over the
  features' variance: features that fold make the next features depend on which
  branch a frame is on, which no function of the features can predict;
- **fold** (with the state, to judge the criterion): the share of test frames whose
  state, estimated by the 5 nearest training features, is off by more than 5 px
  (tile) or 10 degrees (pendulum), and the test R^2 of a quadratic map fitted on the
  training record.

Usage::

    python validation/state_unfold.py --experiments tile pendulum --seeds 0 1 2 3 4

Seconds per seed (pre-training only, no training).
"""

import argparse
import itertools
import json
import os
import warnings

import numpy as np

import sysid_deep as sd
from sysid_deep import experiments
from sysid_deep.predictor import bilinear_regressors, regressor
from sysid_deep.pretraining import slow_directions
from sysid_deep.readout import feature_r2, pendulum_readout, tile_readout
from state_decompose import knn_map  # validation/ is on the path

SYSTEMS = {"tile": (experiments.moving_tile, tile_readout, 5.0), "pendulum": (experiments.pendulum, pendulum_readout, 10.0)}


def last_hidden(model, data):
    """The encoder's last hidden layer (the pre-training's input to the feature layer), rows are samples."""
    P, H = model._blocks(), model._to_features(data).T
    for k in range(model.net_.encoder.n_layers - 1):
        H = np.tanh(P[f"enc.W{k}"] @ H + P[f"enc.b{k}"])
    return H.T


def one_step_error(Z, U, Zv, Uv, order=2):
    """Validation one-step error over the variance of the least-squares structured predictor fitted on (Z, U)."""
    def design(Z, U):
        n, N = order, Z.shape[1]
        Phi = regressor([Z[:, n - 1 - k:N - 1 - k] for k in range(n)], [U[:, n - 1 - k:N - 1 - k] for k in range(n)])
        prod = bilinear_regressors(Phi, n, Z.shape[0], U.shape[0])
        return np.vstack([Phi, prod, np.ones((1, Phi.shape[1]))]).T, Z[:, n:].T

    A, T = design(Z, U)
    Av, Tv = design(Zv, Uv)
    coef = np.linalg.lstsq(A, T, rcond=None)[0]
    return float(np.sum((Av @ coef - Tv) ** 2) / np.sum((Tv - Tv.mean(axis=0)) ** 2))


def candidates(experiment, seed):
    simulate, make, far = SYSTEMS[experiment]
    train, st = simulate(seed=seed, return_state=True)
    val = simulate(seed=seed + experiments.VALIDATION_SEED_OFFSET)
    test, stt = simulate(seed=seed + experiments.TEST_SEED_OFFSET, return_state=True)
    reader = make()
    model = sd.identify(train, order=2, random_state=seed, max_iter=0, verbose=0)  # the pre-training alone
    H, Hv, Ht = (last_hidden(model, d) for d in (train, val, test))
    mean, V = slow_directions(H, H.shape[1])
    Us, Uvs = model._scale_u(train.u).T, model._scale_u(val.u).T
    target, target_t = reader.structure_target(st), reader.structure_target(stt)
    rows = []
    for pair in itertools.combinations(range(V.shape[1]), 2):
        W = V[:, list(pair)]
        s = 1.0 / np.max(np.abs((H - mean) @ W))
        Z, Zv, Zt = (np.tanh(s * (h - mean) @ W) for h in (H, Hv, Ht))
        est = knn_map(Z, target, Zt)
        if experiment == "pendulum":  # the nearest features' mean (cos, sin) read as an angle
            est = np.arctan2(est[:, 1], est[:, 0])[:, None]
        err = reader.error(est, reader.from_state(stt))
        if pair == (0, 1) and not np.allclose(Zt, model.encode(test)):
            raise RuntimeError("candidate (0, 1) should be the pre-training's own features")
        rows.append({"pair": list(pair), "criterion": one_step_error(Z.T, Us, Zv.T, Uvs),
                     "fold_share": float(np.mean(err > far)),
                     "r2": feature_r2(Zt, target_t, train_features=Z, train_target=target)})
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--experiments", nargs="+", default=["tile", "pendulum"], choices=sorted(SYSTEMS))
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--out", default="results/state_unfold.json")
    a = p.parse_args(argv)
    out = {"settings": vars(a)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        for exp in a.experiments:
            out[exp] = {}
            for seed in a.seeds:
                rows = candidates(exp, seed)
                out[exp][seed] = rows
                default = rows[0]
                chosen = min(rows, key=lambda r: r["criterion"])
                best = min(rows, key=lambda r: r["fold_share"])
                rank = np.argsort(np.argsort([r["criterion"] for r in rows]))
                corr = np.corrcoef(rank, np.argsort(np.argsort([r["fold_share"] for r in rows])))[0, 1]
                print(f"{exp} seed {seed}: default {default['pair']} fold {100 * default['fold_share']:.1f} % "
                      f"R^2 {default['r2']:.3f} crit {default['criterion']:.4f} | chosen {chosen['pair']} fold "
                      f"{100 * chosen['fold_share']:.1f} % R^2 {chosen['r2']:.3f} crit {chosen['criterion']:.4f} | "
                      f"least fold {best['pair']} {100 * best['fold_share']:.1f} % R^2 {best['r2']:.3f} | "
                      f"rank corr {corr:.2f}", flush=True)
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
