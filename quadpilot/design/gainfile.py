"""Gain files: one JSON file per design, readable by a person, checked on load.

A file records what made it (airframe name and content hash, interface,
loop rate, trim, weights, noise model, library versions) and everything the
runtime needs (discrete model, servo gain split into K_x, K_I, K_II, Kalman
matrices).  ``load_gains`` validates the format version, every matrix's shape
and finiteness, and — given the airframe in use — that the hash matches;
a mismatch raises ``GainFileMismatch`` unless ``force`` is set.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

FORMAT_VERSION = 1


class GainFileError(ValueError):
    """A gain file that is unreadable, corrupted or of the wrong shape."""


class GainFileMismatch(GainFileError):
    """A valid gain file made for a different airframe than the one in use."""


# name -> (rows, cols) with symbols: n states, m inputs, p outputs, r tracked, k integrators.
MATRICES = {
    "trim_x": ("N16",),
    "trim_u": ("m",),
    "A": ("n", "n"), "B": ("n", "m"), "C": ("p", "n"), "D": ("p", "m"),
    "Phi": ("n", "n"), "Gamma": ("n", "m"),
    "Kx": ("m", "n"), "KI": ("m", "rI"), "KII": ("m", "rII"),
    "input_limits": ("m",),
    "servo_Q": ("na", "na"), "servo_R": ("m", "m"),
    "kf_Qd": ("n", "n"), "kf_Rd": ("p", "p"), "kf_K": ("n", "p"),
    "kf_P_posterior": ("n", "n"), "kf_P_prior": ("n", "n"), "kf_L_predictor": ("n", "p"),
    "kf_G": ("n", "six"), "kf_W": ("six", "six"), "kf_V": ("p", "p"),
    "kf_L_continuous": ("n", "p"),
}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Gains:
    """Everything the runtime servo and estimator need, plus how it was made."""

    airframe_name: str
    airframe_hash: str
    interface: str
    n_integrators: int
    heading: bool
    loop_rate_hz: float
    state_indices: tuple[int, ...]
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_names: tuple[str, ...]
    input_units: tuple[str, ...]
    output_names: tuple[str, ...]
    output_units: tuple[str, ...]
    tracked_names: tuple[str, ...]
    matrices: dict[str, np.ndarray]
    weights: dict
    noise: dict
    poles: dict[str, list[complex]]
    versions: dict[str, str]

    @property
    def dt_s(self) -> float:
        return 1.0 / self.loop_rate_hz

    def __getitem__(self, name: str) -> np.ndarray:
        return self.matrices[name]

    def to_json(self) -> str:
        doc = {
            "format_version": FORMAT_VERSION,
            "airframe": {"name": self.airframe_name, "sha256": self.airframe_hash},
            "interface": self.interface,
            "n_integrators": self.n_integrators,
            "heading": self.heading,
            "loop_rate_hz": self.loop_rate_hz,
            "states": [
                {"index": i, "name": n, "unit": u}
                for i, n, u in zip(self.state_indices, self.state_names, self.state_units)
            ],
            "inputs": [{"name": n, "unit": u} for n, u in zip(self.input_names, self.input_units)],
            "outputs": [
                {"name": n, "unit": u} for n, u in zip(self.output_names, self.output_units)
            ],
            "tracked": list(self.tracked_names),
            "weights": self.weights,
            "noise": self.noise,
            "poles": {k: [[z.real, z.imag] for z in v] for k, v in self.poles.items()},
            "versions": self.versions,
            "matrices": {k: np.asarray(v).tolist() for k, v in self.matrices.items()},
        }
        return json.dumps(doc, indent=1, sort_keys=False) + "\n"


def save_gains(gains: Gains, path: str | Path) -> None:
    """Write atomically (temp file then rename), so a crash leaves no half file."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(gains.to_json())
    tmp.replace(path)


def _fail(path, what: str):
    raise GainFileError(f"gain file {path}: {what}")


