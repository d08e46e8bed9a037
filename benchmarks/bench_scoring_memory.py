"""Memory of scoring a long record: ``compare`` over nine horizons and ``plot.frames``.

A student's long, noisy video: ``--frames`` (default 3000) pendulum frames with
Gaussian pixel noise (standard deviation ``--noise``, default 0.05), kept as uint8 as a
video arrives. N4SID and the naive predictor are identified on it (a deep model's
scoring allocates as N4SID's does: one predicted record per horizon; its training is
the minutes this script does without). Then it prints, against the size of the record
as float64 (what the models predict in), the peak memory Python's tracemalloc sees
during

- ``compare(record, n4sid, naive, horizons=range(9))`` on the record as one, and as two
  records (``merge``);
- ``plot.frames(record, {"n4sid": n4sid}, t)`` over nine horizons, and how many bytes
  the figure keeps alive (the images' arrays and what they are views of).

Before session 11 ``compare`` held every horizon's predicted record at once, and
``plot.frames`` every horizon's while it drew (each shown frame a view of a whole
predicted record); see docs/performance.md.
"""

import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--noise", type=float, default=0.05)
    args = ap.parse_args()
    print(_machine.machine())

    import matplotlib

    matplotlib.use("Agg")
    import sysid_deep as sd
    from sysid_deep import plot, sources
    from sysid_deep.experiments import pendulum

    clean = pendulum(args.frames, seed=0)
    noisy = clean.frames + args.noise * np.random.default_rng(0).standard_normal(clean.frames.shape)
    record = sources.from_frames(np.clip(noisy * 255, 0, 255).astype(np.uint8), clean.u, Ts=clean.Ts)
    size = record.N * record.ny * 8
    models = [sd.identify(record, "n4sid"), sd.identify(record, "naive")]
    print(f"record: {record}, {size / 1e6:.0f} MB as float64; N4SID order {models[0].order_}")

    tracemalloc.start()
    for label, data in (("one record", record), ("two records", sd.merge(record[:record.N // 2],
                                                                         record[record.N // 2:]))):
        tracemalloc.reset_peak()
        t = time.process_time()
        res = sd.compare(data, *models, horizons=range(9))
        peak = tracemalloc.get_traced_memory()[1]
        print(f"compare, {label}, 2 models, p = 0..8: peak {peak / 1e6:.0f} MB = {peak / size:.1f} records, "
              f"{time.process_time() - t:.1f} s CPU; FIT_8 {res.fit['n4sid'][-1]:.2f} / {res.fit['naive'][-1]:.2f}")
    tracemalloc.reset_peak()
    fig = plot.frames(record, {"n4sid": models[0]}, record.N - 20, horizons=range(9))
    peak = tracemalloc.get_traced_memory()[1]
    arrays = [np.asarray(im.get_array()) for ax in fig.axes for im in ax.get_images()]
    kept = {id(a.base if a.base is not None else a): (a.base if a.base is not None else a).nbytes for a in arrays}
    print(f"plot.frames, 9 horizons: peak {peak / 1e6:.0f} MB = {peak / size:.1f} records; the figure keeps "
          f"{sum(kept.values()) / 1e6:.1f} MB of arrays alive")


if __name__ == "__main__":
    main()
