"""What a NARX learns from 400 frames, the encoder held (issue 16): structure, decay, data.

From the encoder of a trained pendulum model (the "lbl" option: ``narx_linear``,
``narx_bilinear``, ``narx_init="linear-first"``), exact dynamics reach 4.3 / 1.8
degrees at p = 8 (RMS / median) while the jointly trained NARX reaches 22.6 / 10.8 in
feature space, and lbl trained on 1600 frames reaches 9.8 / 3.4. This script holds one
model's encoder and refits its NARX (the same structure: ``step`` of
:class:`~sysid_deep.networks.AutoencoderNARX`) in feature space on the 1..8-step
feature errors, changing one thing at a time:

- ``own``: the model's jointly trained NARX, not refitted (stage E of
  ``state_decompose.py``);
- ``refit``: started from it, fitted on the 400 training frames' features (what
  ``refine_narx=8`` does inside the library);
- ``frames=1600``: the same encoder, the NARX fitted on the features of the first 1600
  frames of the same record (its first 400 are the training record): is the 1600-frame
  gain the NARX's data or the encoder's?
- ``residual``: the step written as ``2 z_{t-1} - z_{t-2} + f(...)``, ``f`` the
  structured NARX, with weight decay ``lambda |w|^2`` on ``f``'s weights chosen on the
  validation record's 8-step feature error: decay toward constant velocity;
- ``decay``: the same decay toward zero on the plain form;
- ``symmetry``: the training frames rotated by 90, 180, 270 degrees and mirrored (the
  pendulum is seen from above with its pivot at the frame centre and no gravity
  torque, so its dynamics are invariant under rotations of the frame and, with the
  torque negated, under mirrors: 8 records of valid dynamics from one), encoded by the
  same encoder (``sysid_deep.experiments.symmetric_copies``);
- ``train+val``: the validation record's features added to the training set (so no
  validation is left for selection: an upper bound of what 800 frames give).

Angles are read from the features by the nearest point of the model's loop
(``state_decompose.Loop``, fitted on the training features), on the test record
``s + 2000``. Usage::

    python validation/state_narx.py --models results/models/pendulum_lbl_{0,1,2,3,4}.npz \\
        --out results/state_narx.json [--no-decay]

where each model is ``identify(pendulum(seed=s), order=2, validation_data=pendulum(seed=s
+ 1000), random_state=s, narx_linear=True, narx_bilinear=True,
narx_init="linear-first")``, saved with ``model.save``.
"""

import argparse
import json
import os
import re
import warnings

import casadi as ca
import numpy as np
from threadpoolctl import threadpool_limits

import sysid_deep as sd
from sysid_deep import experiments
from sysid_deep.networks import Layout
from sysid_deep.optimizers import Problem, minimize
from sysid_deep.predictor import rollout
from state_decompose import HORIZON, Loop, degrees, summary  # validation/ is on the path

DECAYS = (1e-3, 1e-2, 1e-1)


class NarxFit:
    """The model's NARX alone, as a function of its own flat parameter vector."""

    def __init__(self, model):
        self.model, self.net = model, model.net_
        names = [b for b in model.net_.layout.blocks if b[0].startswith("narx.")]
        self.layout = Layout(names)
        self.w_own = self.layout.pack({k: v for k, v in model._blocks().items() if k.startswith("narx.")})

    def step(self, P, Phi, residual=False):
        out = self.net.step(P, Phi)
        if residual:  # constant velocity plus what f adds: z_{t-1} + (z_{t-1} - z_{t-2})
            m = self.net.latent_dim
            block = m + self.net.nu
            out = out + 2 * Phi[:m, :] - Phi[block:block + m, :]
        return out

    def predictions(self, P, records, residual):
        n = self.net.order
        return [rollout(lambda Phi: self.step(P, Phi, residual), ca.DM(Z), ca.DM(U), n, HORIZON)
                for Z, U in records]

    def fit(self, records, w0, residual=False, decay=0.0, max_iter=3000):
        """BFGS on the log mean squared 1..8-step feature error of ``records`` (+ decay)."""
        x = ca.MX.sym("x", self.layout.size)
        P = self.layout.unpack(x)
        n = self.net.order
        targets = ca.horzcat(*[ca.DM(Z[:, n - 1 + j:]) for Z, _ in records for j in range(1, HORIZON + 1)])
        preds = ca.horzcat(*[z for rec in self.predictions(P, records, residual) for z in rec])
        J = ca.log(ca.sumsqr(targets - preds) / targets.numel())
        if decay:
            weights = [i for i, b in enumerate(self.layout.blocks) if not b[0].startswith("narx.b")]
            J = J + decay * sum(ca.sumsqr(P[self.layout.blocks[i][0]]) for i in weights)
        problem = Problem(ca.Function("J", [x], [J]), ca.Function("Jg", [x], [J, ca.gradient(J, x)]))
        return minimize(problem, np.asarray(w0, float), "bfgs", max_iter=max_iter, verbose=0).x

    def predict(self, w, Z, U, residual=False):
        P = self.layout.unpack(ca.DM(w))
        return [np.array(z) for z in self.predictions(P, [(Z, U)], residual)[0]]

    def v_f(self, w, Z, U, residual=False):
        """log mean squared 1..8-step feature error over the features' variance (the library's V_F)."""
        n = self.net.order
        err = np.concatenate([(z - Z[:, n - 1 + j:]).ravel() for j, z in enumerate(self.predict(w, Z, U, residual), 1)])
        return float(np.log(np.mean(err**2) / Z.var(axis=1).sum() * Z.shape[0]))


