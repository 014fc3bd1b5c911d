"""The layers, checked on the source: ``bench`` -> ``dcm``, ``baselines`` -> ``oracle``, nothing back up.

An AST scan of every import (function-level ones included), so a lazy import
cannot hide a dependency that points the wrong way. The same scan
(:mod:`studies.import_graph`) finds circles in the full import graph, project
imports inside functions that are not on the allow-list, and imports between
the rooms of ``bench`` that point up their order.
"""

import ast
from pathlib import Path

import pytest

from studies.import_graph import circles, graph_of, scan

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("oracle", "dcm", "baselines", "bench")
# What each package may not import.
FORBIDDEN = {
    "oracle": {"dcm", "baselines", "bench"},
    "dcm": {"baselines", "bench"},
    "baselines": {"dcm", "bench"},
    "bench": set(),
}
# The base modules every sampler uses import neither rendering nor display code.
BASE_MODULES = ("oracle/core.py", "oracle/protocol.py", "oracle/reconstruct.py", "oracle/filter.py",
                "oracle/errors.py", "oracle/stats.py", "oracle/params.py", "oracle/__init__.py")


def _module_name(path):
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imported_modules(path):
    """Absolute names of every module ``path`` imports, relative imports resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    here = _module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
                out.add(name)
                if not node.module:  # from . import x: x is a submodule
                    out.update(f"{name}.{a.name}" for a in node.names)
            else:
                out.add(node.module)
    return out


def _sources(package):
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_points_up_or_across(package):
    bad = []
    for path in _sources(package):
        for name in imported_modules(path):
            if name.split(".")[0] in FORBIDDEN[package]:
                bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("module", BASE_MODULES)
def test_base_modules_import_no_rendering_io_or_display(module):
    names = imported_modules(ROOT / module)
    bad = sorted(n for n in names if n.startswith(("oracle.rendering", "oracle.io", "oracle.noisy", "mitsuba",
                                                   "drjit", "pyrender", "matplotlib", "bench")))
    assert not bad, f"{module} imports {', '.join(bad)}"


def test_the_scan_sees_relative_and_function_level_imports():
    # A scan that missed these would pass on any tree.
    pkg = ROOT / "oracle"
    names = imported_modules(pkg / "rendering" / "stack.py")
    assert "oracle.noisy" in names and "oracle.rendering.live" in names
    names = imported_modules(pkg / "rendering" / "live.py")
    assert "oracle.rendering.render" in names  # imported inside scene_parts()


# -- circles, in-function imports and the rooms of bench, on the full graph ------------------------------------

# Production code: the packages and the studies (tests may import lazily as they like).
GRAPH_PACKAGES = ("oracle", "dcm", "baselines", "bench", "studies")
# Circles allowed on purpose: none.
ALLOWED_CIRCLES = ()
# Project imports inside a function that stay there, as (module, imported module, reason). Only a heavy or
# optional dependency is a reason, and the import line says so (``# deferred: mitsuba``).
ALLOWED_IN_FUNCTION = ()
# The rooms of bench, bottom to top: a module may import its own room and the rooms below, never above.
ROOMS = ("measure", "store", "run", "score", "show", "cost", "cli")


def circle_problems(root, packages, allowed=()):
    """Circles (SCCs of the import graph, function-level imports included) not on ``allowed``."""
    found = circles(graph_of(scan(root, packages)))
    allowed = {tuple(sorted(c)) for c in allowed}
    return [" <-> ".join(c) for c in found if tuple(c) not in allowed]


def in_function_problems(root, packages, allowed=()):
    """Project imports inside functions that are not on ``allowed`` or carry no ``# deferred:`` comment."""
    allowed = {(m, t) for m, t, _ in allowed}
    bad = []
    for imp in scan(root, packages):
        if not imp.in_function:
            continue
        where = f"{imp.module}:{imp.line} ({imp.function}) imports {imp.target}"
        if (imp.module, imp.target) not in allowed:
            bad.append(f"{where}: not on the allow-list; import it at module level")
    return bad


def room_problems(root, rooms, package="bench"):
    """Imports between the rooms of ``package`` that point up the order ``rooms``."""
    rank = {r: k for k, r in enumerate(rooms)}

    def room(mod):
        parts = mod.split(".")
        return parts[1] if len(parts) > 1 and parts[0] == package and parts[1] in rank else None

    bad = []
    for imp in scan(root, (package,)):
        a, b = room(imp.module), room(imp.target)
        if a is not None and b is not None and rank[b] > rank[a]:
            bad.append(f"{imp.module}:{imp.line} ({a}) imports {imp.target} ({b}), a room above it")
    return bad


def test_no_import_circle_in_the_full_graph():
    """No circle, counting imports inside functions: none can be hidden behind a lazy import."""
    bad = circle_problems(ROOT, GRAPH_PACKAGES, ALLOWED_CIRCLES)
    assert not bad, "import circles: " + "; ".join(bad)


def test_no_project_import_inside_a_function_off_the_allow_list():
    bad = in_function_problems(ROOT, GRAPH_PACKAGES, ALLOWED_IN_FUNCTION)
    assert not bad, "\n".join(bad)


