"""Scale of identify() in frames and pixels: setup, time per iteration, plateau, memory, FIT.

For each size (``--sizes``, default 400, 1600, 6400 and 25600 frames of 51 x 51
pixels and 1600 frames of 128 x 128) a fresh process simulates the pendulum
(``experiments.pendulum``, the arm's length and width scaled with the image), keeps
the frames as uint8 (as a video would arrive) and runs

- the setup alone, ``identify(..., max_iter=0)``: PCA, pre-training, graphs;
- the default ``identify(train, "joint", 2, validation_data=val)`` (training ends at
  the plateau; validation on 400 frames of the same size, so the per-iteration time
  is the training record's); a size written ``FRAMESxPIXELS:sub`` trains on random
  subsequences instead (``SUBSEQUENCES``: 16 windows of 100 samples, 100 iterations a
  round), to its plateau whatever ``--max-iter`` says; ``FRAMESxPIXELS:whole`` trains
  the full batch as one graph of the whole record, as before the record was evaluated
  in blocks (``objectives.BLOCKED_ABOVE`` raised past it), to compare in one run;

and prints the setup time (and the PCA's part of it), the time per iteration, the
iterations to the plateau, the peak of memory allocated during identify (Python's
tracemalloc, which sees numpy's arrays, on a second run of 20 iterations since tracing
slows numpy down; the frames as given are allocated before it starts) against the
size of the uint8 frames, the peak resident memory of the process, and FIT_1 and FIT_8 on a 400-frame test record. ``--figure PATH`` writes
the log-log figure of docs/performance.md. Long: the 25600-frame size takes minutes;
run it with ``nice`` on a shared machine.
"""


import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

SIZES = ["400x51", "1600x51", "6400x51", "6400x51:sub", "25600x51:sub", "1600x128"]
#: subsequence training where the full batch no longer pays (``FRAMESxPIXELS:sub``):
#: the settings of bench_subsequences.py, a round sees 1600 samples
SUBSEQUENCES = {"subsequence_length": 100, "n_subsequences": 16, "resample_every": 100}


def record(n_frames, size, seed):
    """A pendulum record with its frames as uint8 (converted a block at a time)."""
    import sysid_deep as sd
    from sysid_deep.experiments import pendulum

    k = size / 51.0
    d = pendulum(n_frames=n_frames, size=size, seed=seed, length=19.0 * k, width=1.4 * k)
    y8 = np.empty(d.y_stored.shape, dtype=np.uint8)
    for i in range(0, d.N, 1024):
        y8[i:i + 1024] = np.rint(d.y_stored[i:i + 1024] * 255.0)
    return sd.IdData(y8, d.u, d.Ts, name=d.name)


