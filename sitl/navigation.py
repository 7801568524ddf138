"""What the flight controller's estimator knows: origin, home, vision data, position.

The SITL has no GPS, so a stack has a position estimate only from vision: its
personality's rules (``Personality.position_fault``: parameters and origin)
must hold, and where the stack times out external vision a vision sample must
have reached it recently: within ``vision_timeout_s`` for the source to be
healthy (ArduPilot AP_VisualOdom: 300 ms), within ``vision_timeout_s +
dead_reckoning_s`` for the estimate to survive on the IMU alone (ArduPilot's
EKF3 dead-reckons ≈ 8 s, measured).  The vision system "reaches" the
flight controller when it sends a sample (after its latency; dropped samples
never arrive).  A global position (GLOBAL_POSITION_INT) also needs the origin;
home is where the vehicle was when it armed with a global position (as both
stacks set home at arming), and stays until the next arming or reboot.
"""

from __future__ import annotations

import math

import numpy as np

from quadpilot.model import state as S

EARTH_RADIUS_M = 6_378_137.0  # WGS-84 equatorial radius: flat-earth offsets from the origin


class Navigation:
    """The estimator's state (mutable runtime state, rebuilt at every reboot)."""

    def __init__(self, personality, params, vehicle):
        self.personality = personality
        self.params = params
        self.vehicle = vehicle
        self.last_vision_s: float | None = None  # simulated time of the last sample received
        self.home: tuple[float, float, float] | None = None  # NED m where it armed

    @property
    def origin(self) -> tuple[int, int, int] | None:
        """EKF origin (lat, lon degE7, alt mm AMSL), or None."""
        return self.vehicle.origin

    def vision_received(self, t_s: float) -> None:
        self.last_vision_s = t_s

    def vision_fault(self, t_s: float, grace_s: float = 0.0) -> str | None:
        """Why the vision source is not healthy now (None: it is)."""
        timeout_s = self.personality.vision_timeout_s
        if timeout_s is None:
            return None
        if self.last_vision_s is None or t_s - self.last_vision_s > timeout_s + grace_s:
            return "no vision data"
        return None

    def position_fault(self, t_s: float) -> str | None:
        """Why there is no local position estimate now (None: there is one)."""
        grace_s = self.personality.dead_reckoning_s if self.last_vision_s is not None else 0.0
        return self.vehicle.position_fault() or self.vision_fault(t_s, grace_s)

    def has_global_position(self, t_s: float) -> bool:
        return self.origin is not None and self.position_fault(t_s) is None

    def on_armed(self, t_s: float) -> None:
        if self.has_global_position(t_s):
            self.home = tuple(float(v) for v in self.vehicle.x[S.POS])

    def to_global(self, ned_m) -> tuple[int, int, int]:
        """(lat, lon degE7, alt mm AMSL) of a local NED point, flat earth around the origin."""
        lat0, lon0, alt0 = self.origin
        lat0_rad = math.radians(lat0 * 1e-7)
        dlat_deg = math.degrees(ned_m[0] / EARTH_RADIUS_M)
        dlon_deg = math.degrees(ned_m[1] / (EARTH_RADIUS_M * math.cos(lat0_rad)))
        return (round(lat0 + dlat_deg * 1e7), round(lon0 + dlon_deg * 1e7),
                round(alt0 - ned_m[2] * 1e3))  # fmt: skip

    def home_height_m(self) -> float:
        """Height above home, m (up positive); above the origin when there is no home."""
        z0 = 0.0 if self.home is None else self.home[2]
        return float(z0 - self.vehicle.x[S.Z])

    def heading_cdeg(self) -> int:
        return round(math.degrees(float(np.mod(self.vehicle.x[S.PSI], 2 * math.pi))) * 100) % 36000
