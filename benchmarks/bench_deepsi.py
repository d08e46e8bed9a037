"""deepSI side by side: its CNN_SUBNET on the suite's frames and SUBNET on PCA scores.

Usage::

    pip install torch==2.13.0          # first: the CPU wheel, so deepSI does not pull a CUDA build
    pip install -e ".[bench]"          # deepSI 0.4.4 and its light dependencies
    python benchmarks/bench_deepsi.py --systems ball pendulum --budget-minutes 60
    python benchmarks/bench_deepsi.py --quick     # a few iterations: checks the plumbing only

Both toolboxes see exactly the same records (``sysid_deep.suite.load_system``: train,
validation, test) and are scored by ``sysid_deep.compare`` on the same test time steps.
deepSI's p-step prediction of ``y[t]`` is its own structure: the encoder estimates the
state at ``k = t - p + 1`` from ``y[k - na .. k - 1]`` (frames up to ``t - p``) and
``u[k - nb .. k - 1]``, ``f`` is stepped ``p - 1`` times with the known inputs
``u[k] .. u[t - 1]``, and ``h`` decodes the frame; it has no ``p = 0`` (its encoder never
sees the current frame), so the table is p = 1..8.

Training follows deepSI's documented use (``deepSI.fit``: Adam at its default rate,
truncated simulation loss over ``T = 20`` steps, the best model on validation NRMS kept),
stopped when the validation NRMS has not improved for ``--patience`` checks (every
``--val-freq`` iterations) or when ``--budget-minutes`` of wall time have passed. Our
side is ``identify(train, "joint", order=2, validation_data=val, random_state=seed)``.
The JSON written to ``--out`` records every setting, the iterations deepSI ran and why it
stopped.
"""

import argparse
import json
import os
import sys
import time

import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import numpy as np  # noqa: E402
from _machine import machine  # noqa: E402

import sysid_deep as sd  # noqa: E402
from sysid_deep.base import DynamicModel  # noqa: E402
from sysid_deep.preprocessing import PixelPCA  # noqa: E402
from sysid_deep.suite import load_system  # noqa: E402

HORIZONS = list(range(1, 9))


class _Stop(KeyboardInterrupt):
    """deepSI.fit ends a run on KeyboardInterrupt and keeps its best model: our stopping rule."""


class DeepSIPredictor(DynamicModel):
    """A trained deepSI SUBNET seen through the sysid_deep interface (for ``compare``).

    ``to_y``/``from_y`` map frames to what the network was trained on (the frames
    themselves for CNN_SUBNET, PCA scores for SUBNET) and back to pixels.
    """

    def __init__(self, net=None, to_y=None, from_y=None, label="deepSI"):
        self.net, self.to_y, self.from_y, self.label = net, to_y, from_y, label

    @property
    def method_name(self):
        return self.label

    def __sklearn_is_fitted__(self):
        return True

    def first_defined(self, horizon):
        return max(self.net.na, self.net.nb) + horizon - 1

    def predict(self, data, horizon=1):
        import torch

        net, p = self.net, int(horizon)
        if p < 1:
            raise ValueError("deepSI's encoder never sees the current frame: horizon must be >= 1")
        y = np.asarray(self.to_y(data), dtype=np.float32)
        u = np.asarray(data.u, dtype=np.float32)
        n0 = max(net.na, net.nb)
        ks = np.arange(n0, data.N - p + 1)  # encoder times; targets t = k + p - 1
        out = np.full((data.N,) + data.y.shape[1:], np.nan)
        with torch.no_grad():
            for s in range(0, len(ks), 256):
                k = ks[s:s + 256]
                upast = torch.as_tensor(np.stack([u[j - net.nb:j] for j in k]))
                ypast = torch.as_tensor(np.stack([y[j - net.na:j] for j in k]))
                x = net.encoder(upast, ypast)
                for j in range(p - 1):
                    x = net.f(x, torch.as_tensor(u[k + j]))
                out[k + p - 1] = self.from_y(net.h(x).numpy().astype(float))
        return out


def _io(data, y):
    from nonlinear_benchmarks import Input_output_data

    return Input_output_data(u=data.u.astype(np.float32), y=np.asarray(y, dtype=np.float32), sampling_time=data.Ts)


