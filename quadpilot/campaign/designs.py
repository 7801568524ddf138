"""A campaign's designs as gain files: loaded, or designed now and saved, then hashed.

Every design ends up as a file, so a case's key can name the gain file's
hash and ``quadpilot simulate --gains FILE`` can fly exactly what the
campaign flew.  The ``Gains`` a worker receives are read back from that
file, not the designer's in-memory arrays.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

from quadpilot.gainfile import GainFileError, Gains, load_gains, save_gains
from quadpilot.model.airframe import Airframe

from .spec import CampaignSpec, DesignSpec, SpecError


@dataclasses.dataclass(frozen=True)
class Design:
    name: str
    gains: Gains
    gains_path: Path
    gains_sha256: str


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def resolve_designs(spec: CampaignSpec, airframe: Airframe, designs_dir: Path) -> list[Design]:
    """Each design of ``spec`` as a checked gain file; designed ones go to ``designs_dir``."""
    return [_resolve(spec, d, airframe, designs_dir) for d in spec.designs]


def _resolve(spec: CampaignSpec, d: DesignSpec, airframe: Airframe, designs_dir: Path) -> Design:
    path = d.gains_path
    if path is None:
        path = designs_dir / f"{d.name}.json"
        _design_to(path, d, airframe, spec)
    try:
        gains = load_gains(path, airframe_hash=airframe.content_hash())
    except GainFileError as exc:
        raise SpecError(f"campaign spec {spec.path}: [designs.{d.name}]: {exc}") from None
    return Design(d.name, gains, path, file_sha256(path))


def _design_to(path: Path, d: DesignSpec, airframe: Airframe, spec: CampaignSpec) -> None:
    """Design now; rewrite the file only when it changes, so its hash stays for --resume."""
    from quadpilot.design.pipeline import design_gains

    try:
        gains = design_gains(airframe, **d.options)
    except ValueError as exc:
        raise SpecError(f"campaign spec {spec.path}: [designs.{d.name}]: {exc}") from None
    if path.exists() and path.read_text() == gains.to_json():
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    save_gains(gains, path)
