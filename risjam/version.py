"""The package version (one place; ``pyproject.toml`` carries the same string, tests/test_packaging.py checks)."""

__version__ = "0.1.0"
