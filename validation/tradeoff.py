"""Why joint training's V_R is not separate training's with the default multi-step loss.

Issue 3 asks for two things at once on the pendulum: joint training beats N4SID and
naive at every horizon up to p = 8, and its reconstruction cost V_R stays within 0.2 of
separate training's. With the default 4-step loss the first holds and the second does
not (train V_R about -6.3 against -6.8). This script measures why, on seeds 0..N-1
(training record ``seed``, validation ``seed + 1000``, test ``seed + 2000``).

1. The joint model for every ``loss_horizon`` in ``--loss-horizons`` (1 is the paper's
   one-step V_P): the shorter the horizon, the sharper the reconstruction and the worse
   the long-horizon FIT.
2. The default model with ``refine_decoder=True``: the same encoder and NARX, hence every
   feature and every predicted feature, with only the decoder refitted on the paper's
   one-step V_R + V_P. If the blur of the default decoder were a training failure, the
   sharper decoder would be better at every horizon. It is not: it reaches separate
   training's V_R and the best FIT_1 and FIT_2 of all models here, but falls below
   N4SID at p = 8. The multi-step feature predictions are uncertain, and under a squared
   error the best prediction of an uncertain frame is a blurred one; one decoder serves
   every horizon, and the default loss chooses the long ones.
3. Why the feature predictions are uncertain, measured without images: the paper's NARX
   network (and a larger one) fitted to the *exact* features of the true angle,
   ``0.8 (cos theta, sin theta)``, on the 1..8-step feature errors, and its rolled-out
   angle error on the training record and on an unseen one. The larger network is
   near-exact on the training record and not on the unseen one: from 400 frames an MLP
   does not learn to rotate a circle by an angle it must read off two points of it.

``--train-frames`` lengthens the training records (validation and test keep the paper's
400 frames). Every number printed is also written to ``--out`` (JSON).

Usage: ``python validation/tradeoff.py [--seeds 3] [--restarts 1] [--train-frames 400]``
(about 3 minutes with the defaults on one core).
"""

import argparse
import json
import os
import warnings

import casadi as ca
import numpy as np
from threadpoolctl import threadpool_limits

import sysid_deep as sd
from sysid_deep.experiments import TEST_SEED_OFFSET, VALIDATION_SEED_OFFSET, pendulum
from sysid_deep.networks import MLP
from sysid_deep.optimizers import Problem, minimize
from sysid_deep.predictor import rollout


def fit_narx(Z, U, hidden, seed=0, horizon=8, restarts=2, order=2):
    """A NARX of order ``order`` fitted to the features ``Z`` ``(2, N)`` on their 1..``horizon``-step errors.

    ``U`` ``(1, N)`` are the scaled inputs. The best of ``restarts`` BFGS fits from
    random initialisations is kept; returns ``predict(Z, U) -> [(2, N - order + 1 - p)]``,
    the rolled-out predictions for p = 1..``horizon`` (of times ``order - 1 + p ..``).
    """
    net = MLP([order * 3, *hidden, 2], ["tanh"] * len(hidden) + ["linear"], "narx")
    x = ca.MX.sym("x", net.layout.size)
    P = net.layout.unpack(x)

    def predictions(Z, U):
        return rollout(lambda Phi: net(P, Phi), ca.DM(Z), ca.DM(U), order, horizon)

    targets = ca.horzcat(*[ca.DM(Z[:, order - 1 + j:]) for j in range(1, horizon + 1)])
    J = ca.log(ca.sumsqr(targets - ca.horzcat(*predictions(Z, U))) / targets.shape[1])
    problem = Problem(ca.Function("J", [x], [J]), ca.Function("Jg", [x], [J, ca.gradient(J, x)]))
    rng = np.random.default_rng(seed)
    fits = [minimize(problem, 0.3 * rng.standard_normal(net.layout.size), "bfgs", max_iter=3000, verbose=0)
            for _ in range(restarts)]
    w = min(fits, key=lambda r: r.fun).x
    return lambda Z, U: [np.array(z) for z in ca.Function("f", [x], predictions(Z, U))(w)]


def oracle_narx(hidden, seed=0, horizon=8, restarts=2):
    """RMS angle error (degrees) of a NARX fitted to the exact features of the true angle.

    Returns ``{"train": [...], "test": [...], "step": float}``: the errors at
    p = 1..``horizon`` on the training record (``seed``) and on its test record, and the
    mean absolute angle step of the training record.
    """
    def record(s):
        data, state = pendulum(seed=s, return_state=True)
        return 0.8 * np.vstack([np.cos(state[:, 0]), np.sin(state[:, 0])]), data.u.T, state[:, 0]

    (Z, U, th), (Zt, Ut, tht) = record(seed), record(seed + TEST_SEED_OFFSET)
    mean, scale = U.mean(), U.std()
    U, Ut = (U - mean) / scale, (Ut - mean) / scale
    predict = fit_narx(Z, U, hidden, seed, horizon, restarts)
    out = {"step": float(np.degrees(np.mean(np.abs(np.diff(th)))))}
    for part, (Zp, Up, thp) in (("train", (Z, U, th)), ("test", (Zt, Ut, tht))):
        err = [np.angle(np.exp(1j * (np.arctan2(*z[::-1]) - thp[1 + p:])))
               for p, z in enumerate(predict(Zp, Up), start=1)]
        out[part] = [float(np.degrees(np.sqrt(np.mean(e**2)))) for e in err]
    return out


