"""The package's import graph: no cycles, and no import points to a higher layer.

The layers are the table of docs/design.md ("Layers"), read here, so the design
document and the code cannot drift apart: a module may import its own layer and the
layers below; a module the table does not place fails until it is placed.

The graph is read from the source with ``ast`` (nothing is imported): every
``import sysid_deep...`` and ``from ... import ...``, absolute or relative, at module
level or inside a function, and ``importlib.import_module("sysid_deep....")`` with a
literal name. Function-level imports count: they are the same dependency, only
deferred (to start fast or to keep an optional dependency optional), and a cycle
through them is still a tangle a reader has to keep in mind. The ``"module:Class"``
strings of :data:`sysid_deep.registry.METHODS` are not edges: the registry is a
table of names that it resolves on request, the one sanctioned lookup from the
ground floor to the estimators.
"""

import ast
import os
import re

import pytest

import sysid_deep

ROOT = os.path.dirname(sysid_deep.__file__)
PKG = "sysid_deep"
DESIGN = os.path.join(os.path.dirname(ROOT), "docs", "design.md")


def _read(path):
    with open(path, encoding="utf-8") as f:
        return f.read()


def _layers():
    """``{module: layer number}`` from the layer table of docs/design.md."""
    text = _read(DESIGN)
    section = text.split("\n## Layers\n", 1)[1].split("\n## ", 1)[0]
    layers = {}
    for row in re.findall(r"^\| (\d+) [^|]*\| ([^|]*) \|", section, flags=re.M):
        for name in re.findall(r"`([a-z_.]+)`", row[1]):
            layers[name if name == PKG else f"{PKG}.{name}"] = int(row[0])
    return layers


LAYERS = _layers()


def _layer(module):
    """The layer of ``module``: its own entry, or its package's (``numpy_eval`` holds its submodules)."""
    name = module
    while name not in LAYERS and name.count(".") > 1:
        name = name.rpartition(".")[0]
    # the package's own entry stands for its __init__ only, not for unplaced modules
    return LAYERS.get(name)


#: modules every other module may import; they import nothing of the package but these
GROUND_FLOOR = {m for m, layer in LAYERS.items() if layer == 0}


def _modules():
    out = {}
    for folder, _, files in os.walk(ROOT):
        for f in files:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(folder, f), os.path.dirname(ROOT))[:-3].split(os.sep)
                is_pkg = rel[-1] == "__init__"
                name = ".".join(rel[:-1] if is_pkg else rel)
                out[name] = (os.path.join(folder, f), is_pkg)
    return out


MODULES = _modules()


def _resolve(target, names):
    """The package modules an import of ``names`` from ``target`` reaches."""
    if target not in MODULES:
        target = target.rpartition(".")[0] if target.rpartition(".")[0] in MODULES else target
    found = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
    # names that are not submodules come from the module (or package __init__) itself
    if len(found) < len(names) and target in MODULES:
        found.append(target)
    return found


def _imports(name):
    path, is_pkg = MODULES[name]
    package = name if is_pkg else name.rpartition(".")[0]
    tree = ast.parse(_read(path), path)
    deps = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name == PKG or a.name.startswith(PKG + "."):
                    deps.update(_resolve(a.name, []) or [a.name])
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target == PKG or target.startswith(PKG + "."):
                deps.update(_resolve(target, [a.name for a in node.names]))
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "import_module" and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and node.args[0].value.startswith(PKG)):
            deps.update(_resolve(node.args[0].value, []) or [node.args[0].value])
    deps.discard(name)
    return deps


GRAPH = {m: _imports(m) for m in MODULES}


def _cycle(graph):
    """One import cycle as a list of modules, or None (depth-first search)."""
    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == "open":
                return stack[stack.index(d):] + [d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        stack.pop()
        state[m] = "done"
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_the_graph_is_read():
    # a reader that found no edges would pass the cycle test vacuously
    assert "sysid_deep.registry" in GRAPH["sysid_deep.io"]
    assert "sysid_deep.io" in GRAPH["sysid_deep.base"]  # a function-level import
    assert "sysid_deep.base" in GRAPH["sysid_deep.baselines.n4sid"]  # a relative import two levels up
    assert "sysid_deep.reproduction" in GRAPH["sysid_deep.cli"]  # importlib.import_module
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycles():
    cycle = _cycle(GRAPH)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


@pytest.mark.parametrize("module", sorted(GROUND_FLOOR))
def test_ground_floor_imports_nothing_above_it(module):
    above = GRAPH[module] - GROUND_FLOOR
    assert not above, f"{module} imports {sorted(above)}"


def test_the_layer_table_is_read():
    assert GROUND_FLOOR == {"sysid_deep._version", "sysid_deep.exceptions", "sysid_deep.checks", "sysid_deep.registry",
                            "sysid_deep.paper", "sysid_deep.machine"}
    assert _layer("sysid_deep.numpy_eval.compiler") == _layer("sysid_deep.optimizers")
    assert _layer("sysid_deep.base") < _layer("sysid_deep.api") < _layer("sysid_deep.cli")
    assert _layer("sysid_deep.not_a_module") is None


def test_every_module_is_placed_in_a_layer():
    unplaced = sorted(m for m in MODULES if _layer(m) is None)
    assert not unplaced, f"add {unplaced} to the layer table of docs/design.md"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_import_points_to_a_higher_layer(module):
    layer = _layer(module)
    above = sorted(d for d in GRAPH[module] if d in MODULES and (_layer(d) or 0) > (layer or 0))
    assert not above, (f"{module} (layer {layer}) imports {above} "
                       f"(layers {[_layer(d) for d in above]}); see docs/design.md, 'Layers'")


def _private_imports(name):
    """``(target module, name)`` of every private name ``name`` imports from another package module."""
    path, is_pkg = MODULES[name]
    package = name if is_pkg else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(_read(path), path)):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package.split(".")
            target = ".".join(base[: len(base) - (node.level - 1)] + ([node.module] if node.module else []))
            out += [(target, a.name) for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__") and target != name]
    return out


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_name_crosses_a_module(module):
    """design.md's rule: a private helper another module needs becomes public in the lower module.

    A subpackage's own modules may share private names (numpy_eval's compiler and
    runtime are one unit).
    """
    found = {(t, n) for t, n in _private_imports(module)
             if t.rpartition(".")[0] != module.rpartition(".")[0] or t.count(".") < 2}
    assert not found, (f"{module} imports private names {sorted(found)}: make them public in the lower module "
                       "(docs/design.md, 'Where new code goes')")
