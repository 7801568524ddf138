"""The SITL's start-up options, each default in one place.

Runtime-tunable values (stream rates, noise, timeouts) are parameters of the
personality (sitl/personality.py); ``params`` here only overrides their
initial values.  Presets expand to parameter overrides, explicit ``params``
win over presets.  Links: ``connection`` and ``connections`` (connection
strings, sitl/transport.py); none given — where the personality's stack
listens by default.
"""

from __future__ import annotations

import dataclasses
import math

from quadpilot.link.signing import SigningKey
from quadpilot.model.airframe import AirframeError, load_airframe
from quadpilot.model.fc_loop import FcLoopError, resolve_fc_loop
from quadpilot.model.plant import DEFAULT_PHYSICS_DT_S
from sitl.personalities import PERSONALITIES
from sitl.sensors import NOISE_PRESETS, WIND_PRESETS
from sitl.transport import Endpoint, parse_connection

CLOCKS = ("realtime", "lockstep", "fast")
STARTS = ("ground", "hover")


class ConfigError(ValueError):
    """An option value the SITL cannot run with."""


@dataclasses.dataclass(frozen=True)
class SitlConfig:
    connection: str | None = None  # one link; None and no ``connections``: the personality's
    connections: tuple[str, ...] = ()  # further links
    clock: str = "realtime"  # realtime | lockstep | fast (free-running, no waiting)
    physics_dt_s: float = DEFAULT_PHYSICS_DT_S
    start: str = "ground"  # ground | hover (hover trim, disarmed)
    start_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_yaw_rad: float = 0.0
    seed: int = 0
    personality: str = "generic"
    airframe_path: str | None = None
    noise: str = "none"
    wind: str = "none"
    params: dict[str, float] = dataclasses.field(default_factory=dict)
    duration_s: float | None = None  # stop after this much simulated time
    system_id: int = 1
    component_id: int = 1
    # The attitude loop: a built-in name or an FC-loop file; None: the personality's.
    fc_loop: str | None = None
    # MAVLink 2 signing (sitl/signing.py): None signs nothing and checks nothing.
    signing_key: SigningKey | None = None
    # Systems that may always command, besides the controlling one (sitl/authority.py).
    allow_sysids: tuple[int, ...] = ()

    def __post_init__(self):
        _choice("clock", self.clock, CLOCKS)
        _choice("start", self.start, STARTS)
        _choice("personality", self.personality, tuple(PERSONALITIES))
        _choice("noise", self.noise, tuple(NOISE_PRESETS))
        _choice("wind", self.wind, tuple(WIND_PRESETS))
        try:
            self.endpoints()
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        if not (math.isfinite(self.physics_dt_s) and 1e-5 <= self.physics_dt_s <= 0.01):
            raise ConfigError(f"physics dt {self.physics_dt_s!r} s: must be in [1e-5, 0.01]")
        if len(self.start_ned_m) != 3 or not all(math.isfinite(v) for v in self.start_ned_m):
            raise ConfigError(f"start position {self.start_ned_m!r}: need 3 finite numbers (m)")
        if self.start == "ground" and self.start_ned_m[2] != 0.0:
            raise ConfigError(f"start on the ground needs Z = 0, got {self.start_ned_m[2]} m")
        if self.start == "hover" and self.start_ned_m[2] >= 0.0:
            raise ConfigError(f"start at hover needs Z < 0 (up is -Z), got {self.start_ned_m[2]} m")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0
        ):
            raise ConfigError(f"duration {self.duration_s!r} s: must be > 0")
        try:
            fc = resolve_fc_loop(
                self.fc_loop or PERSONALITIES[self.personality].fc_loop,
                load_airframe(self.airframe_path),
            )
        except (FcLoopError, AirframeError) as exc:
            raise ConfigError(str(exc)) from None
        if fc.structure != "emulated" and self.physics_dt_s * fc.loop_rate_hz > 1.0 + 1e-9:
            raise ConfigError(
                f"physics dt {self.physics_dt_s * 1e3:g} ms: the {fc.name} FC loop runs at "
                f"{fc.loop_rate_hz:g} Hz, so at most {1e3 / fc.loop_rate_hz:g} ms"
            )
        allowed = [("allowed system id", v) for v in self.allow_sysids]
        for name, value in [("system id", self.system_id), ("component id", self.component_id),
                            *allowed]:  # fmt: skip
            if not 1 <= value <= 255:
                raise ConfigError(f"{name} {value}: must be in 1..255")

    def endpoints(self) -> tuple[Endpoint, ...]:
        texts = ((self.connection,) if self.connection else ()) + tuple(self.connections)
        if not texts:
            return PERSONALITIES[self.personality].endpoints
        return tuple(parse_connection(t) for t in texts)

    def param_overrides(self) -> dict[str, float]:
        return {**NOISE_PRESETS[self.noise], **WIND_PRESETS[self.wind], **self.params}


def _choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConfigError(f"{name} {value!r}: expected one of {', '.join(allowed)}")
