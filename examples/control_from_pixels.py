"""From a video to a controller: MPC on a deep model learnt from the pendulum's frames.

A coursework exercise in four steps: record the paper's pendulum under random
torques (``PendulumPlant``, the Gymnasium ``Env`` API), identify the deep model and
N4SID from the frames, servo the arm to a target *image* with an MPC on each model
(and an LQR on the linearised deep model), and compare with the oracle: the same MPC
on the true (theta, omega) model. The closed-loop record is an ``IdData``, so it can
be merged with the training data (``sd.merge``) and identified again.

Run::

    python examples/control_from_pixels.py [--quick] [--out DIR]
"""

import argparse
import os
import warnings

import numpy as np


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short training (CI)")
    p.add_argument("--out", default=os.path.join("out", "control_from_pixels"), help="output folder")
    args = p.parse_args(argv)
    args.quick = args.quick or os.environ.get("SYSID_DEEP_QUICK", "") not in ("", "0")
    return args


def main(argv=None):
    args = parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    import sysid_deep as sd
    from sysid_deep import plot
    from sysid_deep.closedloop import closed_loop
    from sysid_deep.control_tasks import identify_servo_model, settling_steps
    from sysid_deep.experiments import render_pendulum
    from sysid_deep.mpc import LQR, MPC, pendulum_oracle
    from sysid_deep.plants import PendulumPlant

    # [identify]
    settings = dict(n_frames=300, max_iter=100, narx_hidden=(8,)) if args.quick else {}
    deep, lin, train = identify_servo_model(seed=0, **settings)   # frames of held random torques
    print(f"training data: {train}")
    # [/identify]

    # [servo]
    plant = PendulumPlant(max_torque=2.0)
    start, goal = np.deg2rad(-60.0), np.deg2rad(30.0)
    target = render_pendulum([goal])[0]                       # the target is an image
    steps = 40
    controllers = {
        "oracle": pendulum_oracle(plant, goal, start, 15, bounds=(-2, 2)),   # true (theta, omega) model
        "deep MPC": MPC(deep, target, 15, bounds=(-2, 2), data=train, disturbance_gain=0.5),
        "N4SID MPC": MPC(lin, target, 15, bounds=(-2, 2), data=train),
        "LQR": LQR(deep, target, bounds=(-2, 2), data=train),
    }
    records = {}
    for name, ctrl in controllers.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            rec, info = closed_loop(plant, ctrl, steps, options={"state": [start, 0.0]}, return_info=True)
        records[name] = (rec, info)
        theta = info["state"][:, 0]
        err = np.rad2deg(abs(np.angle(np.exp(1j * (theta[-1] - goal)))))
        solves = getattr(ctrl, "steps_", [])
        ok = sum(s.success for s in solves)
        print(f"{name:>10}: final error {err:6.2f} deg, settled after {settling_steps(theta, goal):2d} steps"
              + (f", {ok}/{len(solves)} solves succeeded, median {1e3 * np.median(ctrl.solve_times_):.1f} ms"
                 if solves else ""))
    # [/servo]

    # [figure]
    rec, info = records["deep MPC"]
    fig = plot.closed_loop(rec, target, angles=info["state"][:, 0], target_angle=goal)
    fig.savefig(os.path.join(args.out, "closed_loop.png"), dpi=110)
    # [/figure]

    # [append]
    # the closed-loop record is identification data: add it and identify again, as a
    # record of its own (no training window spans the join of the two records);
    # control_tasks.servo_learning does this in rounds for the deep model
    more = sd.merge(train, rec)
    print(f"closed-loop record {rec.frames.shape} appended: {more}")
    lin_again = sd.identify(more, method="n4sid")
    held_out = records["N4SID MPC"][0]                         # a closed-loop record neither was fitted on
    print(f"N4SID FIT_1 on the N4SID MPC's record: {lin.score(held_out):.2f}% fitted on the training record, "
          f"{lin_again.score(held_out):.2f}% with the deep MPC's record added")
    # [/append]
    print(f"wrote {sorted(os.listdir(args.out))} to {args.out}")
    return records


if __name__ == "__main__":
    import matplotlib

    matplotlib.use("Agg")
    main()
