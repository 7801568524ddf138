"""The gain file: the typed contract between the offline design and the runtime.

One JSON file per design, readable by a person, checked on load.  In memory
it is a frozen ``Gains`` whose matrices are grouped by who uses them — the
design model (``model``), the servo law (``servo``), the Kalman filter
(``kalman``) — and how the design was made (``provenance``).  Every array is
read-only, so the runtime shares them without defensive copies; signals are
addressed by name through maps built once (``state_row["X"]``,
``input_row["thrust"]``).

``load_gains`` validates the format version, every matrix's shape and
finiteness, and — given the airframe in use — that the airframe hash
matches; a mismatch raises ``GainFileMismatch`` unless ``force`` is set.
Nothing here imports the design code: the runtime loads gain files without
python-control.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path

import numpy as np

from quadpilot.errors import UserError
from quadpilot.model import state as S

FORMAT_VERSION = 1
INTERFACES = ("direct", "attitude")
_ZOH_RTOL, _ZOH_ATOL = 1e-6, 1e-9  # Φ, Γ against the hold of A, B at the file's rate


class GainFileError(UserError, ValueError):
    """A gain file that is unreadable, corrupted or of the wrong shape."""


class GainFileMismatch(GainFileError):
    """A valid gain file made for a different airframe than the one in use."""


def _frozen(a) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.flags.writeable = False
    return arr


@dataclasses.dataclass(frozen=True, eq=False)
class LinearModel:
    """The design model at trim: ẋ = A x + B u, y = C x + D u (deviations), and its
    zero-order-hold discretization x⁺ = Φ x + Γ u at the loop rate."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Phi: np.ndarray
    Gamma: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class ServoGains:
    """u = u_trim − K_x (x̂ − I_rᵀ r) − K_I e_I − K_II e_II, saturated at ±input_limits;
    Q and R are the discrete LQ weights that made the gains."""

    Kx: np.ndarray
    KI: np.ndarray  # (m, r) or (m, 0) without the integrator
    KII: np.ndarray
    input_limits: np.ndarray
    Q: np.ndarray
    R: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class KalmanGains:
    """The discrete filter (Qd, Rd, its stationary gain and covariances) and the
    continuous noise model it was designed from (G, W, V)."""

    Qd: np.ndarray
    Rd: np.ndarray
    K: np.ndarray  # stationary filter gain
    P_posterior: np.ndarray
    P_prior: np.ndarray
    L_predictor: np.ndarray
    G: np.ndarray
    W: np.ndarray
    V: np.ndarray
    L_continuous: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class Provenance:
    """What made the design: airframe, weights, noise model, poles, library versions;
    the design's name, the flight-controller loop it was linearized through, its
    stability margins at the plant input (quadpilot.design.margins) and a digest of
    everything that went into it (unchanged digest: the same design)."""

    airframe_name: str
    airframe_hash: str
    weights: dict
    noise: dict
    poles: dict[str, list[complex]]
    versions: dict[str, str]
    design_name: str = ""
    fc_loop: dict = dataclasses.field(default_factory=dict)
    margins: dict = dataclasses.field(default_factory=dict)
    digest: str = ""


# On-disk matrix name -> (group, field, shape symbols): n states, m inputs, p outputs,
# N16 the full state, six noise inputs, na augmented states, rI/rII integrator widths.
_MATRICES = {
    "trim_x": (None, "trim_x", ("N16",)),
    "trim_u": (None, "trim_u", ("m",)),
    "A": ("model", "A", ("n", "n")), "B": ("model", "B", ("n", "m")),
    "C": ("model", "C", ("p", "n")), "D": ("model", "D", ("p", "m")),
    "Phi": ("model", "Phi", ("n", "n")), "Gamma": ("model", "Gamma", ("n", "m")),
    "Kx": ("servo", "Kx", ("m", "n")), "KI": ("servo", "KI", ("m", "rI")),
    "KII": ("servo", "KII", ("m", "rII")), "input_limits": ("servo", "input_limits", ("m",)),
    "servo_Q": ("servo", "Q", ("na", "na")), "servo_R": ("servo", "R", ("m", "m")),
    "kf_Qd": ("kalman", "Qd", ("n", "n")), "kf_Rd": ("kalman", "Rd", ("p", "p")),
    "kf_K": ("kalman", "K", ("n", "p")),
    "kf_P_posterior": ("kalman", "P_posterior", ("n", "n")),
    "kf_P_prior": ("kalman", "P_prior", ("n", "n")),
    "kf_L_predictor": ("kalman", "L_predictor", ("n", "p")),
    "kf_G": ("kalman", "G", ("n", "six")), "kf_W": ("kalman", "W", ("six", "six")),
    "kf_V": ("kalman", "V", ("p", "p")),
    "kf_L_continuous": ("kalman", "L_continuous", ("n", "p")),
}  # fmt: skip
_GROUPS = {"model": LinearModel, "servo": ServoGains, "kalman": KalmanGains}


