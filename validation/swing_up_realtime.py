"""Real time of the Pendulum-v1 swing-up's MPC from pixels (issue 11), beside the exact-model MPC.

Identifies the swing-up loop's first model (``control_tasks.gym_swing_up`` with one
episode of one step: the same 400 + 200 frames and settings as the loop), then runs,
round-robin so that every ratio is measured in one run at one load, 200-step episodes
from hanging at rest of

* the learnt-model MPC (``control_tasks.swing_up_controller``, |u| <= 2) in each
  solver variant asked for (``--variants``), and
* the oracle: the same horizon and bound on Gymnasium's own equations
  (``mpc.gym_pendulum_oracle``, IPOPT),

and prints per controller the wall and CPU time of a step's solves (median, worst),
their ratio to the oracle's, IPOPT's iterations per solve, where the main solve's time
goes (CasADi's ``t_proc_nlp_*`` function evaluations against IPOPT's own), the steady
target's share, fallbacks and the time upright; the CPU, its SIMD features and the
load beside. The target (issue 11): median <= 10 ms, worst <= 50 ms (the sample time).

Variants (each an MPC setting; "ipopt" is the default MPC):
``ipopt``, ``ipopt-timed`` (the default with CasADi's ``record_time``, which fills the
function-evaluation and steady-target columns), ``ipopt-tol6`` (``ipopt.tol`` 1e-6),
``ipopt-adaptive`` (``ipopt.mu_strategy`` adaptive), ``ipopt-mu`` (``ipopt.mu_init`` 1e-3 with
the warm start), ``ipopt-lbfgs`` (limited-memory Hessian), ``ipopt-it20`` and ``ipopt-it10`` (IPOPT
capped at 20 or 10 iterations: a capped solve counts as failed and applies the shifted
previous plan, a fallback), ``rti`` (one Gauss-Newton
step per sample), ``rti3`` (three), ``no-steady`` (no steady-target solve per step; the
MPC solves one only with ``--disturbance-gain`` > 0).

What is timed is each step's solves (the MPC's ``solve_time`` / ``cpu_time``): the
frame's encoding, before the solve, is not in it (the oracle reads the state). The
order within a round is fixed, the oracle last; with ``--rounds 1`` the controllers
run one after the other.

Usage: ``python validation/swing_up_realtime.py [--seed 0] [--excitation near-top]
[--horizon 15] [--disturbance-gain 0] [--variants ipopt rti ...] [--rounds 2]
[--steps 200] [--start hanging|upright] [--cache DIR] [--out FILE.json]`` (identification a few minutes; then
about a second of one core per step per controller at the session's load).
"""

import argparse
import json
import os
import sys
import time
import warnings

import numpy as np

import sysid_deep as sd
from sysid_deep import control_tasks as tasks
from sysid_deep.closedloop import closed_loop
from sysid_deep.machine import describe
from sysid_deep.mpc import gym_pendulum_oracle
from sysid_deep.plants import GymPendulumPlant
from sysid_deep.readout import wrap_angle

VARIANTS = {
    "ipopt": {},
    # the default with CasADi's timers on (record_time), so that stats() says where the time goes
    "ipopt-timed": {"solver_options": {"record_time": True}},
    "ipopt-tol6": {"solver_options": {"ipopt.tol": 1e-6}},
    "ipopt-adaptive": {"solver_options": {"ipopt.mu_strategy": "adaptive"}},
    "ipopt-mu": {"solver_options": {"ipopt.mu_init": 1e-3}},
    "ipopt-lbfgs": {"solver_options": {"ipopt.hessian_approximation": "limited-memory"}},
    # IPOPT capped: a capped solve is a failed one, which applies the shifted previous plan
    "ipopt-it20": {"max_iter": 20},
    "ipopt-it10": {"max_iter": 10},
    "rti": {"method": "rti"},
    "rti3": {"method": "rti", "max_iter": 3},
    "no-steady": {"steady_target": False},
}
START = {"hanging": [np.pi, 0.0], "upright": [0.0, 0.0]}
FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


