"""Your own recording: frames from a video file or a folder of images, identified and compared.

With your data::

    python examples/own_video.py --video clip.gif --inputs inputs.csv
    python examples/own_video.py --folder frames/ --pattern "*.png" --inputs inputs.csv --Ts 0.05

``inputs.csv`` holds one row per frame (the input applied from that frame to the next),
one column per input. Without ``--video`` or ``--folder`` the script first *makes* a
recording to try it on: the simulated pendulum drawn in colour at 102 x 102 pixels
(a stand-in for a camera), saved as an animated GIF with its input log.

The record is split in time: the first part identifies the models, the rest scores
them. ``--quick`` (or ``SYSID_DEEP_QUICK=1``) trains briefly, for CI.
"""

import argparse
import os
import warnings

import numpy as np


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = p.add_mutually_exclusive_group()
    src.add_argument("--video", help="a video file (GIF reads as is; MP4/AVI need: pip install imageio[ffmpeg])")
    src.add_argument("--folder", help="a folder of frame images, read in name order")
    p.add_argument("--pattern", default="*.png", help="file pattern in --folder (default *.png)")
    p.add_argument("--inputs", help="CSV file, one row of inputs per frame")
    p.add_argument("--Ts", type=float, help="sample time in seconds (default: the video's frame rate)")
    p.add_argument("--crop", type=int, nargs=4, metavar=("TOP", "LEFT", "HEIGHT", "WIDTH"),
                   help="keep this region of every frame (pixels) before resizing to 51 x 51")
    p.add_argument("--train-fraction", type=float, default=0.6, help="share of the record to identify on")
    p.add_argument("--quick", action="store_true", help="few training iterations (CI)")
    p.add_argument("--out", default=os.path.join("out", "own_video"), help="output folder")
    args = p.parse_args(argv)
    args.quick = args.quick or os.environ.get("SYSID_DEEP_QUICK", "") not in ("", "0")
    return args


def make_demo_recording(folder, n_frames):
    """A colour 'camera' recording of the simulated pendulum: a GIF and its input log."""
    import imageio.v3 as iio

    from sysid_deep.experiments import pendulum, render_pendulum

    data, state = pendulum(n_frames, seed=7, return_state=True)
    bar = render_pendulum(state[:, 0], size=102, length=38.0, width=2.8)[..., None]  # 2x the paper's
    background, arm = np.array([225, 215, 190]), np.array([30, 40, 140])           # beige table, blue arm
    rgb = np.round(background * (1 - bar) + arm * bar).astype(np.uint8)               # (N, 102, 102, 3)
    video = os.path.join(folder, "demo_pendulum.gif")
    iio.imwrite(video, rgb, duration=int(round(1000 * data.Ts)), loop=0)            # 100 ms per frame
    inputs = os.path.join(folder, "demo_inputs.csv")
    np.savetxt(inputs, data.u, delimiter=",", header="torque (N m), one row per frame")
    return video, inputs


def main(argv=None):
    args = parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    import sysid_deep as sd
    from sysid_deep import plot, sources

    if args.video is None and args.folder is None:
        args.video, args.inputs = make_demo_recording(args.out, 250 if args.quick else 600)
        print(f"made a demo recording: {args.video} and {args.inputs}")

    # [read]
    u = None if args.inputs is None else np.loadtxt(args.inputs, delimiter=",", ndmin=2)
    if args.video is not None:
        data = sources.from_video(args.video, u=u, Ts=args.Ts, size=(51, 51), crop=args.crop)
    else:
        if args.Ts is None:
            raise SystemExit("--Ts is required with --folder (images carry no frame rate)")
        data = sources.from_image_folder(args.folder, u=u, Ts=args.Ts, size=(51, 51),
                                         pattern=args.pattern, crop=args.crop)
    print(data, f"gray values in [{data.y.min():.2f}, {data.y.max():.2f}]")
    train, test = data.split(args.train_fraction)
    # [/read]

    # [identify]
    settings = dict(max_iter=60) if args.quick else dict(max_iter=3000, n_restarts=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        models = [sd.identify(train, method="joint", random_state=0, verbose=0, **settings)]
    if data.nu:
        models.append(sd.identify(train, method="n4sid"))
    models.append(sd.identify(train, method="naive"))
    result = sd.compare(test, *models, horizons=range(9))
    print(result)
    # [/identify]

    plot.fit_vs_horizon(result, title=f"{data.name}: FIT_p on the last "
                        f"{100 * (1 - args.train_fraction):.0f}% of the record").savefig(
        os.path.join(args.out, "fit_vs_horizon.png"), dpi=120)
    t = test.N // 2 - 4
    plot.frames(test, models[:-1],
                t=t).savefig(os.path.join(args.out, "frames.png"), dpi=120)
    print(f"wrote {sorted(f for f in os.listdir(args.out) if f.endswith('.png'))} to {args.out}")
    return result


if __name__ == "__main__":
    import matplotlib

    matplotlib.use("Agg")
    main()
