"""Coursework: identify a pendulum from camera images.

The tutorial of the documentation as one script (docs/tutorial.rst shows it part by
part). It simulates the paper's pendulum, identifies the deep dynamical model
(joint training), a linear subspace model (N4SID) and the naive previous-frame
predictor, compares their k-step-ahead predictions, looks at the learnt feature space,
predicts frames, and linearises the deep model where the arm rests.

Run::

    python examples/pendulum_coursework.py                # the paper's settings, a few minutes
    python examples/pendulum_coursework.py --quick        # CI-sized, seconds; numbers are rough

Figures and the saved model go to ``--out`` (default ``out/pendulum_coursework``).
``SYSID_DEEP_QUICK=1`` in the environment is the same as ``--quick``.
"""

import argparse
import json
import os
import warnings

import numpy as np


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small data and few iterations (CI)")
    parser.add_argument("--out", default=os.path.join("out", "pendulum_coursework"), help="output folder")
    args = parser.parse_args(argv)
    args.quick = args.quick or os.environ.get("SYSID_DEEP_QUICK", "") not in ("", "0")
    return args


def main(argv=None):
    args = parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    # [simulate]
    import sysid_deep as sd
    from sysid_deep.experiments import TEST_SEED_OFFSET, VALIDATION_SEED_OFFSET, pendulum

    n_frames = 200 if args.quick else 400
    train = pendulum(n_frames, seed=0)                              # fit on this
    val = pendulum(n_frames, seed=VALIDATION_SEED_OFFSET)           # early stopping only
    test = pendulum(n_frames, seed=TEST_SEED_OFFSET)                # every reported number
    print(train)                                                    # IdData(N=400, frames (51, 51), nu=1, Ts=0.1)
    # [/simulate]

    # [identify]
    settings = dict(max_iter=60, n_restarts=1) if args.quick else dict(max_iter=3000, n_restarts=2)
    with warnings.catch_warnings():
        # a short run stops at max_iter before converging: that is expected here
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        deep = sd.identify(train, method="joint", order=2, validation_data=val,
                           random_state=0, verbose=0, **settings)
    lin = sd.identify(train, method="n4sid")        # order from the singular values
    naive = sd.identify(train, method="naive")      # yhat(t|t-p) = y(t-p)
    print(f"N4SID chose order {lin.order_}; deep model V_P = {deep.V_P_:.2f}, V_R = {deep.V_R_:.2f}")
    # [/identify]

    # [compare]
    from sysid_deep import plot

    result = sd.compare(test, deep, lin, naive, horizons=range(9))
    print(result)
    fig = plot.fit_vs_horizon(result, published="pendulum", title="Pendulum: FIT_p on test data")
    fig.savefig(os.path.join(args.out, "fit_vs_horizon.png"), dpi=120)
    # [/compare]

    # [features]
    Z = deep.encode(test)                           # (N, 2): one feature vector per frame
    fig = plot.latent(deep, train, test, labels=("training", "test"))
    fig.savefig(os.path.join(args.out, "latent.png"), dpi=120)
    print(f"features span z1 in [{Z[:, 0].min():.2f}, {Z[:, 0].max():.2f}], "
          f"z2 in [{Z[:, 1].min():.2f}, {Z[:, 1].max():.2f}]")
    # [/features]

    # [predict]
    yhat = sd.predict(deep, test, horizon=8)        # (N, 51, 51), NaN before first_defined(8)
    t = 100
    err = np.sqrt(np.mean((yhat[t + 8] - test.frames[t + 8]) ** 2))
    print(f"8-step prediction of frame {t + 8}: RMS pixel error {err:.3f}")
    fig = plot.frames(test, {"joint": deep, "n4sid": lin}, t=t)
    fig.savefig(os.path.join(args.out, "frames.png"), dpi=120)
    # [/predict]

    # [linearize]
    from sysid_deep.experiments import pendulum_zoh, render_pendulum

    # operating point: the arm at rest at 30 degrees without torque, an equilibrium of the
    # true arm (no gravity in the horizontal plane), and a feature where real frames live
    rest = sd.IdData(render_pendulum(np.full(2, np.deg2rad(30.0))), np.zeros((2, 1)), train.Ts)
    z_op = deep.encode(rest)[-1]                    # the feature of the resting arm, shape (2,)
    ss = deep.linearize(z_op, u0=np.zeros(1))       # control.StateSpace, dt = Ts
    A_true, _ = pendulum_zoh(Ts=train.Ts)           # the simulator's exact ZOH model
    print(f"true arm (angle, rate):  poles {np.round(np.linalg.eigvals(A_true), 3)}")
    print(f"linearised deep model:   {ss.nstates} states, poles {np.round(ss.poles(), 3)}")
    print(f"N4SID model:             {lin.ss.nstates} states, poles {np.round(lin.ss.poles(), 3)}")
    # [/linearize]

    # [save]
    path = deep.save(os.path.join(args.out, "pendulum_joint.npz"))
    same = sd.load(path)
    assert np.array_equal(same.predict(test, 1), deep.predict(test, 1), equal_nan=True)  # bit for bit
    with open(os.path.join(args.out, "metrics.json"), "w") as f:
        json.dump({"quick": args.quick, **result.to_dict()}, f, indent=1, allow_nan=False)  # valid JSON
    # [/save]
    print(f"wrote {sorted(os.listdir(args.out))} to {args.out}")
    return result


if __name__ == "__main__":
    import matplotlib

    matplotlib.use("Agg")
    main()
