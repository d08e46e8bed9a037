"""Time and accuracy of N4SID implementations on the same data.

Run: ``python benchmarks/bench_n4sid.py [--repeats 15]``. BLAS is pinned to one thread
(set before numpy is imported) so the timings compare algorithms, not thread pools.

For each case every implementation identifies a model of the true order from the same
record; the table gives the median wall time per identification and the relative H2
error ``||G_est - G_true||_H2 / ||G_true||_H2`` (the "equal accuracy" check). Ratios
are measured in the same run. A package that is missing or whose API fails is
reported and skipped.
"""


import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import contextlib  # noqa: E402
import io  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import control  # noqa: E402
import numpy as np  # noqa: E402


from _slicot import h2_distance, slicot_n4sid  # noqa: E402

import sysid_deep as sd  # noqa: E402
from sysid_deep.baselines.n4sid import N4SID  # noqa: E402


def make_case(n, ny, nu, N, noise, seed, dense_c=False):
    state = np.random.get_state()
    np.random.seed(seed)
    G = control.drss(n, ny, nu)
    np.random.set_state(state)
    rng = np.random.default_rng(seed)
    if dense_c:
        # PCA-like outputs: every channel a different mix of the states (drss zeroes
        # random entries of C, which can leave whole output channels identically zero)
        G = control.ss(G.A, G.B, rng.standard_normal((ny, n)), np.zeros((ny, nu)), dt=True)
    u = rng.standard_normal((N, nu))
    y = control.forced_response(G, U=u.T).outputs.reshape(ny, N).T
    y = y + noise * y.std(axis=0) * rng.standard_normal(y.shape)
    return G, u, y


def run_ours(u, y, n, s, factorization):
    m = N4SID(order=n, block_rows=s, pca_components=None, factorization=factorization)
    m.fit(sd.IdData(y, u))
    return m.A_, m.B_, m.C_, m.D_


_NO_KALMAN = set()


def run_ctrlsys(u, y, n, s, alg):
    key = (u.shape, y.shape)
    if key not in _NO_KALMAN:
        try:
            r = slicot_n4sid(u, y, s, n, meth="M", alg=alg, kalman=True)
            return r["A"], r["B"], r["C"], r["D"]
        except RuntimeError as exc:
            # IB01BD's covariance/Kalman step can fail where A, B, C, D do not;
            # time the system matrices alone then (ours still computes K).
            print(f"  note: ctrlsys with JOBCK='K' failed ({exc}); timing JOBCK='N' (no Kalman gain)")
            _NO_KALMAN.add(key)
    r = slicot_n4sid(u, y, s, n, meth="M", alg=alg, kalman=False)
    return r["A"], r["B"], r["C"], r["D"]


def run_sippy(u, y, n, s):
    from sippy_unipi import system_identification

    # SIPPY prints progress; keep the table readable.
    with contextlib.redirect_stdout(io.StringIO()):
        m = system_identification(
            y.T, u.T, "N4SID", SS_fixed_order=n, SS_f=s, SS_D_required=True
        )
    return m.A, m.B, m.C, m.D


def run_nfoursid(u, y, n, s):
    import pandas as pd
    from nfoursid.nfoursid import NFourSID

    ycols = [f"y{i}" for i in range(y.shape[1])]
    ucols = [f"u{i}" for i in range(u.shape[1])]
    df = pd.DataFrame(np.hstack([y, u]), columns=ycols + ucols)
    ident = NFourSID(df, output_columns=ycols, input_columns=ucols, num_block_rows=s)
    ident.subspace_identification()
    ss, _ = ident.system_identification(rank=n)
    return ss.a, ss.b, ss.c, ss.d


def timed(fn, repeats):
    out = fn()  # warm-up (imports, caches)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def bench_case(title, G, u, y, n, s, repeats, slow_repeats):
    N, ny = y.shape
    nu = u.shape[1]
    print(f"\n### {title}: order {n}, {nu} in, {ny} out, N={N}, block rows {s}")
    print(f"{'implementation':<34}{'time (ms)':>12}{'rel. H2 error':>16}")
    g_norm = h2_distance(G, 0 * G)
    impls = [
        ("sysid_deep N4SID (auto: Cholesky)", lambda: run_ours(u, y, n, s, "auto"), repeats),
        ("sysid_deep N4SID (qr)", lambda: run_ours(u, y, n, s, "qr"), repeats),
        ("ctrlsys IB01AD/BD ALG='C'", lambda: run_ctrlsys(u, y, n, s, "C"), repeats),
        ("ctrlsys IB01AD/BD ALG='Q'", lambda: run_ctrlsys(u, y, n, s, "Q"), repeats),
        ("SIPPY (sippy-unipi) N4SID", lambda: run_sippy(u, y, n, s), slow_repeats),
        ("nfoursid", lambda: run_nfoursid(u, y, n, s), slow_repeats),
    ]
    results = {}
    for name, fn, rep in impls:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t, (A, B, C, D) = timed(fn, rep)
            Gest = control.ss(A, B, C, D, dt=True)
            err = h2_distance(Gest, G) / g_norm
        except Exception as exc:  # report and carry on: a baseline may be absent or break
            print(f"{name:<34}{'n/a':>12}{'':>16}  ({type(exc).__name__}: {str(exc)[:80]})")
            continue
        results[name] = t
        print(f"{name:<34}{1e3 * t:12.3f}{err:16.3e}")
    ours = results.get("sysid_deep N4SID (auto: Cholesky)")
    if ours:
        for name, t in results.items():
            if not name.startswith("sysid_deep"):
                print(f"  ratio {name} / ours (auto): {t / ours:7.2f}x")
        qr = results.get("sysid_deep N4SID (qr)")
        q = results.get("ctrlsys IB01AD/BD ALG='Q'")
        if qr and q:
            print(f"  ratio ctrlsys ALG='Q' / ours (qr): {q / qr:7.2f}x  (same factorisation)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--slow-repeats", type=int, default=3)
    args = ap.parse_args(argv)
    print(_machine.machine())
    print(f"median of {args.repeats} runs ({args.slow_repeats} for SIPPY, nfoursid)")
    G, u, y = make_case(4, 2, 2, 2000, 0.01, seed=1)
    bench_case("drss, 1% output noise", G, u, y, 4, 10, args.repeats, args.slow_repeats)
    G, u, y = make_case(4, 50, 1, 2000, 0.01, seed=2, dense_c=True)
    bench_case("50 outputs (PCA-like), 1% output noise", G, u, y, 4, 5, args.repeats, args.slow_repeats)
    # the size of the paper's pendulum with this package's default 10 PCA components
    G, u, y = make_case(4, 10, 1, 400, 0.01, seed=3, dense_c=True)
    bench_case("pendulum-sized: 10 outputs, N=400, 1% output noise", G, u, y, 4, 5,
               args.repeats, args.slow_repeats)


if __name__ == "__main__":
    main()
