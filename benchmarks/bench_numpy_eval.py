"""Benchmark CasADi's VM against :class:`sysid_deep.numpy_eval.NumpyFunction`.

Times one loss+gradient evaluation of a 50-25-12-6-2-6-12-25-50 auto-encoder
(tanh on the hidden layers, linear latent and output layers) on a 50 x 400
batch, loss ``log(mean squared reconstruction error)``.  Everything runs
single-threaded so the ratio reflects the evaluators, not the BLAS thread
pool.  Prints results; asserts nothing except agreement of the outputs.

Run with ``python benchmarks/bench_numpy_eval.py [--repeat R] [--number N]``.
"""


import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from contextlib import nullcontext  # noqa: E402

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

try:
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover - env vars above still apply
    threadpool_limits = None

from sysid_deep.numpy_eval import NumpyFunction  # noqa: E402

LAYERS = [50, 25, 12, 6, 2, 6, 12, 25, 50]
LATENT = LAYERS.index(2)
N_BATCH = 400


def autoencoder_loss_grad(layers=LAYERS, n_batch=N_BATCH):
    """Build ``f(X, p) -> (loss, dloss/dp)`` for a tanh auto-encoder."""
    d = layers[0]
    n_par = sum(o * i + o for i, o in zip(layers[:-1], layers[1:]))
    X = ca.MX.sym("X", d, n_batch)
    p = ca.MX.sym("p", n_par)
    h, k = X, 0
    n_layers = len(layers) - 1
    for j, (i, o) in enumerate(zip(layers[:-1], layers[1:])):
        W = ca.reshape(p[k : k + o * i], o, i)
        k += o * i
        b = p[k : k + o]
        k += o
        h = ca.mtimes(W, h) + ca.repmat(b, 1, n_batch)
        # Linear latent (output of layer LATENT) and linear output layer.
        if j + 1 != LATENT and j + 1 != n_layers:
            h = ca.tanh(h)
    loss = ca.log(ca.sumsqr(h - X) / (d * n_batch))
    return ca.Function("ae_loss_grad", [X, p], [loss, ca.gradient(loss, p)]), n_par


def median_time(fn, number, repeat):
    """Median over ``repeat`` runs of the mean time of ``number`` calls."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--number", type=int, default=50)
    args = parser.parse_args(argv)

    f, n_par = autoencoder_loss_grad()
    nf = NumpyFunction(f)
    rng = np.random.default_rng(0)
    X = rng.standard_normal((LAYERS[0], N_BATCH))
    p = 0.3 * rng.standard_normal((n_par, 1))
    X_dm, p_dm = ca.DM(X), ca.DM(p)

    limits = threadpool_limits(limits=1) if threadpool_limits else nullcontext()
    with limits:
        ref = [np.array(r.full()) for r in f(X_dm, p_dm)]
        out = nf(X, p)
        err = max(np.abs(r - o).max() / max(np.abs(r).max(), 1e-300) for r, o in zip(ref, out))
        for _ in range(20):  # warm up caches and allocator
            f(X_dm, p_dm)
            nf(X, p)
        t_ca = median_time(lambda: f(X_dm, p_dm), args.number, args.repeat)
        t_ca_np = median_time(
            lambda: [r.full() for r in f(ca.DM(X), ca.DM(p))], args.number, args.repeat
        )
        t_np = median_time(lambda: nf(X, p), args.number, args.repeat)

    print(f"auto-encoder {'-'.join(map(str, LAYERS))}, batch {LAYERS[0]} x {N_BATCH}, "
          f"{n_par} parameters, {f.n_instructions()} instructions")
    print(f"max relative difference of outputs: {err:.2e}")
    print(f"casadi Function (DM in/out)        : {t_ca * 1e3:8.3f} ms")
    print(f"casadi Function (numpy in/out)     : {t_ca_np * 1e3:8.3f} ms")
    print(f"NumpyFunction   (numpy in/out)     : {t_np * 1e3:8.3f} ms")
    print(f"speed-up vs casadi (DM in/out)     : {t_ca / t_np:8.2f} x")
    print(f"speed-up vs casadi (numpy in/out)  : {t_ca_np / t_np:8.2f} x")


if __name__ == "__main__":
    main()
