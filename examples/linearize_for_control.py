"""From a deep model learnt from pixels to a linear model for control design.

The NARX predictor of the deep dynamical model is linearised around an operating
point in feature space (``DeepDynamicalModel.linearize``): the result is a
discrete-time ``control.StateSpace`` whose state is the stacked past features and
inputs. This script trains a deep model on the paper's pendulum, linearises it where
the arm rests at 30 degrees without torque (an equilibrium of the real arm), looks at
the poles and at step responses in feature space and in pixels, and checks the linear
model against the nonlinear one for small torque pulses.

Run::

    python examples/linearize_for_control.py [--quick] [--out DIR]
"""

import argparse
import os
import warnings

import numpy as np


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short training (CI)")
    p.add_argument("--out", default=os.path.join("out", "linearize_for_control"), help="output folder")
    args = p.parse_args(argv)
    args.quick = args.quick or os.environ.get("SYSID_DEEP_QUICK", "") not in ("", "0")
    return args


def main(argv=None):
    args = parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    import control
    import matplotlib.pyplot as plt

    import sysid_deep as sd
    from sysid_deep.experiments import VALIDATION_SEED_OFFSET, pendulum

    n_frames = 200 if args.quick else 400
    train = pendulum(n_frames, seed=0)
    val = pendulum(n_frames, seed=VALIDATION_SEED_OFFSET)
    settings = dict(max_iter=60) if args.quick else dict(max_iter=3000, n_restarts=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        deep = sd.identify(train, method="joint", order=2, validation_data=val, random_state=0,
                           verbose=0, **settings)

    # [linearize]
    from sysid_deep.experiments import render_pendulum

    # operating point: the arm at rest at 30 degrees with no torque, which is an
    # equilibrium of the true system (no gravity in the horizontal plane)
    rest = render_pendulum(np.full(2, np.deg2rad(30.0)))          # two identical frames
    hist = sd.IdData(rest, np.zeros((2, 1)), train.Ts)           # the history of a resting arm
    z_op = deep.encode(hist)[-1]                                  # its feature, shape (2,)
    ss = deep.linearize(z_op, u0=np.zeros(1))    # deviations: x = stacked lags, u = torque
    assert isinstance(ss, control.StateSpace) and ss.dt == train.Ts
    poles = ss.poles()
    print(f"linearised model: {ss.nstates} states, {ss.ninputs} input, {ss.noutputs} outputs, dt={ss.dt}")
    print("poles:", np.round(poles, 3))
    print(f"the true arm (angle and rate): poles 1 and exp(-b Ts / J) = {np.exp(-0.1):.3f}")
    print("controllable:", bool(np.linalg.matrix_rank(control.ctrb(ss.A, ss.B)) == ss.nstates))
    # [/linearize]

    # [step]
    T = np.arange(20) * ss.dt
    step = control.step_response(ss, T=T)        # features' response to a unit torque step
    fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
    for i in range(ss.noutputs):
        ax.step(T, step.outputs[i, 0], where="post", label=f"feature z{i + 1}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("deviation of the feature")
    ax.set_title("Step response of the linearised deep model")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(os.path.join(args.out, "step_response.png"), dpi=120)
    # [/step]

    # [pixels]
    pix = deep.linearize(z_op, u0=np.zeros(1), output="outputs")   # C maps to the 2601 pixels
    dy = control.step_response(pix, T=T[:5]).outputs[:, 0, -1]    # pixel change after 4 steps
    frame = deep.decode(z_op[None])[0]
    fig, axes = plt.subplots(1, 2, figsize=(6, 3), layout="constrained")
    axes[0].imshow(frame, cmap="gray", vmin=0, vmax=1)
    axes[0].set_title("decoded operating point")
    lim = float(np.max(np.abs(dy))) or 1.0
    axes[1].imshow(dy.reshape(frame.shape), cmap="RdBu_r", vmin=-lim, vmax=lim)
    axes[1].set_title("pixel change 4 steps\nafter a unit torque step")
    for a in axes:
        a.set_xticks([])
        a.set_yticks([])
    fig.savefig(os.path.join(args.out, "pixel_response.png"), dpi=120)
    # [/pixels]

    # [check]
    # the linear model against the nonlinear NARX predictor it came from, both started
    # at the operating point, for small torque pulses u_t, u_t+1, ... (deviations from
    # the zero-torque run, which removes the model's own drift)
    f = deep.casadi_functions()["predictor"]     # (z_lags, u_lags) -> z_next, CasADi

    def narx_run(u):
        z, uu = [z_op, z_op], [0.0]              # z_{t-1}, z_t and u_{t-1}
        for uk in u:
            uu.append(uk)
            z.append(np.array(f(np.r_[z[-1], z[-2]], np.r_[uu[-1], uu[-2]])).ravel())
        return np.array(z[1:])                   # z_t, z_{t+1}, ..., z_{t+M}

    M, du = 6, 0.05 * np.array([1.0, -1.0, 1.0, 0.0, 0.0, 0.0])
    nonlin = narx_run(du) - narx_run(np.zeros(M))
    lin = control.forced_response(ss, T=np.arange(M + 1) * ss.dt, U=np.r_[du, 0.0]).outputs.T
    err = np.abs(nonlin - lin).max(axis=1)
    drift = np.abs(narx_run(np.zeros(1))[1] - z_op).max()
    print(f"linear vs nonlinear feature deviations: step 1 differs by {err[1]:.1e} (second order "
          f"in the pulse), worst over {M} steps {err.max():.1e} (deviations up to {np.abs(lin).max():.1e})")
    print(f"the operating point moves by {drift:.1e} per step without torque: the closer to 0, the "
          "closer it is to an equilibrium of the learnt model and the longer the linear model holds")
    # [/check]
    print(f"wrote {sorted(os.listdir(args.out))} to {args.out}")
    return ss


if __name__ == "__main__":
    import matplotlib

    matplotlib.use("Agg")
    main()