def train_deepsi(kind, train, val, args, log):
    """Train CNN_SUBNET on frames or SUBNET on PCA scores; returns the predictor and a record."""
    import deepSI as dsi
    import torch
    from deepSI.fitting import compute_NMSE
    from deepSI.normalization import Norm

    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    if kind == "cnn":
        to_y, from_y = (lambda d: d.frames), (lambda Y: Y)
        yt = train.frames
        norm = Norm(train.u.mean(0), train.u.std(0), float(yt.mean()), float(yt.std()), train.Ts)
        net = dsi.models.CNN_SUBNET(nu=train.nu, ny=tuple(train.frame_shape), norm=norm, nx=args.nx,
                                    nb=args.cnn_window, na=args.cnn_window)
        settings = {"model": "CNN_SUBNET", "nx": args.nx, "na": args.cnn_window, "nb": args.cnn_window,
                    "batch_size": args.cnn_batch}
        batch = args.cnn_batch
    else:
        pca = PixelPCA(args.pca).fit(train.Y)
        to_y = lambda d: pca.transform(d.Y)  # noqa: E731
        from_y = lambda X: pca.inverse_transform(X).reshape((-1,) + train.frame_shape)  # noqa: E731
        nu, ny, norm = dsi.get_nu_ny_and_auto_norm(_io(train, to_y(train)))
        net = dsi.SUBNET(nu, ny, norm, nx=args.nx, nb=20, na=20)
        settings = {"model": "SUBNET on PCA scores", "pca_components": args.pca, "nx": args.nx, "na": 20,
                    "nb": 20, "batch_size": args.subnet_batch}
        batch = args.subnet_batch
    # deepSI needs a batch no larger than the windows a record holds
    batch = min(batch, train.N - max(net.na, net.nb) - args.T + 1)
    settings["batch_size"] = batch
    history, start, why = [], time.perf_counter(), "n_its reached"
    budget = 60.0 * args.budget_minutes

    def val_fun(model, *arrays):
        nonlocal why
        v = compute_NMSE(model, *arrays)
        history.append(float(v) ** 0.5)
        best = int(np.argmin(history))
        if len(history) - 1 - best >= args.patience:
            why = f"validation NRMS not improved for {args.patience} checks"
            raise _Stop
        if time.perf_counter() - start > budget:
            why = f"wall-time budget of {args.budget_minutes} min"
            raise _Stop
        return v

    d = dsi.fit(net, _io(train, to_y(train)), _io(val, to_y(val)), n_its=args.max_its, T=args.T,
                batch_size=batch, val_freq=args.val_freq, val_fun=val_fun)
    seconds = time.perf_counter() - start
    its = (len(history) - 1) * args.val_freq
    log(f"deepSI {settings['model']}: {its} iterations in {seconds:.0f} s ({why}); best val NRMS "
        f"{min(history):.4f}")
    label = "deepSI CNN_SUBNET" if kind == "cnn" else "deepSI SUBNET/PCA"
    rec = {**settings, "T": args.T, "val_freq": args.val_freq, "iterations": its, "stopped": why,
           "train_time_s": seconds, "val_nrms": history, "samples_per_s": d.get("samples/sec")}
    return DeepSIPredictor(net, to_y, from_y, label), rec


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--systems", nargs="+", default=["ball", "pendulum"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--models", nargs="+", default=["cnn", "subnet"], choices=["cnn", "subnet"])
    p.add_argument("--nx", type=int, default=4, help="deepSI state dimension (default 4)")
    p.add_argument("--cnn-window", type=int, default=5, help="na = nb of CNN_SUBNET (frames stacked)")
    p.add_argument("--cnn-batch", type=int, default=64)
    p.add_argument("--subnet-batch", type=int, default=256)
    p.add_argument("--pca", type=int, default=50)
    p.add_argument("--T", type=int, default=20)
    p.add_argument("--val-freq", type=int, default=100)
    p.add_argument("--patience", type=int, default=10, help="validation checks without improvement")
    p.add_argument("--max-its", type=int, default=100_000)
    p.add_argument("--budget-minutes", type=float, default=60.0, help="wall-time cap of each deepSI training")
    p.add_argument("--n-frames", type=int, default=None)
    p.add_argument("--quick", action="store_true", help="a few iterations on short records (plumbing check)")
    p.add_argument("--out", default=os.path.join("results", "bench_deepsi.json"))
    a = p.parse_args(argv)
    if a.quick:
        a.max_its, a.val_freq, a.n_frames, a.budget_minutes = 4, 2, a.n_frames or 120, min(a.budget_minutes, 5)
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)

    def log(msg):
        print(time.strftime("%H:%M:%S"), msg, flush=True)

    from threadpoolctl import threadpool_limits

    import torch

    header = machine(torch)
    print(header, flush=True)
    # the version of "ours" (the package's joint+val as of this run), read by validation/suite.py
    result = {"settings": vars(a), "machine": header, "sysid_deep_version": sd.__version__, "systems": {}}
    with threadpool_limits(limits=1, user_api="blas"):
        for name in a.systems:
            train, val, test = load_system(name, seed=a.seed, n_frames=a.n_frames)
            models, times, records = {}, {}, {}
            t = time.perf_counter()
            opts = {"max_iter": 40, "patience": 20} if a.quick else {}
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", sd.ConvergenceWarning)
                models["ours joint+val"] = sd.identify(train, "joint", order=2, validation_data=val,
                                                       random_state=a.seed, verbose=0, **opts)
            times["ours joint+val"] = time.perf_counter() - t
            t = time.perf_counter()
            models["n4sid"] = sd.identify(train, "n4sid")
            times["n4sid"] = time.perf_counter() - t
            for kind in a.models:
                model, rec = train_deepsi(kind, train, val, a, log)
                models[model.label], times[model.label], records[model.label] = model, rec["train_time_s"], rec
            res = sd.compare(test, *models.values(), horizons=HORIZONS, names=list(models))
            print(f"\n{name} (seed {a.seed}), test record, FIT_p (%) and training time:")
            rows = str(res).splitlines()
            print(rows[0] + "   time (s)")
            print(rows[1])
            for label, row in zip(models, rows[2:]):
                print(row + f"   {times[label]:8.1f}")
            print(rows[-1])
            result["systems"][name] = {"fit_percent": {k: v.tolist() for k, v in res.fit.items()},
                                       "horizons": HORIZONS, "t0": res.t0, "train_time_s": times,
                                       "deepsi": records}
            with open(a.out, "w") as fh:
                json.dump(result, fh, indent=1)
    return result


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
