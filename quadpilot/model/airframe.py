"""Airframe files: TOML in human units, validated into a frozen dataclass in SI.

Every key is required and every unknown key is an error, so a typo can never
silently fall back to a default.  Degrees and RPM appear only in the file;
``Airframe`` holds radians and rad/s.  ``content_hash`` identifies the physics
(not the formatting) so gain files can refuse an airframe they were not made for.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from quadpilot.errors import UserError

GRAVITY_M_S2 = 9.80665
RPM_TO_RAD_S = 2.0 * math.pi / 60.0
DEFAULT_AIRFRAME = "hummingbird"


class AirframeError(UserError, ValueError):
    """An airframe file that is missing, malformed or physically impossible."""


# section -> key -> (kind, rule); kinds: "str", "int", "float", "vec3", "mat3".
_SCHEMA: dict[str, dict[str, tuple[str, str]]] = {
    "": {"name": ("str", "nonempty"), "description": ("str", "any")},
    "body": {
        "mass_kg": ("float", "positive"),
        "inertia_kg_m2": ("mat3", "inertia"),
        "drag_coeff_n_s2_per_m2": ("vec3", "nonnegative"),
    },
    "geometry": {
        "frame": ("str", "frame"),
        "arm_length_m": ("float", "positive"),
        "rotor_height_m": ("float", "any"),
    },
    "rotor": {
        "blades": ("int", "blades"),
        "thrust_coeff_n_per_rad2_s2": ("float", "positive"),
        "torque_coeff_nm_per_rad2_s2": ("float", "positive"),
        "inertia_kg_m2": ("float", "nonnegative"),
        "drag_coeff_kg_per_rad": ("float", "nonnegative"),
        "inflow_coeff_kg_per_rad": ("float", "nonnegative"),
        "flap_coeff_kg_m_per_rad": ("float", "nonnegative"),
        "speed_min_rpm": ("float", "nonnegative"),
        "speed_max_rpm": ("float", "positive"),
        "motor_time_constant_s": ("float", "positive"),
    },
    "attitude_loop": {
        "angle_bandwidth_rad_s": ("float", "positive"),
        "rate_bandwidth_rad_s": ("float", "positive"),
        "yaw_rate_bandwidth_rad_s": ("float", "positive"),
        "max_tilt_deg": ("float", "tilt"),
    },
}


@dataclasses.dataclass(frozen=True)
class Airframe:
    """A quadrotor's physical parameters in SI units (see the TOML files for sources)."""

    name: str
    description: str
    mass_kg: float
    inertia_kg_m2: tuple[tuple[float, float, float], ...]
    body_drag_coeff_n_s2_per_m2: tuple[float, float, float]
    frame: str
    arm_length_m: float
    rotor_height_m: float
    blades: int
    thrust_coeff_n_per_rad2_s2: float
    torque_coeff_nm_per_rad2_s2: float
    rotor_inertia_kg_m2: float
    rotor_drag_coeff_kg_per_rad: float
    rotor_inflow_coeff_kg_per_rad: float
    rotor_flap_coeff_kg_m_per_rad: float
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float
    motor_time_constant_s: float
    angle_bandwidth_rad_s: float
    rate_bandwidth_rad_s: float
    yaw_rate_bandwidth_rad_s: float
    max_tilt_rad: float

    @property
    def inertia(self) -> np.ndarray:
        """Body inertia tensor about the CG in FRD axes, kg m²."""
        return np.array(self.inertia_kg_m2, dtype=float)

    @property
    def rotor_positions_m(self) -> np.ndarray:
        """Rotor hub positions (4×3, FRD, m) in ArduPilot's motor order.

        '+': 1 right, 2 left, 3 front, 4 back.  'x': 1 front-right,
        2 back-left, 3 front-left, 4 back-right.  Hubs sit ``rotor_height_m``
        above the CG (negative z in FRD).
        """
        d, h = self.arm_length_m, self.rotor_height_m
        if self.frame == "+":
            xy = [(0.0, d), (0.0, -d), (d, 0.0), (-d, 0.0)]
        else:
            c = d / math.sqrt(2.0)
            xy = [(c, c), (-c, -c), (c, -c), (-c, c)]
        return np.array([[x, y, -h] for x, y in xy])

    @property
    def rotor_spin(self) -> np.ndarray:
        """Spin direction of each rotor about body +z (down): +1 CW, -1 CCW seen from above.

        ArduPilot's quad layouts: motors 1 and 2 turn CCW, 3 and 4 CW.
        """
        return np.array([-1.0, -1.0, 1.0, 1.0])

    @property
    def max_thrust_n(self) -> float:
        """Total thrust with every rotor at its top speed, N."""
        return 4.0 * self.thrust_coeff_n_per_rad2_s2 * self.rotor_speed_max_rad_s**2

    @property
    def weight_n(self) -> float:
        return self.mass_kg * GRAVITY_M_S2

    def content_hash(self) -> str:
        """SHA-256 of the physical values (formatting and comments do not count)."""
        values = dataclasses.asdict(self)
        values.pop("description")
        blob = json.dumps(values, sort_keys=True, separators=(",", ":"), default=float)
        return hashlib.sha256(blob.encode()).hexdigest()

    def scaled(self, *, mass: float = 1.0, inertia: float = 1.0) -> Airframe:
        """The same airframe with mass and inertia scaled (for model-error studies)."""
        if not (mass > 0 and inertia > 0 and math.isfinite(mass) and math.isfinite(inertia)):
            raise AirframeError(f"scale factors must be positive and finite: {mass=}, {inertia=}")
        rows = tuple(tuple(inertia * v for v in row) for row in self.inertia_kg_m2)
        return dataclasses.replace(
            self,
            name=f"{self.name} (mass x{mass:g}, inertia x{inertia:g})",
            mass_kg=self.mass_kg * mass,
            inertia_kg_m2=rows,
        )


