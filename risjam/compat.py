"""The old dotted paths (before the package was split into rooms) as aliases of their new homes.

``import risjam.experiments.sweep`` gives the module object of ``risjam.orchestration.sweep`` itself (one module,
one set of classes), and ``python -m risjam.experiments.claims ...`` runs its new home (``risjam.stats.report``) as a
script, so the commands that committed REPORTs and earlier READMEs quote keep working.  A name that was never a
module of the old layout is an ImportError as usual.  Installed by ``risjam/__init__.py``.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import types

#: old dotted path -> new one (the old packages risjam.agents, .baselines, .experiments are namespaces of aliases)
OLD_PATHS: dict[str, str] = {
    "risjam.atomic": "risjam.storage.atomic",
    "risjam.schema": "risjam.storage.schema",
    "risjam.experiments.rundir": "risjam.storage.rundir",
    "risjam.experiments.blobs": "risjam.storage.blobs",
    "risjam.experiments.gather": "risjam.storage.gather",
    "risjam.experiments.profiles": "risjam.profiles",
    "risjam.agents.td3": "risjam.systems.td3",
    "risjam.agents.replay": "risjam.systems.replay",
    "risjam.experiments.train": "risjam.systems.training",
    "risjam.baselines.systems": "risjam.systems.registry",
    "risjam.baselines.planner": "risjam.systems.planner",
    "risjam.baselines.dinkelbach_kernel": "risjam.systems.dinkelbach_kernel",
    "risjam.baselines.dinkelbach": "risjam.systems.dinkelbach",
    "risjam.baselines.references": "risjam.systems.references",
    "risjam.experiments.systems_run": "risjam.systems.untrained",
    "risjam.experiments.evaluate": "risjam.protocol.evaluate",
    "risjam.experiments.beyond": "risjam.protocol.beyond",
    "risjam.experiments.byo": "risjam.protocol.byo",
    "risjam.experiments.claims": "risjam.stats.report",  # its main() and write(): the python -m of committed REPORTs
    "risjam.experiments.findings": "risjam.stats.findings",
    "risjam.experiments.compare": "risjam.stats.compare",
    "risjam.experiments.markdown": "risjam.stats.markdown",
    "risjam.experiments.reproduce": "risjam.orchestration.reproduce",
    "risjam.experiments.sweep": "risjam.orchestration.sweep",
    "risjam.experiments.executors": "risjam.orchestration.executors",
    "risjam.experiments.plot": "risjam.orchestration.plot",
}
OLD_PACKAGES = ("risjam.agents", "risjam.baselines", "risjam.experiments")


class _Alias(importlib.abc.Loader):
    """Loads an old path as the already-imported new module; ``get_code`` serves ``python -m OLD``."""

    def __init__(self, new: str | None):
        self.new = new

    def create_module(self, spec):
        if self.new is None:  # an old package: an empty namespace whose submodules are aliases
            module = types.ModuleType(spec.name, f"Old path of the package layout; see {__name__}.OLD_PATHS.")
            module.__path__ = []
            return module
        return importlib.import_module(self.new)

    def exec_module(self, module):
        pass

    def get_code(self, fullname):
        spec = importlib.util.find_spec(self.new)
        return spec.loader.get_code(self.new)

    def is_package(self, fullname):
        return self.new is None


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        if fullname in OLD_PATHS:
            new = OLD_PATHS[fullname]
            origin = importlib.util.find_spec(new).origin
            return importlib.machinery.ModuleSpec(fullname, _Alias(new), origin=origin)
        if fullname in OLD_PACKAGES:
            return importlib.machinery.ModuleSpec(fullname, _Alias(None), is_package=True)
        return None


def install() -> None:
    """Add the alias finder to ``sys.meta_path`` once."""
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())
