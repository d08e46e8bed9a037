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

T. ``true dynamics, encoder's angles``: no NARX at all, the simulator's exact model
   run from the state fitted to the last 2 (and the model's order, and 4) angles the
   encoder reports (``true_dynamics``): the floor set by the encoder's angle error
   alone, for any predictor of that order that is exact on exact features.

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

``--no-refit``: only the encoder's error and fold, T, E and F (no NARX is refitted).
``--tile-models``: the tile's stages instead (:func:`tile_decompose`).

``--noise 0.5 1 2 --seeds 0 1 2 [--narx-hidden 16 16]``: stage A with white angle
noise of those standard deviations (degrees) on both records, no model: how precise
the features must be for a NARX of that size.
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

    def closest_approach(self, apart=30.0, block=256):
        """How near the loop comes to itself: the least distance between two of its points
        at least ``apart`` degrees apart, and their angles (degrees). Near zero the loop
        (nearly) crosses itself, a fold: frames of both angles get the same features.

        Computed ``block`` rows of the distance matrix at a time (``block x 3600``
        instead of the whole ``3600 x 3600 x 2`` differences, 200 MB), with the same result.
        """
        c, n = self.curve, len(self.curve)
        j = np.arange(n)
        best = (np.inf, 0, 0)
        for start in range(0, n, block):
            i = np.arange(start, min(start + block, n))
            d = np.sqrt(((c[i, None] - c[None]) ** 2).sum(axis=2))
            gap = np.abs((i[:, None] - j[None] + n // 2) % n - n // 2) * (360.0 / n)
            d[gap < apart] = np.inf
            a, b = np.unravel_index(np.argmin(d), d.shape)
            if d[a, b] < best[0]:
                best = (d[a, b], i[a], b)
        return float(best[0]), float(np.degrees(GRID[best[1]])), float(np.degrees(GRID[best[2]]))


def circle(theta):
    return 0.8 * np.vstack([np.cos(theta), np.sin(theta)])


def degrees(angle, theta):
    return np.degrees(np.abs(wrap_angle(angle - theta)))


def summary(errors):
    """RMS and median of the errors at every horizon (a list, p = 0..8)."""
    return {"rms": [float(np.sqrt(np.mean(e**2))) for e in errors],
            "median": [float(np.median(e)) for e in errors]}


def true_dynamics(theta_measured, u, order, horizon=HORIZON):
    """p-step angle predictions of the simulator's own (exact, linear) dynamics from measured angles.

    At every origin ``t`` the state ``[theta_t, omega_t]`` is the least-squares fit to the
    ``order`` measured angles ``theta_{t-k}`` (``k < order``), each written through the
    exact ZOH model and the known inputs as an affine function of the state at ``t``
    (exact on exact angles; for ``order = 2`` the unique fit); then the model runs
    ``horizon`` steps ahead. Returns ``[(N - order + 1 - p,)]`` for p = 0..horizon (of
    times ``order - 1 + p ..``): the floor of every predictor of that order that is exact
    on exact features, given the features' angle errors.
    """
    A, B = experiments.pendulum_zoh()
    Ainv = np.linalg.inv(A)
    N, u = len(theta_measured), np.ravel(u)
    out = [[] for _ in range(horizon + 1)]
    for t in range(order - 1, N):
        # theta_{t-k} = e1 (M_k x_t + c_k): x_{t-k} = A^-1 (x_{t-k+1} - B u_{t-k})
        M, c, rows, rhs = np.eye(2), np.zeros(2), [], []
        for k in range(order):
            if k:
                M, c = Ainv @ M, Ainv @ (c - B * u[t - k])
            rows.append(M[0])
            rhs.append(theta_measured[t - k] - c[0])
        x = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
        for p in range(horizon + 1):
            if t + p < N:
                out[p].append(x[0])
            if t + p + 1 < N:
                x = A @ x + B * u[t + p]
    return [np.array(o) for o in out]


def decompose(model, seed, hidden=None, restarts=2, refit=True):
    """The stages A-G and T for one model (its training record ``seed``); angle errors in degrees.

    ``refit=False`` skips the stages that fit a NARX (A-D, G): the encoder's error, its
    loop's closest approach to itself, T, E and F only (seconds instead of minutes).
    """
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
           "feature error p=0": summary([degrees(loop.angle(Zt), tht)]),
           "share of test frames > 10 deg off": float(np.mean(np.degrees(np.abs(delta_t)) > 10)),
           "loop's closest approach (distance, angles)": loop.closest_approach()}
    if not refit:
        stages = {}
    for k in sorted({2, n, 4}):
        out[f"T true dynamics, encoder's angles, {k} lags"] = summary(
            [degrees(a, tht[k - 1 + p:]) for p, a in enumerate(true_dynamics(tht + delta_t, test.u, k))])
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


def noise_floor(seed, sigmas, hidden, restarts=2, order=2):
    """Stage A with white angle noise of ``sigmas`` degrees on the training and test circles.

    How precise must the features be for a NARX of that size to meet a target: the
    angle error (degrees, against the true angle) at p = 0..8 for each noise level.
    """
    train, st = experiments.pendulum(seed=seed, return_state=True)
    test, stt = experiments.pendulum(seed=seed + experiments.TEST_SEED_OFFSET, return_state=True)
    th, tht = st[:, 0], stt[:, 0]
    mean, scale = train.u.mean(), train.u.std()
    U, Ut = (train.u.T - mean) / scale, (test.u.T - mean) / scale
    rng = np.random.default_rng([seed, 7])
    out = {}
    for sigma in sigmas:
        noisy, noisy_t = (t + np.radians(sigma) * rng.standard_normal(t.shape) for t in (th, tht))
        predict = fit_narx(circle(noisy), U, hidden, seed, HORIZON, restarts, order=order)
        atan = [np.arctan2(z[1], z[0]) for z in predict(circle(noisy_t), Ut)]
        out[f"{sigma:g}"] = summary([degrees(noisy_t, tht)]
                                    + [degrees(a, tht[order - 1 + p:]) for p, a in enumerate(atan, start=1)])
        r, md = out[f"{sigma:g}"]["rms"], out[f"{sigma:g}"]["median"]
        print(f"  circle, white angle noise {sigma:4g} deg, NARX {hidden}, order {order}:"
              + "".join(f"{r[p]:6.1f} /{md[p]:5.1f}" for p in SHOWN), flush=True)
    return out


def knn_map(Z, target, Zq, k=5):
    """The mean target of the ``k`` training features nearest to each query (rows are samples).

    A map from features to the state that assumes nothing of its form: where it fails,
    the features do not determine the state (a fold), whatever map one fits.
    """
    d = ((Zq[:, None, :] - Z[None]) ** 2).sum(axis=2)
    return target[np.argsort(d, axis=1)[:, :k]].mean(axis=1)


def tile_decompose(model, seed):
    """Where the tile's position error comes from: the stages of the tile (docs/state.md), in pixels.

    The tile is an integrator driven by its own increments (``p[k+1] = p[k] + u[k]``
    exactly), so exact dynamics run from any position estimate carry its error
    unchanged to every horizon: the floor at every ``p`` is the error at ``p = 0``.
    Stages, each on the test record ``seed + 2000``:

    - ``PCA-k projection``: the test frames reconstructed by the PCA alone (``k`` the
      model's components, and the decoder's width, which bounds what it can draw);
    - ``reconstruction``: decoder(encoder(frame)), read back (the auto-encoder's p = 0);
    - ``features -> position``: the true position predicted from the test features by
      the 5 nearest training features (no decoder, no assumed form), and by the
      quadratic map fitted on the training record (the structure the issue asks for);
      the quadratic and quintic R^2 on the test record, fitted on the training record;
    - ``T exact dynamics``: the reconstruction's read-back position plus the known
      increments, ``p = 8`` (equal to the reconstruction's error, shifted);
    - ``E own NARX``: the model's feature predictions at ``p = 8`` mapped to positions
      by the nearest training features (feature space, no decoder);
    - ``F frames``: what ``compare`` reports (decoded predictions, read back).

    Returns the RMS / median error (px), the share of frames more than 5 px off, the
    peak ratio where there is a frame, and the R^2 values.
    """
    from sklearn.preprocessing import PolynomialFeatures

    from sysid_deep.preprocessing import PixelPCA
    from sysid_deep.readout import feature_r2, tile_readout

    train, st = experiments.moving_tile(seed=seed, return_state=True)
    test, stt = experiments.moving_tile(seed=seed + experiments.TEST_SEED_OFFSET, return_state=True)
    reader, n = tile_readout(), model.net_.order
    peak_true = test.frames.max(axis=(1, 2)).mean()

    def score(est, true, frames=None):
        e = np.linalg.norm(np.asarray(est) - true, axis=1)
        out = {"rms": float(np.sqrt(np.mean(e**2))), "median": float(np.median(e)), "off_5px": float(np.mean(e > 5))}
        if frames is not None:
            out["peak_ratio"] = float(frames.max(axis=(1, 2)).mean() / peak_true)
        return out

    out = {"seed": seed}
    width = min(int(np.atleast_1d(model.hidden)[0]), model.pca_.n_components)  # the decoder's last hidden layer
    for k in sorted({model.pca_.n_components, width}):
        pca = PixelPCA(k).fit(train.Y)
        R = pca.inverse_transform(pca.transform(test.Y)).reshape(test.frames.shape)
        out[f"PCA-{k} projection"] = score(reader(R), stt, R)
    Z, Zt = model.encode(train), model.encode(test)
    rec = model.decode(Zt).reshape(test.frames.shape)
    pos0 = reader(rec)
    out["reconstruction"] = score(pos0, stt, rec)
    out["features -> position, 5 nearest"] = score(knn_map(Z, st, Zt), stt)
    quad = PolynomialFeatures(2).fit(Z)
    out["features -> position, quadratic (fitted on training)"] = score(
        quad.transform(Zt) @ np.linalg.lstsq(quad.transform(Z), st, rcond=None)[0], stt)
    out["R^2 quadratic / quintic (fitted on training, scored on test)"] = [
        feature_r2(Zt, stt, k, train_features=Z, train_target=st) for k in (2, 5)]
    p = HORIZON
    shift = np.cumsum(test.u, axis=0)  # p[t + p] = p[t] + u[t] + ... + u[t + p - 1]
    moved = pos0[:-p] + (shift[p - 1:-1] - np.vstack([np.zeros((1, 2)), shift[:-p - 1]]))
    out["T exact dynamics from the reconstruction, p=8"] = score(moved, stt[p:])
    P, net = model._blocks(), model.net_
    own = rollout(lambda Phi: net.step(P, Phi), Zt.T, model._scale_u(test.u).T, n, p)
    zp = np.asarray(own[p - 1]).T
    out["E own NARX, p=8, 5 nearest"] = score(knn_map(Z, st, zp), stt[n - 1 + p:])
    frames = model.decode(zp).reshape((-1,) + test.frames.shape[1:])
    out["F frames, p=8"] = score(reader(frames), stt[n - 1 + p:], frames)
    return out


def report(rows):
    """Median over the models of every stage, printed: RMS / median (deg) at p in SHOWN."""
    stages = [k for k in rows[0] if k[:2] in ("T ", "A ", "B ", "C ", "D ", "E ", "F ", "G ") or k == "feature error p=0"]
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
    for r in rows:
        d, a, b = r["loop's closest approach (distance, angles)"]
        print(f"seed {r['seed']}: {100 * r['share of test frames > 10 deg off']:.1f} % of the test frames more than "
              f"10 deg off; the loop comes within {d:.4f} of itself (at {a:.0f} and {b:.0f} deg)")
    return med


def tile_report(rows):
    """Median over the models of every tile stage, printed."""
    print(f"\ntile: position error RMS / median (px), share > 5 px, peak ratio; median over seeds "
          f"{[r['seed'] for r in rows]}")
    med = {}
    for k in rows[0]:
        if k == "seed":
            continue
        if isinstance(rows[0][k], list):
            med[k] = np.median([r[k] for r in rows], axis=0).tolist()
            print(f"  {k:55s}" + " / ".join(f"{v:.3f}" for v in med[k]))
            continue
        med[k] = {f: float(np.median([r[k][f] for r in rows])) for f in rows[0][k]}
        m = med[k]
        print(f"  {k:55s}{m['rms']:6.2f} /{m['median']:5.2f}  {100 * m['off_5px']:5.1f} %"
              + (f"  peak {m['peak_ratio']:.2f}" if "peak_ratio" in m else ""))
        print("     per seed: " + ", ".join(f"{r[k]['rms']:.1f}/{r[k]['median']:.1f}" for r in rows))
    return med


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--models", nargs="+", default=[], help="saved pendulum models, named *_<seed>.npz")
    p.add_argument("--noise", type=float, nargs="+", metavar="DEG",
                   help="instead: stage A with white angle noise of these standard deviations (degrees)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="records of --noise")
    p.add_argument("--order", type=int, default=2, help="NARX order of --noise")
    p.add_argument("--narx-hidden", type=int, nargs="+", default=None,
                   help="hidden widths of the refitted NARXs (default: the model's)")
    p.add_argument("--restarts", type=int, default=2, help="BFGS fits per refitted NARX (best kept)")
    p.add_argument("--no-refit", action="store_true",
                   help="skip the stages that refit a NARX (A-D, G): the encoder, its loop, T, E and F only")
    p.add_argument("--tile-models", nargs="+", default=[], help="instead: saved tile models, named *_<seed>.npz")
    p.add_argument("--out", default="results/state_decompose.json")
    a = p.parse_args(argv)
    if a.tile_models:
        with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
            warnings.simplefilter("ignore", sd.ConvergenceWarning)
            rows = [tile_decompose(sd.load(f), int(re.search(r"_(\d+)\.npz$", f).group(1))) for f in a.tile_models]
        med = tile_report(rows)
        os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
        with open(a.out, "w") as fh:
            json.dump({"settings": vars(a), "per_model": rows, "median": med}, fh, indent=1)
        return 0
    if a.noise:
        hidden = (4,) if a.narx_hidden is None else tuple(a.narx_hidden)
        with threadpool_limits(limits=1, user_api="blas"):
            out = {"settings": vars(a), "noise": {s: noise_floor(s, a.noise, hidden, a.restarts, a.order)
                                                  for s in a.seeds}}
        os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
        with open(a.out, "w") as fh:
            json.dump(out, fh, indent=1)
        return 0
    rows = []
    with threadpool_limits(limits=1, user_api="blas"), warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        for path in a.models:
            seed = int(re.search(r"_(\d+)\.npz$", path).group(1))
            rows.append(decompose(sd.load(path), seed, None if a.narx_hidden is None else tuple(a.narx_hidden),
                                  a.restarts, refit=not a.no_refit))
            print(f"{path}: done", flush=True)
    out = {"settings": vars(a), "per_model": rows, "median": report(rows)}
    os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(out, fh, indent=1)
    print(f"written to {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
