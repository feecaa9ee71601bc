"""Bring your own agent: score any policy on the paper's test protocol (Sec. V-C) and write a run directory.

:func:`evaluate` (``risjam.evaluate``) flies a user's policy through the same rollout and the same table writer as
``risjam test`` (:func:`risjam.protocol.evaluate.evaluate`): the same test episodes (fading keys), the same
``test/episodes.csv`` / ``test/steps.csv``, so ``risjam plot --run``, ``risjam compare`` and gathering read the run like
any trained one.  Its rows carry the policy's ``label`` in the ``algo`` column.

A *policy* is any of

* a callable ``obs (B, obs_dim) float32 -> action (B, act_dim)`` in [-1, 1] (the Gymnasium env's spaces, batched:
  ``risjam/RisUav-v0``: 7 observations, N phases + 3 accelerations);
* an object with ``act(obs)`` of that signature, or with ``predict(obs, deterministic=True) -> (action, state)``
  (a Stable-Baselines3 model);
* a mapping ``{seed: policy}`` or a sequence of policies (seeds 0, 1, ...): one trained policy per training seed,
  flown side by side like a trained ensemble (the statistics then resample seeds, as for TD3).

The run directory holds ``config.json`` (``algo = "policy"``, the ``label``, a ``description``, where the policy came
from, the scenario, whether it is ``learned``, and the provenance), ``test/`` and ``DONE``.
"""

from __future__ import annotations

import importlib
import os
import re
import shutil
import sys
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from risjam.errors import RisjamError
from risjam.scenario import Scenario, load_scenario

ALGO = "policy"  # config.json "algo" of a user's policy (its tables carry the label instead)
PROTOCOL_DURATIONS_S = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0)  # Sec. V-C: T = 5..40 s
PROTOCOL_EPISODES = 500  # Sec. V-C: 500 noise-free test episodes per T
_LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,39}")


def check_label(label: str) -> str:
    """``label`` if it can name a system in the tables (letters, digits, ``._+-``, at most 40 characters, not the name
    of a built-in system such as ``td3`` or ``td3-b1``, so committed rows are never confused with a user's)."""
    from risjam.systems.registry import LEARNED, NON_LEARNED

    if not isinstance(label, str) or not _LABEL.fullmatch(label):
        raise RisjamError(f"label {label!r}: use 1-40 letters, digits or ._+- (starting with a letter or digit)")
    base, sep, bits = label.rpartition("-b")
    if label in (*LEARNED, *NON_LEARNED, ALGO) or (sep and bits.isdigit() and base in (*LEARNED, *NON_LEARNED)):
        raise RisjamError(f"label {label!r} is the name of a built-in system; choose another (e.g. my-{label})")
    return label


# --------------------------------------------------------------------------------------------------------- policies
def _as_batch_fn(policy: Any, what: str) -> Callable[[np.ndarray], Any]:
    """obs (B, obs_dim) -> action of one policy (a callable, ``act`` or an SB3-style ``predict``)."""
    if hasattr(policy, "act") and callable(policy.act):
        return policy.act
    if hasattr(policy, "predict") and callable(policy.predict):
        return lambda obs: policy.predict(obs, deterministic=True)[0]
    if callable(policy):
        return policy
    raise RisjamError(f"{what}: a {type(policy).__name__} is not a policy (a callable obs -> action, an object with "
                      "act(obs) or predict(obs), or a mapping/sequence of those, one per seed)")


class SeedPolicies:
    """A user's policies (one per seed) with the interface the test protocol flies: ``seeds`` and
    ``act(obs (S, E, obs_dim)) -> (S, E, act_dim)``; every action is checked for its shape and finiteness."""

    def __init__(self, policy: Any, act_dim: int):
        if isinstance(policy, Mapping):
            items = list(policy.items())
            if not items:
                raise RisjamError("policy: an empty mapping of seeds to policies")
            for seed, _ in items:
                if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
                    raise RisjamError(f"policy: seed {seed!r} is not an integer >= 0")
        elif isinstance(policy, Sequence) and not isinstance(policy, (str, bytes)):
            if not policy:
                raise RisjamError("policy: an empty sequence of policies")
            items = list(enumerate(policy))
        else:
            items = [(0, policy)]
        self.seeds: tuple[int, ...] = tuple(int(s) for s, _ in items)
        self._fns = [_as_batch_fn(p, f"policy of seed {s}") for s, p in items]
        self.act_dim = act_dim

    def act(self, obs: np.ndarray) -> np.ndarray:
        out = np.empty(obs.shape[:2] + (self.act_dim,))
        for i, (seed, fn) in enumerate(zip(self.seeds, self._fns)):
            a = fn(obs[i])
            try:
                a = np.asarray(a, dtype=np.float64)
            except (TypeError, ValueError):
                raise RisjamError(f"policy of seed {seed} returned a {type(a).__name__}, not an array of "
                                  "actions") from None
            if a.shape != (obs.shape[1], self.act_dim):
                raise RisjamError(f"policy of seed {seed}: action shape {a.shape}, expected ({obs.shape[1]}, "
                                  f"{self.act_dim}) for obs of shape {tuple(obs[i].shape)} (N phases + 3 "
                                  "accelerations in [-1, 1]; 3 without a RIS)")
            if not np.isfinite(a).all():
                raise RisjamError(f"policy of seed {seed} returned a non-finite action")
            out[i] = a
        return out


