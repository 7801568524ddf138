"""Where results go: an output directory, made if missing or refused in one line.

Every command that writes files (logs, plots, gain files, reports) takes its
directory through ``output_dir``, so a path that is a file, or one the user
may not write, is a ``UserError`` naming the flag before anything is flown
or computed.
"""

from __future__ import annotations

import os

from quadpilot.errors import UserError


class OutputDirError(UserError):
    """An output directory that cannot be made or written."""


def output_dir(path: str | os.PathLike, flag: str) -> str:
    """``path`` as a directory that exists and is writable; ``OutputDirError`` if not."""
    path = os.fspath(path)
    try:
        os.makedirs(path, exist_ok=True)
    except FileExistsError:
        raise OutputDirError(f"{flag} {path}: a file is in the way, not a directory") from None
    except OSError as exc:
        raise OutputDirError(f"{flag} {path}: cannot make it: {exc.strerror}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputDirError(f"{flag} {path}: not writable")
    return path
