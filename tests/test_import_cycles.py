"""No import cycles between the package's modules, counting the imports a cycle hides in.

import-linter's layers contract (``make typecheck``) sees only which layer imports which;
a cycle inside one layer (``catalog`` -> ``ros_import`` -> ``catalog``, once hidden behind
an import inside a function) passes it. grimp, import-linter's graph library, reads every
import statement of a module, at the top, inside a function or under ``TYPE_CHECKING``,
so this test sees those cycles too and names each one.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("common", "actors", "learner", "deploy")

_EDGES = """
import json, grimp
graph = grimp.build_graph("scenaug", cache_dir=None)
print(json.dumps({m: sorted(graph.find_modules_directly_imported_by(m)) for m in graph.modules}))
"""


def package_graph(tmp: Path) -> dict[str, list[str]]:
    """Each module of ``scenaug`` and the package's modules it imports, read by grimp over
    the installed layout (``scenaug.common`` = common/, ...) that ``make typecheck`` builds."""
    package = tmp / "scenaug"
    package.mkdir()
    (package / "__init__.py").touch()
    for folder in FOLDERS:
        (package / folder).symlink_to(ROOT / folder)
    env = {**os.environ, "PYTHONPATH": str(tmp)}
    out = subprocess.run([sys.executable, "-c", _EDGES], cwd=tmp, env=env, capture_output=True, text=True, check=True)
    graph: dict[str, list[str]] = json.loads(out.stdout)
    return graph


def cycles(graph: dict[str, list[str]]) -> list[list[str]]:
    """Every strongly connected set of two or more modules (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(start: str) -> None:  # iterative: the graph is deep enough for recursion limits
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
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                members = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    members.append(m)
                    if m == node:
                        break
                if len(members) > 1:
                    found.append(sorted(members))

    for module in sorted(graph):
        if module not in index:
            visit(module)
    return found


def test_no_import_cycles(tmp_path: Path) -> None:
    graph = package_graph(tmp_path)
    assert len(graph) > 100  # the whole package, not an empty one
    found = cycles(graph)
    assert not found, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in found)
