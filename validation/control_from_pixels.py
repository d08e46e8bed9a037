"""Acceptance figures of issue 11 (control from pixels), printed and written as JSON.

Named so as not to be ``control.py``: a script runs with its folder first on
``sys.path``, where a ``control.py`` would shadow python-control.

1. Pendulum servo (the paper's plant, from pixels only): 20 random (start, target
   image) pairs; success = within 5 degrees of the target and settled within 1.5x the
   settling time of the oracle (the same MPC on the true (theta, omega) model); the
   target is at least 19 of 20. N4SID's MPC and the LQR on the linearised deep model
   beside it, with the moves where they fail. The model's torque-step test (how far
   its predicted response to a held torque is from the truth) is the floor.
2. Real time: median and worst solve per step of the deep MPC beside the oracle's
   (same run, interleaved), wall clock and CPU; CPU features and load printed.
3. Gymnasium Pendulum-v1 swing-up (``--gym-seeds N``, 0 skips it): the learning loop
   with at most 2000 frames of interaction, time in |theta| < pi/6 against the
   oracle NMPC's, and the final model's FIT_1..8 on its held-out record against
   N4SID and naive.

Usage: ``python validation/control_from_pixels.py [--quick] [--pairs 20 (0: no servo)] [--gym-seeds 5]
[--gym-first-seed 0] [--gym-excitation square|random|near-top] [--gym-horizon 30] [--gym-disturbance-gain 0.5] [--servo-rounds 2]
[--dither 1.0 (0: none)] [--servo-targets spread|random|error] [--servo-candidates 1] [--learning-seed S] [--pairs-seed S] [--no-n4sid] [--terminal 1.0 [lqr]] [--method ipopt [rti]] [--handover 0 [1 ...]] [--max-iter N] [--out results]``
(the servo takes about 5 minutes of one core; each swing-up seed about 10-20 minutes).
"""

import argparse
import inspect
import itertools
import json
import os
import sys

import numpy as np

import sysid_deep as sd
from sysid_deep import control_tasks as tasks


def servo(args):
    opts = {"n_frames": 300, "max_iter": 100, "narx_hidden": (8,)} if args.quick else {}
    deep, lin, train = tasks.identify_servo_model(seed=args.seed, n4sid=not (args.servo_rounds or args.no_n4sid), **opts)
    first = {"torque_step_test": tasks.torque_step_test(deep), "torque_gain": tasks.torque_gain(deep)}
    if args.servo_rounds:
        # re-identification on the servo's own closed-loop records (pairs never measured below)
        deep, train, first["servo_learning"] = tasks.servo_learning(
            deep, train, rounds=args.servo_rounds, pairs=3 if args.quick else 10,
            seed=args.seed if args.learning_seed is None else args.learning_seed,
            dither=args.dither, targets=args.servo_targets, candidates=args.servo_candidates, **({"max_iter": 100, "narx_hidden": (8,)} if args.quick else {}))
        lin = None if args.no_n4sid else sd.identify(train, method="n4sid")
    step, gain = tasks.torque_step_test(deep), tasks.torque_gain(deep)
    # every terminal weight asked for is measured on the same model and pairs
    runs = {}
    for terminal, method, handover in itertools.product(args.terminal, args.method, args.handover):
        res = tasks.pendulum_servo(deep, lin, data=train, n_pairs=args.pairs, verbose=1,
                                   seed=args.seed if args.pairs_seed is None else args.pairs_seed,
                                   terminal_weight=terminal, method=method, handover=handover,
                                   max_iter=args.max_iter if method == "rti" else None)
        res["torque_step_test"], res["torque_gain"], res["first_model"] = step, gain, first
        runs[f"{terminal} {method} {handover}"] = res
        report_servo(args, res, train, first, terminal, method, handover)
    res = runs[f"{args.terminal[0]} {args.method[0]} {args.handover[0]}"]
    if len(runs) > 1:
        res["by_setting"] = {k: r["success"] for k, r in runs.items()}
    print(f"torque-step test ({step['true_deg']:.1f} deg true after 8 steps of 2 N m from rest): median model error "
          f"{step['median_abs_error_deg']:.1f} deg, wrong direction {step['wrong_sign']} of 24")
    res["runs"] = {k: {"success": r["success"], "solve_ms": r["solve_ms"], "cases": r["cases"]} for k, r in runs.items()}
    return res


def _non_negative(text):
    # checked when parsed, not after minutes of identification
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
    return value


