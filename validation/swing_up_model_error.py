"""The Pendulum-v1 swing-up from pixels (issue 11): model error near the top or MPC error?

Identifies the swing-up loop's first model (``control_tasks.gym_swing_up`` with one
episode: the same 400 + 200 frames and settings as the loop), then separates the two
causes of the learnt-model MPC failing to hold the top:

1. **The MPC on its own model.** The plant is the learnt model itself (its NARX
   stepped on the lags, the frame its decoded features), so model and plant agree up to
   the decode-encode gap (the MPC encodes the decoded frame again, which is not the
   plant's features exactly, and its disturbance estimate sees that gap): the MPC (``control_tasks.swing_up_controller``, horizon 30, |u| <= 2) from
   upright at rest and from hanging at rest. If it holds its own model's arm up, the
   optimisation is not what fails on the real plant.
2. **The model's open-loop error on the states the loops visit.** The p-step
   predictions (p = 1, 5, 10, 30: 30 is the MPC's horizon) along the oracle's
   swing-up and along the learnt-model MPC's own run from upright on the real plant,
   their angle read back by the nearest of 720 rendered frames, against the true
   angle: the median error near the top (|theta| < pi/6) and away from it.

``--loss-horizon`` and ``--restarts`` change the model's training (the suite found
``loss_horizon=8`` the best on gym-pendulum frames).

Usage: ``python validation/swing_up_model_error.py [--seed 0] [--loss-horizon 4] [--restarts 1]
[--mpc-horizon 30] [--disturbance-gain 0.5] [--own-steps 200]
[--excitation square|near-top]``
(a few minutes of one core per seed).
"""

import argparse
import sys
import warnings

import numpy as np

from sysid_deep import control_tasks as tasks
from sysid_deep.closedloop import closed_loop
from sysid_deep.data import IdData
from sysid_deep.mpc import PixelModel, gym_pendulum_oracle
from sysid_deep.plants import Box, GymPendulumPlant, Plant
from sysid_deep.readout import wrap_angle

HORIZONS = (1, 5, 10, 30)
UPRIGHT = np.pi / 6


class ModelPlant(Plant):
    """The learnt model as a plant: its NARX stepped on its own lags, the frame its decoded features."""

    def __init__(self, model, Ts):
        super().__init__(None)
        self.pm = PixelModel(model)
        self.Ts, self.action_space = Ts, Box(-2.0, 2.0, (1,))
        self.observation_space = Box(0.0, 1.0, self.pm.frame_shape)
        self.x = np.zeros(self.pm.nx)

    def _reset_state(self, options):
        z0 = self.pm.features(options.pop("frame")[None])[0]
        self.x = np.r_[np.tile(z0, self.pm.order), np.zeros((self.pm.order - 1) * self.pm.nu)]

    def _advance(self, u):
        self.x = np.array(self.pm.f(self.x, u, np.zeros(self.pm.ny))).ravel()
        return 0.0

    def _state(self):
        return self.x[: self.pm.ny].copy()

    def _render(self):
        return np.clip(np.array(self.pm.decoder(self.x[: self.pm.ny])).reshape(self.pm.frame_shape), 0, 1)


def reader(plant):
    """The angle of a frame: the nearest of 720 frames rendered by the plant at rest."""
    grid = np.linspace(-np.pi, np.pi, 721)[:-1]
    frames = np.array([plant.reset(options={"state": [th, 0.0]})[0] for th in grid]).reshape(len(grid), -1)

    def read(F):
        F = np.asarray(F).reshape(len(F), -1)
        d = (F ** 2).sum(1)[:, None] - 2 * F @ frames.T + (frames ** 2).sum(1)[None]
        return grid[np.argmin(d, axis=1)]
    return read


