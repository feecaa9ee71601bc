"""A Stable-Baselines3 ``.zip`` as a policy, read without unpickling anything (``risjam test --sb3``).

An SB3 zip holds ``policy.pth`` (the policy's state dict: tensors only) and ``data`` (JSON whose non-JSON entries are
base64 cloudpickles: loading them runs whatever code they carry).  :func:`load_sb3` by default reads ``policy.pth``
with ``torch.load(weights_only=True)`` and only the plain JSON fields of ``data`` (the policy class's module name,
``policy_kwargs``' plain entries, the spaces' shapes and bounds), and rebuilds the deterministic actor from the tensor
shapes: TD3 / DDPG (``actor.mu``, tanh), SAC (``actor.latent_pi`` + ``actor.mu``, tanh of the mean) and PPO / A2C
(``mlp_extractor.policy_net`` + ``action_net``, the mean clipped to the action space), each followed by SB3's own
``predict`` post-processing, so it acts exactly as ``model.predict(obs, deterministic=True)``.  What it cannot rebuild
(gSDE, custom feature extractors, image or dict observations, unknown activations) is an error naming it; SB3's full
``load`` (which unpickles) runs only with ``trust=True`` (``--sb3-trust``), after a warning.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import zipfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from risjam.errors import RisjamError

#: policy class module -> (family, algorithms whose zips carry it)
FAMILIES = {
    "stable_baselines3.td3.policies": ("td3", ("TD3", "DDPG")),
    "stable_baselines3.sac.policies": ("sac", ("SAC",)),
    "stable_baselines3.common.policies": ("actor-critic", ("PPO", "A2C")),
}
ALGOS = ("TD3", "DDPG", "SAC", "PPO", "A2C")
_DEFAULT_ACTIVATION = {"td3": "ReLU", "sac": "ReLU", "actor-critic": "Tanh"}  # SB3's defaults per policy class
_ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU", "Sigmoid", "Softplus", "Mish", "Identity")
#: policy_kwargs that do not change the deterministic forward pass (net_arch is read from the tensor shapes)
_HARMLESS = {"net_arch", "activation_fn", "n_critics", "share_features_extractor", "ortho_init", "log_std_init",
             "optimizer_class", "optimizer_kwargs", "normalize_images", "use_expln", "clip_mean", "full_std"}
TRUST_WARNING = ("--sb3-trust: loading {name} with Stable-Baselines3's own load, which unpickles parts of the zip "
                 "and runs any code they carry; only for files you trust")


def sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes (provenance of a scored agent)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _read(path: Path) -> tuple[dict, zipfile.ZipFile]:
    try:
        zf = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as exc:
        raise RisjamError(f"--sb3 {path}: not a zip file ({exc})") from None
    try:
        data = json.loads(zf.read("data"))  # plain JSON parsing; the ":serialized:" strings are never decoded
    except KeyError:
        raise RisjamError(f"--sb3 {path}: not a Stable-Baselines3 zip (no 'data' entry)") from None
    except (ValueError, zipfile.BadZipFile) as exc:
        raise RisjamError(f"--sb3 {path}: not a Stable-Baselines3 zip (its 'data' is not JSON: {exc})") from None
    if not isinstance(data, dict):
        raise RisjamError(f"--sb3 {path}: not a Stable-Baselines3 zip (its 'data' is not a JSON object)")
    return data, zf


def identify(path: str | os.PathLike, algo: str | None = None) -> tuple[str, str, dict]:
    """(family, algorithm, data JSON) of an SB3 zip, from plain JSON only; ``algo`` (e.g. ``TD3``) must match it."""
    path = Path(path)
    if not path.is_file():
        raise RisjamError(f"--sb3 {path}: no such file")
    data, zf = _read(path)
    zf.close()
    pc = data.get("policy_class")
    module = pc.get("__module__") if isinstance(pc, dict) else None
    if module not in FAMILIES:
        raise RisjamError(f"--sb3 {path}: not a Stable-Baselines3 zip of {', '.join(ALGOS)} (policy class module "
                          f"{module!r})")
    family, algos = FAMILIES[module]
    if algo is not None:
        if algo.upper() not in ALGOS:
            raise RisjamError(f"--sb3-algo {algo}: choose one of {', '.join(ALGOS)}")
        if algo.upper() not in algos:
            raise RisjamError(f"--sb3-algo {algo}: {path.name} holds a {' / '.join(algos)} model (policy class of "
                              f"{module}), not {algo.upper()}")
        return family, algo.upper(), data
    if family == "td3":  # DDPG is TD3 with one actor update per critic update and no target smoothing
        guess = "DDPG" if data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0 else "TD3"
    elif family == "actor-critic":
        guess = "PPO" if "clip_range" in data else "A2C"
    else:
        guess = "SAC"
    return family, guess, data


def _bounds(space: Any, what: str, path: Path) -> tuple[tuple[int, ...], np.ndarray, np.ndarray]:
    """Shape, low, high of a Box space from its plain JSON attributes (numpy reprs of the arrays)."""
    if not isinstance(space, dict) or "gymnasium.spaces.box.Box" not in str(space.get(":type:", "")):
        raise RisjamError(f"--sb3 {path}: its {what} space is not a Box; only a Box of floats is rebuilt safely")
    try:
        shape = tuple(int(x) for x in space["_shape"])
        arrays = []
        for key in ("low", "high"):
            text = str(space[key])
            if "..." in text:
                raise ValueError(f"{key} is abbreviated")
            arrays.append(np.array([float(x) for x in text.strip("[] \n").split()], dtype=space.get("dtype",
                                                                                                      "float32")))
    except (KeyError, TypeError, ValueError) as exc:
        raise RisjamError(f"--sb3 {path}: cannot read its {what} space ({exc})") from None
    low, high = (a.reshape(shape) if a.size == int(np.prod(shape)) else np.broadcast_to(a, shape).copy()
                 for a in arrays)
    return shape, low, high


def _activation(kwargs: Any, family: str, path: Path) -> str:
    """The activation's class name from policy_kwargs' plain entries (SB3's default for the family if absent)."""
    if not isinstance(kwargs, dict):
        return _DEFAULT_ACTIVATION[family]
    unknown = sorted(k for k in kwargs if not k.startswith(":") and k not in _HARMLESS
                     and not (k in ("use_sde", "squash_output") and kwargs[k] is False))
    if unknown:
        raise RisjamError(f"--sb3 {path}: policy_kwargs {', '.join(unknown)} cannot be rebuilt safely; if you trust "
                          "the file, add --sb3-trust")
    fn = kwargs.get("activation_fn")
    if fn is None:
        return _DEFAULT_ACTIVATION[family]
    m = re.fullmatch(r"<class 'torch\.nn\.modules\.activation\.(\w+)'>", str(fn))
    if not m or m.group(1) not in _ACTIVATIONS:
        raise RisjamError(f"--sb3 {path}: activation {fn} cannot be rebuilt safely; if you trust the file, add "
                          "--sb3-trust")
    return m.group(1)


def _mlp(state: dict, prefix: str, path: Path) -> list:
    """The (weight, bias) pairs of the Linear layers ``prefix.<i>`` in index order."""
    idx = sorted({int(m.group(1)) for k in state for m in [re.fullmatch(re.escape(prefix) + r"\.(\d+)\.weight", k)]
                  if m})
    if not idx:
        raise RisjamError(f"--sb3 {path}: policy.pth has no {prefix}.* layers")
    return [(state[f"{prefix}.{i}.weight"], state.get(f"{prefix}.{i}.bias")) for i in idx]


class SafeSB3Policy:
    """The deterministic actor of an SB3 zip, rebuilt from ``policy.pth`` (tensors) and plain JSON; acts as
    ``model.predict(obs, deterministic=True)[0]`` does."""

    def __init__(self, path: str | os.PathLike, algo: str | None = None):
        import torch
        from torch import nn

        path = Path(path)
        family, self.algo, data = identify(path, algo)
        if data.get("use_sde"):
            raise RisjamError(f"--sb3 {path}: trained with gSDE, which is not rebuilt safely; if you trust the file, "
                              "add --sb3-trust")
        self.obs_shape, _, _ = _bounds(data.get("observation_space"), "observation", path)
        act_shape, self.low, self.high = _bounds(data.get("action_space"), "action", path)
        act = getattr(nn, _activation(data.get("policy_kwargs"), family, path))
        with zipfile.ZipFile(path) as zf:
            try:
                raw = zf.read("policy.pth")
            except KeyError:
                raise RisjamError(f"--sb3 {path}: no policy.pth in the zip") from None
        try:
            state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)  # tensors only: no code runs
        except Exception as exc:  # an UnpicklingError for anything that is not a plain state dict
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise RisjamError(f"--sb3 {path}: policy.pth is not a plain state dict of tensors ({first})") from None
        if not isinstance(state, dict) or any("features_extractor." in k for k in state):
            raise RisjamError(f"--sb3 {path}: a custom feature extractor is not rebuilt safely; if you trust the "
                              "file, add --sb3-trust")
        if family == "td3":
            layers, self.squash = _mlp(state, "actor.mu", path), True
        elif family == "sac":
            mu = (state.get("actor.mu.weight"), state.get("actor.mu.bias"))
            if mu[0] is None:
                raise RisjamError(f"--sb3 {path}: policy.pth has no actor.mu layer")
            layers, self.squash = _mlp(state, "actor.latent_pi", path) + [mu], True
        else:
            head = (state.get("action_net.weight"), state.get("action_net.bias"))
            if head[0] is None:
                raise RisjamError(f"--sb3 {path}: policy.pth has no action_net layer")
            layers, self.squash = _mlp(state, "mlp_extractor.policy_net", path) + [head], False
        modules: list = []
        for i, (w, b) in enumerate(layers):
            lin = nn.Linear(w.shape[1], w.shape[0], bias=b is not None)
            with torch.no_grad():
                lin.weight.copy_(w)
                if b is not None:
                    lin.bias.copy_(b)
            modules.append(lin)
            if i < len(layers) - 1:  # SB3's MLPs: an activation after every Linear but the output layer
                modules.append(act())
        if self.squash:
            modules.append(nn.Tanh())
        self.net = nn.Sequential(*modules).eval()
        if layers[0][0].shape[1] != int(np.prod(self.obs_shape)) or layers[-1][0].shape[0] != int(np.prod(act_shape)):
            raise RisjamError(f"--sb3 {path}: policy.pth's layer shapes do not match its observation / action spaces")
        self.act_shape = act_shape
        self._torch = torch

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        """SB3's ``predict`` for a batch of Box observations: actor, then unscale (tanh policies) or clip."""
        obs = np.asarray(obs)
        if obs.shape[1:] != self.obs_shape:
            raise RisjamError(f"the SB3 model expects observations of shape {self.obs_shape}; risjam flies "
                              f"{obs.shape[1:]} (N, --set or a clock option other than in training?)")
        with self._torch.no_grad():
            a = self.net(self._torch.as_tensor(obs).float()).numpy().reshape((-1, *self.act_shape))
        if self.squash:
            return self.low + (0.5 * (a + 1.0) * (self.high - self.low)), None
        return np.clip(a, self.low, self.high), None


