"""The import structure, read from the source: three floors and no circle.

The library ``leakyrnn`` (the network, its kernels, losses, optimizers, tasks, the training loop)
stands on the ground floor and imports neither of the others.  The simulator ``biped`` stands on it
and imports only the library.  The thesis's applications, ``thesis`` (the command-line tools, studies,
claims, report, grids, fine-tuning and robustness), stand on top and import both.  Every import counts,
also one inside a function: a lazy import that closes a circle is still a circle.
"""

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLOORS = ("leakyrnn", "biped", "thesis")  # ground floor first: a package imports only those below it or itself


def modules() -> dict[str, Path]:
    found = {}
    for package in FLOORS:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def import_graph() -> dict[str, set[str]]:
    """Each module of FLOORS → the modules of FLOORS it imports (a name imported from a package is
    the submodule of that name where there is one, else the package)."""
    known = modules()

    def owner(name: str) -> str | None:
        while name and name not in known:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for module, path in known.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets.update(owner(alias.name) for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parent = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                    base = ".".join(parent + ([node.module] if node.module else []))
                for alias in node.names:
                    full = f"{base}.{alias.name}"
                    targets.add(full if full in known else owner(base))
        graph[module] = targets - {None, module}
    return graph


def floor(module: str) -> int:
    return FLOORS.index(module.split(".")[0])


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph.get(node, ())):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def test_the_graph_sees_the_imports_it_should():
    graph = import_graph()
    assert {"biped.control", "biped.body", "leakyrnn.checkpoint", "leakyrnn.network"} <= graph["biped.closed_loop"]
    assert "biped.control" in graph["biped.data"]  # a lazy import, inside a function
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circle():
    assert circles(import_graph()) == []


def test_each_package_imports_only_the_floors_below_it():
    arrows = [f"{module} -> {target}" for module, targets in sorted(import_graph().items())
              for target in sorted(targets) if floor(target) > floor(module)]
    assert arrows == []
    assert floor("thesis.report") > floor("biped.body") > floor("leakyrnn.network")


def test_walk_py_loads_neither_training_nor_tensorboard():
    code = ("import sys, thesis.commands.walk; "
            "print(sorted(m for m in sys.modules if m in ('leakyrnn.training', 'thesis.grid', 'leakyrnn.tensorboard') "
            "or m.split('.')[0] == 'tensorboard' or m.startswith('torch.utils.tensorboard')))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == "[]"