def report_servo(args, res, train, first, terminal, method, handover):
    """Print one servo run: successes with the failing moves, and its real-time figures."""
    g0, g = first["torque_gain"], res["torque_gain"]
    print(f"\nPendulum servo, {args.pairs} pairs (train: {sd.merge(train).n_samples} frames: held random torques"
          f"{f' + {args.servo_rounds} rounds of servo records' if args.servo_rounds else ''}); "
          f"deep MPC terminal weight {terminal}, method {method}"
          f"{f', {args.max_iter or 1} Gauss-Newton steps per sample' if method == 'rti' else ''}"
          f", LQR handover {handover}")
    print(f"torque gain at rest, model / true (median; median |ratio - 1|; wrong sign of 24): first model "
          f"{g0['median_ratio']:.2f}; {g0['median_abs_error']:.2f}; {g0['wrong_sign']}, used "
          f"{g['median_ratio']:.2f}; {g['median_abs_error']:.2f}; {g['wrong_sign']}")
    print(f"{'controller':<12}{'success':>9}   failing moves (deg)")
    for k, v in res["success"].items():
        bad = [f"{c['move_deg']:.0f}" for c in res["cases"] if not c[f"{k}_ok"]]
        print(f"{k:<12}{v:>5}/{args.pairs}   {', '.join(bad) or '-'}")
    ang, ratio = np.array(g["angle_deg"]), np.array(g["ratio"])

    def gain_at(c):  # the model's torque gain over the true one at rest at the nearest of 24 angles to the target
        return ratio[np.argmin(np.abs((ang - c["target_deg"] + 180) % 360 - 180))]

    print("deep MPC failures, target (deg) : the model's torque gain / true there: " + (", ".join(
        f"{c['target_deg']:.0f}: {gain_at(c):.2f}" for c in res["cases"] if not c["deep_ok"]) or "-")
          + f"; median over the successes' targets {np.median([gain_at(c) for c in res['cases'] if c['deep_ok']] or [np.nan]):.2f}")
    for k in res["success"]:
        # a failure either ends off the target or settles there too slowly: which, per case
        off = [f"{c['move_deg']:.0f} ({c[f'{k}_final_err_deg']:.0f} deg off)" for c in res["cases"]
               if not c[f"{k}_ok"] and c[f"{k}_final_err_deg"] > tasks.TOLERANCE_DEG]
        slow = [f"{c['move_deg']:.0f} ({c[f'{k}_settle']} > {1.5 * max(c['oracle_settle'], 1):.1f})" for c in res["cases"]
                if not c[f"{k}_ok"] and c[f"{k}_final_err_deg"] <= tasks.TOLERANCE_DEG]
        print(f"{k:<12}ends off: {', '.join(off) or '-'}; too slow (samples > 1.5x oracle's): {', '.join(slow) or '-'}")
    need = int(np.ceil(0.95 * args.pairs))
    print(f"acceptance (deep >= {need}/{args.pairs}): {'met' if res['success']['deep'] >= need else 'NOT met'}")
    t, m = res["solve_ms"], res["machine"]
    print(f"MPC solve per step, {method} ({m['cpu']}, {m['features']}, load {m['load']} on {m['cores']} cores):")
    print(f"  deep   wall median {t['deep_median']:.1f} ms, worst {t['deep_max']:.1f} ms; CPU median "
          f"{t['deep_cpu_median']:.1f} ms, worst {t['deep_cpu_max']:.1f} ms")
    print(f"  oracle (exact model, IPOPT) wall median {t['oracle_median']:.1f} ms, worst {t['oracle_max']:.1f} ms; "
          f"CPU median {t['oracle_cpu_median']:.1f} ms, worst {t['oracle_cpu_max']:.1f} ms")
    print(f"  ratio deep / exact model: {t['ratio_median']:.2f} (wall), {t['ratio_cpu_median']:.2f} (CPU); "
          f"sample time {t['sample_ms']:.0f} ms")
    ok = {k: t[f"deep{c}_median"] <= 10 and t[f"deep{c}_max"] <= t["sample_ms"]
          for k, c in (("CPU", "_cpu"), ("wall", ""))}
    print(f"  real-time acceptance (median <= 10 ms, worst <= {t['sample_ms']:.0f} ms): "
          + ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in ok.items()))