def _models(seed, restarts, loss_horizons, train_frames):
    train = pendulum(n_frames=train_frames, seed=seed)
    val = pendulum(seed=seed + VALIDATION_SEED_OFFSET)
    kw = {"validation_data": val, "random_state": seed, "n_restarts": restarts, "verbose": 0}
    models = {f"joint, loss_horizon={k}": sd.identify(train, "joint", loss_horizon=k, **kw) for k in loss_horizons}
    # the default model with its decoder refitted: with one restart the same encoder and
    # NARX as the loss_horizon=4 row, bit for bit (with more, the restarts are compared
    # on the refit's cost and the kept one may differ)
    models["joint, refine_decoder"] = sd.identify(train, "joint", refine_decoder=True, **kw)
    models["separate"] = sd.identify(train, "separate", **kw)
    models["n4sid"] = sd.identify(train, "n4sid")
    models["naive"] = sd.identify(train, "naive")
    return train, models


HORIZONS = tuple(range(1, 9))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 (default 3)")
    p.add_argument("--restarts", type=int, default=1, help="restarts of every deep model (default 1)")
    p.add_argument("--loss-horizons", type=int, nargs="+", default=[1, 2, 4, 8])
    p.add_argument("--train-frames", type=int, default=400,
                   help="frames of the training records (default 400, the paper's; validation and test keep 400)")
    p.add_argument("--oracle-only", action="store_true", help="only the exact-feature NARX fits")
    p.add_argument("--out", default="results/tradeoff.json", help="JSON file of every number printed")
    a = p.parse_args(argv)
    out = {"settings": vars(a), "horizons": list(HORIZONS), "oracle": {}, "per_seed": []}
    with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        for hidden in ((4,), (16, 16)):
            out["oracle"][str(hidden)] = oracle_narx(hidden)
        print("NARX on the exact features of the true angle, fitted on the 1..8-step errors; RMS angle")
        print(f"error (degrees) of the rolled-out predictions, seed 0 (mean step "
              f"{out['oracle']['(4,)']['step']:.1f} degrees)")
        print(f"{'narx_hidden':14s}{'record':8s}" + "".join(f"{f'p={p}':>8s}" for p in HORIZONS))
        for hidden, res in out["oracle"].items():
            for part in ("train", "test"):
                print(f"{hidden:14s}{part:8s}" + "".join(f"{res[part][p - 1]:8.2f}" for p in HORIZONS))
        for seed in range(0 if a.oracle_only else a.seeds):
            train, models = _models(seed, a.restarts, a.loss_horizons, a.train_frames)
            test = pendulum(seed=seed + TEST_SEED_OFFSET)
            cmp = sd.compare(test, *models.values(), horizons=HORIZONS, names=list(models))
            row = {"seed": seed}
            for name, m in models.items():
                row[name] = {"fit_percent": cmp.fit[name].tolist()}
                # naive has no reconstruction: null in the JSON, nan in the table
                v_r = (sd.costs(m, train)["V_R"], sd.costs(m, test)["V_R"]) if name != "naive" else (None, None)
                row[name] |= {"V_R_train": v_r[0], "V_R_test": v_r[1]}
            out["per_seed"].append(row)
            print(f"seed {seed} done", flush=True)
    if out["per_seed"]:
        cols = ("V_R train", "V_R test") + tuple(f"FIT_{p}" for p in HORIZONS)
        print(f"\npendulum, {a.train_frames} training frames, median over {a.seeds} seed(s); V_R on the "
              "training and test records, FIT_p (%) on the test record")
        print(f"{'model':24s}" + "".join(f"{c:>9s}" for c in cols))
        out["median"] = {}
        for name in out["per_seed"][0]:
            if name == "seed":
                continue
            rows = [[r[name]["V_R_train"], r[name]["V_R_test"], *r[name]["fit_percent"]] for r in out["per_seed"]]
            med = np.median(np.array(rows, dtype=float), axis=0)
            out["median"][name] = {c: (float(v) if np.isfinite(v) else None) for c, v in zip(cols, med)}
            print(f"{name:24s}" + "".join(f"{v:9.2f}" for v in med))
    folder = os.path.dirname(a.out)
    if folder:
        os.makedirs(folder, exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(out, fh, indent=1, allow_nan=False)
    print(f"written to {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
