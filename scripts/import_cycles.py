"""Count the import cycles among a package's modules (default: pastel_lite); exit 1 if there is one.

How they are counted: grimp builds the graph of the package's own imports (no external
packages), every `import` statement it finds, including imports inside functions and under
`if TYPE_CHECKING:`, so a lazy or type-checking-only import still closes a cycle. A cycle is a
strongly connected component of more than one module (modules that can all reach each other by
imports); each is printed with one shortest loop through it and the lines that make it.
`make lint` runs it beside `lint-imports` (the layering contracts in `.importlinter`).

    .venv/bin/python scripts/import_cycles.py [package]
"""

from __future__ import annotations

import sys
from pathlib import Path

import grimp


def import_cycles(package: str = "pastel_lite") -> list[list[str]]:
    """Return the import cycles of `package`: each a sorted list of 2+ modules that import each other."""
    return _cycles(_graph(package))


def _graph(package: str) -> grimp.ImportGraph:
    return grimp.build_graph(package, include_external_packages=False, cache_dir=None)


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    edges = {m: sorted(graph.find_modules_directly_imported_by(m)) for m in sorted(graph.modules)}
    return sorted(sorted(c) for c in _strongly_connected(edges) if len(c) > 1)


def _strongly_connected(edges: dict[str, list[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of `edges` (module -> imported modules), without recursion."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []
    for root in edges:
        if root in index:
            continue
        work = [(root, iter(edges[root]))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(edges.get(child, []))))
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
                components.append(component)
    return components


def _loop(graph: grimp.ImportGraph, cycle: list[str]) -> list[str]:
    """Return the lines of one shortest loop through `cycle`'s first module and the imports that make it."""
    start = cycle[0]
    chains = [graph.find_shortest_chain(importer=m, imported=start) for m in cycle[1:]]
    back = min(
        (c for c in chains if c and graph.direct_import_exists(importer=start, imported=c[0])),
        key=len,
    )
    path = [start, *back]
    lines = [" -> ".join(path)]
    for importer, imported in zip(path, path[1:]):
        for detail in graph.get_import_details(importer=importer, imported=imported):
            lines.append(f"{importer}:{detail['line_number']}: {detail['line_contents']}")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Print each import cycle of the package named in `argv` (default pastel_lite); return 1 if any."""
    args = sys.argv[1:] if argv is None else argv
    package = args[0] if args else "pastel_lite"
    graph = _graph(package)
    cycles = _cycles(graph)
    for k, cycle in enumerate(cycles, 1):
        print(f"cycle {k} ({len(cycle)} modules): {', '.join(cycle)}")
        print("\n".join(f"  {line}" for line in _loop(graph, cycle)))
    print(
        f"{len(cycles)} import cycle(s) among {package}'s modules "
        "(imports inside functions and under TYPE_CHECKING count)"
    )
    return 1 if cycles else 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's pastel_lite
    sys.exit(main())
