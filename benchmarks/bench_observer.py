"""What ``observer="scalar"`` costs in scoring: ``compare`` over nine horizons with and without it.

One deep model is trained on a noisy pendulum record (``--frames`` training frames,
pixel noise ``--noise``, ``--iter`` iterations: the timing does not need a good model),
its gain is fitted with ``with_observer``, and ``compare(test, model, horizons=range(9))``
is timed for the plain model and the observed copy, ``--repeats`` times each, the two
interleaved so that the machine's load falls on both alike. It prints the median CPU
seconds of each and their ratio, and the time of fitting the gain.

The filter is a Python loop over the record (one NARX step a sample); since session 11
it runs once a record for all the horizons of a ``compare`` (``_prediction_start``),
where it ran once a horizon before (the observer's first version: 2.2 times the plain
``compare``, measured on the noisy ball by the helper who built it).
"""

import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402


def _noisy(data, std, seed):
    import sysid_deep as sd

    rng = np.random.default_rng(seed)
    return sd.IdData(data.frames + std * rng.standard_normal(data.frames.shape), data.u, data.Ts, unit_range=False)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--test-frames", type=int, default=600)
    ap.add_argument("--noise", type=float, default=0.6)
    ap.add_argument("--iter", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(_machine.machine())

    import sysid_deep as sd
    from sysid_deep.experiments import pendulum

    train = _noisy(pendulum(args.frames, seed=0), args.noise, 1)
    test = _noisy(pendulum(args.test_frames, seed=2000), args.noise, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)
        plain = sd.identify(train, max_iter=args.iter, random_state=0, verbose=0)
    t = time.process_time()
    observed = plain.with_observer(train)
    gain_s = time.process_time() - t
    print(f"train {train.N} frames, test {test.N}, noise {args.noise}; fitted gain {observed.observer_gain_:.3f} "
          f"in {gain_s:.2f} s CPU")
    times = {"plain": [], "observer": []}
    for _ in range(args.repeats):
        for label, model in (("plain", plain), ("observer", observed)):
            t = time.process_time()
            res = sd.compare(test, model, horizons=range(9))
            times[label].append(time.process_time() - t)
            fit8 = res.fit[next(iter(res.fit))][-1]
        print(f"  repeat: plain {times['plain'][-1]:.3f} s, observer {times['observer'][-1]:.3f} s CPU")
    med = {k: float(np.median(v)) for k, v in times.items()}
    print(f"compare, p = 0..8, median of {args.repeats}: plain {med['plain']:.3f} s, observer "
          f"{med['observer']:.3f} s CPU; ratio {med['observer'] / med['plain']:.2f} (last FIT_8 {fit8:.2f})")


if __name__ == "__main__":
    main()