def load_gains(path: str | Path, *, airframe_hash: str | None = None, force: bool = False) -> Gains:
    """Read and validate a gain file; refuse one made for another airframe."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        _fail(path, f"cannot read: {exc.strerror}")
    except json.JSONDecodeError as exc:
        _fail(path, f"not valid JSON: {exc.msg} at line {exc.lineno}")
    if not isinstance(doc, dict):
        _fail(path, "top level must be a JSON object")
    if doc.get("format_version") != FORMAT_VERSION:
        _fail(path, f"format_version = {doc.get('format_version')!r}, expected {FORMAT_VERSION}")
    try:
        states, inputs, outputs = doc["states"], doc["inputs"], doc["outputs"]
        n_int = doc["n_integrators"]
        tracked = list(doc["tracked"])
        raw = doc["matrices"]
        af = doc["airframe"]
        gains_kwargs = dict(
            airframe_name=str(af["name"]),
            airframe_hash=str(af["sha256"]),
            interface=str(doc["interface"]),
            n_integrators=int(n_int),
            heading=bool(doc["heading"]),
            loop_rate_hz=float(doc["loop_rate_hz"]),
            state_indices=tuple(int(s["index"]) for s in states),
            state_names=tuple(str(s["name"]) for s in states),
            state_units=tuple(str(s["unit"]) for s in states),
            input_names=tuple(str(s["name"]) for s in inputs),
            input_units=tuple(str(s["unit"]) for s in inputs),
            output_names=tuple(str(s["name"]) for s in outputs),
            output_units=tuple(str(s["unit"]) for s in outputs),
            tracked_names=tuple(str(t) for t in tracked),
            weights=dict(doc["weights"]),
            noise=dict(doc["noise"]),
            poles={k: [complex(a, b) for a, b in v] for k, v in doc["poles"].items()},
            versions=dict(doc["versions"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        _fail(path, f"missing or malformed field: {exc}")
    if gains_kwargs["interface"] not in ("direct", "attitude"):
        _fail(path, f"interface = {gains_kwargs['interface']!r}, expected direct or attitude")
    if n_int not in (0, 1, 2):
        _fail(path, f"n_integrators = {n_int!r}, expected 0, 1 or 2")
    rate = gains_kwargs["loop_rate_hz"]
    if not (math.isfinite(rate) and rate > 0):
        _fail(path, f"loop_rate_hz = {rate!r}, must be positive")
    n, m, p, r = len(states), len(inputs), len(outputs), len(tracked)
    dims = {"N16": 16, "n": n, "m": m, "p": p, "six": 6, "na": n + r * n_int,
            "rI": r if n_int >= 1 else 0, "rII": r if n_int == 2 else 0}  # fmt: skip
    matrices = {}
    for name, shape in MATRICES.items():
        if name not in raw:
            _fail(path, f"matrix {name} is missing")
        try:
            arr = np.array(raw[name], dtype=float)
        except (TypeError, ValueError):
            _fail(path, f"matrix {name} is not numeric")
        want = tuple(dims[s] for s in shape)
        if arr.size == 0 and 0 in want:
            arr = arr.reshape(want)
        if arr.shape != want:
            _fail(path, f"matrix {name} has shape {arr.shape}, expected {want}")
        if not np.all(np.isfinite(arr)):
            _fail(path, f"matrix {name} has non-finite entries")
        matrices[name] = arr
    gains = Gains(matrices=matrices, **gains_kwargs)
    if airframe_hash is not None and gains.airframe_hash != airframe_hash and not force:
        raise GainFileMismatch(
            f"gain file {path}: made for airframe {gains.airframe_name!r} "
            f"(sha256 {gains.airframe_hash[:12]}…), not the one in use "
            f"(sha256 {airframe_hash[:12]}…); regenerate with `quadpilot gains` or pass --force"
        )
    return gains
