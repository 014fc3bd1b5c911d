"""The layers, checked on the source: ``bench`` -> ``dcm``, ``baselines`` -> ``oracle``, nothing back up.

An AST scan of every import (function-level ones included), so a lazy import
cannot hide a dependency that points the wrong way.
"""

import ast
from pathlib import Path

import pytest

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


def test_no_import_cycle_among_top_level_imports():
    """Module-level imports form no cycle (a lazy import inside a function may close one on purpose)."""
    graph = {}
    for package in PACKAGES:
        for path in _sources(package):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            top = ast.Module(body=[n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))],
                             type_ignores=[])
            mod = _module_name(path)
            here = mod.split(".")
            pkg_parts = here if path.name == "__init__.py" else here[:-1]
            deps = set()
            for node in ast.walk(top):
                if isinstance(node, ast.ImportFrom) and node.level:
                    base = pkg_parts[: len(pkg_parts) - node.level + 1]
                    deps.add(".".join(base + ([node.module] if node.module else [])))
                elif isinstance(node, ast.ImportFrom):
                    deps.add(node.module)
                elif isinstance(node, ast.Import):
                    deps.update(a.name for a in node.names)
            graph[mod] = {d for d in deps if d in _known_modules() and d != mod}
    seen, stack, cycles = set(), [], []

    def visit(m):
        if m in stack:
            cycles.append(stack[stack.index(m):] + [m])
            return
        if m in seen:
            return
        seen.add(m)
        stack.append(m)
        for d in graph.get(m, ()):
            # a package's __init__ importing its own submodules is not a cycle through the package
            if not d.startswith(m + "."):
                visit(d)
        stack.pop()

    for m in graph:
        visit(m)
    assert not cycles, "; ".join(" -> ".join(c) for c in cycles)


def _known_modules():
    return {_module_name(p) for package in PACKAGES for p in _sources(package)}
