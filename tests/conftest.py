"""Test-wide settings: one torch thread (faster for small nets, and deterministic), headless matplotlib."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OMP_NUM_THREADS", "1")

try:
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass

#: Whole files marked ``numeric`` (their numbers depend on floating-point kernels: closed forms and optimisers at
#: tight tolerances, torch against autograd, numba-compiled mobility); single tests elsewhere carry the mark
#: themselves (goldens recorded on another machine). CI reruns ``-m numeric`` with other CPU kernels (.ci/run).
NUMERIC_FILES = frozenset({"test_agents.py", "test_channels.py", "test_dinkelbach.py", "test_mobility.py"})


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        if item.path.name in NUMERIC_FILES:
            item.add_marker(pytest.mark.numeric)
