"""No import circles in ``hil`` and ``firmware_model``, module by module.

The import-linter layers contract (``lint-imports``, pyproject.toml) keeps the arrows between
``hil``'s subpackages pointing down; inside a subpackage it allows any order, so a circle of
modules (``a`` imports ``b`` imports ``a``, often broken at run time by an import inside a
function) would go unseen there. This test reads the same import graph import-linter reads
(grimp, function-level imports included; type-only imports under ``TYPE_CHECKING`` left out,
as in the contract, since they load nothing) and asks for its strongly connected components.
"""

from __future__ import annotations

import grimp


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one module (or a self-import)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0

    def visit(root: str) -> None:  # iterative: the graph is deep enough to hit recursion limits
        nonlocal counter
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root))))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    imported = graph.find_modules_directly_imported_by(child)
                    work.append((child, iter(sorted(imported))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1 or node in graph.find_modules_directly_imported_by(node):
                    found.append(sorted(component))

    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return found


def _modules_only(graph: grimp.ImportGraph) -> grimp.ImportGraph:
    """The graph without package -> own-submodule edges (``hil/x/__init__`` importing from
    ``hil.x.y`` while ``hil.x.y`` imports ``hil.x`` is how Python loads packages, not a
    circle of modules)."""
    for module in list(graph.modules):
        for imported in list(graph.find_modules_directly_imported_by(module)):
            if imported.startswith(module + ".") or module.startswith(imported + "."):
                graph.remove_import(importer=module, imported=imported)
    return graph


def test_there_is_no_import_circle() -> None:
    graph = _modules_only(grimp.build_graph("hil", "firmware_model",
                                            exclude_type_checking_imports=True))
    assert len(graph.modules) > 100  # the whole code base was read
    assert _cycles(graph) == []


def test_the_check_finds_a_circle() -> None:
    """The same check on a graph with a circle (the one hil.link had: bus -> hub ->
    hub_server -> bus) reports exactly those modules."""
    graph = grimp.ImportGraph()
    for a, b in (("p.bus", "p.hub"), ("p.hub", "p.hub_server"), ("p.hub_server", "p.bus"),
                 ("p.cli", "p.bus")):
        graph.add_import(importer=a, imported=b)
    assert _cycles(graph) == [["p.bus", "p.hub", "p.hub_server"]]