class Timed:
    """A controller whose main solve's CasADi statistics are kept after every step."""

    def __init__(self, ctrl):
        self.ctrl, self.stats = ctrl, []

    def reset(self):
        self.ctrl.reset()
        self.stats = []

    def __call__(self, obs, info=None):
        u = self.ctrl(obs, info)
        problem = getattr(self.ctrl, "problem_", None)
        self.stats.append(dict(problem.solver.stats()) if problem is not None else {})
        return u


def first_model(args):
    """The loop's first model, its training records and the upright frame (cached in ``--cache``)."""
    files = os.path.join(args.cache, "model.npz") if args.cache else None
    # the first model depends on the seed and the excitation only (the MPC's settings come after it)
    made_with = {"seed": args.seed, "excitation": args.excitation}
    if files and os.path.exists(files):
        made = os.path.join(args.cache, "made_with.json")
        if not os.path.exists(made):
            raise SystemExit(f"--cache {args.cache} holds a model but not what it was made with (made_with.json, "
                             "written since session 11): use another folder")
        with open(made) as fh:
            cached = json.load(fh)
        if cached != made_with:
            raise SystemExit(f"--cache {args.cache} holds the first model of {cached}, not of {made_with}: "
                             "use another folder")
        n = len([f for f in os.listdir(args.cache) if f.startswith("record")])
        data = sd.MultiExperiment([sd.IdData.load(os.path.join(args.cache, f"record{i}.npz")) for i in range(n)])
        return sd.load(files), data, np.load(os.path.join(args.cache, "target.npy"))
    opts = {**tasks.SERVO_MODEL, "max_iter": 1000}
    _, res, target = tasks.gym_swing_up(args.seed, n_episodes=1, episode_steps=1, horizon=args.horizon,
                                        disturbance_gain=args.disturbance_gain, excitation=args.excitation,
                                        identify_options=opts, return_learning=True, verbose=0)
    if files:
        os.makedirs(args.cache, exist_ok=True)
        res.model.save(files)
        for i, rec in enumerate(res.data):
            rec.save(os.path.join(args.cache, f"record{i}.npz"))
        np.save(os.path.join(args.cache, "target.npy"), target)
        with open(os.path.join(args.cache, "made_with.json"), "w") as fh:
            json.dump(made_with, fh)
    return res.model, res.data, target