def import_policy(spec: str) -> Any:
    """The policy named by ``module:attr`` (``attr`` may be dotted); ``module:attr()`` calls it with no arguments
    (a factory or a class).  The current directory is importable, as for ``python -m``."""
    text = spec.strip()
    call = text.endswith("()")
    module_name, sep, attr = text.removesuffix("()").partition(":")
    if not sep or not module_name or not attr:
        raise RisjamError(f"--policy {spec}: expected module:attr (or module:factory() to call it)")
    if "" not in sys.path and os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise RisjamError(f"--policy {spec}: cannot import {module_name} ({exc})") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise RisjamError(f"--policy {spec}: {module_name} has no attribute {attr}")
        obj = getattr(obj, part)
    if call or isinstance(obj, type):
        if not callable(obj):
            raise RisjamError(f"--policy {spec}: {attr} is not callable")
        obj = obj()
    return obj


def load_sb3(path: str | os.PathLike, algo: str | None = None) -> Any:
    """A Stable-Baselines3 model from its ``.zip`` (``algo``: TD3, SAC, DDPG, PPO, A2C; default: read from the zip).

    Loading unpickles parts of the zip (SB3's own format): only load files you trust."""
    import json
    import zipfile

    path = Path(path)
    if not path.is_file():
        raise RisjamError(f"--sb3 {path}: no such file")
    try:
        import stable_baselines3 as sb3
    except ImportError:
        raise RisjamError("--sb3 needs Stable-Baselines3: pip install 'risjam[sb3]'") from None
    if algo is None:
        try:
            with zipfile.ZipFile(path) as zf:
                module = json.loads(zf.read("data"))["policy_class"]["__module__"]
            algo = module.split(".")[1]  # stable_baselines3.<algo>.policies
        except (OSError, KeyError, IndexError, TypeError, ValueError, zipfile.BadZipFile):
            raise RisjamError(f"--sb3 {path}: not a Stable-Baselines3 zip whose algorithm can be read; "
                              "name it with --sb3-algo") from None
    cls = getattr(sb3, algo.upper(), None)
    if cls is None:
        raise RisjamError(f"--sb3-algo {algo}: not an algorithm of Stable-Baselines3")
    try:
        return cls.load(str(path), device="cpu")
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        raise RisjamError(f"--sb3 {path}: cannot load it as {algo.upper()} ({exc})") from None


# --------------------------------------------------------------------------------------------------------- evaluate
def evaluate(policy: Any, N: int | None = 20, label: str = "my-policy", out: str | os.PathLike | None = None,
             durations: Sequence[float] = PROTOCOL_DURATIONS_S, episodes: int = PROTOCOL_EPISODES,
             scenario: Scenario | None = None, sets: Mapping[str, Any] | None = None,
             jammers: Sequence[tuple[float, float]] | None = None, trajectories: int = 3, description: str = "",
             learned: bool = True, source: str = "python") -> Path:
    """Fly ``policy`` on the test protocol and write the run directory ``out`` (default ``runs/<label>-N<N>``).

    ``N``: RIS elements (5 x N/5 array; None keeps ``scenario``'s).  ``scenario`` / ``sets``: the scenario (default:
    the shipped one) and key overrides, e.g. ``{"p_jam_dbm": 20}``.  ``durations``, ``episodes``: T and test episodes
    per T (default: the paper's 5-40 s, 500).  ``learned``: False for a policy without training randomness (a scripted
    flight): the statistics then resample only its test episodes, not its seeds.  ``out`` must not exist or be empty
    (a run directory is never replaced); on an error it is left as it was.  Returns ``out``.
    """
    from risjam.storage.atomic import ensure_writable_dir
    from risjam.protocol.evaluate import evaluate as protocol
    from risjam.storage.rundir import mark_complete, write_config
    from risjam.sim.batch import OBS_DIM, BatchSim

    check_label(label)
    overrides = dict(sets or {})
    if N is not None:
        overrides["N"] = N
    sc = scenario.replace(**overrides) if scenario is not None else load_scenario(overrides)
    if episodes <= 0 or not durations or any(not float(t) > 0 for t in durations):
        raise RisjamError("evaluate needs episodes > 0 and positive durations")
    if trajectories < 0:
        raise RisjamError(f"trajectories {trajectories}: not a number of episodes (>= 0)")
    n = sc.n_elements if sc.ris else 0
    run = Path(out) if out is not None else Path("runs") / f"{label}-N{n}"
    if run.exists() and (not run.is_dir() or any(run.iterdir())):
        raise RisjamError(f"{run} exists and is not empty: a run directory is never replaced; choose another out")
    act_dim = BatchSim(sc).action_dim
    flyer = SeedPolicies(policy, act_dim)
    existed = run.is_dir()
    ensure_writable_dir(run)
    try:
        write_config(run, {"algo": ALGO, "label": label, "n_elements": n, "obs_dim": OBS_DIM, "act_dim": act_dim,
                           "description": description or f"a user's policy ({source})", "policy": source,
                           "learned": bool(learned), "seeds": list(flyer.seeds), "scenario": sc.to_dict()})
        protocol(run, [float(t) for t in durations], int(episodes), jammers, int(trajectories), policy=flyer)
        mark_complete(run)
    except BaseException:
        if existed:
            for child in run.iterdir():
                shutil.rmtree(child) if child.is_dir() else child.unlink()
        else:
            shutil.rmtree(run, ignore_errors=True)
        raise
    return run
