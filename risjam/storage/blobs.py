"""Policies and checkpoints on disk: tensors and plain data only, loaded with ``torch.load(weights_only=True)``.

A ``policy.pt`` or ``checkpoint`` is a pickle; a full unpickle (``weights_only=False``) of a file from a shared run
directory could run arbitrary code when ``risjam test``, ``plot`` or a resume reads it.  So every blob risjam writes is
checked to hold only tensors, ``None``, bools, ints, floats, strings and lists / tuples / str-keyed dicts of them
(:func:`save_blob`), and every blob it reads is loaded with ``weights_only=True`` (:func:`load_blob`): a file holding
anything else is refused with a one-line :class:`RisjamError` before any of its code can run.
"""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path
from typing import Any

import torch

from risjam.storage.atomic import atomic_write_bytes
from risjam.errors import RisjamError

_SCALARS = (type(None), bool, int, float, str)


def plain_data_problem(obj: Any, where: str = "") -> str | None:
    """Where ``obj`` holds something other than tensors and plain data (what ``weights_only=True`` loads), or None."""
    if isinstance(obj, torch.Tensor) or type(obj) in _SCALARS:
        return None
    if type(obj) in (list, tuple):
        return next((p for i, v in enumerate(obj) if (p := plain_data_problem(v, f"{where}[{i}]"))), None)
    if type(obj) is dict:
        for k, v in obj.items():
            if type(k) is not str:
                return f"{where} has a {type(k).__name__} key {k!r}"
            if (p := plain_data_problem(v, f"{where}/{k}")) is not None:
                return p
        return None
    return f"{where or 'the blob'} is a {type(obj).__module__}.{type(obj).__qualname__}"


def blob_bytes(blob: dict[str, Any]) -> bytes:
    """``blob`` serialised by ``torch.save``; a value that is not plain data is a bug (ValueError), caught here
    rather than by a later refusal to load the file."""
    problem = plain_data_problem(blob)
    if problem is not None:
        raise ValueError(f"not tensors and plain data: {problem}")
    buf = io.BytesIO()
    torch.save(blob, buf)
    return buf.getvalue()


def save_blob(path: str | os.PathLike, blob: dict[str, Any]) -> None:
    """Write :func:`blob_bytes` of ``blob`` atomically to ``path``."""
    atomic_write_bytes(path, blob_bytes(blob))


def _reason(exc: BaseException) -> str:
    """The line of torch's weights-only error that names the refused object (e.g. ``unsupported GLOBAL posix.system``),
    without its advice to retry with ``weights_only=False``."""
    lines = [" ".join(line.split()) for line in str(exc).splitlines() if line.strip()]
    named = [line for line in lines if "GLOBAL" in line or "nsupported" in line]
    return (named or lines or [type(exc).__name__])[-1][:200]


def load_blob(path: str | os.PathLike, what: str) -> dict[str, Any]:
    """``torch.load(path, weights_only=True)``: a file holding other objects (whose unpickling could run code) is
    refused, a truncated or corrupt one too, each with a one-line RisjamError naming ``what`` and the path."""
    path = Path(path)
    try:
        blob = torch.load(path, weights_only=True, map_location="cpu")
    except pickle.UnpicklingError as exc:
        if "GLOBAL" in str(exc):  # a well-formed pickle naming an object to import and call: refused unread
            raise RisjamError(f"refusing to load {what} {path}: it holds more than tensors and plain data, so "
                              f"loading it could run code ({_reason(exc)})") from None
        raise RisjamError(f"corrupt {what} {path}: not a file of tensors and plain data ({_reason(exc)})") from None
    except Exception as exc:  # torch raises many types for truncated or corrupt files
        raise RisjamError(f"corrupt {what} {path}: {' '.join(str(exc).split()) or type(exc).__name__}") from None
    if type(blob) is not dict:
        raise RisjamError(f"corrupt {what} {path}: holds a {type(blob).__name__}, not a dict")
    return blob
