"""Restarts in parallel: n_restarts=4 on n_jobs=2 joblib workers against the serial run.

``identify(train, "joint", 2, validation_data=val, n_restarts=4)`` on the paper's
pendulum, serial (``n_jobs=1``) and on two workers (``n_jobs=2``, joblib's loky
processes), alternating, ``--rounds`` times; prints the wall times, their ratio,
whether the fitted parameters are identical, and each restart's time in the serial
run with the bound their schedule on the workers puts on the ratio (restarts end at
their own plateaus, so they are of unequal length). On a machine shared with other jobs two
workers do not get two cores: the load average is printed beside the figures.
"""

import os

import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

import sysid_deep as sd  # noqa: E402
from sysid_deep.experiments import VALIDATION_SEED_OFFSET, pendulum  # noqa: E402

from _machine import machine  # noqa: E402


def greedy_makespan(durations, workers):
    """When the last of ``durations``, dispatched in order to the first free worker, ends."""
    free = [0.0] * workers
    for d in durations:
        k = free.index(min(free))
        free[k] += d
    return max(free)


def timing_restarts():
    """Record each restart's time in this process (the serial run; workers run their own copy)."""
    import functools

    from sysid_deep import deep

    times, restart = [], deep.DeepDynamicalModel._restart

    # named as the original, so a worker unpickles the method as its own (untimed) one
    @functools.wraps(restart)
    def timed(self, r, *args):
        t = time.perf_counter()
        out = restart(self, r, *args)
        times.append((r, time.perf_counter() - t, sum(s.nit for s in out[2])))
        return out

    deep.DeepDynamicalModel._restart = timed
    return times


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--restarts", type=int, default=4)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    print(machine())
    train, val = pendulum(seed=0), pendulum(seed=VALIDATION_SEED_OFFSET)
    times = {1: [], args.jobs: []}
    params = {}
    per_restart = timing_restarts()
    for rnd in range(args.rounds):
        for jobs in times:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", sd.ConvergenceWarning)
                t = time.perf_counter()
                m = sd.identify(train, "joint", 2, validation_data=val, n_restarts=args.restarts, n_jobs=jobs,
                                random_state=0, verbose=0)
                times[jobs].append(time.perf_counter() - t)
            params[jobs] = m.params_
            print(f"round {rnd + 1}: n_jobs={jobs}: {times[jobs][-1]:.1f} s (load {os.getloadavg()[0]:.1f})",
                  flush=True)
    serial, par = np.median(times[1]), np.median(times[args.jobs])
    print(f"\nmedian wall: serial {serial:.1f} s, n_jobs={args.jobs} {par:.1f} s, ratio {par / serial:.2f} "
          f"(target <= 0.6); parameters identical: {np.array_equal(params[1], params[args.jobs])}")
    # the restarts are of unequal length (each ends at its own plateau): the ratio can
    # be no lower than their schedule on the workers, in the order joblib dispatches them
    last = per_restart[-args.restarts:]
    durations = [d for _, d, _ in last]
    bound = greedy_makespan(durations, args.jobs) / sum(durations)
    print("restarts in the last serial round: " + ", ".join(f"{r}: {d:.1f} s ({it} it)" for r, d, it in last)
          + f"; their schedule on {args.jobs} workers bounds the ratio of the training at {bound:.2f}")


if __name__ == "__main__":
    main()
