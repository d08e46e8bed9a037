"""Training on random subsequences against the full batch, on long uint8 records.

For each size (``--sizes``, default 6400 and 25600 frames of 51 x 51, simulated as in
``bench_scale.py`` and kept as uint8; validation and test on 400 frames each) this runs,
interleaved in one process,

- the full batch, ``identify(train, "joint", 2, validation_data=val)`` capped at
  ``--full-iter`` iterations (at these sizes an iteration costs 30-300 ms, so the full
  batch to the plateau would take most of an hour), and
- subsequence training, the same call with ``subsequence_length=--length``,
  ``n_subsequences=--windows`` and ``resample_every=--every``, to the plateau
  (or ``max_iter``),

and prints for each the setup and training CPU time, iterations, CPU ms per
iteration, the peak of memory allocated during a separate 3-iteration run (Python's
tracemalloc; frames as given excluded) against the uint8 frames, and FIT_1 / FIT_8
on the test record. CPU times, since the machine is shared.
"""


import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
import warnings  # noqa: E402

import sysid_deep as sd  # noqa: E402
from sysid_deep.experiments import TEST_SEED_OFFSET, VALIDATION_SEED_OFFSET  # noqa: E402

from _machine import machine  # noqa: E402
from bench_scale import record  # noqa: E402


def run(train, val, test, **opts):
    """CPU seconds of setup and training, iterations, FIT_1 and FIT_8 of one identify."""
    c = time.process_time()
    sd.identify(train, "joint", 2, validation_data=val, random_state=0, verbose=0, max_iter=0)
    setup = time.process_time() - c
    c = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)  # a capped run ends at max_iter
        model = sd.identify(train, "joint", 2, validation_data=val, random_state=0, verbose=0, **opts)
    total = time.process_time() - c
    tracemalloc.start()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        sd.identify(train, "joint", 2, validation_data=val, random_state=0, verbose=0,
                    **{**opts, "max_iter": 3, "resample_every": 1} if "subsequence_length" in opts else
                    {**opts, "max_iter": 3})
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    res = model.training_result_
    fit = next(iter(sd.compare(test, model, horizons=[1, 8]).fit.values()))
    return {"setup": setup, "train": total - setup, "nit": res.nit, "peak": peak, "fit": fit, "msg": res.message}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[6400, 25600])
    ap.add_argument("--full-iter", type=int, default=200, help="iteration cap of the full batch")
    ap.add_argument("--length", type=int, default=100, help="subsequence_length")
    ap.add_argument("--windows", type=int, default=16, help="n_subsequences")
    ap.add_argument("--every", type=int, default=100, help="resample_every")
    args = ap.parse_args(argv)
    print(machine())
    sub = {"subsequence_length": args.length, "n_subsequences": args.windows, "resample_every": args.every}
    print(f"subsequences: {sub}; full batch capped at {args.full_iter} iterations\n")
    print("| frames | training | setup s CPU | training s CPU | iterations | ms / iteration CPU "
          "| peak allocated MB (x uint8 frames) | FIT_1 | FIT_8 |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for n in args.sizes:
        train = record(n, 51, 0)
        val = record(400, 51, VALIDATION_SEED_OFFSET)
        test = record(400, 51, TEST_SEED_OFFSET)
        mb = train.y_stored.nbytes / 2**20
        for name, opts in (("full batch", {"max_iter": args.full_iter}), ("subsequences", sub)):
            r = run(train, val, test, **opts)
            print(f"| {n} | {name} | {r['setup']:.1f} | {r['train']:.1f} | {r['nit']} "
                  f"| {1e3 * r['train'] / max(r['nit'], 1):.1f} | {r['peak']:.0f} ({r['peak'] / mb:.1f}x) "
                  f"| {r['fit'][0]:.2f} | {r['fit'][1]:.2f} |", flush=True)
            print(f"  ({r['msg']})", flush=True)


if __name__ == "__main__":
    main()