def summarise(runs, sample_ms, steady):
    """The figures of each controller; ``steady``: whether the MPCs solve a steady target (disturbance gain > 0)."""
    out = {}
    for name, r in runs.items():
        wall, cpu = 1e3 * np.array(r["wall"]), 1e3 * np.array(r["cpu"])
        st = [s for s in r["stats"] if "t_proc_total" in s]
        row = {"wall_median": float(np.median(wall)), "wall_max": float(wall.max()),
               "cpu_median": float(np.median(cpu)), "cpu_max": float(cpu.max()),
               "iterations_median": float(np.median(r["iterations"])), "iterations_max": int(max(r["iterations"])),
               "fallbacks": int(r["fallbacks"]), "upright": float(np.mean(r["upright"])), "solves": len(wall)}
        if st:
            total = sum(s["t_proc_total"] for s in st)
            funcs = sum(s.get(f"t_proc_{k}", 0.0) for s in st for k in FUNCTIONS)
            row["main_cpu_ms_median"] = float(np.median([1e3 * s["t_proc_total"] for s in st]))
            row["function_share"] = funcs / total if total else float("nan")
            # what the step spends beside its main solve: the steady target where there is one,
            # else only CasADi's and Python's call overhead
            row["outside_main_share"] = 1 - total / (1e-3 * cpu.sum()) if name != "oracle" else float("nan")
            row["steady_share"] = row["outside_main_share"] if steady and name != "oracle" else float("nan")
        row["met"] = bool(row["wall_median"] <= 10 and row["wall_max"] <= sample_ms)
        row["met_cpu"] = bool(row["cpu_median"] <= 10 and row["cpu_max"] <= sample_ms)
        out[name] = row
    o = out["oracle"]
    for row in out.values():
        row["ratio_wall"], row["ratio_cpu"] = row["wall_median"] / o["wall_median"], row["cpu_median"] / o["cpu_median"]
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--excitation", choices=["square", "near-top"], default="near-top")
    p.add_argument("--horizon", type=int, default=15, help="the MPCs' horizon (the oracle's too)")
    p.add_argument("--disturbance-gain", type=float, default=0.0)
    p.add_argument("--variants", nargs="+", default=["ipopt", "rti"], choices=sorted(VARIANTS))
    p.add_argument("--rounds", type=int, default=2, help="episodes per controller, round-robin")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--start", choices=["hanging", "upright"], default="hanging",
                   help="the episodes' start at rest (upright: how long each variant holds the top)")
    p.add_argument("--cache", default=None, help="a folder keeping the first model between runs")
    p.add_argument("--out", default=None, help="a JSON file for the figures")
    args = p.parse_args(argv)
    if "no-steady" in args.variants and args.disturbance_gain == 0:
        p.error("--variants no-steady needs --disturbance-gain > 0: at gain 0 the MPC solves no steady target")
    t0 = time.perf_counter()
    model, data, target = first_model(args)
    print(f"first model (seed {args.seed}, {args.excitation}, {sd.merge(data).n_samples} training frames) in "
          f"{time.perf_counter() - t0:.0f} s", flush=True)
    plant = GymPendulumPlant(max_episode_steps=None)
    ctrls = {v: Timed(tasks.swing_up_controller(model, data, target, horizon=args.horizon,
                                                disturbance_gain=args.disturbance_gain, **VARIANTS[v]))
             for v in args.variants}
    ctrls["oracle"] = Timed(gym_pendulum_oracle(plant, args.horizon))
    runs = {k: {"wall": [], "cpu": [], "iterations": [], "stats": [], "fallbacks": 0, "upright": []} for k in ctrls}
    loads = []
    for r in range(args.rounds):
        for name, c in ctrls.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _, info = closed_loop(plant, c, args.steps, options={"state": START[args.start]},
                                      return_info=True)
            steps = c.ctrl._solves()
            run = runs[name]
            run["wall"] += [s.solve_time for s in steps]
            run["cpu"] += [s.cpu_time for s in steps]
            run["iterations"] += [s.iterations for s in steps]
            run["fallbacks"] += sum(s.fallback for s in steps)
            run["stats"] += c.stats
            run["upright"] += (np.abs(wrap_angle(info["state"][:, 0])) < np.pi / 6).tolist()
            loads.append(os.getloadavg()[0])
            print(f"round {r + 1} {name}: wall median {1e3 * np.median([s.solve_time for s in steps]):.1f} ms, "
                  f"load {loads[-1]:.2f}", flush=True)
    plant.close()
    m = describe()
    sample_ms = 1e3 * plant.Ts
    res = summarise(runs, sample_ms, args.disturbance_gain > 0)
    print(f"\nSwing-up MPC real time, horizon {args.horizon}, disturbance gain {args.disturbance_gain}, "
          f"{args.rounds} x {args.steps} steps from {args.start} at rest per controller, round-robin; sample time "
          f"{sample_ms:.0f} ms\n{m['cpu']}, {m['features']}, {m['cores']} cores, load during the runs "
          f"{min(loads):.1f}-{max(loads):.1f}")
    print(f"{'controller':<12}{'wall med/worst ms':>19}{'CPU med/worst ms':>18}{'ratio wall/CPU':>16}"
          f"{'iter med/max':>14}{'f-eval share':>14}{'steady share':>14}{'fallbacks':>11}{'upright':>9}  target")
    for k, v in res.items():
        print(f"{k:<12}{v['wall_median']:>9.1f} /{v['wall_max']:>7.1f}{v['cpu_median']:>9.1f} /{v['cpu_max']:>6.1f}"
              f"{v['ratio_wall']:>9.2f} /{v['ratio_cpu']:>5.2f}{v['iterations_median']:>8.0f} /{v['iterations_max']:>4d}"
              f"{v.get('function_share', float('nan')):>14.2f}{v.get('steady_share', float('nan')):>14.2f}"
              f"{v['fallbacks']:>11d}{100 * v['upright']:>8.0f}%  wall {'met' if v['met'] else 'NOT met'}, "
              f"CPU {'met' if v['met_cpu'] else 'NOT met'}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"args": vars(args), "results": res, "machine": m, "load_range": [min(loads), max(loads)]},
                      fh, indent=1)
        print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
