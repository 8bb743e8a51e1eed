"""The package's structure: no module imports itself through others, no package imports one
above it, and every package's index (its ``__init__`` docstring) names each of its modules.

The graph is read from the source (``ast``), so lazy imports inside functions count like
module-level ones; imports under ``if TYPE_CHECKING:`` are for annotations only and do not.
``from package import name`` is an edge to ``package.name`` when that is a module, else to the
package.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import edgeis

ROOT = Path(edgeis.__file__).parent

# Each top-level package or module of edgeis and its layer: a module may import its own layer
# and those below it, never one above (protocol < transport < server/client <
# evaluation/loadtest/training, with the leaf libraries below the protocol's users).
LAYERS: dict[str, int] = {
    "protocol": 0,
    "camera": 0,
    "provenance": 0,
    "runtime": 0,
    "configspec": 0,
    "configfile": 0,
    "configflags": 0,
    "masks": 1,
    "security": 1,
    "datasets": 1,
    "netem": 1,
    "scoring": 2,
    "encoding": 3,
    "transport": 3,
    "server": 4,
    "client": 4,
    "processes": 5,
    "evaluation": 6,
    "loadtest": 6,
    "training": 6,
    "bench": 7,
    "demo": 7,
    "configdoc": 7,
    "report": 7,
    "cli": 8,
}


def module_files() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package."""
    modules = {}
    for path in ROOT.rglob("*.py"):
        parts = ["edgeis", *path.relative_to(ROOT).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts.pop()
        modules[".".join(parts)] = path
    return modules


TYPE_ONLY = ("TYPE_CHECKING", "typing.TYPE_CHECKING")


def runtime_imports(tree: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    """The import statements of ``tree``, less those under ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and ast.unparse(node.test) in TYPE_ONLY:
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def import_graph() -> dict[str, set[str]]:
    """Module -> the edgeis modules it imports."""
    modules = module_files()

    def known(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        targets: set[str | None] = set()
        for node in runtime_imports(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(known(a.name) for a in node.names if a.name.startswith("edgeis"))
                continue
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            if not source.startswith("edgeis"):
                continue
            submodules = [f"{source}.{a.name}" for a in node.names]
            submodules = [name for name in submodules if name in modules]
            targets.update(submodules)
            if len(submodules) < len(node.names):
                targets.add(known(source))
        graph[module] = {t for t in targets if t is not None and t != module}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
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
    return found


def top(module: str) -> str:
    return module.split(".")[1] if "." in module else module


def test_the_graph_is_read_from_the_source():
    graph = import_graph()
    # a module-level import, a lazy one inside a function, a submodule imported from its package
    assert "edgeis.protocol.limits" in graph["edgeis.masks"]
    assert "edgeis.server.segmenters.base" in graph["edgeis.server.hardware"]
    assert "edgeis.datasets.synthetic.textures" in graph["edgeis.datasets.synthetic.scene"]


def test_the_cycle_finder_finds_a_circle_and_nothing_else():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert cycles(graph) == [["a", "b", "c"]]


def test_no_import_circle():
    assert cycles(import_graph()) == []


def test_every_top_level_package_has_a_layer():
    assert {top(m) for m in module_files() if m != "edgeis"} <= set(LAYERS)


def test_no_package_imports_one_above_it():
    upward = sorted(
        f"{module} -> {target}"
        for module, targets in import_graph().items()
        if module != "edgeis"
        for target in targets
        if target != "edgeis" and LAYERS[top(target)] > LAYERS[top(module)]
    )
    assert upward == []


def test_every_package_index_names_each_of_its_modules():
    unnamed = []
    for init in sorted(ROOT.rglob("__init__.py")):
        index = ast.get_docstring(ast.parse(init.read_text())) or ""
        folder = init.parent
        members = {p.stem for p in folder.glob("*.py")} - {"__init__", "__main__"}
        members |= {p.parent.name for p in folder.glob("*/__init__.py")}
        where = folder.relative_to(ROOT.parent)
        unnamed += [f"{where}: {m}" for m in sorted(members) if f"``{m}``" not in index]
    assert unnamed == []