def undeclared_deferrals(root, packages):
    """Imports inside functions, of any module, whose line (or the line above) does not say ``# deferred: why``.

    An import stays inside a function only to defer a heavy or optional
    dependency (mitsuba, distributed, an OIDN binding...), and then it says so.
    """
    bad = []
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            lines = path.read_text(encoding="utf-8").splitlines()
            tree = ast.parse("\n".join(lines), filename=str(path))
            seen = set()
            for fn in ast.walk(tree):
                if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                for node in ast.walk(fn):
                    if isinstance(node, (ast.Import, ast.ImportFrom)) and node.lineno not in seen:
                        seen.add(node.lineno)
                        here, above = lines[node.lineno - 1], lines[node.lineno - 2] if node.lineno > 1 else ""
                        if "# deferred:" not in here and "# deferred:" not in above:
                            bad.append(f"{path.relative_to(root)}:{node.lineno}: {here.strip()}")
    return bad


def test_every_import_inside_a_function_says_why_it_is_deferred():
    bad = undeclared_deferrals(ROOT, GRAPH_PACKAGES)
    assert not bad, "import at module level, or say '# deferred: why':\n" + "\n".join(bad)


def test_allow_list_names_imports_that_exist():
    # An entry whose import has moved to module level must go, or the list only grows.
    inner = {(i.module, i.target) for i in scan(ROOT, GRAPH_PACKAGES) if i.in_function}
    stale = [(m, t) for m, t, _ in ALLOWED_IN_FUNCTION
             if (m, t) not in inner and (ROOT / m.replace(".", "/")).with_suffix(".py").is_file()]
    assert not stale, f"allow-list entries without their import: {stale}"


def test_bench_rooms_import_only_downward():
    bad = room_problems(ROOT, ROOMS)
    assert not bad, "\n".join(bad)


def test_every_bench_room_is_ordered():
    # A new room must take its place in ROOMS, or the order test would not see it.
    rooms = {p.name for p in (ROOT / "bench").iterdir() if (p / "__init__.py").is_file()}
    assert rooms == set(ROOMS), sorted(rooms ^ set(ROOMS))


# -- the checkers themselves, on a tiny tree that breaks each rule -----------------------------------------------


def _tree(root, files):
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_checkers_catch_a_circle_closed_inside_a_function(tmp_path):
    root = _tree(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "from pkg.b import g\n\ndef f():\n    return g()\n",
        "pkg/b.py": "def g():\n    from pkg.a import f  # closes the circle lazily\n    return f\n",
        "pkg/c.py": "from . import a\n",
    })
    assert circle_problems(root, ("pkg",)) == ["pkg.a <-> pkg.b"]
    assert circle_problems(root, ("pkg",), allowed=[("pkg.b", "pkg.a")]) == []
    bad = in_function_problems(root, ("pkg",))
    assert len(bad) == 1 and bad[0].startswith("pkg.b:2 (g) imports pkg.a")
    assert in_function_problems(root, ("pkg",), allowed=[("pkg.b", "pkg.a", "test")]) == []


def test_checkers_see_relative_and_deferred_imports(tmp_path):
    root = _tree(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/sub/__init__.py": "",
        "pkg/sub/x.py": "def f():\n    # deferred: heavy\n    from ..y import h\n    return h\n",
        "pkg/y.py": "import json\n\ndef h():\n    from pkg.sub import x\n    return json, x\n",
    })
    imps = [i for i in scan(root, ("pkg",)) if i.in_function]
    assert {(i.module, i.target, i.deferred) for i in imps} == {("pkg.sub.x", "pkg.y", "heavy"),
                                                                ("pkg.y", "pkg.sub.x", "")}
    assert circle_problems(root, ("pkg",)) == ["pkg.sub.x <-> pkg.y"]


def test_room_checker_catches_an_import_up_the_order(tmp_path):
    root = _tree(tmp_path, {
        "bench/__init__.py": "",
        "bench/low/__init__.py": "",
        "bench/low/m.py": "def f():\n    from bench.high.n import g\n    return g\n",
        "bench/high/__init__.py": "",
        "bench/high/n.py": "from bench.low.m import f\n\ndef g():\n    return f\n",
    })
    bad = room_problems(root, ("low", "high"))
    assert len(bad) == 1 and bad[0].startswith("bench.low.m:2 (low) imports bench.high.n (high)")
    assert room_problems(root, ("high", "low")) == [
        "bench.high.n:1 (high) imports bench.low.m (low), a room above it"]



def test_deferral_checker_wants_a_reason_for_every_lazy_import(tmp_path):
    root = _tree(tmp_path, {
        "pkg/__init__.py": "import json\n",
        "pkg/a.py": ("def f():\n    import json\n    return json\n\n\n"
                     "def g():\n    import mitsuba  # deferred: heavy\n    # deferred: optional\n    import pyoidn\n"),
    })
    assert undeclared_deferrals(root, ("pkg",)) == ["pkg/a.py:2: import json"]
