"""The one description of the machine that timing figures are recorded with."""

import json
import os
import sys

import numpy as np

from sysid_deep.machine import describe, simd_features

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_describe_names_the_machine_and_stack_as_json():
    m = describe()
    assert json.loads(json.dumps(m)) == m
    assert m["cores"] == os.cpu_count() and m["numpy"] == np.__version__
    assert m["cpu"] and isinstance(m["cpu"], str)
    assert m["load"] is None or m["load"] >= 0
    # numpy's SIMD features, not the CPU's whole flag list: what its kernels dispatch on
    try:
        from numpy._core import _multiarray_umath as umath
    except ImportError:  # numpy < 2
        from numpy.core import _multiarray_umath as umath
    detected = {k for k, v in umath.__cpu_features__.items() if v}
    assert set(m["features"]) <= detected and m["features"] == simd_features()
    assert all(f.startswith(("AVX", "FMA", "SSE4", "X86_V", "NEON", "ASIMD", "SVE")) for f in m["features"])


def test_benchmarks_print_the_librarys_description(monkeypatch):
    monkeypatch.syspath_prepend(os.path.join(ROOT, "benchmarks"))
    monkeypatch.delitem(sys.modules, "_machine", raising=False)
    import _machine

    fake = {"cpu": "Test CPU 9000", "cores": 3, "features": ["AVX2", "FMA3"], "load": 0.5, "python": "3.x",
            "numpy": "n", "scipy": "s", "casadi": "c", "blas": ["openblas 0.3 Haswell threads=1"]}
    monkeypatch.setattr("sysid_deep.machine.describe", lambda: fake)
    monkeypatch.setattr(_machine, "tanh_kernels", lambda: {"numpy": 1.0})
    text = _machine.machine()
    assert text.startswith("3 CPUs (Test CPU 9000), python 3.x, numpy n, scipy s, casadi c, torch absent\n")
    assert "CPU features (numpy): AVX2 FMA3\n" in text and "BLAS: openblas 0.3 Haswell threads=1" in text
    assert text.endswith("load average at start: 0.50")
