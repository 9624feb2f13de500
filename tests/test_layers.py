"""The package's layers: a module never imports from a layer above its own.

    base (errors, interrupts, clock, _backend, _jit_cache, _version) < model < discretisation < analysis < solvers < output
    < studies < the command line (cli, entry) and the package's front door (fem_couette/__init__.py)

Every import statement of every module is read from its source (ast), those inside functions included, so a
cycle cannot hide in a function body. Imports inside functions are allowed only for the heavy optional
packages (matplotlib, gmsh), and in the top layer: the command line imports the solvers only after it has
parsed its arguments and installed its signal handlers (a refused --out or `show` costs no DOLFINx import;
fem_couette.interrupts says why signals come first), and the front door's attributes are lazy.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "fem_couette"
LAYERS = ["base", "model", "discretisation", "analysis", "solvers", "output", "studies", "top"]
BASE = {"errors", "interrupts", "clock", "_backend", "_jit_cache", "_version"}
TOP = {"cli", "entry", "__main__", "__init__"}
LAZY = {"matplotlib", "gmsh"}  # heavy and optional: imported where they are used


def layer(module: str) -> str:
    """The layer of a dotted module name inside fem_couette ("fem_couette.model.scene" -> "model")."""
    parts = module.split(".")[1:]
    if not parts or parts[0] in TOP:
        return "top"
    if parts[0] in BASE:
        return "base"
    assert parts[0] in LAYERS, module
    return parts[0]


def modules() -> dict[str, Path]:
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        found[".".join(rel.parts)] = path
    return found


def imports(path: Path, module: str):
    """(imported module, line, inside a function) for every import of the file; relative ones resolved."""
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    functions = [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)]
    inside = {id(node) for f in functions for node in ast.walk(f) if node is not f}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno, id(node) in inside
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            if target == "fem_couette" or (node.level and not node.module):
                for alias in node.names:  # from fem_couette import x: x may be a module
                    yield f"{target}.{alias.name}", node.lineno, id(node) in inside
            else:
                yield target, node.lineno, id(node) in inside


MODULES = modules()


def _owning(target: str) -> str:
    """The module a `from X import y` reaches: X, or X.y where X.y is a module."""
    return target if target in MODULES or target.rsplit(".", 1)[0] not in MODULES else target.rsplit(".", 1)[0]


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_imports_a_layer_above_its_own(module):
    own = LAYERS.index(layer(module))
    above = []
    for target, line, _ in imports(MODULES[module], module):
        if target.split(".")[0] != "fem_couette":
            continue
        if LAYERS.index(layer(target)) > own:
            above.append(f"line {line}: {target} ({layer(target)})")
    assert not above, f"{module} ({layer(module)}) imports from above: {above}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if layer(m) != "top"))
def test_imports_at_module_level(module):
    """Imports inside functions only for the heavy optional packages (and in the top layer)."""
    late = [f"line {line}: {target}" for target, line, inside in imports(MODULES[module], module)
            if inside and target.split(".")[0] not in LAZY]
    assert not late, f"{module} imports inside functions: {late}"


def test_layers_cover_every_module():
    assert {layer(m) for m in MODULES} <= set(LAYERS)
    assert layer("fem_couette.model.scene") == "model" and layer("fem_couette.cli") == "top"
