"""The package's import layers: agents <- tasks <- policy <- eval <- cli, every import at module top unless a
comment says why, and no import cycle between the package's modules (function-level imports included)."""

import ast
import importlib
import importlib.util
import pkgutil
from dataclasses import dataclass
from pathlib import Path

import tomllib

LAYERS = ("agents", "tasks", "policy", "eval", "cli")
"""low to high: a module of a layer imports nothing of a higher one, directly or through any other module"""


@dataclass(frozen=True)
class Import:
    module: str
    line: str
    nested: bool
    """inside a function or method"""


def _modules() -> dict[str, str]:
    """Every module of the package (the root's ``__init__`` aside: every import runs it first) by name, with its
    file: the modules of each package ``pyproject.toml`` lists (the top-level folders are mapped to
    subpackages)."""
    packages = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"
    ]
    out = {}
    for package in packages:
        path = importlib.import_module(package).__path__
        names = [package] * (package != "manilong_ms") + [f"{package}.{m.name}" for m in pkgutil.iter_modules(path)]
        for name in names:
            origin = importlib.util.find_spec(name).origin
            if origin and origin.endswith(".py"):
                out[name] = origin
    return out


MODULES = _modules()


def _imports(path: str) -> list[Import]:
    """The package modules ``path`` imports (``from a import b`` counts ``a.b`` where that is a module)."""
    source = open(path).read()
    lines = source.splitlines()
    tree = ast.parse(source)
    nested = {
        id(n) for f in ast.walk(tree) if isinstance(f, ast.FunctionDef | ast.AsyncFunctionDef) for n in ast.walk(f)
    }
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            out.append(Import(name, lines[node.lineno - 1], id(node) in nested))
    return out


IMPORTS = {name: _imports(path) for name, path in MODULES.items()}
GRAPH = {
    name: {i.module for i in imports if i.module in MODULES and i.module != name} for name, imports in IMPORTS.items()
}


def _reach(start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for other in GRAPH[todo.pop()]:
            if other not in seen:
                seen.add(other)
                todo.append(other)
    return seen


REACH = {name: _reach(name) for name in MODULES}


def _layer(module: str) -> str | None:
    part = module.split(".")[1]
    return part if part in LAYERS else None


def test_the_import_graph_covers_the_package():
    assert {
        "manilong_ms.cli",
        "manilong_ms.eval.rollout",
        "manilong_ms.tasks.execution",
        "manilong_ms.agents.planner",
    } <= set(MODULES)
    assert "manilong_ms.eval.protocol" in GRAPH["manilong_ms.eval.rollout"]
    assert "manilong_ms.tasks.execution" in REACH["manilong_ms.cli"]


def test_no_import_cycle_between_the_package_modules():
    cycles = sorted({" <-> ".join(sorted((a, b))) for a in MODULES for b in REACH[a] if a != b and a in REACH[b]})
    assert not cycles, f"modules that import each other (directly or through others): {cycles}"


def test_each_layer_imports_only_the_layers_below_it():
    upward = [
        f"{module} ({_layer(module)}) reaches {other} ({_layer(other)})"
        for module in MODULES
        if _layer(module)
        for other in REACH[module]
        if _layer(other) and LAYERS.index(_layer(other)) > LAYERS.index(_layer(module))
    ]
    assert not upward, upward


def test_an_import_inside_a_function_says_why():
    """Imports are at module top; a lazy one (a heavy optional dependency) carries a comment naming its reason."""
    silent = [
        f"{m}: {i.line.strip()}" for m, imports in IMPORTS.items() for i in imports if i.nested and "#" not in i.line
    ]
    assert not silent, silent


def test_the_policy_and_training_packages_do_not_import_each_other():
    """A policy is deployable with the networks' code and checkpoints alone: every module the policies import,
    followed through the package, is outside ``manilong_ms.train``; training needs no policy either."""
    policy = {m for m in MODULES if m.startswith("manilong_ms.policy")}
    reached = set().union(*(REACH[m] for m in policy))
    assert {"manilong_ms.policy.manilong", "manilong_ms.checkpoint", "manilong_ms.frames"} <= reached | policy
    assert not [m for m in reached if m.startswith("manilong_ms.train")]
    training = [m for m in MODULES if m.startswith("manilong_ms.train")]
    assert not [m for t in training for m in REACH[t] if m.startswith("manilong_ms.policy")]