@dataclasses.dataclass(frozen=True, eq=False)
class Gains:
    """Everything the runtime estimator and servo need, and how it was made.

    States are the design's reduced state, as deviations from trim; their
    positions in the full 16-state vector are ``state_indices``.
    """

    interface: str  # "direct" or "attitude"
    n_integrators: int
    heading: bool  # psi is a state and tracked
    loop_rate_hz: float
    state_indices: tuple[int, ...]
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_names: tuple[str, ...]
    input_units: tuple[str, ...]
    output_names: tuple[str, ...]
    output_units: tuple[str, ...]
    tracked_names: tuple[str, ...]
    trim_x: np.ndarray  # (16,) the full trim state
    trim_u: np.ndarray  # (m,) the trim input, interface units
    model: LinearModel
    servo: ServoGains
    kalman: KalmanGains
    provenance: Provenance

    def __post_init__(self):
        for name in ("trim_x", "trim_u"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        for group in _GROUPS:
            old = getattr(self, group)
            fields = {f.name: _frozen(getattr(old, f.name)) for f in dataclasses.fields(old)}
            object.__setattr__(self, group, type(old)(**fields))

    @property
    def dt_s(self) -> float:
        return 1.0 / self.loop_rate_hz

    @property
    def airframe_hash(self) -> str:
        return self.provenance.airframe_hash

    @functools.cached_property
    def state_row(self) -> dict[str, int]:
        """State name -> row of the reduced state."""
        return {n: i for i, n in enumerate(self.state_names)}

    @functools.cached_property
    def input_row(self) -> dict[str, int]:
        """Input name -> row of the input vector (e.g. "thrust")."""
        return {n: i for i, n in enumerate(self.input_names)}

    @functools.cached_property
    def output_row(self) -> dict[str, int]:
        """Measured output name -> row of C."""
        return {n: i for i, n in enumerate(self.output_names)}

    @functools.cached_property
    def tracked_rows(self) -> tuple[int, ...]:
        """Rows of the reduced state that the servo tracks (I_r)."""
        return tuple(self.state_row[n] for n in self.tracked_names)

    @functools.cached_property
    def trim_state(self) -> np.ndarray:
        """The trim of the reduced state (absolute), read-only."""
        return _frozen(self.trim_x[list(self.state_indices)])

    def trim_of(self, name: str) -> float:
        """The trim value of a state by name (any of the 16)."""
        return float(self.trim_x[S.STATE_NAMES.index(name)])

    def matrices(self) -> dict[str, np.ndarray]:
        """Every matrix by its on-disk name (for comparing two gain files)."""
        out = {}
        for key, (group, field, _) in _MATRICES.items():
            out[key] = getattr(self if group is None else getattr(self, group), field)
        return out

    def to_json(self) -> str:
        p = self.provenance
        doc = {
            "format_version": FORMAT_VERSION,
            "airframe": {"name": p.airframe_name, "sha256": p.airframe_hash},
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
            "weights": p.weights,
            "noise": p.noise,
            "poles": {k: [[z.real, z.imag] for z in v] for k, v in p.poles.items()},
            "versions": p.versions,
            "design": {"name": p.design_name, "digest": p.digest},
            "fc_loop": p.fc_loop,
            "margins": p.margins,
            "matrices": {k: v.tolist() for k, v in self.matrices().items()},
        }
        return json.dumps(doc, indent=1, sort_keys=False) + "\n"


_SIGNATURE = ("interface", "n_integrators", "heading", "loop_rate_hz", "state_indices",
              "state_names", "input_names", "output_names", "tracked_names")  # fmt: skip


def differences(a: Gains, b: Gains, *, rtol: float, atol: float) -> list[str]:
    """What differs between two designs: signature fields and signal names exactly,
    matrices beyond the tolerance (by their on-disk names)."""
    fields = [f for f in _SIGNATURE if getattr(a, f) != getattr(b, f)]
    if fields:
        return fields  # matrices of other shapes or meanings are not comparable
    ma, mb = a.matrices(), b.matrices()
    return [k for k in ma if not np.allclose(ma[k], mb[k], rtol=rtol, atol=atol)]


def save_gains(gains: Gains, path: str | Path) -> None:
    """Write atomically (temp file then rename), so a crash leaves no half file."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(gains.to_json())
    tmp.replace(path)


def _fail(path, what: str):
    raise GainFileError(f"gain file {path}: {what}")


def _names_problem(g: Gains) -> str | None:
    """Names that contradict the model: a state at another index, an input list that is
    not the interface's, an output whose row of C measures another state."""
    from quadpilot.model.inputs import ATTITUDE_SETPOINT_NAMES, PILOT_COMMAND_NAMES

    for index, name, unit in zip(g.state_indices, g.state_names, g.state_units):
        if not (0 <= index < S.N_STATES) or S.STATE_NAMES[index] != name:
            return f"state {name!r} at index {index} is not the model's"
        if S.STATE_UNITS[index] != unit:
            return f"state {name!r} has unit {unit!r}, expected {S.STATE_UNITS[index]!r}"
    want = PILOT_COMMAND_NAMES if g.interface == "direct" else ATTITUDE_SETPOINT_NAMES
    if g.input_names != want:
        return f"inputs {list(g.input_names)} are not the {g.interface} interface's {list(want)}"
    for i, name in enumerate(g.output_names):
        if name not in g.state_row:
            return f"output {name!r} is not a state of the design"
        if int(np.argmax(np.abs(g.model.C[i]))) != g.state_row[name]:
            measured = g.state_names[int(np.argmax(np.abs(g.model.C[i])))]
            return f"output {name!r}: its row of C measures {measured!r}"
    heading = ("psi",) if g.heading else ()
    if g.tracked_names != ("X", "Y", "Z") + heading:
        return f"tracked {list(g.tracked_names)}, expected {['X', 'Y', 'Z', *heading]}"
    return None


def _rate_problem(g: Gains) -> str | None:
    """Φ and Γ must be the zero-order hold of A and B at the file's loop rate."""
    from scipy.linalg import expm

    n, m = g.model.B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = g.model.A, g.model.B
    held = expm(block * g.dt_s)
    close = dict(rtol=_ZOH_RTOL, atol=_ZOH_ATOL)
    if not (np.allclose(held[:n, :n], g.model.Phi, **close)
            and np.allclose(held[:n, n:], g.model.Gamma, **close)):  # fmt: skip
        return (f"Phi and Gamma are not A and B held for 1/{g.loop_rate_hz:g} s: "
                "loop_rate_hz does not match the matrices")  # fmt: skip
    return None


def _stability_problem(g: Gains) -> str | None:
    """The file's own discrete loops must be stable: the servo on the augmented plant
    (the runtime's forward-Euler integrators) and the filter's error dynamics."""
    Phi, Gamma, dt = g.model.Phi, g.model.Gamma, g.dt_s
    n, k, r = Phi.shape[0], g.n_integrators, len(g.tracked_names)
    na = n + k * r
    A = np.eye(na)
    A[:n, :n] = Phi
    Ir = np.zeros((r, n))
    Ir[np.arange(r), list(g.tracked_rows)] = 1.0
    if k >= 1:
        A[n : n + r, :n] = -dt * Ir
    if k == 2:
        A[n + r :, n : n + r] = dt * np.eye(r)
    B = np.zeros((na, Gamma.shape[1]))
    B[:n] = Gamma
    K = np.hstack([g.servo.Kx, g.servo.KI, g.servo.KII])
    servo = float(np.max(np.abs(np.linalg.eigvals(A - B @ K))))
    observer = float(np.max(np.abs(np.linalg.eigvals(Phi @ (np.eye(n) - g.kalman.K @ g.model.C)))))
    if servo >= 1.0:
        return f"the servo loop is unstable (largest |eigenvalue| {servo:.6g} >= 1)"
    if observer >= 1.0:
        return f"the Kalman filter is unstable (largest |eigenvalue| {observer:.6g} >= 1)"
    return None


def load_gains(path: str | Path, *, airframe_hash: str | None = None, force: bool = False) -> Gains:
    """Read and validate a gain file; refuse one made for another airframe."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        _fail(path, f"cannot read: {exc.strerror}")
    except UnicodeDecodeError as exc:
        _fail(path, f"not UTF-8 text (byte {exc.start})")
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
        fields = dict(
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
        )
        provenance = Provenance(
            airframe_name=str(af["name"]),
            airframe_hash=str(af["sha256"]),
            weights=dict(doc["weights"]),
            noise=dict(doc["noise"]),
            poles={k: [complex(a, b) for a, b in v] for k, v in doc["poles"].items()},
            versions=dict(doc["versions"]),
            design_name=str(doc.get("design", {}).get("name", "")),
            fc_loop=dict(doc.get("fc_loop", {})),
            margins=dict(doc.get("margins", {})),
            digest=str(doc.get("design", {}).get("digest", "")),
        )
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        _fail(path, f"missing or malformed field: {exc}")
    if fields["interface"] not in INTERFACES:
        _fail(path, f"interface = {fields['interface']!r}, expected direct or attitude")
    if n_int not in (0, 1, 2):
        _fail(path, f"n_integrators = {n_int!r}, expected 0, 1 or 2")
    rate = fields["loop_rate_hz"]
    if not (math.isfinite(rate) and rate > 0):
        _fail(path, f"loop_rate_hz = {rate!r}, must be positive")
    if not isinstance(raw, dict):
        _fail(path, "matrices must be a JSON object")
    n, m, p, r = len(states), len(inputs), len(outputs), len(tracked)
    dims = {"N16": S.N_STATES, "n": n, "m": m, "p": p, "six": 6, "na": n + r * n_int,
            "rI": r if n_int >= 1 else 0, "rII": r if n_int == 2 else 0}  # fmt: skip
    groups: dict[str | None, dict[str, np.ndarray]] = {None: {}, **{g: {} for g in _GROUPS}}
    for key, (group, field, shape) in _MATRICES.items():
        if key not in raw:
            _fail(path, f"matrix {key} is missing")
        try:
            arr = np.array(raw[key], dtype=float)
        except (TypeError, ValueError):
            _fail(path, f"matrix {key} is not numeric")
        want = tuple(dims[s] for s in shape)
        if arr.size == 0 and 0 in want:
            arr = arr.reshape(want)
        if arr.shape != want:
            _fail(path, f"matrix {key} has shape {arr.shape}, expected {want}")
        if not np.all(np.isfinite(arr)):
            _fail(path, f"matrix {key} has non-finite entries")
        groups[group][field] = arr
    gains = Gains(
        **fields, **groups[None], provenance=provenance,
        **{g: cls(**groups[g]) for g, cls in _GROUPS.items()},
    )  # fmt: skip
    for check in (_names_problem, _rate_problem, _stability_problem):  # names first: the
        problem = check(gains)  # later checks look signals up by name
        if problem:
            _fail(path, problem)
    if airframe_hash is not None and gains.airframe_hash != airframe_hash and not force:
        raise GainFileMismatch(
            f"gain file {path}: made for airframe {provenance.airframe_name!r} "
            f"(sha256 {gains.airframe_hash[:12]}…), not the one in use "
            f"(sha256 {airframe_hash[:12]}…); design for it with `quadpilot gains --airframe "
            "FILE --out DIR`, or leave out --gains to design now"
        )
    return gains
