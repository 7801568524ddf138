"""A design's digest: everything that goes into a gain file and its report, hashed.

Same digest, same files: ``quadpilot gains`` skips a design whose committed
gain file carries its digest and whose report is there, so a run after an
unrelated change costs neither a design nor python-control's import.  The
digest covers the airframe, the design's options, the FC loop, the versions
of numpy, scipy, python-control and matplotlib, and the source of every
module a design or its report is computed with (quadpilot/design but the
identification, which no design imports; model; gainfile).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent
SOURCES = ("design/*.py", "model/*.py", "gainfile.py", "errors.py")
NOT_DESIGN = ("design/identify.py",)
LIBRARIES = ("numpy", "scipy", "control", "matplotlib")


def code_digest() -> bytes:
    """The source files' and libraries' part of every digest (computed once per run)."""
    h = hashlib.sha256()
    for pattern in SOURCES:
        for path in sorted(PACKAGE.glob(pattern)):
            if path.relative_to(PACKAGE).as_posix() in NOT_DESIGN:
                continue
            h.update(path.relative_to(PACKAGE).as_posix().encode())
            h.update(path.read_bytes())
    for lib in LIBRARIES:
        h.update(f"{lib} {importlib.metadata.version(lib)}".encode())
    return h.digest()


def design_digest(airframe_hash: str, options: dict, fc_loop_text: str, sources: bytes) -> str:
    """sha256 of one design's inputs; ``sources`` is ``code_digest()``'s value."""
    h = hashlib.sha256(sources)
    h.update(airframe_hash.encode())
    h.update(repr(sorted(options.items())).encode())
    h.update(fc_loop_text.encode())
    return h.hexdigest()