def default_airframe_path() -> Path:
    """The airframe shipped with the package."""
    return Path(str(resources.files("quadpilot") / "airframes" / f"{DEFAULT_AIRFRAME}.toml"))


def load_airframe(path: str | Path | None = None) -> Airframe:
    """Read and validate an airframe TOML file (default: the shipped Hummingbird)."""
    path = Path(path) if path is not None else default_airframe_path()
    try:
        text = path.read_text()
    except OSError as exc:
        raise AirframeError(f"airframe {path}: cannot read: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"airframe {path}: not valid TOML: {exc}") from None
    return airframe_from_dict(data, source=str(path))


def airframe_from_dict(data: dict, *, source: str = "<dict>") -> Airframe:
    """Validate a parsed airframe table; errors name the key and the value."""
    v = _Validator(source)
    for key in data:
        if key not in _SCHEMA[""] and (key == "" or key not in _SCHEMA):
            v.fail(key, data[key], "unknown key")
    got = {}
    for section, keys in _SCHEMA.items():
        table = data if section == "" else data.get(section)
        if table is None:
            v.fail(section, "missing", "required section")
        if not isinstance(table, dict):
            v.fail(section, table, "must be a table")
        if section:
            for key in table:
                if key not in keys:
                    v.fail(f"{section}.{key}", table[key], "unknown key")
        for key, (kind, rule) in keys.items():
            full = f"{section}.{key}" if section else key
            if key not in table:
                v.fail(full, "missing", "required key")
            got[full] = v.check(full, table[key], kind, rule)

    af = Airframe(
        name=got["name"],
        description=got["description"],
        mass_kg=got["body.mass_kg"],
        inertia_kg_m2=got["body.inertia_kg_m2"],
        body_drag_coeff_n_s2_per_m2=got["body.drag_coeff_n_s2_per_m2"],
        frame=got["geometry.frame"],
        arm_length_m=got["geometry.arm_length_m"],
        rotor_height_m=got["geometry.rotor_height_m"],
        blades=got["rotor.blades"],
        thrust_coeff_n_per_rad2_s2=got["rotor.thrust_coeff_n_per_rad2_s2"],
        torque_coeff_nm_per_rad2_s2=got["rotor.torque_coeff_nm_per_rad2_s2"],
        rotor_inertia_kg_m2=got["rotor.inertia_kg_m2"],
        rotor_drag_coeff_kg_per_rad=got["rotor.drag_coeff_kg_per_rad"],
        rotor_inflow_coeff_kg_per_rad=got["rotor.inflow_coeff_kg_per_rad"],
        rotor_flap_coeff_kg_m_per_rad=got["rotor.flap_coeff_kg_m_per_rad"],
        rotor_speed_min_rad_s=got["rotor.speed_min_rpm"] * RPM_TO_RAD_S,
        rotor_speed_max_rad_s=got["rotor.speed_max_rpm"] * RPM_TO_RAD_S,
        motor_time_constant_s=got["rotor.motor_time_constant_s"],
        angle_bandwidth_rad_s=got["attitude_loop.angle_bandwidth_rad_s"],
        rate_bandwidth_rad_s=got["attitude_loop.rate_bandwidth_rad_s"],
        yaw_rate_bandwidth_rad_s=got["attitude_loop.yaw_rate_bandwidth_rad_s"],
        max_tilt_rad=math.radians(got["attitude_loop.max_tilt_deg"]),
    )
    # Cross-key physics: the rotors must be able to lift the vehicle and
    # the rate loop must be faster than the angle loop it serves.
    if af.rotor_speed_max_rad_s <= af.rotor_speed_min_rad_s:
        v.fail("rotor.speed_max_rpm", data["rotor"]["speed_max_rpm"], "must exceed speed_min_rpm")
    if af.max_thrust_n <= af.weight_n:
        v.fail(
            "rotor.speed_max_rpm",
            data["rotor"]["speed_max_rpm"],
            f"max thrust {af.max_thrust_n:.3g} N cannot lift weight {af.weight_n:.3g} N",
        )
    if af.rate_bandwidth_rad_s <= af.angle_bandwidth_rad_s:
        v.fail(
            "attitude_loop.rate_bandwidth_rad_s",
            af.rate_bandwidth_rad_s,
            "must exceed angle_bandwidth_rad_s",
        )
    return af


class _Validator:
    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, value, reason: str):
        raise AirframeError(f"airframe {self.source}: {key} = {value!r}: {reason}")

    def number(self, key: str, value) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, value, "must be a number")
        if not math.isfinite(value):
            self.fail(key, value, "must be finite")
        return float(value)

    def check(self, key: str, value, kind: str, rule: str):
        if kind == "str":
            if not isinstance(value, str):
                self.fail(key, value, "must be a string")
            if rule == "nonempty" and not value.strip():
                self.fail(key, value, "must not be empty")
            if rule == "frame" and value not in ("+", "x"):
                self.fail(key, value, "must be '+' or 'x'")
            return value
        if kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(key, value, "must be an integer")
            if rule == "blades" and value != 2:
                self.fail(key, value, "the gyroscopic model is for two-bladed rotors")
            return value
        if kind == "float":
            x = self.number(key, value)
            if rule == "positive" and x <= 0:
                self.fail(key, value, "must be > 0")
            if rule == "nonnegative" and x < 0:
                self.fail(key, value, "must be >= 0")
            if rule == "tilt" and not 0 < x < 90:
                self.fail(key, value, "must be between 0 and 90 degrees")
            return x
        if kind == "vec3":
            if not isinstance(value, list) or len(value) != 3:
                self.fail(key, value, "must be a list of 3 numbers")
            xs = tuple(self.number(key, x) for x in value)
            if rule == "nonnegative" and min(xs) < 0:
                self.fail(key, value, "must be >= 0")
            return xs
        # mat3: a symmetric, positive-definite inertia obeying the triangle inequality
        if not isinstance(value, list) or len(value) != 3:
            self.fail(key, value, "must be a 3x3 list of lists")
        for row in value:
            if not isinstance(row, list) or len(row) != 3:
                self.fail(key, value, "must be a 3x3 list of lists")
        m = np.array([[self.number(key, x) for x in row] for row in value])
        if not np.allclose(m, m.T, rtol=0, atol=1e-12 * np.abs(m).max()):
            self.fail(key, value, "must be symmetric")
        eig = np.linalg.eigvalsh(m)
        if eig.min() <= 0:
            self.fail(key, value, "must be positive definite")
        a, b, c = eig
        if a + b < c * (1 - 1e-9):
            self.fail(key, value, "principal moments violate the triangle inequality")
        return tuple(tuple(float(x) for x in row) for row in m)