def load_sb3(path: str | os.PathLike, algo: str | None = None, trust: bool = False,
             warn: Callable[[str], None] | None = None) -> Any:
    """A policy of an SB3 ``.zip``: by default :class:`SafeSB3Policy` (nothing unpickled); ``trust=True``: SB3's
    own ``<ALGO>.load`` (unpickles: ``warn`` gets :data:`TRUST_WARNING` first; default ``warnings.warn``)."""
    path = Path(path)
    if not trust:
        return SafeSB3Policy(path, algo)
    _, name, _ = identify(path, algo)
    message = TRUST_WARNING.format(name=path.name)
    if warn is None:
        import warnings

        warnings.warn(message, stacklevel=2)
    else:
        warn(message)
    try:
        import stable_baselines3 as sb3
    except ImportError:
        raise RisjamError("--sb3-trust needs Stable-Baselines3: pip install 'risjam[sb3]'") from None
    try:
        return getattr(sb3, name).load(str(path), device="cpu")
    except Exception as exc:  # SB3 raises many kinds for a zip of another algorithm or version
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RisjamError(f"--sb3 {path}: Stable-Baselines3 cannot load it as {name} ({first})") from None


def sb3_version(path: str | os.PathLike) -> str | None:
    """The SB3 version the zip was saved with (its plain-text ``_stable_baselines3_version`` entry), if any."""
    try:
        with zipfile.ZipFile(path) as zf:
            return zf.read("_stable_baselines3_version").decode().strip() or None
    except (OSError, KeyError, zipfile.BadZipFile, UnicodeDecodeError):
        return None