def one(n_frames, size, max_iter=None, seed=0, subsequences=False, whole=False):
    import sysid_deep as sd
    from sysid_deep import objectives, preprocessing

    if whole:
        objectives.BLOCKED_ABOVE = float("inf")
    from sysid_deep.experiments import TEST_SEED_OFFSET, VALIDATION_SEED_OFFSET

    train = record(n_frames, size, seed)
    val = record(400, size, seed + VALIDATION_SEED_OFFSET)
    test = record(400, size, seed + TEST_SEED_OFFSET)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out = {"frames": n_frames, "size": size, "frames_MB": train.y_stored.nbytes / 2**20, "subsequences": subsequences,
           "whole": whole}
    opts = {} if max_iter is None or subsequences else {"max_iter": max_iter}
    if subsequences:
        opts.update(SUBSEQUENCES)
    t, c = time.perf_counter(), time.process_time()
    pca = preprocessing.PixelPCA(50).fit(train)
    out["pca_s"], out["pca_cpu_s"], out["pca_solver"] = time.perf_counter() - t, time.process_time() - c, pca.solver_
    del pca
    t, c = time.perf_counter(), time.process_time()
    sd.identify(train, "joint", 2, validation_data=val, random_state=seed, verbose=0, **{**opts, "max_iter": 0})
    out["setup_s"], out["setup_cpu_s"] = time.perf_counter() - t, time.process_time() - c
    t, c = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sd.ConvergenceWarning)  # a capped run ends at max_iter
        model = sd.identify(train, "joint", 2, validation_data=val, random_state=seed, verbose=0, **opts)
    out["identify_s"], out["identify_cpu_s"] = time.perf_counter() - t, time.process_time() - c
    out["rss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    # tracemalloc slows numpy's allocations many times over: the memory is measured on
    # a second, short run (the peak is in the setup and the first evaluations)
    tracemalloc.start()
    sd.identify(train, "joint", 2, validation_data=val, random_state=seed, verbose=0, **{**opts, "max_iter": 20})
    out["peak_MB"] = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    res = model.training_result_
    out["iterations"], out["train_s"] = int(res.nit), float(res.wall_time)
    out["ms_per_it"] = 1e3 * res.wall_time / max(res.nit, 1)
    # CPU time of training: the identify call's less its setup's (robust on a shared machine)
    out["cpu_ms_per_it"] = 1e3 * (out["identify_cpu_s"] - out["setup_cpu_s"]) / max(res.nit, 1)
    out["capped"] = max_iter is not None and not subsequences
    out["message"] = res.message
    out["rss_before_MB"] = rss0
    fit = sd.compare(test, model, horizons=[1, 8]).fit
    out["FIT_1"], out["FIT_8"] = (float(v) for v in next(iter(fit.values())))
    return out


def figure(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [("setup_cpu_s", "setup (CPU s)"), ("cpu_ms_per_it", "time per iteration (CPU ms)"),
            ("peak_MB", "peak memory allocated (MB)"), ("frames_MB", "frames as uint8 (MB)")]
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    full = [r for r in rows if r["size"] == 51 and not r.get("subsequences") and not r.get("whole")]
    sub = [r for r in rows if r["size"] == 51 and r.get("subsequences")]
    colors = {}
    for key, label in keys:
        line, = ax.loglog([r["frames"] for r in full], [r[key] for r in full], "o-", label=label)
        colors[key] = line.get_color()
    if sub:
        for key, _ in keys[:3]:
            ax.loglog([r["frames"] for r in sub], [r[key] for r in sub], "s--", mfc="none", color=colors[key])
        ax.plot([], [], "ks--", mfc="none", label="with subsequences (same colours)")
    N = np.array([r["frames"] for r in full], dtype=float)
    ax.loglog(N, N / N[0] * full[0]["cpu_ms_per_it"], "k:", lw=1, label="linear in frames")
    for r in rows:
        if r["size"] != 51:
            ax.loglog([r["frames"]] * 3, [r["setup_cpu_s"], r["cpu_ms_per_it"], r["peak_MB"]], "k^", ms=7)
    ax.plot([], [], "k^", label="1600 frames of 128 x 128")
    ax.set_xlabel("training frames (51 x 51)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", nargs="*", default=SIZES, help="FRAMESxPIXELS, e.g. 1600x51")
    ap.add_argument("--max-iter", type=int,
                    help="cap the training (time per iteration and memory only; not the plateau)")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--figure", help="write the log-log figure here")
    ap.add_argument("--json", help="append the rows to this JSON-lines file")
    ap.add_argument("--table", help="print the table (and figure) of the rows in this JSON-lines file; no runs")
    args = ap.parse_args(argv)
    if args.one:
        spec, _, how = args.one.partition(":")
        n, s = (int(v) for v in spec.split("x"))
        print("ROW " + json.dumps(one(n, s, args.max_iter, subsequences=how == "sub", whole=how == "whole")),
              flush=True)
        return
    from _machine import machine

    print(machine())
    rows = [json.loads(x) for x in open(args.table)] if args.table else []
    for spec in [] if args.table else args.sizes:
        # one process per size: its peak resident memory is its own
        cap = [] if args.max_iter is None else ["--max-iter", str(args.max_iter)]
        p = subprocess.run([sys.executable, __file__, "--one", spec, *cap], capture_output=True, text=True)
        line = [x for x in p.stdout.splitlines() if x.startswith("ROW ")]
        if p.returncode or not line:
            print(f"{spec}: failed\n{p.stderr[-2000:]}")
            continue
        r = json.loads(line[0][4:])
        rows.append(r)
        if args.json:
            with open(args.json, "a") as fh:
                fh.write(json.dumps(r) + "\n")
        print(f"{spec}: {r}", flush=True)
    print("\n| frames | pixels | training | frames uint8 MB | PCA s CPU (solver) | setup s CPU "
          "| ms / iteration CPU (wall) | iterations | identify s CPU (wall) | peak allocated MB (x frames) "
          "| peak RSS MB | FIT_1 | FIT_8 |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        its = f"{r['iterations']}" + (" (capped)" if r.get("capped") else " (plateau)" if "plateau" in r["message"]
                                      else "")
        how = "subsequences" if r.get("subsequences") else "full batch" + (", one graph" if r.get("whole") else "")
        print(f"| {r['frames']} | {r['size']} x {r['size']} | {how} | {r['frames_MB']:.1f} "
              f"| {r['pca_cpu_s']:.2f} ({r['pca_solver']}) | {r['setup_cpu_s']:.2f} "
              f"| {r['cpu_ms_per_it']:.1f} ({r['ms_per_it']:.1f}) | {its} "
              f"| {r['identify_cpu_s']:.1f} ({r['identify_s']:.1f}) "
              f"| {r['peak_MB']:.0f} ({r['peak_MB'] / r['frames_MB']:.1f}x) | {r['rss_MB']:.0f} "
              f"| {r['FIT_1']:.2f} | {r['FIT_8']:.2f} |")
    if args.figure and rows:
        figure(rows, args.figure)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
