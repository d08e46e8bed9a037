"""The benchmarks' common ground: one BLAS thread, the repository on the path, and the machine.

Every benchmark imports this module first, before numpy, scipy or torch::

    import _machine  # noqa: F401  (first: one BLAS thread, the repository importable)

Importing it sets ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` and ``MKL_NUM_THREADS``
to 1 unless the environment already sets them (BLAS and OpenMP runtimes read them
once, when they load, so this must happen before numpy is imported; threadpoolctl
in the benchmarks is the run-time guard for libraries that ignore them), and puts
the repository root and ``benchmarks/`` first on ``sys.path``, so a script run from
anywhere times this checkout. It imports nothing heavy itself: :func:`machine`
describes what a benchmark ran on (CPU, its SIMD features as numpy sees them, BLAS,
load) and loads numpy when called.
"""

import os
import platform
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


def cpu_features():
    """numpy's detected CPU features (the ones its SIMD kernels dispatch on)."""
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # pragma: no cover - numpy < 2
        from numpy.core import _multiarray_umath as umath
    feats = getattr(umath, "__cpu_features__", {})
    return [k for k, v in feats.items() if v]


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
    """A few lines describing the machine, for the top of a benchmark's output."""
    import casadi as ca
    import numpy as np
    import scipy
    from threadpoolctl import threadpool_info

    from sysid_deep.numpy_eval import compiler as _mxeval

    cpu = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    blas = "; ".join(f"{i.get('internal_api')} {i.get('version')} {i.get('architecture')} threads={i.get('num_threads')}"
                     for i in threadpool_info())
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",)
    simd = [f for f in cpu_features() if f.startswith(("AVX", "FMA", "SSE4", "X86_V", "NEON", "ASIMD", "SVE"))]
    k = tanh_kernels()
    return (f"{os.cpu_count()} CPUs ({cpu}), python {platform.python_version()}, numpy {np.__version__}, "
            f"scipy {scipy.__version__}, casadi {ca.__version__}, torch {getattr(torch, '__version__', 'absent')}\n"
            f"CPU features (numpy): {' '.join(simd)}\n"
            f"numpy float64 tanh target: {_mxeval._numpy_tanh_target()}; tanh kernel in use: {_mxeval.tanh_kernel()} "
            f"(25 x 1600 block: " + ", ".join(f"{n} {t:.0f} us" for n, t in k.items()) + ")\n"
            f"BLAS: {blas}\nload average at start: {load[0]:.2f}")
