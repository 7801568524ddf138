"""A flight's .tlog read back on the tick: the attitude setpoints quadpilot sent and what
the vehicle measured, for ``quadpilot identify``.

Each ATTITUDE the vehicle sent is one tick (its ``time_boot_ms``, the vehicle's
clock, so a lockstep SITL's simulated time too); the SET_ATTITUDE_TARGET that
followed it, before the next ATTITUDE, is that tick's setpoint, and the latest
LOCAL_POSITION_NED, ODOMETRY or VISION_SPEED_ESTIMATE before it the velocity
(body u, v and the upward speed).  The setpoint in the design's convention:
roll and pitch from the quaternion; the yaw rate as body_yaw_rate, or — with
the yaw rate ignored (type_mask bit 4, ArduPilot) — the lead k (ψ_q − ψ)
quadpilot put in the quaternion, with k the vehicle's ATC_ANG_YAW_P from the
PARAM_VALUE in the same log; thrust as sent.  The longest run of consecutive
ticks that each have a setpoint and a velocity is returned.
"""

from __future__ import annotations

import math

import numpy as np

from quadpilot.errors import UserError
from quadpilot.link.wire import mavutil
from quadpilot.model.frames import euler_from_quaternion, rotation_ned_frd

IGNORE_YAW_RATE = 4
BODY_FRD = 12  # MAV_FRAME_BODY_FRD
YAW_GAIN_PARAM = "ATC_ANG_YAW_P"


class TlogError(UserError, ValueError):
    """A .tlog that holds no attitude-interface flight."""


def _wrap(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


def read_tlog(path: str):
    """(t_s, setpoints, measurements) on the tick, as ``quadpilot.design.identify.axis_data``
    takes them; TlogError naming what is missing."""
    try:
        log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    except OSError as exc:
        raise TlogError(f"{path}: cannot read: {exc.strerror}") from None
    rows: list[dict] = []
    yaw_gain = None
    vel = None  # ("body" | "ned", vector) of the latest velocity message
    while True:
        msg = log.recv_match(type=["ATTITUDE", "SET_ATTITUDE_TARGET", "LOCAL_POSITION_NED",
                                   "ODOMETRY", "VISION_SPEED_ESTIMATE", "PARAM_VALUE"])  # fmt: skip
        if msg is None:
            break
        kind = msg.get_type()
        if kind == "PARAM_VALUE" and msg.param_id == YAW_GAIN_PARAM:
            yaw_gain = float(msg.param_value)
        elif kind == "LOCAL_POSITION_NED":
            vel = ("ned", np.array([msg.vx, msg.vy, msg.vz], float))
        elif kind == "VISION_SPEED_ESTIMATE":
            vel = ("ned", np.array([msg.x, msg.y, msg.z], float))
        elif kind == "ODOMETRY":
            frame = "body" if msg.child_frame_id == BODY_FRD else "ned"
            vel = (frame, np.array([msg.vx, msg.vy, msg.vz], float))
        elif kind == "ATTITUDE":
            rows.append(dict(t_s=msg.time_boot_ms * 1e-3, phi=msg.roll, theta=msg.pitch,
                             psi=msg.yaw, R=msg.yawspeed, sp=None,
                             **_velocity(vel, msg.roll, msg.pitch, msg.yaw)))  # fmt: skip
        elif kind == "SET_ATTITUDE_TARGET" and rows and rows[-1]["sp"] is None:
            rows[-1]["sp"] = msg
    log.close()
    run = _longest_run(rows)
    if not run:
        raise TlogError(
            f"{path}: no tick with ATTITUDE, SET_ATTITUDE_TARGET and a velocity "
            "(LOCAL_POSITION_NED, ODOMETRY or VISION_SPEED_ESTIMATE) before it"
        )
    setpoints = {n: np.empty(len(run)) for n in ("roll", "pitch", "yaw_rate", "thrust")}
    for k, row in enumerate(run):
        sp = row["sp"]
        roll, pitch, yaw = euler_from_quaternion(np.array(sp.q, float))
        setpoints["roll"][k], setpoints["pitch"][k] = roll, pitch
        setpoints["thrust"][k] = sp.thrust
        if sp.type_mask & IGNORE_YAW_RATE:
            if yaw_gain is None:
                raise TlogError(f"{path}: the yaw rate was sent in the quaternion but the log "
                                f"has no {YAW_GAIN_PARAM} to turn it back")  # fmt: skip
            setpoints["yaw_rate"][k] = yaw_gain * _wrap(yaw - row["psi"])
        else:
            setpoints["yaw_rate"][k] = sp.body_yaw_rate
    names = ("phi", "theta", "psi", "R", "u", "v", "vz_up")
    meas = {n: np.array([r[n] for r in run], float) for n in names}
    return np.array([r["t_s"] for r in run]), setpoints, meas


def _velocity(vel, phi: float, theta: float, psi: float) -> dict[str, float]:
    """Body u, v and the upward speed from the latest velocity message (nan if none)."""
    if vel is None:
        return {"u": math.nan, "v": math.nan, "vz_up": math.nan}
    rot = rotation_ned_frd(phi, theta, psi)
    frame, vec = vel
    body, ned = (vec, rot @ vec) if frame == "body" else (rot.T @ vec, vec)
    return {"u": float(body[0]), "v": float(body[1]), "vz_up": -float(ned[2])}


def _longest_run(rows: list[dict]) -> list[dict]:
    best, current = [], []
    for row in rows:
        if row["sp"] is None or not math.isfinite(row["vz_up"]):
            current = []
            continue
        current.append(row)
        if len(current) > len(best):
            best = current
    return best
