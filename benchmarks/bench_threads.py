"""What evaluating the objective on two threads could give: the frames in two halves.

The lever measured: split the record's frames in two, evaluate the joint objective and
gradient (``loss_horizon=4``, 50 PCA scores, 50-25-12-6-2 with a 6-4-2 NARX) of each
half on its own thread (numpy and BLAS release the GIL inside their loops), so that
wall time falls below CPU time on a 2-core machine. Two halves cost the work of the
whole plus the per-call overhead twice; the GIL serialises everything but the loops
themselves. This script times, interleaved, on random records of each size:

- the whole record on one thread (what ``minimize`` runs),
- the two halves one after the other (the extra work of splitting),
- the two halves on two threads (the best an exact split can do: an exact one also
  needs both halves' sums before the backward pass, i.e. two passes or a barrier),
- a record of 12 frames (the per-call cost that does not scale with the frames: the
  interpreter's dispatch of every instruction, held under the GIL).

Wall and process CPU time per evaluation (medians of interleaved rounds); on a shared
machine compare the ratios of the same run. Prints figures; asserts nothing.
"""

import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import os  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ThreadPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from sysid_deep.numpy_eval import NumpyFunction  # noqa: E402
from sysid_deep.objectives import CostGraph  # noqa: E402
from sysid_deep.optimizers import _large_arrays_reused  # noqa: E402

from bench_eval_scale import setting  # noqa: E402


def main(argv=None):
    args, rng, net, w = setting(__doc__.splitlines()[0], [400, 1600, 6400], 7, argv)

    def graph(X, U, r):
        return NumpyFunction(CostGraph(net, X, U, r, 2601, "joint", 4).cost_grad_terms)

    pool = ThreadPoolExecutor(2)
    print("\nms per evaluation, wall (process CPU); ratios to the whole record on one thread\n")
    print("| frames | whole, 1 thread | halves, serial | halves, 2 threads | wall ratio | CPU ratio "
          "| 12 frames (fixed cost) |\n| --- | --- | --- | --- | --- | --- | --- |")
    with threadpool_limits(limits=1, user_api="blas"), _large_arrays_reused():
        for N in args.sizes:
            X, U, r = rng.standard_normal((N, 50)), rng.standard_normal((N, 1)), rng.random(N)
            h = N // 2
            whole, a, b = graph(X, U, r), graph(X[:h], U[:h], r[:h]), graph(X[h:], U[h:], r[h:])
            tiny = graph(X[:12], U[:12], r[:12])
            runs = {
                "whole": lambda: whole(w),
                "serial": lambda: (a(w), b(w)),
                "threads": lambda: [f.result() for f in (pool.submit(a, w), pool.submit(b, w))],
                "tiny": lambda: tiny(w),
            }
            calls = max(3, 40000 // N)
            times = {k: ([], []) for k in runs}
            for _ in range(args.rounds):
                for name, run in runs.items():
                    run()
                    t, c = time.perf_counter(), time.process_time()
                    for _ in range(calls):
                        run()
                    times[name][0].append((time.perf_counter() - t) / calls * 1e3)
                    times[name][1].append((time.process_time() - c) / calls * 1e3)
            med = {k: (np.median(v[0]), np.median(v[1])) for k, v in times.items()}
            cell = {k: f"{v[0]:.3f} ({v[1]:.3f})" for k, v in med.items()}
            print(f"| {N} | {cell['whole']} | {cell['serial']} | {cell['threads']} "
                  f"| {med['threads'][0] / med['whole'][0]:.2f} | {med['threads'][1] / med['whole'][1]:.2f} "
                  f"| {cell['tiny']} |", flush=True)
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