def prediction_errors(model, rec, theta, read):
    """Median |angle error| (deg) of the p-step predictions near the top and away, per horizon."""
    out = {}
    for p in HORIZONS:
        if rec.N <= model.first_defined(p):
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pred = model.predict(rec, p)
        t = np.arange(model.first_defined(p), rec.N)
        err = np.rad2deg(np.abs(wrap_angle(read(pred[t]) - theta[t])))
        top = np.abs(wrap_angle(theta[t])) < UPRIGHT
        out[p] = (float(np.median(err[top])) if top.any() else float("nan"), int(top.sum()),
                  float(np.median(err[~top])) if (~top).any() else float("nan"))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--loss-horizon", type=int, default=None, help="the model's loss_horizon (default SERVO_MODEL's)")
    p.add_argument("--restarts", type=int, default=1, help="the model's n_restarts")
    p.add_argument("--excitation", choices=["square", "near-top"], default="square", help="gym_swing_up's excitation")
    p.add_argument("--mpc-horizon", type=int, default=30, help="the swing-up MPC's horizon on the model and the plant")
    p.add_argument("--disturbance-gain", type=float, default=0.5, help="the swing-up MPC's disturbance_gain")
    p.add_argument("--own-steps", type=int, default=200, help="steps of the MPC on its own model")
    args = p.parse_args(argv)
    mpc = dict(horizon=args.mpc_horizon, disturbance_gain=args.disturbance_gain)
    opts = {**tasks.SERVO_MODEL, "max_iter": 1000, "n_restarts": args.restarts}
    if args.loss_horizon is not None:
        opts["loss_horizon"] = args.loss_horizon
    plant = GymPendulumPlant(max_episode_steps=None)
    summary, res, target = tasks.gym_swing_up(args.seed, n_episodes=1, identify_options=opts, plant=plant, excitation=args.excitation,
                                              return_learning=True, verbose=0)
    model, e = res.model, res.episodes[0]
    print(f"seed {args.seed}, excitation {args.excitation}, {opts}: {e.n_frames} frames, held-out FIT_1 {e.fit[0]:.1f}, FIT_8 {e.fit[-1]:.1f}; "
          f"first episode {100 * e.goal_fraction:.0f}% in goal, the oracle {100 * summary['oracle_goal_fraction']:.0f}%")
    read = reader(plant)
    # 1. the MPC with its own model as the plant
    own = ModelPlant(model, plant.Ts)
    starts = {"upright": [0.0, 0.0], "hanging": [np.pi, 0.0]}
    for name, start in starts.items():
        frame = plant.reset(options={"state": start})[0]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rec = closed_loop(own, tasks.swing_up_controller(model, res.data, target, **mpc), args.own_steps,
                              options={"frame": frame})
        th = read(rec.frames)
        print(f"  MPC {mpc} on its own model, from {name}: {100 * np.mean(np.abs(th) < UPRIGHT):.0f}% of "
              f"{args.own_steps} steps within "
              f"30 deg of upright (the decoded frames' angle), |u| median {np.median(np.abs(rec.u)):.2f}", flush=True)
    # 2. the model's predictions along the oracle's swing-up and its own MPC's run from upright
    runs = {"oracle from hanging": gym_pendulum_oracle(plant, 30),
            "learnt-model MPC from upright": tasks.swing_up_controller(model, res.data, target, **mpc)}
    for name, ctrl in runs.items():
        start = starts["hanging" if "hanging" in name else "upright"]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rec, info = closed_loop(plant, ctrl, 200, options={"state": start}, return_info=True)
        theta = info["state"][:, 0]
        errs = prediction_errors(model, IdData(rec.frames, rec.u, rec.Ts), theta, read)
        print(f"  along the {name} on the plant ({100 * np.mean(np.abs(wrap_angle(theta)) < UPRIGHT):.0f}% up), "
              "median |angle error| of the p-step prediction, near the top (n) / away: " + "; ".join(
                  f"p={k}: {v[0]:.1f} ({v[1]}) / {v[2]:.1f} deg" for k, v in errs.items()), flush=True)
    read_err = np.rad2deg(np.abs(wrap_angle(read(rec.frames) - theta)))
    print(f"  the reader's own error on the plant's frames: median {np.median(read_err):.2f}, max {read_err.max():.2f} deg")
    plant.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
