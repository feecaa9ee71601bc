"""The layers of DESIGN.md: imports point down only (parsed with ast, so lazy imports inside functions count too)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "risjam"
#: layer -> packages it must never import
FORBIDDEN = {
    "baselines": ("risjam.experiments", "risjam.figures", "risjam.cli"),
    "sim": ("risjam.experiments", "risjam.figures", "risjam.cli", "risjam.baselines", "risjam.agents"),
    "agents": ("risjam.experiments", "risjam.figures", "risjam.cli", "risjam.baselines", "risjam.sim"),
    "figures": ("risjam.experiments", "risjam.cli", "risjam.agents", "risjam.sim", "risjam.baselines"),
}


def imported_modules(path: Path) -> list[str]:
    """Every module named by an import statement of ``path`` (relative imports resolved against the package)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(parts[: len(parts) - node.level])
                names.append(f"{base}.{node.module}" if node.module else base)
            else:
                names.append(node.module or "")
    return names


def offenders(layer: str) -> list[str]:
    bad = []
    for path in sorted((PACKAGE / layer).rglob("*.py")):
        for name in imported_modules(path):
            if any(name == f or name.startswith(f + ".") for f in FORBIDDEN[layer]):
                bad.append(f"{path.relative_to(PACKAGE.parent)} imports {name}")
    return bad


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_no_upward_imports(layer):
    assert offenders(layer) == []


def test_the_check_can_fail(tmp_path, monkeypatch):
    """A lazy upward import inside a function is caught."""
    fake = tmp_path / "risjam" / "baselines"
    fake.mkdir(parents=True)
    (fake / "bad.py").write_text("def f():\n    from risjam.experiments.rundir import write_config\n")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", tmp_path / "risjam")
    assert offenders("baselines") == ["risjam/baselines/bad.py imports risjam.experiments.rundir"]
