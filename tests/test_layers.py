"""The import contract of the layered layout (docs/architecture.md).

Every module of ``codegen``, ``sim_harness`` and ``tvcfdi`` belongs to one layer; an
import (module level or inside a function, read with :mod:`ast`, plus
``importlib.import_module("...")`` with a literal name) may only point to
its own layer or to one the layer is allowed to use:

    codegen.config  <  codegen.fdi  <  codegen.discrete  <  codegen.c  <  codegen.apps
    codegen.identify: codegen.config only
    sim_harness.sim (the bench twin): nothing of codegen
    sim_harness.verify: the generator layers and the twin
    composition (the CLIs, generate-firmware, tvcfdi.campaign): everything

Project modules are imported at module level only (a function-level import
of the project hides a cycle; :data:`LAZY` lists the exceptions, each for a
heavy third-party import), and the module graph has no cycle.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("codegen", "sim_harness", "tvcfdi")
#: the packages each top-level package may import (the package-level rule)
PACKAGE_ALLOWED = {"codegen": {"codegen"}, "sim_harness": {"codegen", "sim_harness"},
                   "tvcfdi": {"codegen", "sim_harness", "tvcfdi"}}
#: project modules that may be imported inside a function, and why
LAZY = {"tvcfdi.plots": "imports matplotlib"}
GENERATOR = {"config", "fdi", "discrete", "c", "apps", "identify"}
ALLOWED = {
    "config": {"config"},
    "fdi": {"config", "fdi"},
    "identify": {"config", "identify"},
    "discrete": {"config", "fdi", "discrete"},
    "c": {"config", "fdi", "discrete", "c"},
    "apps": {"config", "fdi", "discrete", "c", "apps"},
    "codegen": {"fdi"},                       # the package's public API: FDIModel, synthesize, ...
    "sim": {"sim"},
    "verify": GENERATOR | {"sim", "verify"},
    "composition": GENERATOR | {"codegen", "sim", "verify", "composition"},
}


def layer(module):
    """The layer of a dotted module name of the project."""
    parts = module.split(".")
    if parts[0] == "tvcfdi":
        return "composition"
    if parts[0] == "codegen":
        if len(parts) == 1:
            return "codegen"
        if module == "codegen.config":
            return "config"
        if parts[1] in GENERATOR:
            return parts[1]
    else:
        if len(parts) == 1:
            return "sim"                      # ``import sim_harness``: the twin's public API
        if parts[1] in ("sim", "verify"):
            return parts[1]
    raise LookupError(f"{module}: in no layer; place it in a layer folder (docs/architecture.md)")


def project_modules(root=ROOT):
    """``{dotted name: path}`` of every module of the two packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _target(name, modules):
    """The project module an imported dotted name denotes (its longest module prefix)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in modules:
            return ".".join(parts[:k])
    return None


def imports(module, path, modules):
    """``[(target module, line, at module level)]`` of one module's project imports."""
    tree = ast.parse(path.read_text(), str(path))
    top = {id(n) for n in tree.body}
    is_pkg = path.name == "__init__.py"
    package = module if is_pkg else module.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")
                up = up[:len(up) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
            # ``from pkg import submodule`` names the submodule
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr == "import_module" and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            names = [node.args[0].value]
        for name in names:
            target = _target(name, modules)
            if target is not None and target != module:
                out.append((target, node.lineno, id(node) in top or isinstance(node, ast.Call)))
    return out


def violations(graph):
    """Messages for every import that leaves the allowed layers, every
    project import inside a function, and every cycle of ``graph``
    (``{module: [(target, line, at module level)]}``)."""
    bad = []
    for mod, edges in sorted(graph.items()):
        for target, line, toplevel in edges:
            src, dst = layer(mod), layer(target)
            if dst not in ALLOWED[src]:
                bad.append(f"{mod}:{line} imports {target}: layer {src} may not use layer {dst}")
            if not toplevel and target not in LAZY:
                bad.append(f"{mod}:{line} imports {target} inside a function")
    # cycles: depth-first search with colours
    colour, stack = {}, []

    def visit(m):
        colour[m] = "grey"
        stack.append(m)
        for t, _, _ in graph.get(m, ()):
            if colour.get(t) == "grey":
                bad.append("cycle: " + " -> ".join(stack[stack.index(t):] + [t]))
            elif t not in colour:
                visit(t)
        stack.pop()
        colour[m] = "black"

    for m in sorted(graph):
        if m not in colour:
            visit(m)
    return bad


def project_graph():
    modules = project_modules()
    return {m: imports(m, p, modules) for m, p in modules.items()}


def test_every_module_is_in_a_layer():
    unplaced = []
    for m in project_modules():
        try:
            layer(m)
        except LookupError as exc:
            unplaced.append(str(exc))
    assert not unplaced


def test_imports_point_down_the_layers_without_cycles():
    assert violations(project_graph()) == []


def test_the_twin_never_imports_the_generator():
    graph = project_graph()
    twin = [m for m in graph if layer(m) == "sim"]
    assert twin and all(t.startswith("sim_harness") for m in twin for t, _, _ in graph[m])


def package_violations(graph):
    """Messages for every import from one top-level package into one it may not use."""
    return [f"{m}:{line} imports {t}: package {m.split('.')[0]} may not use package {t.split('.')[0]}"
            for m, edges in sorted(graph.items()) for t, line, _ in edges
            if t.split(".")[0] not in PACKAGE_ALLOWED[m.split(".")[0]]]


def test_package_arrows_point_down():
    assert package_violations(project_graph()) == []


def test_only_the_composition_uses_all_three_packages():
    graph = project_graph()
    users = {m.split(".")[0]: set() for m in graph}
    for m, edges in graph.items():
        users[m.split(".")[0]] |= {t.split(".")[0] for t, _, _ in edges}
    assert users["tvcfdi"] == set(PACKAGES)
    assert users["codegen"] <= {"codegen"} and users["sim_harness"] <= {"codegen", "sim_harness"}


def test_the_package_checker_catches_an_upward_arrow():
    assert package_violations({"codegen.c.build": [("sim_harness.verify.device", 7, True)]})
    assert package_violations({"sim_harness.verify.device": [("tvcfdi.pipeline", 3, True)]})


@pytest.mark.parametrize("graph, expected", [
    ({"codegen.fdi.model": [("codegen.c.float32", 3, True)], "codegen.c.float32": []},
     "layer fdi may not use layer c"),
    ({"sim_harness.sim.plant": [("codegen.config", 5, True)], "codegen.config": []},
     "layer sim may not use layer config"),
    ({"codegen.c.update": [("codegen.c.float32", 1, True)], "codegen.c.float32": [("codegen.c.update", 2, True)]},
     "cycle: codegen.c.float32 -> codegen.c.update -> codegen.c.float32"),
    ({"codegen.c.update": [("codegen.c.common", 9, False)], "codegen.c.common": []},
     "inside a function"),
])
def test_the_checker_catches_each_kind_of_violation(graph, expected):
    assert any(expected in v for v in violations(graph))


def test_a_module_outside_every_layer_is_named():
    with pytest.raises(LookupError, match="codegen.stray"):
        layer("codegen.stray")
