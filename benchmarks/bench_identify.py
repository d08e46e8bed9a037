"""identify() on the paper's pendulum: the default stopping rule against 3000 iterations.

For every seed ``s`` (training record ``pendulum(seed=s)``, validation
``s + VALIDATION_SEED_OFFSET``, test ``s + TEST_SEED_OFFSET``, ``random_state=s``, as
the reproduction draws them) this runs, interleaved in one process,

- ``identify(train, method="joint", order=2, validation_data=val)`` with the defaults
  (training ends at the plateau) and with ``plateau_tol=None`` (the previous defaults:
  3000 iterations, patience 500), and
- the same two without validation data,

and prints the wall and CPU time of each call, the iterations, and FIT_p (p = 0..8)
on the test record, with the difference of the defaults to the 3000-iteration run.
Every call runs the whole identification (PCA, pre-training, graphs, training).

``--plateau W TOL`` replaces the default rule (to measure candidates).
``--numpy-lbfgs M [M ...]`` adds, per seed, the default call with the L-BFGS-B driver
replaced by ``bench_training.lean_lbfgs`` (a numpy L-BFGS, same line search) of memory
``M`` (a what-if: does torch's history 100 help on our side?). Times on a shared
machine: compare the CPU times and the ratios of the same run.
"""


import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

import sysid_deep as sd  # noqa: E402
from sysid_deep.experiments import TEST_SEED_OFFSET, VALIDATION_SEED_OFFSET, pendulum  # noqa: E402

from _machine import machine  # noqa: E402

HORIZONS = range(9)


def timed_identify(train, val, seed, **opts):
    """``(model, wall s, CPU s, warnings)`` of one identify call."""
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always", sd.ConvergenceWarning)
        t, c = time.perf_counter(), time.process_time()
        model = sd.identify(train, "joint", 2, validation_data=val, random_state=seed, verbose=0, **opts)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
    n_warn = sum(isinstance(w.message, sd.ConvergenceWarning) for w in rec)
    return model, wall, cpu, n_warn


def numpy_lbfgs(memory):
    """A context in which ``minimize(solver="bfgs")`` runs ``lean_lbfgs`` of this memory."""
    import contextlib

    from bench_training import lean_lbfgs

    from sysid_deep import optimizers

    def run(problem, x0, mon, max_iter, tol, _memory):
        def callback(x, f):
            mon(x, f)
            return mon.stop

        x, _, _, message = lean_lbfgs(problem.fun_grad, x0, memory=memory, max_iter=max_iter, callback=callback,
                                      ftol=tol)
        return x, True, 0, message

    @contextlib.contextmanager
    def patched():
        saved, optimizers._run_bfgs = optimizers._run_bfgs, run
        try:
            yield
        finally:
            optimizers._run_bfgs = saved

    return patched()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2, 3, 4])
    ap.add_argument("--plateau", nargs=2, type=float, metavar=("WINDOW", "TOL"),
                    help="candidate rule instead of the default")
    ap.add_argument("--cases", nargs="*", default=["validation", "no-validation"],
                    choices=["validation", "no-validation"], help="with and/or without validation data")
    ap.add_argument("--numpy-lbfgs", type=int, nargs="*", default=[], metavar="M",
                    help="also run the defaults with a numpy L-BFGS of these memories (with validation)")
    args = ap.parse_args(argv)
    print(machine())
    new = {} if args.plateau is None else {"plateau_window": int(args.plateau[0]), "plateau_tol": args.plateau[1]}
    defaults = sd.DeepDynamicalModel()
    rule = (new.get("plateau_window", defaults.plateau_window), new.get("plateau_tol", defaults.plateau_tol))
    print(f"rule: plateau_window={rule[0]}, plateau_tol={rule[1]}; reference: plateau_tol=None "
          f"(max_iter={defaults.max_iter}, patience={defaults.patience})\n")
    cases = [(c.replace("-", " "), c == "validation") for c in args.cases]
    rows = {c: [] for c, _ in cases}
    for seed in args.seeds:
        train = pendulum(seed=seed)
        val = pendulum(seed=seed + VALIDATION_SEED_OFFSET)
        test = pendulum(seed=seed + TEST_SEED_OFFSET)
        for case, with_val in cases:
            v = val if with_val else None
            m_new, w_new, c_new, warn_new = timed_identify(train, v, seed, **new)
            m_old, w_old, c_old, _ = timed_identify(train, v, seed, plateau_tol=None)
            fit = sd.compare(test, m_new, m_old, horizons=HORIZONS, names=["new", "old"]).fit
            it_new = sum(r.nit for r in m_new.stage_results_)
            it_old = sum(r.nit for r in m_old.stage_results_)
            d = fit["new"] - fit["old"]
            rows[case].append((seed, w_new, c_new, it_new, w_old, c_old, it_old, d, fit["old"], warn_new))
            for mem in args.numpy_lbfgs if with_val else ():
                with numpy_lbfgs(mem):
                    m_np, _, c_np, _ = timed_identify(train, v, seed, **new)
                d_np = sd.compare(test, m_np, m_old, horizons=HORIZONS, names=["np", "old"]).fit
                d_np = d_np["np"] - d_np["old"]
                print(f"[{case}] seed {seed}: numpy L-BFGS m={mem}: {c_np:.2f} s CPU, "
                      f"{sum(r.nit for r in m_np.stage_results_)} it; FIT_p - 3000-it: "
                      f"{np.array2string(d_np, precision=2)}", flush=True)
            print(f"[{case}] seed {seed}: defaults {w_new:.2f} s wall / {c_new:.2f} s CPU, {it_new} it, "
                  f"{warn_new} ConvergenceWarning; 3000-it {w_old:.2f} / {c_old:.2f} s, {it_old} it; "
                  f"CPU ratio {c_new / c_old:.2f}; FIT_p - 3000-it: {np.array2string(d, precision=2)}", flush=True)
    for case, rs in rows.items():
        a = np.array([r[1:7] for r in rs])
        d = np.array([r[7] for r in rs])
        print(f"\n### {case} ({len(rs)} seeds)")
        print("| | defaults | 3000 iterations |\n| --- | --- | --- |")
        print(f"| median wall s | {np.median(a[:, 0]):.2f} | {np.median(a[:, 3]):.2f} |")
        print(f"| median CPU s | {np.median(a[:, 1]):.2f} | {np.median(a[:, 4]):.2f} |")
        print(f"| median iterations | {np.median(a[:, 2]):.0f} | {np.median(a[:, 5]):.0f} |")
        print(f"| median CPU ratio | {np.median(a[:, 1] / a[:, 4]):.2f} | 1 |")
        print(f"| ConvergenceWarnings | {sum(r[9] for r in rs)} | |")
        print("FIT_p difference (defaults - 3000 iterations), per p = 0..8:")
        print("  worst over seeds: " + " ".join(f"{x:+.2f}" for x in d.min(axis=0)))
        print("  median:           " + " ".join(f"{x:+.2f}" for x in np.median(d, axis=0)))
        print("  3000-it FIT_p median: " + " ".join(f"{x:.2f}" for x in np.median([r[8] for r in rs], axis=0)))


if __name__ == "__main__":
    main()
