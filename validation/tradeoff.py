"""Why joint training's V_R is not separate training's with the default multi-step loss.

Issue 3 asks for two things at once on the pendulum: joint training beats N4SID and
naive at every horizon up to p = 8, and its reconstruction cost V_R stays within 0.2 of
separate training's. With the default 4-step loss the first holds and the second does
not (train V_R about -6.3 against -6.8). This script measures why.

For each seed it trains the default joint model and then refits *only its decoder* on
the paper's one-step joint cost V_R + V_P, with the encoder and the NARX, hence every
feature and every predicted feature, unchanged. If the blur of the default decoder were
a training failure, the sharper decoder would be better at every horizon. It is not:
it reaches separate training's V_R, and the best FIT at p <= 2 of any model here, but
its long-horizon FIT drops below N4SID's and naive's. The multi-step feature predictions
are uncertain (the NARX must rotate a loop by an angle read off two feature vectors),
and under a squared error the best prediction of an uncertain frame is a blurred one.
Sharp reconstruction and good 8-step predictions pull the one decoder in opposite
directions; the default loss takes the second.

It also trains the joint model with every ``loss_horizon`` in ``--loss-horizons`` (1 is
the paper's one-step V_P), the other side of the same trade-off.

Why the feature predictions are uncertain is measured last, without any images: the
paper's NARX network (and a larger one) is fitted to the *exact* features of the true
angle, ``0.8 (cos theta, sin theta)``, on the 1..8-step feature errors, and its
rolled-out angle error is reported on the training record and on an unseen one. The
larger network is near-exact on the training record and not on the unseen one: from 400
frames an MLP does not learn to rotate a circle by an angle it must read off two points
of it, the uncertainty the decoder hedges against.

Usage: ``python validation/tradeoff.py [--seeds 3] [--restarts 1]`` (about a minute per
seed and restart on one core).
"""

import argparse
import copy
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

import casadi as ca

import sysid_deep as sd
from sysid_deep.experiments import TEST_SEED_OFFSET, VALIDATION_SEED_OFFSET, pendulum
from sysid_deep.networks import MLP
from sysid_deep.objectives import CostGraph
from sysid_deep.optimizers import Problem, minimize
from sysid_deep.predictor import rollout


def refit_decoder(model, train, val):
    """Refit the decoder of a fitted joint model on the paper's one-step ``V_R + V_P``.

    Everything else is held at the fitted values; early stopping on ``val`` as in
    training. Returns a new model (the input is not changed).
    """
    sharp = copy.deepcopy(model)
    net = sharp.net_
    free = net.layout.indices("dec.")

    def graph(data):
        return CostGraph(net, sharp._to_features(data), sharp._scale_u(data.u), sharp._residual(data),
                         sharp.n_outputs_, "joint", 1, sharp.params_, free)

    g, gv = graph(train), graph(val)

    def validation(x):
        return float(gv.cost(x)), float(gv.terms(x)[0])

    res = minimize(Problem(g.cost, g.cost_grad, g.terms, validation), sharp.params_[free], "bfgs",
                   max_iter=3000, patience=500, verbose=0, label="decoder")
    sharp.params_ = g.full(res.x)
    return sharp


