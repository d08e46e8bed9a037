"""The documentation builds with Sphinx, warnings as errors, as CI builds it.

The build covers every docstring of the API reference (autodoc, numpydoc), the
pages in docs/ (reStructuredText and the Markdown pages through myst-parser) and the
example code the tutorial includes, so a malformed docstring or a broken link fails here.
"""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

for _module in ("sphinx", "numpydoc", "myst_parser"):
    pytest.importorskip(_module, reason=f"{_module} is needed to build the docs (pip install -e '.[docs]')")


def test_docs_build_without_warnings(tmp_path):
    out = tmp_path / "html"
    env = dict(os.environ, MPLBACKEND="Agg", OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q",
         "-d", str(tmp_path / "doctrees"), os.path.join(ROOT, "docs"), str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, f"sphinx-build -W failed:\n{proc.stderr[-6000:]}"
    for page in ("index", "getting_started", "tutorial", "method", "conventions", "recording",
                 "examples", "results", "api"):
        assert (out / f"{page}.html").is_file(), f"{page}.html missing"
    api = (out / "api.html").read_text(encoding="utf-8")
    for name in ("sysid_deep.identify", "sysid_deep.DeepDynamicalModel", "sysid_deep.sources.from_video",
                 "sysid_deep.baselines.n4sid.N4SID", "sysid_deep.plot", "sysid_deep.experiments"):
        assert name in api, f"{name} is not in the API reference"
    # the tutorial shows the example script's code
    tutorial = (out / "tutorial.html").read_text(encoding="utf-8")
    assert "pendulum" in tutorial and "linearize" in tutorial
    # every Markdown page of docs/ is in the built site
    for md in sorted(f for f in os.listdir(os.path.join(ROOT, "docs")) if f.endswith(".md")):
        assert (out / (md[:-3] + ".html")).is_file(), f"{md} was not built"
