"""The vehicle's parameter table: typed, range-checked, in a fixed order.

The order is the personality's, so PARAM_VALUE indices are stable for ground
stations.  A rejected set leaves the table unchanged and says why in one line.

Wire encoding of a value (PARAM_VALUE / PARAM_SET carry a float32), as each
stack does it and announces it in AUTOPILOT_VERSION:
* ``c_cast`` (ArduPilot, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST): the
  value converted to float, whatever the type (GCS_Param.cpp);
* ``bytewise`` (PX4, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE): an
  integer's int32 bytes copied into the float field, so EKF2_EV_CTRL = 3
  arrives as the float 4.2e-45 (mavlink_parameters.cpp); a PARAM_SET must
  carry the parameter's own type, or PX4 ignores it without an answer;
* ``float`` (the generic personality): every parameter REAL32.

Reboot-only parameters (``ParamSpec.reboot``): a set is stored and reported at
once, but ``store[name]`` — what the vehicle acts on — keeps the value it had
at boot until ``reboot()``.
"""

from __future__ import annotations

import dataclasses
import math
import struct

from sitl.wire import mavlink as M

REAL32, INT8, INT16, INT32 = (M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT8,
                              M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_INT32)  # fmt: skip
ENCODINGS = ("float", "bytewise", "c_cast")


class ParamError(ValueError):
    """A parameter name or value the vehicle refuses."""


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One parameter: default, accepted range, wire type, and whether it needs a reboot."""

    name: str  # at most 16 characters (MAVLink param_id)
    default: float
    min: float
    max: float
    doc: str
    type: int = REAL32  # MAV_PARAM_TYPE_*
    reboot: bool = False  # a new value takes effect only after a reboot

    @property
    def is_integer(self) -> bool:
        return self.type != REAL32


def specs_from_table(rows) -> tuple[ParamSpec, ...]:
    """ParamSpecs from rows (name, default, min, max, type, doc[, reboot])."""
    return tuple(
        ParamSpec(
            name,
            float(default),
            float(low),
            float(high),
            doc,
            type=kind,
            reboot=bool(rest and rest[0]),
        )  # fmt: skip
        for name, default, low, high, kind, doc, *rest in rows
    )


def encode_value(spec: ParamSpec, value: float, encoding: str) -> tuple[float, int]:
    """(param_value, param_type) of a PARAM_VALUE for this encoding."""
    if encoding == "float":
        return value, REAL32
    if encoding == "bytewise" and spec.is_integer:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], spec.type
    return value, spec.type


def decode_value(spec: ParamSpec, raw: float, param_type: int, encoding: str) -> float:
    """The value a PARAM_SET asks for; ParamError if the stack would ignore it."""
    if encoding == "bytewise":
        if param_type != spec.type:
            raise ParamError(f"{spec.name}: param type {param_type}, the parameter is {spec.type}")
        if spec.is_integer:
            return float(struct.unpack("<i", struct.pack("<f", raw))[0])
        return raw
    if encoding == "c_cast" and spec.is_integer and math.isfinite(raw):
        return float(round(raw))  # AP_Param::set_float rounds to the integer type
    return raw


class ParamStore:
    """Current values of a personality's parameters (stored, and as the vehicle acts on them)."""

    def __init__(self, specs: tuple[ParamSpec, ...], overrides: dict[str, float] | None = None):
        self._specs = {s.name: s for s in specs}
        self._order = [s.name for s in specs]
        self._stored = {s.name: s.default for s in specs}
        self._effective: dict[str, float] = {}
        for name, value in (overrides or {}).items():
            self.set(name, value)
        unset = [n for n, v in self._stored.items() if not math.isfinite(v)]
        if unset:
            raise ParamError(f"parameters without a value: {', '.join(unset)}")
        self._effective = dict(self._stored)

    def __getitem__(self, name: str) -> float:
        """The value the vehicle acts on (a reboot-only parameter: its value at boot)."""
        return self._effective[name]

    def __len__(self) -> int:
        return len(self._order)

    def stored(self, name: str) -> float:
        """The value a ground station reads back."""
        return self._stored[name]

    def names(self) -> list[str]:
        return list(self._order)

    def index(self, name: str) -> int:
        return self._order.index(name)

    def name_at(self, index: int) -> str:
        if not 0 <= index < len(self._order):
            raise ParamError(f"param index {index} out of range 0..{len(self._order) - 1}")
        return self._order[index]

    def spec(self, name: str) -> ParamSpec:
        if name not in self._specs:
            raise ParamError(f"unknown parameter {name!r}")
        return self._specs[name]

    def pending_reboot(self) -> list[str]:
        """Reboot-only parameters whose stored value is not yet in effect."""
        return [n for n in self._order if self._stored[n] != self._effective.get(n, math.nan)]

    def reboot(self) -> None:
        self._effective = dict(self._stored)

    def set(self, name: str, value: float) -> float:
        """Set and return the stored value; raise ParamError (table unchanged) if refused."""
        spec = self.spec(name)
        value = float(value)
        if not math.isfinite(value):
            raise ParamError(f"{name} = {value!r}: must be finite")
        if not spec.min <= value <= spec.max:
            raise ParamError(f"{name} = {value:g}: outside [{spec.min:g}, {spec.max:g}]")
        self._stored[name] = value
        if not spec.reboot:
            self._effective[name] = value
        return value

    def learn(self, name: str, value: float) -> None:
        """A value the vehicle itself found (MOT_THST_HOVER learning), clipped to the range."""
        spec = self.spec(name)
        clipped = min(max(float(value), spec.min), spec.max)
        self._stored[name] = self._effective[name] = clipped
