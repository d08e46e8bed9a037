"""Choosing the order of a subspace model: singular values, then a validated sweep with joblib.

MATLAB's ``n4sid(data, 1:10)`` shows the singular values and lets you pick an order;
here the same two views, on the paper's pendulum (frames reduced to 10 PCA scores):

1. the singular values of N4SID's weighted projection, whose largest gap is the
   default order rule (``N4SID(order=None)``);
2. a sweep over orders, each fitted on training data and scored by its FIT_p on
   validation data, run in parallel with ``joblib`` (any joblib backend works: set it
   with ``joblib.parallel_config``, e.g. a dask cluster); the chosen order is the
   smallest one within ``--tol`` FIT points of the best.

Run::

    python examples/order_selection.py [--quick] [--n-jobs 2] [--horizon 1] [--backend loky] [--out DIR]
"""

import argparse
import os

import numpy as np


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer orders and frames (CI)")
    p.add_argument("--n-jobs", type=int, default=2, help="joblib workers (default 2)")
    p.add_argument("--horizon", type=int, default=1, help="prediction horizon p of the score (default 1)")
    p.add_argument("--backend", default="loky", choices=["loky", "threading", "dask"],
                   help="joblib backend (dask starts a local dask.distributed cluster)")
    p.add_argument("--tol", type=float, default=0.1, help="FIT points within which a smaller order wins")
    p.add_argument("--out", default=os.path.join("out", "order_selection"), help="output folder")
    args = p.parse_args(argv)
    args.quick = args.quick or os.environ.get("SYSID_DEEP_QUICK", "") not in ("", "0")
    return args


# [sweep]
def order_sweep(train, val, orders, horizon=5, n_jobs=2, tol=0.1):
    """FIT_p on validation data for every order, all scored on the same time steps."""
    import sysid_deep as sd

    sel = sd.select_order(train, val, "n4sid", orders, horizon=horizon, n_jobs=n_jobs, tol=tol, refit=False)
    return sel.best_order, dict(zip(sel.orders, sel.fit))
# [/sweep]


def main(argv=None):
    args = parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    import matplotlib.pyplot as plt

    import sysid_deep as sd
    from sysid_deep import plot
    from sysid_deep.experiments import VALIDATION_SEED_OFFSET, pendulum

    n_frames = 200 if args.quick else 400
    train = pendulum(n_frames, seed=0)
    val = pendulum(n_frames, seed=VALIDATION_SEED_OFFSET)

    # [singular]
    auto = sd.identify(train, method="n4sid")    # order=None: the largest gap of the singular values
    print(f"order from the singular values: {auto.order_} (block_rows={auto.block_rows_})")
    print("singular values:", np.array2string(auto.singular_values_[:12], precision=3))
    plot.singular_values(auto).savefig(os.path.join(args.out, "singular_values.png"), dpi=120)
    # [/singular]

    # [backend]
    from contextlib import ExitStack

    from joblib import parallel_config

    orders = list(range(1, 7 if args.quick else 16))
    with ExitStack() as stack:
        if args.backend == "dask":               # pip install "dask[distributed]"
            from dask.distributed import Client

            stack.enter_context(Client(processes=False, n_workers=1, threads_per_worker=args.n_jobs,
                                       dashboard_address=None))
        stack.enter_context(parallel_config(backend=args.backend))
        chosen, fits = order_sweep(train, val, orders, args.horizon, args.n_jobs, args.tol)
    # [/backend]
    print(f"FIT_{args.horizon} on validation data by order:")
    for n, f in fits.items():
        print(f"  {n:3d}  {f:7.3f} %" + ("   <- chosen" if n == chosen else ""))

    fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
    ax.plot(list(fits), list(fits.values()), "o-", color="k")
    ax.axvline(chosen, color="C3", linestyle="--", label=f"chosen: {chosen}")
    ax.set_xlabel("N4SID order n")
    ax.set_ylabel(f"validation FIT$_{args.horizon}$ (%)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(os.path.join(args.out, "fit_vs_order.png"), dpi=120)

    final = sd.identify(train, method="n4sid", order=chosen)   # refit the chosen order
    print(f"chosen order {chosen}: poles {np.round(np.sort(np.abs(final.ss.poles()))[::-1], 3)}")
    print(f"wrote {sorted(os.listdir(args.out))} to {args.out}")
    return chosen, fits


if __name__ == "__main__":
    import matplotlib

    matplotlib.use("Agg")
    main()
