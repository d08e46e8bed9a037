"""PixelPCA's subspace iteration against the exact SVD, on clean and noisy pendulum frames.

For each record (``--frames`` pendulum frames of 51 x 51, clean and with Gaussian pixel
noise of std ``--noise``, not clipped) this prints the passes the subspace solver ran,
whether it warned, its CPU time against the exact SVD's (``svd_solver="full"``, same
process, interleaved), and its agreement with the exact PCA: the largest
``1 - |cos|`` between matching components, the largest error of the explained-variance
ratios relative to the first one, and the sine of the largest angle between the two
50-dimensional subspaces.
"""


import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from sysid_deep.experiments import pendulum  # noqa: E402
from sysid_deep.preprocessing import PixelPCA  # noqa: E402

from _machine import machine  # noqa: E402


def compare(Y, k):
    """Passes, warnings, CPU seconds (subspace, full) and the agreement of the two PCAs."""
    times = {"subspace": [], "full": []}
    for _ in range(2):  # interleaved
        for solver in times:
            c = time.process_time()
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                pca = PixelPCA(k, solver).fit(Y)
            times[solver].append(time.process_time() - c)
            if solver == "subspace":
                sub, warned = pca, len(caught)
            else:
                full = pca
    cos = np.abs(np.sum(sub.components_ * full.components_, axis=1))
    evr = np.max(np.abs(sub.explained_variance_ratio_ - full.explained_variance_ratio_))
    evr /= full.explained_variance_ratio_[0]
    # largest principal angle between the two subspaces
    angle = np.linalg.norm(full.components_.T - sub.components_.T @ (sub.components_ @ full.components_.T), 2)
    return sub.n_passes_, warned, min(times["subspace"]), min(times["full"]), np.max(1 - cos), evr, angle


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=900)
    ap.add_argument("--noise", type=float, default=0.2)
    ap.add_argument("--components", type=int, default=50)
    args = ap.parse_args(argv)
    print(machine())
    Y = pendulum(args.frames, seed=0).Y
    noisy = Y + args.noise * np.random.default_rng(1).standard_normal(Y.shape)
    print(f"\n{args.frames} pendulum frames of 51 x 51, {args.components} components")
    print("| record | passes | warned | CPU s subspace / full | max 1-|cos| | max |d evr| / evr_1 | sin(subspace angle) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, data in (("clean", Y), (f"noise std {args.noise:g}", noisy)):
        passes, warned, ts, tf, cos, evr, angle = compare(data, args.components)
        print(f"| {name} | {passes} | {warned} | {ts:.2f} / {tf:.2f} | {cos:.1e} | {evr:.1e} | {angle:.1e} |")


if __name__ == "__main__":
    main()
