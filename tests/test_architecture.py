"""The package's layers, checked on its source (docs/ARCHITECTURE.md).

Every ``import`` in ``src/trackdeg`` — at module level or inside a function — is an edge of the
import graph. The checks: no edge goes upward in the layer order; no circle among the modules'
top-level imports; :mod:`trackdeg.core` imports nothing outside numpy, scipy, the standard
library and the base modules; no private name is imported from another module; no module is
longer than :data:`MAX_LINES`.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "trackdeg"

#: Lines a module may have (the issue's "~600").
MAX_LINES = 600

#: The layer of each subpackage or base module: an import may only go to the same or a lower layer.
LAYERS: dict[str, int] = {
    "trackdeg.errors": 0,
    "trackdeg.units": 0,
    "trackdeg._deprecated": 0,
    "trackdeg._lazy": 0,
    "trackdeg._iterables": 0,
    "trackdeg.core": 1,
    "trackdeg.network": 2,
    "trackdeg.io": 3,
    "trackdeg.store": 4,
    "trackdeg.testing": 5,
    "trackdeg.pipeline": 5,
    "trackdeg.orchestration": 6,
    "trackdeg.studies": 6,
    "trackdeg.cli": 7,
    "trackdeg": 8,  # the package's front door re-exports the core
}

#: Edges allowed across the layer order, each with its reason.
ALLOWED_UPWARD: dict[tuple[str, str], str] = {}

#: What the physics core may import besides itself and the base modules.
CORE_THIRD_PARTY = {"numpy", "scipy"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py")) if "migrations" not in p.parts}


def _resolve(module: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    is_package = _modules()[module].name == "__init__.py"
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def _imports(module: str, path: Path, *, top_level_only: bool = False) -> list[tuple[str, list[str], int]]:
    """(imported module, names imported from it, line) of every import in the file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    found = []
    for node in nodes:
        if isinstance(node, ast.Import):
            found += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(module, node)
            # `from trackdeg.core import params` imports the module trackdeg.core.params (an edge to
            # it, not to the package); `from trackdeg.core import solve` is an edge to the package
            submodules = [a.name for a in node.names if f"{target}.{a.name}" in _modules()]
            names = [a.name for a in node.names if a.name not in submodules]
            if names or not submodules:
                found.append((target, names, node.lineno))
            found += [(f"{target}.{name}", [], node.lineno) for name in submodules]
    return found


def _layer(module: str) -> tuple[str, int]:
    for name in sorted(LAYERS, key=len, reverse=True):
        if module == name or module.startswith(name + "."):
            return name, LAYERS[name]
    raise AssertionError(f"{module} is in no layer of LAYERS: add it (docs/ARCHITECTURE.md)")


def test_every_module_is_in_a_layer() -> None:
    for module in _modules():
        _layer(module)


def test_no_import_goes_upward() -> None:
    upward = []
    for module, path in _modules().items():
        group, level = _layer(module)
        for target, _, line in _imports(module, path):
            if not (target == "trackdeg" or target.startswith("trackdeg.")):
                continue
            target_group, target_level = _layer(target)
            if target_level > level and (group, target_group) not in ALLOWED_UPWARD:
                upward.append(f"{path.relative_to(SRC)}:{line}: {module} (layer {level}) imports "
                              f"{target} (layer {target_level})")
    assert upward == []


def test_no_import_circle() -> None:
    graph: dict[str, set[str]] = {}
    modules = _modules()
    for module, path in modules.items():
        graph[module] = {t for t, _, _ in _imports(module, path, top_level_only=True) if t in modules and t != module}
    # Tarjan's strongly connected components
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in graph:
        if v not in index:
            visit(v)
    assert circles == []


@pytest.mark.parametrize("layer", ["trackdeg.core", "trackdeg.network"])
def test_core_and_network_import_only_numpy_scipy_and_the_standard_library(layer: str) -> None:
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    foreign = []
    for module, path in _modules().items():
        if _layer(module)[0] != layer:
            continue
        for target, _, line in _imports(module, path):
            top = target.split(".")[0]
            if top == "trackdeg":
                if _layer(target)[1] > LAYERS[layer]:
                    foreign.append(f"{module}:{line} {target}")
            elif top not in stdlib and top not in CORE_THIRD_PARTY:
                foreign.append(f"{module}:{line} {target}")
    assert foreign == []


def test_core_runs_without_the_service_stack() -> None:
    """Importing the core (in a fresh interpreter) loads no third-party package but numpy and scipy."""
    import subprocess

    code = ("import sys, trackdeg.core.params, trackdeg.core.quadrature\n"
            "import trackdeg.core\n"
            "tops = {m.split('.')[0] for m in sys.modules}\n"
            "print(sorted(t for t in tops if t not in sys.stdlib_module_names and not t.startswith('_')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = set(ast.literal_eval(out.strip()))
    assert loaded <= {"trackdeg", "numpy", "scipy"}


def test_no_private_name_is_imported_from_another_module() -> None:
    private = []
    for module, path in _modules().items():
        for target, names, line in _imports(module, path):
            if not target.startswith("trackdeg"):
                continue
            if target == "trackdeg" and names == ["_deprecated"]:
                continue  # the package installs its own alias finder
            if target == "trackdeg._lazy":
                continue  # a module of the package's own machinery (lazy exports), public inside
            bad = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if bad and target != module:
                private.append(f"{path.relative_to(SRC)}:{line}: {target} -> {bad}")
    assert private == []


def test_only_the_command_line_imports_the_test_generators() -> None:
    users = []
    for module, path in _modules().items():
        if _layer(module)[0] in ("trackdeg.testing", "trackdeg.cli"):
            continue
        users += [f"{module}:{line} {target}" for target, _, line in _imports(module, path)
                  if target == "trackdeg.testing" or target.startswith("trackdeg.testing.")]
    assert users == []


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_size(path: Path) -> None:
    n_lines = len(path.read_text().splitlines())
    assert n_lines <= MAX_LINES, f"{path.relative_to(SRC)} has {n_lines} lines"
