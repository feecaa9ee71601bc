"""The one exception type for problems a user can fix (bad config, missing file, corrupt CSV).

The CLI prints these as a single line and exits non-zero; any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

from typing import Iterable


class RisjamError(Exception):
    """A user-facing error: the message names the offending key, file or value."""


def did_you_mean(word: str, known: Iterable[str]) -> str:
    """``" (did you mean 'zeta'?)"`` for the closest of ``known`` to a mistyped ``word`` (difflib), else ``""``."""
    import difflib

    close = difflib.get_close_matches(word, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""