def gym(args):
    runs = []
    for s in range(args.gym_first_seed, args.gym_first_seed + args.gym_seeds):
        settings = (dict(horizon=15, n_episodes=2, episode_steps=40, excitation_steps=150, validation_steps=60,
                         identify_options={"max_iter": 60}) if args.quick else {})
        # a flag given wins over --quick's settings; neither given: gym_swing_up's defaults
        for key, value in (("horizon", args.gym_horizon), ("disturbance_gain", args.gym_disturbance_gain)):
            if value is not None:
                settings[key] = value
        r = tasks.gym_swing_up(s, verbose=1, excitation=args.gym_excitation, **settings)
        # the JSON keeps the MPC's horizon and gain actually used (the flags' None means gym_swing_up's default)
        defaults = inspect.signature(tasks.gym_swing_up).parameters
        r["mpc_settings"] = {k: settings.get(k, defaults[k].default) for k in ("horizon", "disturbance_gain")}
        runs.append(r)
        print(f"seed {s}: {r['frames_total']} frames, last episode {100 * r['episodes'][-1]['goal_fraction']:.0f}% "
              f"in goal, oracle {100 * r['oracle_goal_fraction']:.0f}% (ratio {r['last_ratio']:.2f}); FIT on the "
              f"held-out record: " + "; ".join(f"{k} {v[0]:.1f}..{v[-1]:.1f}" for k, v in r["fit_held_out"].items()),
              flush=True)
    met = sum(r["last_ratio"] >= 0.9 and r["frames_total"] <= 2000 for r in runs)
    print(f"swing-up acceptance (>= 90% of the oracle in 4 of 5 seeds, <= 2000 frames): {met} of {len(runs)} seeds")
    return runs


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a small smoke run")
    p.add_argument("--pairs", type=int, default=20, help="servo pairs (0 skips the servo)")
    p.add_argument("--gym-seeds", type=int, default=5, help="swing-up seeds (0 skips the swing-up)")
    p.add_argument("--gym-first-seed", type=int, default=0, help="the first swing-up seed")
    p.add_argument("--gym-excitation", default="square", choices=["square", "random", "near-top"],
                   help="the swing-up's excitation (gym_swing_up's excitation=)")
    p.add_argument("--gym-horizon", type=int, default=None,
                   help="the swing-up MPC's horizon, the oracle's as well (gym_swing_up's horizon=, 30 unless "
                        "given; --quick: 15)")
    p.add_argument("--gym-disturbance-gain", type=float, default=None,
                   help="the swing-up MPC's disturbance-estimate gain (gym_swing_up's disturbance_gain=, 0.5 "
                        "unless given)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--servo-rounds", type=int, default=2, help="rounds of re-identification on servo records")
    p.add_argument("--dither", type=float, default=1.0,
                   help="servo_learning's held random torque added in its episodes, N m")
    p.add_argument("--learning-seed", type=int, default=None,
                   help="servo_learning's seed (its pairs, dither, validation record, initialisation); default --seed")
    p.add_argument("--pairs-seed", type=int, default=None,
                   help="seeds the servo's (start, target) pairs alone; default --seed")
    p.add_argument("--no-n4sid", action="store_true",
                   help="skip N4SID's MPC on the servo (the other controllers' cases do not change)")
    p.add_argument("--servo-targets", default="spread", choices=["spread", "random", "error"],
                   help="where servo_learning's episodes end (its targets=)")
    p.add_argument("--servo-candidates", type=int, default=1,
                   help="models identified per servo_learning round, the best on held-out move records kept "
                        "(its candidates=)")
    p.add_argument("--terminal", default=[1.0], nargs="+", type=lambda v: v if v == "lqr" else float(v),
                   help="the deep MPC's terminal weight: 'lqr' or a number; several are measured on one model")
    p.add_argument("--method", default=["ipopt"], nargs="+", choices=["ipopt", "rti"],
                   help="the MPCs' solver (the oracle's is IPOPT); several are measured on one model")
    p.add_argument("--handover", default=[0.0], nargs="+", type=_non_negative,
                   help="the deep MPC's handover to the LQR near the target (MPC(handover=)); several are "
                        "measured on one model")
    p.add_argument("--max-iter", type=int, default=None, help="Gauss-Newton steps per sample of --method rti (default 1)")
    p.add_argument("--out", default="results")
    args = p.parse_args(argv)
    out = {"args": vars(args), "servo": servo(args) if args.pairs else None}  # the settings beside what they gave
    if args.gym_seeds:
        out["gym"] = gym(args)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "control_validation.json")
    with open(path, "w") as fh:
        json.dump(out, fh, indent=1, default=float)
    print(f"written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
