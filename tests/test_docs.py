"""The documentation builds with Sphinx, warnings as errors, as CI builds it.

The build covers every docstring of the API reference (autodoc, numpydoc with the
validation checks of docs/conf.py), the pages in docs/ (reStructuredText and the
Markdown pages through myst-parser) and the example code the tutorial includes, so a
malformed docstring or a broken link fails here. The fast tests below keep the API
reference complete (every public name reaches it, so validation sees it), run the same
numpydoc checks on public names the pages do not show (module-level functions outside
``__all__``), and ask for a Raises section wherever a public function raises.
"""

import ast
import functools
import importlib
import inspect
import os
import re
import runpy
import subprocess
import sys
import textwrap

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
                 "sysid_deep.N4SID", "sysid_deep.baselines.n4sid", "sysid_deep.plot", "sysid_deep.experiments"):
        assert name in api, f"{name} is not in the API reference"
    # the tutorial shows the example script's code
    tutorial = (out / "tutorial.html").read_text(encoding="utf-8")
    assert "pendulum" in tutorial and "linearize" in tutorial
    # every name of every public module's __all__ is documented, on its module's page
    # or where that page links it (docs/_templates/autosummary/module.rst)
    html = "".join(p.read_text(encoding="utf-8") for p in (out / "api" / "generated").glob("*.html"))
    homes = CONF["autosummary_context"]["homes"]
    undocumented = [
        f"{m}.{n}" for m in MODULES for n in getattr(importlib.import_module(m), "__all__", ())
        if f'id="{homes.get(m, {}).get(n, f"{m}.{n}")}"' not in html
    ]
    assert not undocumented, f"not in the API reference: {undocumented}"
    # every Markdown page of docs/ is in the built site
    for md in sorted(f for f in os.listdir(os.path.join(ROOT, "docs")) if f.endswith(".md")):
        assert (out / (md[:-3] + ".html")).is_file(), f"{md} was not built"


# -- the API reference reaches every public name ------------------------------------

CONF = runpy.run_path(os.path.join(ROOT, "docs", "conf.py"))
MODULES = CONF["public_modules"]()


def _api_entries():
    """The names listed in docs/api.rst's autosummary tables (relative to ``sysid_deep``)."""
    with open(os.path.join(ROOT, "docs", "api.rst"), encoding="utf-8") as f:
        text = f.read()
    entries = set()
    for block in re.findall(r"^\.\. autosummary::\n((?:   .*\n|\n)+)", text, flags=re.M):
        entries.update(line.strip() for line in block.splitlines()
                       if line.strip() and not line.strip().startswith(":"))
    return entries


def test_api_reference_lists_every_public_name():
    entries = _api_entries()
    import sysid_deep

    missing = [n for n in sysid_deep.__all__ if n not in entries]
    assert not missing, f"names of sysid_deep.__all__ missing from docs/api.rst: {missing}"
    # a module's page lists its __all__ (docs/_templates/autosummary/module.rst)
    modules = [m.removeprefix("sysid_deep.") for m in MODULES[1:]]
    missing = [m for m in modules if m not in entries]
    assert not missing, f"public modules missing from docs/api.rst: {missing}"


def _public_objects():
    """``{qualified name: object}``: every public function and class of every public module
    (its ``__all__`` and the functions and classes it defines outside it), with their
    public methods and properties defined in the package."""
    found = {}
    for name in MODULES:
        mod = importlib.import_module(name)
        names = list(getattr(mod, "__all__", ()))
        names += [n for n, v in vars(mod).items() if not n.startswith("_") and n not in names
                  and (inspect.isfunction(v) or inspect.isclass(v)) and v.__module__ == name]
        for n in names:
            obj = getattr(mod, n)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            found[f"{obj.__module__}.{obj.__qualname__}"] = obj
            if inspect.isclass(obj):
                for cls in obj.__mro__:
                    if not cls.__module__.startswith("sysid_deep"):
                        continue
                    for attr, raw in vars(cls).items():
                        if attr.startswith("_"):
                            continue
                        if isinstance(raw, (classmethod, staticmethod)):
                            raw = raw.__func__
                        if inspect.isfunction(raw) or isinstance(raw, (property, functools.cached_property)):
                            found.setdefault(f"{cls.__module__}.{cls.__qualname__}.{attr}", raw)
    return found


OBJECTS = _public_objects()


def test_the_public_names_are_found():
    # a walker that found nothing would pass the tests below vacuously
    for name in ("sysid_deep.api.identify", "sysid_deep.data.IdData.with_outputs",
                 "sysid_deep.preprocessing.PixelPCA.from_arrays", "sysid_deep.api.model_label",
                 "sysid_deep.deep.DeepDynamicalModel.n_initial_"):
        assert name in OBJECTS


def test_numpydoc_sections():
    from numpydoc.validate import get_validation_checks, validate

    checks = get_validation_checks(CONF["numpydoc_validation_checks"])
    failures = []
    for name in sorted(OBJECTS):
        errors = [f"{code}: {msg}" for code, msg in validate(name)["errors"] if code in checks]
        if errors:
            failures.append(f"{name}:\n  " + "\n  ".join(errors))
    assert not failures, f"{len(failures)} docstrings fail numpydoc's checks:\n" + "\n".join(failures)


def _raises_itself(func):
    """Whether the body of ``func`` (not its nested functions) has a ``raise X``."""
    try:
        source = inspect.getsource(func)
    except OSError:  # generated code (a dataclass's __init__) has no source and raises nothing
        return False
    tree = ast.parse(textwrap.dedent(source)).body[0]
    todo = list(ast.iter_child_nodes(tree))
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            continue
        if isinstance(node, ast.Raise) and node.exc is not None:
            return True
        todo.extend(ast.iter_child_nodes(node))
    return False


def test_raises_section_where_the_code_raises():
    missing = []
    for name, obj in sorted(OBJECTS.items()):
        code = obj.fget if isinstance(obj, property) else getattr(obj, "func", obj)
        if inspect.isclass(obj):
            if "__init__" not in vars(obj):
                continue
            code = obj.__init__
        if _raises_itself(code) and "Raises\n------" not in inspect.getdoc(obj):
            missing.append(name)
    assert not missing, f"these raise, but their docstrings have no Raises section: {missing}"
