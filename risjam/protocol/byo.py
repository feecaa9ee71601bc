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
    ``act(obs (S, E, obs_dim)) -> (S, E, act_dim)``; every action is checked for its shape and finiteness, a policy
    that raises is a RisjamError naming its seed, and the entries outside [-1, 1] (which the simulator clips) are
    counted (:attr:`clipped_fraction`)."""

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
        self.policies = [p for _, p in items]
        self.act_dim = act_dim
        self.provenance: dict[str, Any] = {}  # merged into the test's test_config.json by the protocol
        self._clipped = self._entries = 0

    @property
    def clipped_fraction(self) -> float:
        """Fraction of the action entries flown so far that lay outside [-1, 1] (clipped by the simulator)."""
        return self._clipped / self._entries if self._entries else 0.0

    def act(self, obs: np.ndarray) -> np.ndarray:
        out = np.empty(obs.shape[:2] + (self.act_dim,))
        for i, (seed, fn) in enumerate(zip(self.seeds, self._fns)):
            try:
                a = fn(obs[i])
            except RisjamError:
                raise
            except Exception as exc:  # the user's code: one line naming it, not a traceback through the rollout
                first = (str(exc).strip().splitlines() or [""])[0]
                raise RisjamError(f"policy of seed {seed} raised {type(exc).__name__}"
                                  + (f": {first}" if first else "")) from None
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
            self._clipped += int(np.count_nonzero(np.abs(a) > 1.0))
            self._entries += a.size
            out[i] = a
        return out


# ------------------------------------------------------------------------------------------------------- provenance
def package_versions() -> dict[str, str]:
    """Versions of the packages behind a score: risjam, numpy, torch and stable-baselines3 (those installed)."""
    from importlib.metadata import PackageNotFoundError, version

    from risjam.version import __version__

    out = {"risjam": __version__, "numpy": np.__version__}
    for name in ("torch", "stable-baselines3"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            pass
    return out


def _shown_path(path: Path) -> str:
    """A file's path relative to the current directory if inside it, else its name (never a machine path)."""
    try:
        return Path(os.path.abspath(path)).relative_to(os.getcwd()).as_posix()
    except ValueError:
        return path.name


def origin(policy: Any) -> dict[str, Any]:
    """Where one policy object came from: its ``risjam_origin`` (an SB3 zip: file name, sha256, loader), else
    ``module:qualname`` of its function or class and the sha256 of that module's source file (if it has one)."""
    import inspect

    from risjam.protocol.sb3 import sha256

    own = getattr(policy, "risjam_origin", None)
    if isinstance(own, dict):
        return dict(own)
    target = policy if inspect.isfunction(policy) or inspect.isclass(policy) else getattr(policy, "__func__", None)
    target = target if target is not None else type(policy)
    out: dict[str, Any] = {"kind": "python",
                           "object": f"{getattr(target, '__module__', '?')}:{getattr(target, '__qualname__', '?')}"}
    try:
        src = inspect.getsourcefile(target)
    except TypeError:
        src = None
    if src and Path(src).is_file():
        out.update(source_file=_shown_path(Path(src)), source_sha256=sha256(src))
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


def load_sb3(path: str | os.PathLike, algo: str | None = None, trust: bool = False,
             warn: Callable[[str], None] | None = None) -> Any:
    """A Stable-Baselines3 model's policy from its ``.zip`` (``algo``: TD3, DDPG, SAC, PPO, A2C; default: read from
    the zip), rebuilt from its tensors and plain JSON with nothing unpickled; ``trust=True`` uses SB3's own load
    (which unpickles: only for files you trust) after a warning.  See :mod:`risjam.protocol.sb3`."""
    from risjam.protocol import sb3

    path = Path(path)
    policy = sb3.load_sb3(path, algo, trust=trust, warn=warn)
    algo_name = getattr(policy, "algo", None) or sb3.identify(path, algo)[1]
    policy = policy if not trust else _Trusted(policy)
    policy.risjam_origin = {"kind": "sb3", "file": path.name, "sha256": sb3.sha256(path), "algo": algo_name,
                            "loader": "stable-baselines3 load (--sb3-trust)" if trust else "weights only",
                            "saved_with": sb3.sb3_version(path)}
    return policy


