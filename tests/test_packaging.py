"""Packaging: an editable install is found from any working directory; Ray is an extra of its own (CI installs it);
no build artefacts are tracked."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _clean_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSAFEPATH")}


@pytest.mark.slow
def test_editable_install_is_not_shadowed_by_a_risjam_directory_in_the_working_directory(tmp_path):
    """`pip install -e` into a fresh venv, then run from a directory holding an empty `risjam/` (as the clone looks
    from its parent): `risjam` is still this package and the env is registered."""
    import importlib.util

    if not all(importlib.util.find_spec(m) for m in ("pip", "setuptools")):  # find, not import: setuptools patches
        pytest.skip("needs pip and setuptools")                               # distutils on import
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    py = str(env_dir / "bin" / "python")
    purelib = subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], check=True,
                             capture_output=True, text=True, env=_clean_env()).stdout.strip()
    # dependencies (and pip, setuptools) from this interpreter, as plain path entries: their .pth hooks do not run
    deps = [p for p in sys.path if p.endswith(("site-packages", "dist-packages")) and Path(p).is_dir()]
    Path(purelib, "_deps.pth").write_text("\n".join(deps) + "\n")
    subprocess.run([py, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index", "-e",
                    str(ROOT)], check=True, capture_output=True, text=True, env=_clean_env(), cwd=tmp_path)
    parent = tmp_path / "parent"
    (parent / "risjam").mkdir(parents=True)
    script = ("import gymnasium as gym\n"
              "env = gym.make('risjam:risjam/RisUav-v0', N=40)\n"  # gymnasium imports the module before the id
              "import risjam\n"
              "print(risjam.__file__)\n"
              "print(gym.make('risjam/RisUav-v0').action_space.shape)\n")
    r = subprocess.run([py, "-c", script], cwd=parent, capture_output=True, text=True, env=_clean_env())
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(ROOT / "risjam" / "__init__.py"), "(23,)"]


def test_ray_is_its_own_extra_and_ci_installs_it():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = meta["optional-dependencies"]
    assert not [d for d in extras["test"] if d.startswith("ray")]
    assert [d for d in extras["ray"] if d.startswith("ray")]
    assert 'pip install -q -e ".[test,ray]"' in (ROOT / ".ci" / "run").read_text()


def test_ray_tests_skip_cleanly_without_ray():
    code = ("import sys; sys.modules['ray'] = None; import pytest; "
            f"sys.exit(pytest.main(['-q', '-n', '0', '-p', 'no:cacheprovider', '-rs', {str(ROOT / 'tests' / 'test_executors.py')!r},"
            " '-k', 'ray']))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, env=_clean_env())
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 passed, 1 skipped" in r.stdout and "could not import 'ray'" in r.stdout


def test_no_build_artefacts_are_tracked():
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    r = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip("git unavailable")
    tracked = [p for p in r.stdout.splitlines() if ".egg-info/" in p or p.startswith("build/") or "__pycache__" in p]
    assert tracked == []