def oracle_narx(hidden, seed=0, horizon=8, restarts=2):
    """RMS angle error (degrees) of a NARX fitted to the exact features of the true angle.

    Returns ``{"train": [...], "test": [...]}`` at p = 1..``horizon``.
    """
    def record(s):
        data, state = pendulum(seed=s, return_state=True)
        return 0.8 * np.vstack([np.cos(state[:, 0]), np.sin(state[:, 0])]), data.u.T, state[:, 0]

    (Z, U, th), (Zt, Ut, tht) = record(seed), record(seed + TEST_SEED_OFFSET)
    mean, scale = U.mean(), U.std()
    U, Ut = (U - mean) / scale, (Ut - mean) / scale
    net = MLP([2 * 3, *hidden, 2], ["tanh"] * len(hidden) + ["linear"], "narx")
    x = ca.MX.sym("x", net.layout.size)
    P = net.layout.unpack(x)

    def predictions(Z, U):
        return rollout(lambda Phi: net(P, Phi), ca.DM(Z), ca.DM(U), 2, horizon)

    targets = ca.horzcat(*[ca.DM(Z[:, 1 + j:]) for j in range(1, horizon + 1)])
    J = ca.log(ca.sumsqr(targets - ca.horzcat(*predictions(Z, U))) / targets.shape[1])
    problem = Problem(ca.Function("J", [x], [J]), ca.Function("Jg", [x], [J, ca.gradient(J, x)]))
    rng = np.random.default_rng(seed)
    fits = [minimize(problem, 0.3 * rng.standard_normal(net.layout.size), "bfgs", max_iter=3000, verbose=0)
            for _ in range(restarts)]
    w = min(fits, key=lambda r: r.fun).x
    out = {}
    for part, (Zp, Up, thp) in (("train", (Z, U, th)), ("test", (Zt, Ut, tht))):
        preds = ca.Function("f", [x], predictions(Zp, Up))(w)
        err = [np.angle(np.exp(1j * (np.arctan2(*np.array(z)[::-1]) - thp[1 + p:])))
               for p, z in enumerate(preds, start=1)]
        out[part] = [float(np.degrees(np.sqrt(np.mean(e**2)))) for e in err]
    return out


def _models(seed, restarts, horizons):
    train = pendulum(seed=seed)
    val = pendulum(seed=seed + VALIDATION_SEED_OFFSET)
    kw = {"validation_data": val, "random_state": seed, "n_restarts": restarts, "verbose": 0}
    models = {f"joint, loss_horizon={k}": sd.identify(train, "joint", loss_horizon=k, **kw) for k in horizons}
    models["joint, sharp decoder"] = refit_decoder(models["joint, loss_horizon=4"], train, val)
    models["separate"] = sd.identify(train, "separate", **kw)
    models["n4sid"] = sd.identify(train, "n4sid")
    models["naive"] = sd.identify(train, "naive")
    return train, models


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 (default 3)")
    p.add_argument("--restarts", type=int, default=1, help="restarts of every deep model (default 1)")
    p.add_argument("--loss-horizons", type=int, nargs="+", default=[1, 2, 4, 8])
    p.add_argument("--oracle-only", action="store_true", help="only the exact-feature NARX fits")
    a = p.parse_args(argv)
    if 4 not in a.loss_horizons:
        p.error("--loss-horizons must include 4, the default whose decoder is refitted")
    cols = ("V_R train", "V_R test", "FIT_1", "FIT_4", "FIT_8")
    table = {}
    with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        print("NARX on the exact features of the true angle, fitted on the 1..8-step errors;")
        print("RMS angle error (degrees) of the rolled-out predictions, seed 0 (motion ~3.4 deg/step)")
        print(f"{'narx_hidden':14s}{'record':8s}" + "".join(f"{f'p={p}':>8s}" for p in (1, 2, 4, 8)))
        for hidden in ((4,), (16, 16)):
            res = oracle_narx(hidden)
            for part in ("train", "test"):
                print(f"{str(hidden):14s}{part:8s}" + "".join(f"{res[part][p - 1]:8.2f}" for p in (1, 2, 4, 8)))
    if a.oracle_only:
        return 0
    with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        for seed in range(a.seeds):
            train, models = _models(seed, a.restarts, a.loss_horizons)
            test = pendulum(seed=seed + TEST_SEED_OFFSET)
            cmp = sd.compare(test, *models.values(), horizons=[1, 4, 8], names=list(models))
            for name, m in models.items():
                v_r = (sd.costs(m, train)["V_R"], sd.costs(m, test)["V_R"]) if name != "naive" else (np.nan, np.nan)
                table.setdefault(name, []).append([*v_r, *cmp.fit[name]])
            print(f"seed {seed} done", flush=True)
    print(f"\npendulum, median over {a.seeds} seed(s); V_R on the training and test records, "
          "FIT_p (%) on the test record")
    print(f"{'model':26s}" + "".join(f"{c:>10s}" for c in cols))
    for name, rows in table.items():
        med = np.median(np.array(rows), axis=0)
        print(f"{name:26s}" + "".join(f"{v:10.2f}" for v in med))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
