"""Where the pendulum's long-horizon angle error comes from (issue 16): a decomposition.

The pendulum is deterministic given the torques (``pendulum_zoh``: linear angle
dynamics, no process noise), so every bit of its p-step angle error is model error.
This script follows one trained model's error from ideal features to its own
predicted frames, each stage changing one thing, all NARXs fitted by the same
procedure (``tradeoff.fit_narx``: BFGS on the 1..8-step feature errors, the paper's
network size unless ``--narx-hidden`` says otherwise, the order of the model):

A. ``circle``: the exact features ``0.8 (cos theta, sin theta)`` of the true angle
   (what a NARX of that size learns from 400 frames with perfect features);
B. ``circle + model's angle error``: the same circle at the angle the model's
   encoder reports, ``theta + delta`` (``delta`` below), so only the encoder's angle
   error is added, with its real correlation in time;
C. ``model's loop``: the smooth curve ``f(theta)`` the model's features follow
   (``f`` a least-squares Fourier series of the true angle, 6 harmonics, fitted to
   the training record's features), so only the warp of the loop is added;
D. ``model's features``: the encoded training and test frames (warp and error), a
   NARX refitted on them;
E. ``model's own NARX``: the jointly trained predictor, unchanged;
F. ``model's frames``: E decoded and read back from the pixels by template matching
   (the number ``compare`` reports);
G. ``D's predictions decoded``: the NARX refitted in D, its predictions drawn by the
   model's decoder and read back as in F.

Angles are read from features by the nearest point of the loop (``f`` on a 0.1
degree grid; for A and B, ``atan2``), so A-E are scored in feature space and only F
goes through the decoder. ``delta`` is the angle the encoder reports minus the true
one: the feature error at p = 0, printed beside the pixel error at p = 0 (the
decoder's readback).

Usage::

    python validation/state_decompose.py --models results/models/pendulum_joint_{0,1,2}.npz \\
        --out results/state_decompose.json

where each model file is ``model.save(...)`` of ``identify(pendulum(seed=s), ...,
validation_data=pendulum(seed=s + 1000), random_state=s)``, named ``*_<s>.npz`` (the
seed is read from the name). Scores are on the test record ``s + 2000``.
"""

import argparse
import json
import os
import re
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

import sysid_deep as sd
from sysid_deep import experiments
from sysid_deep.predictor import rollout
from sysid_deep.readout import pendulum_readout, wrap_angle
from tradeoff import fit_narx  # validation/ is on the path of a script run from anywhere

HORIZON = 8
SHOWN = (0, 1, 2, 4, 8)
GRID = np.radians(np.arange(0.0, 360.0, 0.1))


def fourier(theta, harmonics=6):
    """The Fourier design matrix ``[1, cos k theta, sin k theta]`` (N, 1 + 2 harmonics)."""
    k = np.arange(1, harmonics + 1)
    return np.column_stack([np.ones_like(theta), np.cos(np.outer(theta, k)), np.sin(np.outer(theta, k))])


class Loop:
    """The model's loop ``f(theta)`` and its inverse (nearest grid point), for scoring."""

    def __init__(self, theta, Z):
        self.coef = np.linalg.lstsq(fourier(theta), Z.T, rcond=None)[0]
        self.curve = fourier(GRID) @ self.coef  # (len(GRID), 2)

    def __call__(self, theta):
        return (fourier(theta) @ self.coef).T

    def angle(self, Z):
        d = ((Z.T[:, None, :] - self.curve[None]) ** 2).sum(axis=2)
        return GRID[np.argmin(d, axis=1)]


def circle(theta):
    return 0.8 * np.vstack([np.cos(theta), np.sin(theta)])


def degrees(angle, theta):
    return np.degrees(np.abs(wrap_angle(angle - theta)))


def summary(errors):
    """RMS and median of the errors at every horizon (a list, p = 0..8)."""
    return {"rms": [float(np.sqrt(np.mean(e**2))) for e in errors],
            "median": [float(np.median(e)) for e in errors]}


