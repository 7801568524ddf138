"""MAVLink sensor messages as tagged, checked ``Measurement`` values.

One small decoder per message: ATTITUDE (φ θ ψ, P Q R body FRD),
VISION_POSITION_ESTIMATE (X Y Z NED), ODOMETRY (velocity in body FRD when
child_frame_id is MAV_FRAME_BODY_FRD) and VISION_SPEED_ESTIMATE (NED
velocity, rotated into body axes with the latest attitude: v_frd = Rᵀ v_ned).
Each stream's timestamp (s, the sender's clock) must increase: an equal one
is a duplicate, a smaller one out of order, and one more than
``max_forward_jump_s`` plus the wall time since the stream's last sample
ahead is a time jump (one spoofed ATTITUDE 4·10⁶ s ahead would otherwise
make every genuine sample after it "out of order"); a vision value older
than ``max_age_s`` behind the latest attitude is stale; a non-finite field
is rejected.  Every rejection raises ``Rejected`` with a one-line reason and
is counted per reason in ``rejected``.

A stream that really moved its clock (a vehicle that rebooted, a first
sample that was the spoofed one) sends a run of samples on the far side of
the check, each consistent with the one before; after ``RESYNC_AFTER_S`` of
wall time of such a run the stream is re-anchored at it (counted in
``resyncs``).
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable

import numpy as np

from quadpilot.measurement import ATTITUDE, POSITION, VELOCITY, Measurement
from quadpilot.model.frames import rotation_ned_frd

VELOCITY_SOURCES = ("ODOMETRY", "VISION_SPEED_ESTIMATE")
MAV_FRAME_BODY_FRD = 12
DEFAULT_MAX_AGE_S = 0.5
# Beyond the wall time that passed: a stream's clock may run ahead of ours by
# this much between two samples (lockstep runs faster than real time, one
# tick per sample; a real link cut advances both clocks alike).
DEFAULT_MAX_FORWARD_JUMP_S = 1.0
RESYNC_AFTER_S = 1.0


class Rejected(ValueError):
    """A sensor message that must not reach the filter; ``reason`` is its counter key."""

    def __init__(self, reason: str, text: str):
        super().__init__(text)
        self.reason = reason


class MeasurementDecoder:
    """Runtime state of decoding: the last timestamp per stream and the latest attitude."""

    def __init__(self, velocity_source: str = "ODOMETRY", max_age_s: float = DEFAULT_MAX_AGE_S,
                 max_forward_jump_s: float = DEFAULT_MAX_FORWARD_JUMP_S,
                 clock: Callable[[], float] = time.monotonic):  # fmt: skip
        if velocity_source not in VELOCITY_SOURCES:
            raise ValueError(f"velocity source {velocity_source!r}: expected one of "
                             f"{', '.join(VELOCITY_SOURCES)}")  # fmt: skip
        self.velocity_source = velocity_source
        self.max_age_s = max_age_s
        self.max_forward_jump_s = max_forward_jump_s
        self.clock = clock
        self._decoders = {
            "ATTITUDE": self._attitude,
            "VISION_POSITION_ESTIMATE": self._vision_position,
            velocity_source: (
                self._odometry if velocity_source == "ODOMETRY" else self._vision_speed
            ),
        }
        self._last_time_s: dict[str, float] = {}
        self._last_wall_s: dict[str, float] = {}
        self._run: dict[str, tuple[float, float]] = {}  # kind -> (wall start, latest time)
        self.attitude: Measurement | None = None
        self.rejected: collections.Counter[str] = collections.Counter()
        self.resyncs: collections.Counter[str] = collections.Counter()

    def handles(self, msg_type: str) -> bool:
        return msg_type in self._decoders

    def decode(self, msg) -> Measurement:
        """The measurement in ``msg`` (a type ``handles``), or raise ``Rejected``."""
        kind = msg.get_type()
        now_s = self.clock()
        try:
            m = self._decoders[kind](msg)
            self._check_time(kind, m, now_s)
        except Rejected as exc:
            self.rejected[exc.reason] += 1
            raise
        self._last_time_s[kind] = m.time_s
        self._last_wall_s[kind] = now_s
        self._run.pop(kind, None)
        if m.kind == ATTITUDE:
            self.attitude = m
        return m

    def _check_time(self, kind: str, m: Measurement, now_s: float) -> None:
        last = self._last_time_s.get(kind)
        if last is not None and m.time_s == last:
            raise Rejected("duplicate", f"{kind}: duplicate timestamp {m.time_s:.6f} s")
        if last is not None and m.time_s < last and not self._resynced(kind, m, now_s):
            raise Rejected(
                "out_of_order", f"{kind}: timestamp {m.time_s:.6f} s before {last:.6f} s"
            )
        if last is not None and m.time_s > last:
            allowed_s = self.max_forward_jump_s + (now_s - self._last_wall_s[kind])
            if m.time_s - last > allowed_s and not self._resynced(kind, m, now_s):
                raise Rejected("time_jump", f"{kind}: timestamp {m.time_s:.6f} s jumps "
                               f"{m.time_s - last:.3f} s ahead of {last:.6f} s "
                               f"(> {allowed_s:.3f} s)")  # fmt: skip
        if m.kind != ATTITUDE and self.attitude is not None:
            age_s = self.attitude.time_s - m.time_s
            if age_s > self.max_age_s:
                raise Rejected("stale", f"{kind}: {age_s:.3f} s older than the attitude")

    def _resynced(self, kind: str, m: Measurement, now_s: float) -> bool:
        """True once a run of consistent samples past the check has lasted RESYNC_AFTER_S."""
        run = self._run.get(kind)
        consistent = run is not None and 0 < m.time_s - run[1] <= (
            self.max_forward_jump_s + now_s - run[0])  # fmt: skip
        if not consistent:
            self._run[kind] = (now_s, m.time_s)
            return False
        self._run[kind] = (run[0], m.time_s)
        if now_s - run[0] < RESYNC_AFTER_S:
            return False
        self.resyncs[kind] += 1
        return True

    def _attitude(self, msg) -> Measurement:
        values = {"phi": msg.roll, "theta": msg.pitch, "psi": msg.yaw,
                  "P": msg.rollspeed, "Q": msg.pitchspeed, "R": msg.yawspeed}  # fmt: skip
        return _measurement("ATTITUDE", ATTITUDE, msg.time_boot_ms * 1e-3, values)

    def _vision_position(self, msg) -> Measurement:
        values = {"X": msg.x, "Y": msg.y, "Z": msg.z}
        return _measurement("VISION_POSITION_ESTIMATE", POSITION, msg.usec * 1e-6, values)

    def _odometry(self, msg) -> Measurement:
        if msg.child_frame_id != MAV_FRAME_BODY_FRD:
            raise Rejected(
                "frame", f"ODOMETRY child_frame_id {msg.child_frame_id}: expected BODY_FRD (12)"
            )
        values = {"u": msg.vx, "v": msg.vy, "w": msg.vz}
        return _measurement("ODOMETRY", VELOCITY, msg.time_usec * 1e-6, values)

    def _vision_speed(self, msg) -> Measurement:
        vel_ned = (msg.x, msg.y, msg.z)
        _check_finite("VISION_SPEED_ESTIMATE", dict(zip("xyz", vel_ned)))
        if self.attitude is None:
            raise Rejected("no_attitude", "VISION_SPEED_ESTIMATE: no attitude yet to rotate it")
        a = self.attitude.values
        vel_frd = rotation_ned_frd(a["phi"], a["theta"], a["psi"]).T @ np.array(vel_ned)
        values = dict(zip(("u", "v", "w"), (float(v) for v in vel_frd)))
        return _measurement("VISION_SPEED_ESTIMATE", VELOCITY, msg.usec * 1e-6, values)


def _check_finite(kind: str, values: dict[str, float]) -> None:
    if not all(map(math.isfinite, values.values())):
        bad = {k: v for k, v in values.items() if not math.isfinite(v)}
        raise Rejected("non_finite", f"{kind}: non-finite {bad}")


def _measurement(kind: str, tag: str, time_s: float, values: dict[str, float]) -> Measurement:
    _check_finite(kind, values)
    return Measurement(tag, float(time_s), {k: float(v) for k, v in values.items()})
