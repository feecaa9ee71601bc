"""The rooms of the package and their order (docs/ARCHITECTURE.md): imports point down only, and no two modules
import each other, directly or through others.  Parsed with ast, so lazy imports inside functions count too."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "risjam"
#: the rooms from the bottom up; a module may import its own room and the rooms below it
LAYERS: tuple[tuple[str, ...], ...] = (
    ("risjam.errors", "risjam.version"),
    ("risjam.scenario", "risjam.profiles"),
    ("risjam.storage",),
    ("risjam.sim",),
    ("risjam.systems",),
    ("risjam.protocol",),
    ("risjam.stats",),
    ("risjam.figures",),
    ("risjam.orchestration",),
    ("risjam.cli", "risjam", "risjam.compat"),
)


def module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@functools.lru_cache(maxsize=None)
def _modules(package: Path) -> frozenset[str]:
    """Every module name of the package (listed once per package, not once per file parsed)."""
    return frozenset(module_name(p, package) for p in package.rglob("*.py"))


def imported_modules(path: Path, package: Path = PACKAGE) -> list[str]:
    """Every risjam module named by an import statement of ``path`` (``from a import b`` names ``a.b`` when that is
    a module of the package, else ``a``)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    modules = _modules(package)
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = module_name(path, package).split(".")
                keep = len(parts) - node.level + (path.name == "__init__.py")
                base = ".".join(parts[:keep] + ([node.module] if node.module else []))
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
            names += subs or [base]
    return [n for n in names if n == "risjam" or n.startswith("risjam.")]


def layer_of(module: str) -> int:
    best, level = -1, -1
    for i, room in enumerate(LAYERS):
        for prefix in room:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, level = len(prefix), i
    return level


def import_graph(package: Path = PACKAGE) -> dict[str, set[str]]:
    return {module_name(p, package): set(imported_modules(p, package)) for p in sorted(package.rglob("*.py"))}


def upward_imports(package: Path = PACKAGE) -> list[str]:
    graph = import_graph(package)
    return sorted(f"{m} imports {d}" for m, deps in graph.items() for d in deps
                  if m != "risjam" and layer_of(d) > layer_of(m))


def cycles(package: Path = PACKAGE) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted."""
    graph = import_graph(package)
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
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
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_every_module_has_a_room():
    assert [m for m in import_graph() if layer_of(m) < 0] == []


def test_no_upward_imports():
    assert upward_imports() == []


def test_no_import_cycles():
    assert cycles() == []


def test_no_private_names_across_modules():
    """A module takes only public names from another (a shared helper gets a public name in its proper home)."""
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("risjam"):
                bad += [f"{module_name(path)}: {node.module}.{a.name}" for a in node.names
                        if a.name.startswith("_") and a.name != "__version__"]
    assert bad == []


def _fake(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / "risjam" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return tmp_path / "risjam"


def test_the_checks_can_fail(tmp_path):
    """A lazy upward import inside a function, and a cycle through a lazy import, are both caught."""
    pkg = _fake(tmp_path, {"__init__.py": "", "sim/__init__.py": "", "stats/__init__.py": "",
                           "sim/bad.py": "def f():\n    from risjam.stats.claims import verdict\n",
                           "stats/claims.py": "from risjam.stats import findings\n",
                           "stats/findings.py": "def g():\n    from risjam.stats.claims import x\n"})
    assert upward_imports(pkg) == ["risjam.sim.bad imports risjam.stats.claims"]
    assert cycles(pkg) == [["risjam.stats.claims", "risjam.stats.findings"]]


def test_old_import_paths_are_the_new_modules():
    """``risjam.experiments.gather`` (README, earlier notes) is the module object of ``risjam.storage.gather``, not a
    copy; every old path resolves; an old package holds no module that never existed."""
    import importlib

    from risjam.compat import OLD_PATHS

    for old, new in OLD_PATHS.items():
        assert importlib.import_module(old) is importlib.import_module(new), old
    with pytest.raises(ImportError):
        importlib.import_module("risjam.experiments.no_such_module")


def test_python_m_of_an_old_path_runs_the_new_module(tmp_path):
    """The command that committed REPORTs quote, ``python -m risjam.experiments.claims``, still runs (its new home is
    ``risjam.stats.report``)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "risjam.experiments.claims", "--help"], capture_output=True,
                         text=True, cwd=tmp_path, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "python -m risjam.stats.report" in out.stdout and "--report" in out.stdout
