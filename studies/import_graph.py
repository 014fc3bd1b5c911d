"""Import circles and in-function project imports of the package tree.

An AST scan (nothing is imported) of every ``.py`` file of the production
packages. Each ``import`` or ``from ... import`` of a module of the tree is an
edge of the import graph, whether it sits at module level or inside a
function; a circle is a strongly connected component of that full graph with
more than one module. An import inside a function is *deferred* when its line,
or the line above, carries a ``# deferred: <reason>`` comment.

Run from the repository root::

    python -m studies.import_graph            # the two counts
    python -m studies.import_graph --list     # and every circle and in-function import
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import re
from pathlib import Path

__all__ = ["PACKAGES", "ProjectImport", "scan", "graph_of", "circles", "main"]

ROOT = Path(__file__).resolve().parents[1]
# Production code: what the counts of issue 22 are about (tests/ and docs/ are not).
PACKAGES = ("oracle", "dcm", "baselines", "bench", "studies")
_DEFERRED = re.compile(r"#\s*deferred:\s*(\S.*)$")


@dataclasses.dataclass(frozen=True)
class ProjectImport:
    """One import of a module of the tree.

    ``module`` imports ``target`` (a module of the tree) at ``line``;
    ``names`` are the names taken from it (empty for ``import target``).
    ``function`` is the enclosing function's name, ``""`` at module level.
    ``deferred`` is the reason of a ``# deferred:`` comment, ``""`` without one.
    """

    module: str
    target: str
    names: tuple
    line: int
    function: str
    deferred: str

    @property
    def in_function(self):
        return bool(self.function)


def module_name(path, root):
    """Dotted name of a source file: ``a/b/c.py`` is ``a.b.c``, ``a/b/__init__.py`` is ``a.b``."""
    rel = Path(path).relative_to(root).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _sources(root, packages):
    return sorted(p for pkg in packages for p in (Path(root) / pkg).rglob("*.py") if "__pycache__" not in p.parts)


class _Visitor(ast.NodeVisitor):
    def __init__(self, module, package, known, lines):
        self.module, self.package, self.known, self.lines = module, package, known, lines
        self.function = []
        self.found = []

    def _enter(self, node):
        self.function.append(node.name if hasattr(node, "name") else "<lambda>")
        self.generic_visit(node)
        self.function.pop()

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _enter

    def _resolve(self, name):
        # The longest prefix that is a module of the tree; None for a third-party module.
        parts = name.split(".")
        for k in range(len(parts), 0, -1):
            cand = ".".join(parts[:k])
            if cand in self.known:
                return cand
        return None

    def _add(self, target, names, node):
        if target is None or target == self.module:
            return
        above = self.lines[node.lineno - 2].strip() if node.lineno >= 2 else ""
        m = _DEFERRED.search(self.lines[node.lineno - 1]) or (_DEFERRED.search(above)
                                                              if above.startswith("#") else None)
        self.found.append(ProjectImport(self.module, target, tuple(names), node.lineno,
                                        ".".join(self.function), m.group(1).strip() if m else ""))

    def visit_Import(self, node):
        for alias in node.names:
            self._add(self._resolve(alias.name), (), node)

    def visit_ImportFrom(self, node):
        if node.level:
            base = self.package[: len(self.package) - node.level + 1]
            name = ".".join(base + ([node.module] if node.module else []))
        else:
            name = node.module
        # ``from pkg import mod`` imports the module pkg.mod; ``from mod import f`` imports mod.
        by_target = {}
        for alias in node.names:
            sub = f"{name}.{alias.name}"
            target = sub if sub in self.known else self._resolve(name)
            by_target.setdefault(target, []).append(alias.name)
        for target, names in by_target.items():
            self._add(target, names, node)


def scan(root=ROOT, packages=PACKAGES):
    """Every import of a module of the tree under ``root``.

    Parameters
    ----------
    root : Path, optional
        The folder holding the packages (default the repository root).
    packages : sequence of str, optional
        Top-level package folders to scan.

    Returns
    -------
    imports : list of ProjectImport
        In file and line order.
    """
    root = Path(root)
    paths = _sources(root, packages)
    known = {module_name(p, root) for p in paths}
    out = []
    for path in paths:
        text = path.read_text(encoding="utf-8")
        mod = module_name(path, root)
        here = mod.split(".")
        package = here if path.name == "__init__.py" else here[:-1]
        v = _Visitor(mod, package, known, text.splitlines())
        v.visit(ast.parse(text, filename=str(path)))
        out.extend(v.found)
    return out


def graph_of(imports, *, function_level=True):
    """``{module: set of modules it imports}``; module-level edges only when ``function_level`` is False."""
    graph = {}
    for imp in imports:
        graph.setdefault(imp.module, set())
        graph.setdefault(imp.target, set())
        if function_level or not imp.in_function:
            graph[imp.module].add(imp.target)
    return graph


def circles(graph):
    """Strongly connected components of ``graph`` with more than one module, each sorted, largest first."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []

    def connect(v):  # Tarjan; the package graph is a few hundred modules deep at most
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return sorted(out, key=lambda c: (-len(c), c))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", default=str(ROOT), help="folder holding the packages (default the repository root)")
    ap.add_argument("--list", action="store_true", help="print every circle and every in-function import")
    args = ap.parse_args(argv)
    imports = scan(args.root)
    found = circles(graph_of(imports))
    inner = [i for i in imports if i.in_function]
    deferred = [i for i in inner if i.deferred]
    print(f"packages: {', '.join(PACKAGES)}")
    print(f"circles (SCCs of the full import graph, function-level imports included): {len(found)}")
    print(f"circles among module-level imports: {len(circles(graph_of(imports, function_level=False)))}")
    print(f"project imports inside functions: {len(inner)} ({len(deferred)} marked '# deferred:')")
    if args.list:
        for comp in found:
            print("circle: " + " <-> ".join(comp))
        for i in inner:
            why = f"  # deferred: {i.deferred}" if i.deferred else ""
            print(f"{i.module}:{i.line} {i.function}: {i.target} {', '.join(i.names)}{why}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