def decompose(model, seed, hidden=None, restarts=2):
    """The stages A-F for one model (its training record ``seed``); angle errors in degrees."""
    train, st = experiments.pendulum(seed=seed, return_state=True)
    test, stt = experiments.pendulum(seed=seed + experiments.TEST_SEED_OFFSET, return_state=True)
    th, tht = st[:, 0], stt[:, 0]
    n = model.net_.order
    hidden = tuple(model.narx_hidden) if hidden is None else hidden
    mean, scale = train.u.mean(), train.u.std()
    U, Ut = (train.u.T - mean) / scale, (test.u.T - mean) / scale
    Z, Zt = model.encode(train).T, model.encode(test).T
    loop = Loop(th, Z)
    delta, delta_t = wrap_angle(loop.angle(Z) - th), wrap_angle(loop.angle(Zt) - tht)

    def atan(z):
        return np.arctan2(z[1], z[0])

    def targets(p):  # the true angle at the times predictions of horizon p are made for
        return tht[n - 1 + p:]

    stages = {"A circle": (circle(th), circle(tht), atan, atan(circle(tht))),
              "B circle + model's angle error": (circle(th + delta), circle(tht + delta_t), atan, tht + delta_t),
              "C model's loop": (loop(th), loop(tht), loop.angle, tht),
              "D model's features": (Z, Zt, loop.angle, loop.angle(Zt))}
    out = {"order": n, "narx_hidden": list(hidden), "seed": seed,
           "feature error p=0": summary([degrees(loop.angle(Zt), tht)])}
    reader = pendulum_readout()
    for name, (Ztr, Zte, angle, a0) in stages.items():
        predict = fit_narx(Ztr, U, hidden, seed, HORIZON, restarts, order=n)
        Zp = predict(Zte, Ut)
        out[name] = summary([degrees(a0, tht)] + [degrees(angle(z), targets(p)) for p, z in enumerate(Zp, start=1)])
        if name.startswith("D"):  # the refitted NARX's predictions through the model's decoder
            frames = [reader(model.decode(z.T))[:, 0] for z in Zp]
            out["G D's predictions decoded"] = summary(
                [degrees(reader(model.decode(Zt.T))[:, 0], tht)]
                + [degrees(a, targets(p)) for p, a in enumerate(frames, start=1)])
    P, net = model._blocks(), model.net_
    own = rollout(lambda Phi: net.step(P, Phi), Zt, model._scale_u(test.u).T, n, HORIZON)
    own = [np.asarray(z) for z in own]
    out["E model's own NARX"] = summary([degrees(loop.angle(Zt), tht)]
                                        + [degrees(loop.angle(z), targets(p)) for p, z in enumerate(own, start=1)])
    res = sd.compare(test, model, horizons=list(range(HORIZON + 1)), state=stt, readout=pendulum_readout())
    err = res.to_dict()["state_error"]
    name = next(iter(err))
    out["F model's frames"] = {"rms": err[name]["rms"], "median": err[name]["median"]}
    return out


def report(rows):
    """Median over the models of every stage, printed: RMS / median (deg) at p in SHOWN."""
    stages = [k for k in rows[0] if k[:2] in ("A ", "B ", "C ", "D ", "E ", "F ", "G ") or k == "feature error p=0"]
    print(f"\nangle error RMS / median (deg), median over seeds {[r['seed'] for r in rows]} "
          f"(order {rows[0]['order']}, NARX {rows[0]['narx_hidden']})")
    print(f"{'stage':34s}" + "".join(f"{f'p={p}':>13s}" for p in SHOWN))
    med = {}
    for k in stages:
        rms = np.median([r[k]["rms"] for r in rows], axis=0)
        md = np.median([r[k]["median"] for r in rows], axis=0)
        med[k] = {"rms": rms.tolist(), "median": md.tolist()}
        cols = SHOWN if len(rms) > 1 else (0,)
        print(f"{k:34s}" + "".join(f"{rms[p]:6.1f} /{md[p]:5.1f}" for p in cols))
    return med


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--models", nargs="+", required=True, help="saved pendulum models, named *_<seed>.npz")
    p.add_argument("--narx-hidden", type=int, nargs="+", default=None,
                   help="hidden widths of the refitted NARXs (default: the model's)")
    p.add_argument("--restarts", type=int, default=2, help="BFGS fits per refitted NARX (best kept)")
    p.add_argument("--out", default="results/state_decompose.json")
    a = p.parse_args(argv)
    rows = []
    with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        for path in a.models:
            seed = int(re.search(r"_(\d+)\.npz$", path).group(1))
            rows.append(decompose(sd.load(path), seed, None if a.narx_hidden is None else tuple(a.narx_hidden),
                                  a.restarts))
            print(f"{path}: done", flush=True)
    out = {"settings": vars(a), "per_model": rows, "median": report(rows)}
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(out, fh, indent=1)
    print(f"written to {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
