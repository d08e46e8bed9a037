"""The benchmarks' common ground: one BLAS thread, the repository on the path, and the machine.

Every benchmark imports this module first, before numpy, scipy or torch::

    import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

Importing it sets ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` and ``MKL_NUM_THREADS``
to 1 unless the environment already sets them (BLAS and OpenMP runtimes read them
once, when they load, so this must happen before numpy is imported; threadpoolctl
in the benchmarks is the run-time guard for libraries that ignore them), and puts
the repository root and ``benchmarks/`` first on ``sys.path``, so a script run from
anywhere times this checkout. It imports nothing heavy itself: :func:`machine`
describes what a benchmark ran on (the library's :func:`sysid_deep.machine.describe`:
CPU, its SIMD features as numpy sees them, BLAS, load; with torch and the tanh kernels)
and loads numpy when called.
"""

import os
import sys
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = Path(__file__).resolve().parent
for _path in (HERE, HERE.parent):
    if str(_path) not in sys.path[:2]:
        sys.path.insert(0, str(_path))
del _var, _path


def tanh_kernels(shape=(25, 1600), rounds=15, number=20):
    """Median microseconds of each tanh kernel on a block of activations."""
    import numpy as np

    from sysid_deep.numpy_eval import compiler as _mxeval

    x = np.random.default_rng(0).standard_normal(shape) * 0.7
    out = np.empty_like(x)
    times = {name: [] for name in _mxeval._TANH_KERNELS}
    with np.errstate(all="ignore"):
        for _ in range(rounds):  # interleaved rounds
            for name, f in _mxeval._TANH_KERNELS.items():
                t = time.perf_counter()
                for _ in range(number):
                    f(x, out=out)
                times[name].append((time.perf_counter() - t) / number * 1e6)
    return {k: float(np.median(v)) for k, v in times.items()}


def machine(torch=None):
    """A few lines describing the machine, for the top of a benchmark's output.

    The library's :func:`sysid_deep.machine.describe` (CPU, SIMD features, BLAS, load),
    with the torch version and the timing of each tanh kernel of the numpy evaluator.
    """
    from sysid_deep.machine import describe
    from sysid_deep.numpy_eval import compiler as _mxeval

    m = describe()
    k = tanh_kernels()
    load = "?" if m["load"] is None else f"{m['load']:.2f}"
    return (f"{m['cores']} CPUs ({m['cpu']}), python {m['python']}, numpy {m['numpy']}, "
            f"scipy {m['scipy']}, casadi {m['casadi']}, torch {getattr(torch, '__version__', 'absent')}\n"
            f"CPU features (numpy): {' '.join(m['features'])}\n"
            f"numpy float64 tanh target: {_mxeval._numpy_tanh_target()}; tanh kernel in use: {_mxeval.tanh_kernel()} "
            f"(25 x 1600 block: " + ", ".join(f"{n} {t:.0f} us" for n, t in k.items()) + ")\n"
            f"BLAS: {'; '.join(m['blas'])}\nload average at start: {load}")
