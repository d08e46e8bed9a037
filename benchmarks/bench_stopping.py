"""Candidate stopping rules at the plateau, measured on the paper's pendulum.

For every seed ``s`` (records and ``random_state`` as the reproduction draws them)
this trains the default joint model for the full 3000 iterations with the rule off
(``plateau_tol=None``), with and without validation data, and keeps the parameters
at every history record (every 10 iterations). A rule ``(window, tol)`` stops at the
first record where the best monitored cost (validation, else training) fell by less
than ``tol`` over ``window`` iterations; the model it returns is the best on
validation so far (or the iterate, without validation), so its FIT_p on the test
record is read off the recorded parameters without training again. Prints, per
rule, the iterations at which it stops on each seed and the worst FIT_p difference
to the 3000-iteration result over seeds and p = 0..8.

The rule in ``sysid_deep.optimizers`` also scores the starting point (iteration 0);
here the first record is iteration 1, which can only delay a stop by one record.
"""


import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import itertools  # noqa: E402
import warnings  # noqa: E402
from bisect import bisect_right  # noqa: E402

import numpy as np  # noqa: E402

import sysid_deep as sd  # noqa: E402
import sysid_deep.deep as deep  # noqa: E402
from sysid_deep.experiments import TEST_SEED_OFFSET, VALIDATION_SEED_OFFSET, pendulum  # noqa: E402

from _machine import machine  # noqa: E402


def recorded_run(seed, with_val):
    """History, test FIT_p at every record, and the 3000-iteration result of one training."""
    snaps = []

    class Recording(deep.Problem):
        def terms(self, x):
            snaps.append(np.array(x))
            return super().terms(x)

    train, val, test = (pendulum(seed=seed + off) for off in (0, VALIDATION_SEED_OFFSET, TEST_SEED_OFFSET))
    original, deep.Problem = deep.Problem, Recording
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", sd.ConvergenceWarning)
            m = sd.identify(train, "joint", 2, validation_data=val if with_val else None, random_state=seed,
                            verbose=0, plateau_tol=None, patience=10**9)
    finally:
        deep.Problem = original
    final = sd.compare(test, m).fit
    final = next(iter(final.values()))
    fits = []
    for x in snaps:
        m.params_ = x
        fits.append(next(iter(sd.compare(test, m).fit.values())))
    return {"hist": m.training_result_.history, "fits": np.array(fits), "final": final, "val": with_val}


def stop_at(run, window, tol):
    """``(iteration, FIT_p)`` where the rule stops and what it returns."""
    h = run["hist"]
    its, cost = h["iteration"], h["validation"] if run["val"] else h["cost"]
    best, b, kb = [], np.inf, 0
    for k, (it, v) in enumerate(zip(its, cost)):
        if np.isfinite(v) and v < b:
            b, kb = v, k
        best.append(b)
        j = bisect_right(its, it - window) - 1
        if j >= 0 and best[j] - b < tol:
            break
    return its[k], run["fits"][kb if run["val"] else k]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2, 3, 4])
    ap.add_argument("--windows", type=int, nargs="*", default=[100, 200, 300, 500])
    ap.add_argument("--tols", type=float, nargs="*", default=[1e-3, 2e-3, 5e-3, 1e-2, 2e-2])
    args = ap.parse_args(argv)
    print(machine())
    for with_val in (True, False):
        runs = [recorded_run(s, with_val) for s in args.seeds]
        print(f"\n### {'validation' if with_val else 'no validation'} cost, seeds {args.seeds}\n")
        print("| window | tol | stops at (iterations per seed) | median | worst FIT_p - 3000-it (p) |")
        print("| --- | --- | --- | --- | --- |")
        for window, tol in itertools.product(args.windows, args.tols):
            out = [stop_at(r, window, tol) for r in runs]
            d = np.array([fit - r["final"] for (_, fit), r in zip(out, runs)])
            its = [int(it) for it, _ in out]
            print(f"| {window} | {tol:g} | {' '.join(map(str, its))} | {np.median(its):.0f} "
                  f"| {d.min():+.2f} ({int(d.min(axis=0).argmin())}) |", flush=True)


if __name__ == "__main__":
    main()
