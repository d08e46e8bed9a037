"""The training objective evaluated in blocks of frames against the whole record as one graph.

The joint objective and gradient (``loss_horizon=4``, 50 PCA scores, 50-25-12-6-2 with a
6-4-2 NARX, as bench_eval_scale.py) on random records of each size (``--sizes``), as one
graph of the whole record (``block=0``, what training used before) and in blocks of
``--blocks`` origins (``CostGraph(block=B)``). For each it prints the CPU seconds to
build and compile the evaluator, the thread CPU time of one evaluation (median of
``--rounds`` interleaved rounds, glibc's thresholds as ``minimize`` sets them) and its
ratio to the whole graph's, the peak memory Python's tracemalloc sees during one
evaluation (a deterministic count of the arrays allocated), and the largest relative
difference of the outputs from the whole graph's.
"""


import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

from bench_eval_scale import setting  # noqa: E402

from sysid_deep.objectives import CostGraph  # noqa: E402
from sysid_deep.optimizers import _large_arrays_reused  # noqa: E402


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(add_help=False)
    ap.add_argument("--blocks", type=int, nargs="*", default=[400, 800, 1600, 3200])
    known, rest = ap.parse_known_args(argv)
    args, rng, net, w = setting(__doc__.splitlines()[0], [1600, 6400, 25600], 7, rest)
    print("| frames | block (origins) | build + compile s CPU | evaluation ms CPU | ratio to one graph "
          "| peak allocated in an evaluation MB (kB / frame) | max relative difference |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for N in args.sizes:
        X, U, r = rng.standard_normal((N, 50)), rng.standard_normal((N, 1)), rng.random(N)
        fs, setup = {}, {}
        for B in [0, *known.blocks]:
            if B and B >= N - 2:
                continue
            c = time.process_time()
            f = CostGraph(net, X, U, r, 2601, "joint", 4, block=B).evaluator("cost_grad_terms")
            f(w)
            setup[B], fs[B] = time.process_time() - c, f
        ref = fs[0](w)
        diff = {B: max(float(np.max(np.abs(a - b)) / np.max(np.abs(a))) for a, b in zip(ref, f(w)))
                for B, f in fs.items()}
        peak = {}
        for B, f in fs.items():
            tracemalloc.start()
            f(w)
            peak[B] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        calls = max(2, 6400 // N)
        times = {B: [] for B in fs}
        with _large_arrays_reused():
            for _ in range(args.rounds):
                for B, f in fs.items():
                    t = time.thread_time()
                    for _ in range(calls):
                        f(w)
                    times[B].append((time.thread_time() - t) / calls)
        t0 = np.median(times[0])
        for B in fs:
            t = np.median(times[B])
            print(f"| {N} | {B or 'one graph'} | {setup[B]:.2f} | {t * 1e3:.1f} | {t / t0:.2f} "
                  f"| {peak[B] / 2**20:.1f} ({peak[B] / N / 1e3:.1f}) | {diff[B]:.1e} |", flush=True)


if __name__ == "__main__":
    main()
