"""The reproduction's training budget: what a setting costs in CPU time and in results.

Runs ``sysid_deep.reproduction.run`` at full scale with the deep models' training
settings overridden (``--plateau-tol``, ``--plateau-window``, ``--restarts``,
``--max-iter``) and prints, beside a reference run's ``metrics.json`` (by default the
committed fixed-budget reproduction): the jobs' CPU seconds per identification, the
run's wall and CPU time, FIT_p medians at every horizon, Table 1's medians, the state
read-back error at p = 8, and the reproduction's acceptance checks
(``docs/reproduction.md``). On a shared machine the wall time says little: the
CPU time is the cost, and the load average is printed beside both.

    python benchmarks/bench_reproduction.py --plateau-tol auto --out /tmp/plateau
"""

import os

import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from sysid_deep import reproduction  # noqa: E402
from sysid_deep.paper import DEEP_VARIANTS  # noqa: E402

from _machine import HERE, machine  # noqa: E402


def _tol(text):
    return None if text == "none" else ("auto" if text == "auto" else float(text))


def run(experiment, overrides, seeds, n_jobs, out):
    """``reproduction.run`` with the training settings ``overrides``; its metrics."""
    settings = reproduction._settings

    def patched(*args):
        cfg, n_frames, training = settings(*args)
        return cfg, n_frames, {**training, **overrides}

    reproduction._settings = patched
    try:
        return reproduction.run(experiment, seeds=seeds, out=out, n_jobs=n_jobs, figures=False, verbose=1)
    finally:
        reproduction._settings = settings


def checks(m):
    """The reproduction's acceptance (docs/reproduction.md) on one run's medians."""
    fit = {k: np.array(v["median"]) for k, v in m["fit_percent"].items()}
    paper = m["paper"]["fit_percent_by_horizon_p0_to_p8"]["joint"]
    t1 = {k: {c: v[c]["median"] for c in v} for k, v in m["table1"].items()}
    margins = {other: round(float(np.min(fit["joint"][1:] - fit[other][1:])), 2)
               for other in ("separate", "n4sid", "naive")}
    return {
        "joint above separate, n4sid, naive at p >= 1 (smallest margin)": margins,
        "joint's FIT_1 - FIT_8 <= the paper's": (round(float(fit["joint"][1] - fit["joint"][8]), 2),
                                                 round(paper[1] - paper[8], 2)),
        "Table 1: joint_paper V_P_train < separate_paper's - 0.5": round(
            t1["joint_paper"]["V_P_train"] - t1["separate_paper"]["V_P_train"], 2),
        "Table 1: |V_R_train joint_paper - separate_paper| <= 0.2": round(
            abs(t1["joint_paper"]["V_R_train"] - t1["separate_paper"]["V_R_train"]), 2),
    }


def report(m, ref):
    rows = [("run", m)] + ([("reference", ref)] if ref else [])
    for name, r in rows:
        training = r["settings"]["training"]
        extra = f", run {r['run']}" if "run" in r else ""
        print(f"\n{name}: training {training}{extra}")
        if "cpu_time_s" in r:
            cpu = r["cpu_time_s"]
            print("  CPU s per identification (median over seeds): "
                  + ", ".join(f"{k} {v:.1f}" for k, v in zip(cpu["methods"], cpu["median"])))
            per_seed = [sum(s["cpu_time_s"].values()) + s["scoring_cpu_s"] for s in r["per_seed"]]
            print(f"  CPU s per seed: {[round(c, 1) for c in per_seed]}, total {sum(per_seed):.0f}")
        its = {k: int(np.median([s["costs"][k]["iterations"] for s in r["per_seed"]])) for k in DEEP_VARIANTS}
        print(f"  iterations of the kept restart (median over seeds): {its}")
    print("\nFIT_p median (run / reference), p = 0..8")
    for k in m["fit_percent"]:
        a = m["fit_percent"][k]["median"]
        b = ref["fit_percent"][k]["median"] if ref else [np.nan] * len(a)
        print(f"  {k:15s} " + " ".join(f"{x:6.2f}/{y:6.2f}" for x, y in zip(a, b)))
    print("\nTable 1 medians (run / reference)")
    for k, row in m["table1"].items():
        print(f"  {k:15s} " + " ".join(
            f"{c} {row[c]['median']:.2f}/{(ref['table1'][k][c]['median'] if ref else np.nan):.2f}" for c in row))
    unit = m["state_unit"]
    print(f"\nstate error at p = 8 ({unit}), median over seeds of the median / RMS (run ; reference)")
    for k in m["state_error"]:
        a = m["state_error"][k]
        line = f"  {k:15s} {a['median']['median'][8]:6.2f} / {a['rms']['median'][8]:6.2f}"
        if ref and "state_error" in ref:
            b = ref["state_error"][k]
            line += f"  ;  {b['median']['median'][8]:6.2f} / {b['rms']['median'][8]:6.2f}"
        print(line)
    for name, r in rows:
        print(f"\nacceptance ({name}):")
        for k, v in checks(r).items():
            print(f"  {k}: {v}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiment", default="pendulum", choices=["pendulum", "tile"])
    ap.add_argument("--plateau-tol", type=_tol, default=None, help="auto, none or a float (default: none)")
    ap.add_argument("--plateau-window", type=int)
    ap.add_argument("--restarts", type=int)
    ap.add_argument("--max-iter", type=int)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="results/bench_reproduction")
    ap.add_argument("--reference", help="a metrics.json to compare with (default: the committed one)")
    ap.add_argument("--report", metavar="METRICS", help="only print the report of an earlier run's metrics.json")
    args = ap.parse_args(argv)
    reference = args.reference or HERE.parent / "docs" / "figures" / f"{args.experiment}_metrics.json"
    ref = json.loads(Path(reference).read_text()) if Path(reference).exists() else None
    if args.report:
        return report(json.loads(Path(args.report).read_text()), ref)
    print(machine())
    overrides = {"plateau_tol": args.plateau_tol}
    for key, value in (("plateau_window", args.plateau_window), ("n_restarts", args.restarts),
                       ("max_iter", args.max_iter)):
        if value is not None:
            overrides[key] = value
    report(run(args.experiment, overrides, args.seeds, args.jobs, args.out), ref)
    print(f"\nload average at the end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