def study(model, seed, decays=DECAYS, decay=True):
    """Angle errors (degrees) at p = 0..8 on the test record of every NARX fit above.

    ``decay=False`` skips the ``decay`` and ``residual`` grids (8 of the fits).
    """
    train, st = experiments.pendulum(seed=seed, return_state=True)
    long_ = experiments.pendulum(seed=seed, n_frames=1600)
    val = experiments.pendulum(seed=seed + experiments.VALIDATION_SEED_OFFSET)
    test, stt = experiments.pendulum(seed=seed + experiments.TEST_SEED_OFFSET, return_state=True)

    def rec(d):
        return model.encode(d).T, model._scale_u(d.u).T

    R, Rl, Rv, Rt = rec(train), rec(long_), rec(val), rec(test)
    loop = Loop(st[:, 0], R[0])
    tht, n = stt[:, 0], model.net_.order
    fit = NarxFit(model)
    # zero output layer and structured terms for the residual form: f starts at nothing
    last = fit.net.narx.n_layers - 1
    w_zero = fit.w_own.copy()
    for name in ("narx.L", "narx.B", f"narx.W{last}", f"narx.b{last}"):
        w_zero[fit.layout.indices(name)] = 0.0

    def score(w, residual=False):
        Zp = fit.predict(w, *Rt, residual)
        s = summary([degrees(loop.angle(Rt[0]), tht)]
                    + [degrees(loop.angle(z), tht[n - 1 + p:]) for p, z in enumerate(Zp, start=1)])
        s["val_V_F"] = fit.v_f(w, *Rv, residual)
        return s

    def show(name, s):
        print(f"  seed {seed} {name}: p = 8 {s['rms'][HORIZON]:.1f} / {s['median'][HORIZON]:.1f}, "
              f"validation V_F {s['val_V_F']:.3f}", flush=True)
        return s

    out = {"seed": seed, "own": show("own", score(fit.w_own))}
    out["refit"] = show("refit", score(fit.fit([R], fit.w_own)))
    out["frames=1600"] = show("frames=1600", score(fit.fit([Rl], fit.w_own)))
    out["symmetry"] = show("symmetry", score(fit.fit([rec(d) for d in experiments.symmetric_copies(train)], fit.w_own)))
    out["train+val"] = show("train+val", score(fit.fit([R, Rv], fit.w_own)))
    for residual, w0, label in ((False, fit.w_own, "decay"), (True, w_zero, "residual")) if decay else ():
        runs = {lam: show(f"{label} {lam:g}", score(fit.fit([R], w0, residual, lam), residual))
                for lam in (0.0, *decays)}
        out[f"{label}, lambda per value"] = {f"{lam:g}": r for lam, r in runs.items()}
        best = min(runs, key=lambda lam: runs[lam]["val_V_F"])
        out[label] = dict(runs[best], chosen=best)
    return out


def report(rows):
    names = [k for k in rows[0] if k != "seed" and "per value" not in k]
    print(f"\np = 8 angle error RMS / median (deg), feature space, seeds {[r['seed'] for r in rows]}")
    med = {}
    for k in names:
        rms = np.median([r[k]["rms"][HORIZON] for r in rows])
        md = np.median([r[k]["median"][HORIZON] for r in rows])
        med[k] = {"rms": float(rms), "median": float(md)}
        per = ", ".join(f"{r[k]['rms'][HORIZON]:.1f}/{r[k]['median'][HORIZON]:.1f}" for r in rows)
        chosen = [r[k].get("chosen") for r in rows]
        print(f"  {k:14s}{rms:6.1f} /{md:5.1f}   per seed {per}"
              + (f"   lambda {chosen}" if chosen[0] is not None else ""))
    return med


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--models", nargs="+", required=True, help="saved pendulum models, named *_<seed>.npz")
    p.add_argument("--no-decay", action="store_true", help="skip the decay and residual grids")
    p.add_argument("--out", default="results/state_narx.json")
    a = p.parse_args(argv)
    rows = []
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        for path in a.models:
            rows.append(study(sd.load(path), int(re.search(r"_(\d+)\.npz$", path).group(1)), decay=not a.no_decay))
            print(f"{path}: done", flush=True)
            with open(a.out, "w") as fh:  # what is done survives an interrupted run
                json.dump({"settings": vars(a), "per_model": rows, "median": report(rows)}, fh, indent=1)
    print(f"written to {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
