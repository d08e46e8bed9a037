"""What limits the Pendulum-v1 swing-up from pixels (issue 11): can the learnt model's MPC hold the top?

Identifies the swing-up's first model exactly as ``control_tasks.gym_swing_up`` does
(400 frames of excitation in pieces from Gymnasium's random starts, 200 held out,
``SERVO_MODEL`` with 1000 iterations), then runs its MPC (horizon 30, |u| <= 2) for
200 steps from three starts: upright at rest, 17 degrees off the top at rest, and
hanging at rest (the task). An MPC that cannot hold the arm it is given upright
cannot swing it up and hold it: then the model near the top is the floor, not the
energy pumping or the horizon (the oracle NMPC on Gymnasium's equations, same
horizon and bound, swings up from hanging and then holds: 70 % of the 200 steps).

``--excitation near-top`` replaces every other excitation piece by one that starts
within 23 degrees of upright (at most 0.5 rad/s) under small held random torques
(uniform in [-1, 1] N m, held 2 samples), the other pieces staying the square wave:
the same 600 frames, with rests near the top in them.

Usage: ``python validation/swing_up_floor.py [--seed 0] [--excitation square|near-top]
[--pieces 100] [--disturbance-gain 0.5 [0.0]]`` (a few minutes of one core per seed).
"""

import argparse
import sys
import warnings

import numpy as np

from sysid_deep import control_tasks as tasks
from sysid_deep.closedloop import closed_loop, learn_to_control, square_wave_excitation
from sysid_deep.mpc import MPC
from sysid_deep.plants import GymPendulumPlant
from sysid_deep.readout import wrap_angle

STARTS = {"upright": [0.0, 0.0], "17 deg off the top": [0.3, 0.0], "hanging": [np.pi, 0.0]}


class NearTopStarts(GymPendulumPlant):
    """Pendulum-v1 whose every other excitation piece (by its seed) starts near upright."""

    def __init__(self, pieces, **kw):
        super().__init__(**kw)
        self.pieces = pieces

    def near_top(self, seed):
        return (seed // self.pieces) % 2 == 1

    def reset(self, *, seed=None, options=None):
        if seed is not None and not options and self.near_top(seed):
            r = np.random.default_rng([seed, 7])
            options = {"state": [r.uniform(-0.4, 0.4), r.uniform(-0.5, 0.5)]}
        return super().reset(seed=seed, options=options)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--excitation", choices=["square", "near-top"], default="square")
    p.add_argument("--pieces", type=int, default=100, help="samples per excitation piece")
    p.add_argument("--disturbance-gain", type=float, nargs="+", default=[0.5])
    args = p.parse_args(argv)
    if args.excitation == "near-top":
        plant = NearTopStarts(args.pieces, max_episode_steps=None)

        def excite(plant, n, s):
            if plant.near_top(s):
                r = np.random.default_rng([s, 8])
                return np.repeat(r.uniform(-1.0, 1.0, -(-n // 2)), 2)[:n, None]
            return square_wave_excitation(plant, n, s)
    else:
        plant, excite = GymPendulumPlant(max_episode_steps=None), square_wave_excitation
    target = plant.reset(options={"state": [0.0, 0.0]})[0]

    def make(model, data, gain=0.5):
        return MPC(model, target, 30, bounds=(-2.0, 2.0), data=data, R=1e-3, disturbance_gain=gain)

    res = learn_to_control(plant, make, goal=tasks._upright, n_episodes=1, episode_steps=200, excitation_steps=400,
                           validation_steps=200, reset_options={"state": STARTS["hanging"]},
                           identify_options={**tasks.SERVO_MODEL, "max_iter": 1000}, excitation_restarts=args.pieces,
                           excitation=excite, seed=args.seed, verbose=0)
    e = res.episodes[0]
    print(f"seed {args.seed}, excitation {args.excitation}: {e.n_frames} frames, held-out FIT_1 {e.fit[0]:.1f}, "
          f"FIT_8 {e.fit[-1]:.1f}")
    for gain in args.disturbance_gain:
        for name, start in STARTS.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _, info = closed_loop(plant, make(res.model, res.data, gain), 200, options={"state": start},
                                      return_info=True)
            th = np.abs(wrap_angle(info["state"][:, 0]))
            fell = np.flatnonzero(th > np.pi / 6)
            print(f"  disturbance gain {gain}, from {name}: {100 * np.mean(th < np.pi / 6):.0f}% of 200 steps "
                  f"within 30 deg of upright (first out at step {fell[0] if fell.size else '-'}), "
                  f"cost {-info['reward'].sum():.0f}", flush=True)
    plant.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
