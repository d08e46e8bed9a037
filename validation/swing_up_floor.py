"""What limits the Pendulum-v1 swing-up from pixels (issue 11): can the learnt model's MPC hold the top?

Identifies the swing-up's first model with ``control_tasks.gym_swing_up`` itself (one
episode: 400 frames of excitation in pieces from Gymnasium's random starts, 200 held
out, ``SERVO_MODEL`` with 1000 iterations), then runs its MPC
(``control_tasks.swing_up_controller``: horizon 30, |u| <= 2) for
200 steps from three starts: upright at rest, 17 degrees off the top at rest, and
hanging at rest (the task). An MPC that cannot hold the arm it is given upright
cannot swing it up and hold it: then the model near the top is the floor, not the
energy pumping or the horizon (the oracle NMPC on Gymnasium's equations, same
horizon and bound, swings up from hanging and then holds: 70 % of the 200 steps).

``--excitation near-top`` (``control_tasks.NearTopExcitation``) replaces every other
excitation piece by one that starts within 23 degrees of upright (at most 0.5 rad/s)
under small held random torques (uniform in [-1, 1] N m, held 2 samples), the other
pieces staying the square wave: the same 600 frames, with rests near the top in them.

Usage: ``python validation/swing_up_floor.py [--seed 0] [--excitation square|near-top]
[--pieces 100] [--disturbance-gain 0.5 [0.0]]`` (a few minutes of one core per seed).
"""

import argparse
import sys
import warnings

import numpy as np

from sysid_deep import control_tasks as tasks
from sysid_deep.closedloop import closed_loop
from sysid_deep.plants import GymPendulumPlant
from sysid_deep.readout import wrap_angle

STARTS = {"upright": [0.0, 0.0], "17 deg off the top": [0.3, 0.0], "hanging": [np.pi, 0.0]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--excitation", choices=["square", "near-top"], default="square")
    p.add_argument("--pieces", type=int, default=100, help="samples per excitation piece")
    p.add_argument("--disturbance-gain", type=float, nargs="+", default=[0.5])
    args = p.parse_args(argv)
    plant = GymPendulumPlant(max_episode_steps=None)
    # the loop's first model: one episode (from hanging) of the swing-up's own learning loop
    summary, res, target = tasks.gym_swing_up(args.seed, n_episodes=1, excitation=args.excitation,
                                              excitation_restarts=args.pieces, plant=plant,
                                              return_learning=True, verbose=0)
    e = res.episodes[0]
    print(f"seed {args.seed}, excitation {args.excitation}: {e.n_frames} frames, held-out FIT_1 {e.fit[0]:.1f}, "
          f"FIT_8 {e.fit[-1]:.1f}; the oracle {100 * summary['oracle_goal_fraction']:.0f}% from hanging")
    for gain in args.disturbance_gain:
        for name, start in STARTS.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ctrl = tasks.swing_up_controller(res.model, res.data, target, disturbance_gain=gain)
                _, info = closed_loop(plant, ctrl, 200, options={"state": start}, return_info=True)
            th = np.abs(wrap_angle(info["state"][:, 0]))
            fell = np.flatnonzero(th > np.pi / 6)
            print(f"  disturbance gain {gain}, from {name}: {100 * np.mean(th < np.pi / 6):.0f}% of 200 steps "
                  f"within 30 deg of upright (first out at step {fell[0] if fell.size else '-'}), "
                  f"cost {-info['reward'].sum():.0f}", flush=True)
    plant.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