class _Trusted:
    """An SB3 model loaded by SB3 itself, with the provenance attribute a model of another class may refuse."""

    def __init__(self, model: Any):
        self.model = model

    def predict(self, obs: np.ndarray, deterministic: bool = True):
        return self.model.predict(obs, deterministic=deterministic)


# --------------------------------------------------------------------------------------------------------- evaluate
def evaluate(policy: Any, N: int | None = 20, label: str = "my-policy", out: str | os.PathLike | None = None,
             durations: Sequence[float] = PROTOCOL_DURATIONS_S, episodes: int = PROTOCOL_EPISODES,
             scenario: Scenario | None = None, sets: Mapping[str, Any] | None = None,
             jammers: Sequence[tuple[float, float]] | None = None, trajectories: int = 3, description: str = "",
             learned: bool = True, source: str = "python", replace: bool = False,
             warn: Callable[[str], None] | None = None) -> Path:
    """Fly ``policy`` on the test protocol and write the run directory ``out`` (default ``runs/<label>-N<N>``).

    ``N``: RIS elements (5 x N/5 array; None keeps ``scenario``'s).  ``scenario`` / ``sets``: the scenario (default:
    the shipped one) and key overrides, e.g. ``{"p_jam_dbm": 20}``.  ``durations``, ``episodes``: T and test episodes
    per T (default: the paper's 5-40 s, 500).  ``learned``: False for a policy without training randomness (a scripted
    flight): the statistics then resample only its test episodes, not its seeds.  ``out`` must not exist or be empty
    (a run directory is never replaced) unless ``replace``: then an earlier scored policy run there is re-scored in
    place.  The run is built beside ``out`` and put in place whole, so on an error (or Ctrl-C) ``out`` is left as it
    was.  ``warn`` (default ``warnings.warn``) gets one message if any action lay outside [-1, 1] (clipped by the
    simulator), with the fraction clipped.  config.json and test_config.json record where the policy came from
    (:func:`origin`: an SB3 zip's sha256, or ``module:qualname`` and its source file's sha256) and
    :func:`package_versions`.  Returns ``out``.
    """
    from risjam.protocol.evaluate import evaluate as protocol
    from risjam.sim.batch import OBS_DIM, BatchSim
    from risjam.storage.atomic import ensure_writable_dir, install_dir, staging_dir
    from risjam.storage.rundir import mark_complete, read_config, write_config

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
        if not replace:
            raise RisjamError(f"{run} exists and is not empty: a run directory is never replaced unasked; choose "
                              "another out, or re-score a policy run there with --replace (replace=True)")
        if run.is_dir() and (run / "config.json").is_file() and read_config(run).get("algo") == ALGO:
            pass
        else:
            raise RisjamError(f"{run} is not a scored policy run (no config.json with algo \"{ALGO}\"): --replace "
                              "re-scores only a run written by --policy / --sb3 / risjam.evaluate")
    act_dim = BatchSim(sc).action_dim
    flyer = SeedPolicies(policy, act_dim)
    origins = []
    for seed, p in zip(flyer.seeds, flyer.policies):
        o = origin(p)
        same = next((x for x in origins if {k: v for k, v in x.items() if k != "seeds"} == o), None)
        if same is not None:
            same["seeds"].append(seed)
        else:
            origins.append({**o, "seeds": [seed]})
    record = {"policy": source, "policy_origin": origins, "versions": package_versions()}
    flyer.provenance = record
    ensure_writable_dir(run.parent)
    holder = staging_dir(run)  # the new run is built at holder/<name>, so its files record its own name
    staged = holder / run.name
    try:
        staged.mkdir()
        write_config(staged, {"algo": ALGO, "label": label, "n_elements": n, "obs_dim": OBS_DIM, "act_dim": act_dim,
                              "description": description or f"a user's policy ({source})", **record,
                              "learned": bool(learned), "seeds": list(flyer.seeds), "scenario": sc.to_dict()})
        protocol(staged, [float(t) for t in durations], int(episodes), jammers, int(trajectories), policy=flyer)
        mark_complete(staged)
        install_dir(staged, run)
    finally:
        shutil.rmtree(holder, ignore_errors=True)
    if flyer.clipped_fraction > 0:
        message = (f"{label}: {100 * flyer.clipped_fraction:.3g} % of the action entries lay outside [-1, 1] and "
                   "were clipped to it by the simulator")
        if warn is None:
            import warnings

            warnings.warn(message, stacklevel=2)
        else:
            warn(message)
    return run
