"""The project's import graph: packages depend one way (msgs <- sim <- scheduler <- bringup), no
module imports itself back through others, and an import inside a function is kept for what is
heavy (torch, rclpy and what pulls them in), so that light commands stay light."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "ros_ws" / "src"
LAYERS = ("wpmec_msgs_py", "wpmec_sim", "wpmec_scheduler", "wpmec_bringup")

#: (importing module, imported module) inside a function, and why it is not at the top
LAZY_PROJECT_IMPORTS = {
    ("wpmec_scheduler.algorithms", "wpmec_scheduler.distral.policy"): "torch",
    ("wpmec_scheduler.algorithms", "wpmec_scheduler.distral.model_io"): "torch",
    ("wpmec_bringup.graph", "wpmec_sim.fault_injector_node"): "rclpy node",
    ("wpmec_bringup.cli.train", "wpmec_scheduler.learning.train"): "torch",
    ("wpmec_bringup.cli.train", "wpmec_scheduler.learning.seeds"): "torch",
    ("wpmec_bringup.cli.ablation", "wpmec_scheduler.learning.ablation"): "torch",
}


def module_name(path: Path) -> str:
    rel = path.relative_to(SRC).with_suffix("")
    parts = rel.parts[1:]                      # drop the ROS package folder
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_modules() -> dict[str, Path]:
    return {module_name(p): p for layer in LAYERS for p in (SRC / layer / layer).rglob("*.py")}


def imports(name: str, path: Path, modules) -> list[tuple[str, bool]]:
    """(imported project module, inside a function?) of every import statement of a module."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            nested = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            targets = []
            if isinstance(child, ast.Import):
                targets = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    up = package.split(".")
                    up = up[:len(up) - child.level + 1]
                    base = ".".join(up + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in child.names]
            for t in targets:
                while t and t not in modules:      # a name inside a module -> the module
                    t = t.rpartition(".")[0]
                if t and t != name:
                    found.append((t, in_function))
            visit(child, nested)

    visit(tree, False)
    return found


@pytest.fixture(scope="module")
def graph():
    modules = project_modules()
    return {n: imports(n, p, modules) for n, p in modules.items()}


def layer(module: str) -> int:
    return LAYERS.index(module.split(".")[0])


def test_no_package_imports_one_above_it(graph):
    up = [(a, b) for a, edges in graph.items() for b, _ in edges if layer(b) > layer(a)]
    assert not up, f"imports against the layering {' <- '.join(LAYERS)}: {up}"


def test_no_import_cycle_between_modules(graph):
    """Tarjan's strongly connected components over every import, top-level or not."""
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w, _ in graph.get(v, ()):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            strong(v)
    assert not cycles, f"import cycles: {cycles}"


def test_project_imports_inside_functions_are_the_declared_heavy_ones(graph):
    lazy = {(a, b) for a, edges in graph.items() for b, inside in edges if inside}
    undeclared = sorted(lazy - set(LAZY_PROJECT_IMPORTS))
    assert not undeclared, ("project modules imported inside a function: move them to the top, "
                            f"or declare why they are heavy: {undeclared}")
    stale = sorted(set(LAZY_PROJECT_IMPORTS) - lazy)
    assert not stale, f"declared lazy imports that no longer exist: {stale}"


def test_the_checker_sees_a_cycle_and_a_layer_violation(tmp_path):
    """The checks above can fail: a hand-made cycle and an upward import are found."""
    a = tmp_path / "wpmec_sim" / "wpmec_sim"
    a.mkdir(parents=True)
    (a / "__init__.py").write_text("")
    (a / "x.py").write_text("from .y import f\n")
    (a / "y.py").write_text("def f():\n    from wpmec_bringup import cli\n    from . import x\n")
    global SRC
    old, SRC = SRC, tmp_path
    try:
        modules = {module_name(p): p for p in a.rglob("*.py")} | {"wpmec_bringup.cli": None}
        y = imports("wpmec_sim.y", a / "y.py", modules)
        x = imports("wpmec_sim.x", a / "x.py", modules)
    finally:
        SRC = old
    assert ("wpmec_sim.y", False) in x
    assert ("wpmec_sim.x", True) in y and ("wpmec_bringup.cli", True) in y
