"""The Isomap pre-training's embedding on long videos: exact against landmark Isomap.

For each simulator (``--systems``) and record length (``--frames``) this prints the
wall and CPU seconds of :func:`sysid_deep.manifold.manifold_embedding` with
``method="landmark"`` (the default above ``EXACT_MAX_FRAMES``) and, up to
``--exact-max`` frames, with ``method="exact"``; the peak memory each allocates
(``tracemalloc``'s peak, which sees numpy's buffers; a second, untimed call); and how
well each embedding shows the true state (the quadratic map's R^2 of
:func:`sysid_deep.readout.feature_r2`, in sample) and how far apart the two are (the
share of the exact one's spread left after the best orthogonal map and scale). Ratios
are of this one run, the methods interleaved per record. The frames' own memory
(``8 N M`` bytes) is allocated before and not counted.

Usage::

    python benchmarks/bench_isomap.py --frames 2000 8000 --out docs/figures/bench_isomap.json
"""

import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

from sysid_deep import experiments  # noqa: E402
from sysid_deep.manifold import manifold_embedding  # noqa: E402
from sysid_deep.readout import feature_r2  # noqa: E402

from _machine import machine  # noqa: E402

SYSTEMS = {"tile": (experiments.moving_tile, lambda s: s[:, :2]),
           "pendulum": (experiments.pendulum, lambda s: np.column_stack([np.cos(s[:, 0]), np.sin(s[:, 0])]))}


def aligned_error(A, X):
    """``||c A Q - X|| / ||X||``, best orthogonal ``Q`` and scale ``c`` (both centred)."""
    A, X = A - A.mean(axis=0), X - X.mean(axis=0)
    U, s, Vt = np.linalg.svd(A.T @ X)
    return np.linalg.norm(s.sum() / np.sum(A**2) * A @ (U @ Vt) - X) / np.linalg.norm(X)


def measure(Y, method):
    """(embedding, wall s, CPU s, peak MiB) of one embedding, timed and then traced."""
    w, c = time.perf_counter(), time.process_time()
    E = manifold_embedding(Y, 2, method=method)
    wall, cpu = time.perf_counter() - w, time.process_time() - c
    tracemalloc.start()
    manifold_embedding(Y, 2, method=method)
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    return E, wall, cpu, peak


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[2000, 8000])
    ap.add_argument("--systems", nargs="+", default=["tile", "pendulum"], choices=sorted(SYSTEMS))
    ap.add_argument("--exact-max", type=int, default=2000,
                    help="run the exact method up to this many frames (50 N^2 bytes: 3.2 GB at 8000)")
    ap.add_argument("--out", default=None, help="also write every figure to this JSON file")
    args = ap.parse_args(argv)
    print(machine())
    print("\n| system | frames | method | wall s | CPU s | peak MiB | R^2 of the state | off the exact one |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    rows, records = {}, []
    for system in args.systems:
        simulate, target = SYSTEMS[system]
        for N in args.frames:
            data, state = simulate(n_frames=N, seed=0, return_state=True)
            methods = ["landmark"] + (["exact"] if N <= args.exact_max else [])
            out = {m: measure(data.Y, m) for m in methods}
            for m, (E, wall, cpu, peak) in out.items():
                rows[system, N, m] = (wall, cpu, peak)
                r2 = float(feature_r2(E, target(state)))
                off = float(aligned_error(E, out["exact"][0])) if "exact" in out and m != "exact" else None
                records.append({"system": system, "frames": N, "method": m, "wall_s": wall, "cpu_s": cpu,
                                "peak_mib": peak, "state_r2": r2, "off_exact": off})
                print(f"| {system} | {N} | {m} | {wall:.1f} | {cpu:.1f} | {peak:.0f} | {r2:.4f} | "
                      f"{'' if off is None else f'{off:.4f}'} |", flush=True)
    print("\nratios (this run):")
    for system in args.systems:
        for N in args.frames:
            if (system, N, "exact") in rows:
                e, lm = rows[system, N, "exact"], rows[system, N, "landmark"]
                print(f"  {system} {N}: exact / landmark: wall {e[0] / lm[0]:.1f}, CPU {e[1] / lm[1]:.1f}, "
                      f"peak memory {e[2] / lm[2]:.1f}")
        lo, hi = min(args.frames), max(args.frames)
        if lo != hi:
            a, b = rows[system, lo, "landmark"], rows[system, hi, "landmark"]
            print(f"  {system} landmark {hi} / {lo} frames ({hi / lo:.0f}x the frames, {(hi / lo) ** 2:.0f}x the "
                  f"pairs): wall {b[0] / a[0]:.1f}, CPU {b[1] / a[1]:.1f}, peak memory {b[2] / a[2]:.1f}")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            json.dump({"command": "python " + " ".join(sys.argv), "machine": machine(), "records": records}, f,
                      indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
