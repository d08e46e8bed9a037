"""The machine a run was timed on, recorded beside its timing figures.

A wall time says little without the machine: its CPU, how many cores, the SIMD
features numpy's kernels dispatch on (a user's machine may lack the AVX-512 of the
development one), the BLAS and its threads, the load of other jobs. The reproduction,
the control tasks and the benchmarks all record this one description.
"""

import os
import platform

__all__ = ["describe"]

#: SIMD feature families worth naming: numpy detects dozens of features
SIMD_PREFIXES = ("AVX", "FMA", "SSE4", "X86_V", "NEON", "ASIMD", "SVE")


def simd_features():
    """The SIMD features numpy detected (the ones its kernels dispatch on).

    Returns
    -------
    list of str
        The detected features of the families in :data:`SIMD_PREFIXES`, e.g.
        ``["SSE41", "AVX2", "FMA3", "AVX512F", ...]``; empty if numpy does not say.
    """
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # pragma: no cover - numpy < 2
        from numpy.core import _multiarray_umath as umath
    return [k for k, v in getattr(umath, "__cpu_features__", {}).items() if v and k.startswith(SIMD_PREFIXES)]


def _cpu_name():
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def describe():
    """A JSON-able description of this machine and the numerical stack.

    Returns
    -------
    dict
        ``"cpu"`` (model name), ``"cores"`` (``os.cpu_count()``), ``"features"``
        (:func:`simd_features`), ``"load"`` (the 1-minute load average, or None where
        the system does not report it), ``"python"``, ``"numpy"``, ``"scipy"``,
        ``"casadi"`` (versions) and ``"blas"`` (each BLAS or OpenMP library loaded,
        with its version and thread count, as threadpoolctl sees it).

    Examples
    --------
    >>> from sysid_deep.machine import describe
    >>> sorted(describe())  # doctest: +NORMALIZE_WHITESPACE
    ['blas', 'casadi', 'cores', 'cpu', 'features', 'load', 'numpy', 'python', 'scipy']
    """
    import casadi
    import numpy
    import scipy
    from threadpoolctl import threadpool_info

    load = round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None
    blas = [f"{i.get('internal_api')} {i.get('version')} {i.get('architecture')} threads={i.get('num_threads')}"
            for i in threadpool_info()]
    return {"cpu": _cpu_name(), "cores": os.cpu_count(), "features": simd_features(), "load": load,
            "python": platform.python_version(), "numpy": numpy.__version__, "scipy": scipy.__version__,
            "casadi": casadi.__version__, "blas": blas}
