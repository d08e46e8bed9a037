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

``--plateau W TOL`` (repeatable) adds a candidate rule, run beside the defaults on every
seed.
``--numpy-lbfgs M [M ...]`` adds, per seed, the default call with the L-BFGS-B driver
replaced by ``bench_training.lean_lbfgs`` (a numpy L-BFGS, same line search) of memory
``M`` (a what-if: does torch's history 100 help on our side?). Times on a shared
machine: compare the CPU times and the ratios of the same run.
"""


import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import os  # noqa: E402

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
    ap.add_argument("--plateau", nargs=2, type=float, metavar=("WINDOW", "TOL"), action="append", default=[],
                    help="a candidate rule run beside the defaults (repeat for several)")
    ap.add_argument("--cases", nargs="*", default=["validation", "no-validation"],
                    choices=["validation", "no-validation"], help="with and/or without validation data")
    ap.add_argument("--numpy-lbfgs", type=int, nargs="*", default=[], metavar="M",
                    help="also run the defaults with a numpy L-BFGS of these memories (with validation)")
    args = ap.parse_args(argv)
    print(machine())
    defaults = sd.DeepDynamicalModel()
    configs = [("defaults", {})] + [(f"{int(w)}/{tol:g}", {"plateau_window": int(w), "plateau_tol": tol})
                                    for w, tol in args.plateau]
    print(f"defaults: plateau_window={defaults.plateau_window}, plateau_tol={defaults.plateau_tol}; candidates "
          f"(window/tol): {', '.join(c for c, _ in configs[1:]) or 'none'}; reference: plateau_tol=None "
          f"(max_iter={defaults.max_iter}, patience={defaults.patience})\n")
    cases = [(c.replace("-", " "), c == "validation") for c in args.cases]
    # rows[case][config]: (wall, CPU, iterations, FIT_p - 3000-it) per seed; ref[case]: the 3000-it runs
    rows = {c: {name: [] for name, _ in configs} for c, _ in cases}
    ref = {c: [] for c, _ in cases}
    for seed in args.seeds:
        train = pendulum(seed=seed)
        val = pendulum(seed=seed + VALIDATION_SEED_OFFSET)
        test = pendulum(seed=seed + TEST_SEED_OFFSET)
        for case, with_val in cases:
            v = val if with_val else None
            # interleaved: each configuration, then the reference, on the same seed
            runs = [(name,) + timed_identify(train, v, seed, **opts) for name, opts in configs]
            m_old, w_old, c_old, _ = timed_identify(train, v, seed, plateau_tol=None)
            it_old = sum(r.nit for r in m_old.stage_results_)
            models = [r[1] for r in runs]
            fit = sd.compare(test, *models, m_old, horizons=HORIZONS,
                             names=[r[0] for r in runs] + ["old"]).fit
            ref[case].append((w_old, c_old, it_old, fit["old"]))
            line = [f"3000-it {w_old:.2f} s wall / {c_old:.2f} s CPU, {it_old} it"]
            for name, m, wall, cpu, n_warn in runs:
                it = sum(r.nit for r in m.stage_results_)
                d = fit[name] - fit["old"]
                rows[case][name].append((wall, cpu, it, d, n_warn))
                line.append(f"{name} {wall:.2f} / {cpu:.2f} s, {it} it, {n_warn} warnings, CPU ratio "
                            f"{cpu / c_old:.2f}, FIT_p - 3000-it {np.array2string(d, precision=2)}")
            for mem in args.numpy_lbfgs if with_val else ():
                with numpy_lbfgs(mem):
                    m_np, _, c_np, _ = timed_identify(train, v, seed)
                d_np = sd.compare(test, m_np, m_old, horizons=HORIZONS, names=["np", "old"]).fit
                d_np = d_np["np"] - d_np["old"]
                line.append(f"numpy L-BFGS m={mem}: {c_np:.2f} s CPU, {sum(r.nit for r in m_np.stage_results_)} it; "
                            f"FIT_p - 3000-it {np.array2string(d_np, precision=2)}")
            print(f"[{case}] seed {seed} (load {os.getloadavg()[0]:.1f}): " + "\n    ".join(line), flush=True)
    for case, by_config in rows.items():
        r0 = np.array([r[:3] for r in ref[case]])
        print(f"\n### {case} ({len(ref[case])} seeds)")
        print("| | " + " | ".join(by_config) + " | 3000 iterations |")
        print("| --- " * (len(by_config) + 2) + "|")
        stats = {name: np.array([r[:3] for r in rs]) for name, rs in by_config.items()}
        print("| median wall s | " + " | ".join(f"{np.median(a[:, 0]):.2f}" for a in stats.values())
              + f" | {np.median(r0[:, 0]):.2f} |")
        print("| median CPU s | " + " | ".join(f"{np.median(a[:, 1]):.2f}" for a in stats.values())
              + f" | {np.median(r0[:, 1]):.2f} |")
        print("| median iterations | " + " | ".join(f"{np.median(a[:, 2]):.0f}" for a in stats.values())
              + f" | {np.median(r0[:, 2]):.0f} |")
        print("| median CPU ratio | " + " | ".join(f"{np.median(a[:, 1] / r0[:, 1]):.2f}" for a in stats.values())
              + " | 1 |")
        print("| median wall / CPU | " + " | ".join(f"{np.median(a[:, 0] / a[:, 1]):.2f}" for a in stats.values())
              + f" | {np.median(r0[:, 0] / r0[:, 1]):.2f} |")
        print("| worst FIT_p - 3000-it | " + " | ".join(
            f"{np.min([r[3] for r in rs]):+.2f}" for rs in by_config.values()) + " | 0 |")
        print("| ConvergenceWarnings | " + " | ".join(str(sum(r[4] for r in rs)) for rs in by_config.values())
              + " | |")
        for name, rs in by_config.items():
            d = np.array([r[3] for r in rs])
            print(f"{name}: FIT_p - 3000-it per p = 0..8, worst over seeds "
                  + " ".join(f"{x:+.2f}" for x in d.min(axis=0))
                  + "; median " + " ".join(f"{x:+.2f}" for x in np.median(d, axis=0)))
        print("3000-it FIT_p median: " + " ".join(f"{x:.2f}" for x in np.median([r[3] for r in ref[case]], axis=0)))


if __name__ == "__main__":
    main()
