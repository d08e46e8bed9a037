"""Objective + gradient per frame from 1600 to 25600 frames, inside and outside minimize().

The joint objective and gradient (``loss_horizon=4``, 50 PCA scores, 50-25-12-6-2 with a
6-4-2 NARX) on random records of each size, timed (thread CPU, median of interleaved
rounds) with glibc's allocation thresholds as ``minimize`` sets them during training
(freed large arrays reused) and as they are outside it (arrays above 32 MB mapped
afresh on every allocation), with the page faults per evaluation. Shows why time per
iteration grew faster than the frames at 25600 frames (docs/performance.md).
"""


import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import contextlib  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from sysid_deep.networks import AutoencoderNARX  # noqa: E402
from sysid_deep.numpy_eval import NumpyFunction  # noqa: E402
from sysid_deep.objectives import CostGraph  # noqa: E402
from sysid_deep.optimizers import _large_arrays_reused  # noqa: E402

from _machine import machine  # noqa: E402


def setting(description, sizes, rounds, argv=None):
    """Arguments ``--sizes``/``--rounds``, the machine printed, and the paper's network.

    Returns ``(args, rng, net, w)``: the network (50 PCA scores, 50-25-12-6-2 with a
    6-4-2 NARX, one input) with random parameters ``w``; ``rng`` draws the records.
    """
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--sizes", type=int, nargs="*", default=sizes)
    ap.add_argument("--rounds", type=int, default=rounds)
    args = ap.parse_args(argv)
    print(machine())
    rng = np.random.default_rng(0)
    net = AutoencoderNARX(50, 2, (25, 12, 6), (4,), 2, 1)
    return args, rng, net, 0.3 * rng.standard_normal(net.n_params)


def main(argv=None):
    args, rng, net, w = setting(__doc__.splitlines()[0], [1600, 6400, 25600], 5, argv)
    print("| frames | outside minimize: ms (us / frame) | page faults / evaluation | inside: ms (us / frame) "
          "| page faults | ratio |\n| --- | --- | --- | --- | --- | --- |")
    for N in args.sizes:
        X, U, r = rng.standard_normal((N, 50)), rng.standard_normal((N, 1)), rng.random(N)
        f = NumpyFunction(CostGraph(net, X, U, r, 2601, "joint", 4).cost_grad_terms)
        f(w)
        calls = max(2, 12800 // N)
        times, faults = {"outside": [], "inside": []}, {}
        for _ in range(args.rounds):
            for where in times:
                with _large_arrays_reused() if where == "inside" else contextlib.nullcontext():
                    f(w)
                    r0, t = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, time.thread_time()
                    for _ in range(calls):
                        f(w)
                    times[where].append((time.thread_time() - t) / calls)
                    faults[where] = (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - r0) / calls
        a, b = np.median(times["outside"]), np.median(times["inside"])
        print(f"| {N} | {a * 1e3:.1f} ({a / N * 1e6:.2f}) | {faults['outside']:.0f} "
              f"| {b * 1e3:.1f} ({b / N * 1e6:.2f}) | {faults['inside']:.0f} | {a / b:.2f} |", flush=True)


if __name__ == "__main__":
    main()
