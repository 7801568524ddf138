"""The flight controller's attitude loop as compiled dynamics: ṡ, η_cmd = f(x, s, setpoint).

``FcLoop`` (quadpilot.model.fc_loop) says what the loop is; this module packs
it with the airframe into ``FcParams`` and runs it inside the physics step.
The loop's own states ``s`` (targets, filters, integrators — only those the
structure uses, ``FcParams.slot``) are integrated with the body's, so the
linearization sees them like any other state.

The kernel's input is the flight controller's setpoint as it comes off the
wire (``SP_*``): desired roll, pitch and yaw (the quaternion's), body rates
and normalized thrust, and whether the yaw rate was given or the setpoint is
rates only.  ``companion_setpoint`` turns the design's attitude-interface
input [roll, pitch, yaw_rate, thrust] into that setpoint the way quadpilot
sends it to the stack (``FcLoop.companion_yaw``).

Torque: the stacks' normalized rate-loop outputs become torques through the
airframe's mixer with each stack's normalization (ArduPilot: motor factors at
±0.5 of a motor's maximum thrust; PX4: roll/pitch columns at RMS √2, yaw at a
maximum of 1), the emulated loop's angular accelerations through the inertia.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from quadpilot.model.airframe import Airframe
from quadpilot.model.fc_loop import FcLoop
from quadpilot.model.inputs import force_torque_map

# The flight controller's setpoint (SET_ATTITUDE_TARGET as the stack reads it).
SP_ROLL, SP_PITCH, SP_YAW, SP_P, SP_Q, SP_R, SP_THRUST, SP_MODE = range(8)
SETPOINT_SIZE = 8
MODE_ATTITUDE = 0.0  # quaternion and thrust; body rates ignored (type_mask 7)
MODE_ATTITUDE_YAW_RATE = 1.0  # quaternion, body_yaw_rate and thrust (type_mask 3)
MODE_RATES = 2.0  # body rates and thrust, attitude ignored (type_mask 128)

STRUCTURE_CODE = {"emulated": 0, "ardupilot": 1, "px4": 2}
COMPANION_YAW_CODE = {"rate": 0, "lead": 1, "feedforward": 2}

# State slots per axis (roll, pitch, yaw), then one for thrust.
TARGET, TARGET_RATE, T_FILTER, E_FILTER, D_FILTER, INTEGRATOR, O_FILTER = range(7)
SLOTS_PER_AXIS = 7
THRUST_SLOT = 3 * SLOTS_PER_AXIS
N_SLOTS = THRUST_SLOT + 1
SLOT_NAMES = ("target", "target_rate", "rate_target_filter", "error_filter", "d_filter",
              "integrator", "output_filter")  # fmt: skip
HZ = 2.0 * math.pi


class FcParams(NamedTuple):
    """An FC loop and its airframe packed for the compiled kernel (SI, per axis arrays)."""

    structure: int
    companion_yaw: int
    n_states: int
    slot: np.ndarray  # N_SLOTS ints: index into the FC state, or -1 if unused
    angle_p: np.ndarray  # 3, 1/s
    shaping_gain: float  # 1 / ATC_INPUT_TC (0: no input shaping)
    accel_max: np.ndarray  # 3, rad/s² (0: unlimited)
    accel_ctrl: np.ndarray  # 3, the angle controller's sqrt-controller limit
    rate_max: np.ndarray  # 3, rad/s (0: unlimited)
    track_gain: float  # 1/s: the loop rate, for per-cycle acceleration limits
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    kff: np.ndarray
    imax: np.ndarray
    w_target: np.ndarray  # filter cutoffs, rad/s (0: none)
    w_error: np.ndarray
    w_d: np.ndarray
    w_output: np.ndarray
    torque_map: np.ndarray  # 3×3, torque (N m) from the rate loops' outputs
    max_tilt_rad: float
    w_thrust: float
    angle_boost: bool
    inertia_kg_m2: np.ndarray  # for the emulated loop's torque
    mixer_inv: np.ndarray  # 4×4, η² from [thrust, τ]
    max_thrust_n: float
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float


# ArduPilot's angle-controller acceleration bounds (AC_AttitudeControl.h).
_AP_ACCEL_RP_CTRL = (math.radians(40.0), math.radians(720.0))
_AP_ACCEL_Y_CTRL = (math.radians(10.0), math.radians(120.0))


def torque_per_unit_nm(airframe: Airframe, structure: str) -> np.ndarray:
    """Torque (N m) per unit of each normalized rate-loop output, roll pitch yaw."""
    A = force_torque_map(airframe) / airframe.thrust_coeff_n_per_rad2_s2  # per motor thrust
    mix = np.linalg.inv(A)  # motor thrusts (N) per [thrust, τx, τy, τz]
    motor_max_n = airframe.max_thrust_n / 4.0
    cols = mix[:, 1:]
    if structure == "ardupilot":  # AP_MotorsMatrix::normalise_rpy_factors: ±0.5
        scale = 2.0 * np.abs(cols).max(axis=0)
    else:  # PX4 ControlAllocationPseudoInverse::updateControlAllocationMatrixScale
        used = np.sum(np.abs(cols) > 1e-3 * np.abs(cols).max(), axis=0)
        rms = np.sqrt(np.sum(cols**2, axis=0) / (used / 2.0))
        rp = max(rms[0], rms[1])
        scale = np.array([rp, rp, cols[:, 2].max()])
    return motor_max_n / scale


def fc_params(fc: FcLoop, airframe: Airframe) -> FcParams:
    """Pack ``fc`` for ``airframe`` (the slots its structure uses get state indices)."""
    used = np.zeros(N_SLOTS, bool)
    shaping = fc.structure == "ardupilot" and fc.input_tc_s > 0
    for a, pid in enumerate(fc.rate):
        base = a * SLOTS_PER_AXIS
        used[base + TARGET] = used[base + TARGET_RATE] = shaping
        used[base + T_FILTER] = pid.target_filter_hz > 0
        used[base + E_FILTER] = pid.error_filter_hz > 0
        used[base + D_FILTER] = pid.d > 0
        used[base + INTEGRATOR] = pid.i > 0
        used[base + O_FILTER] = pid.output_filter_hz > 0
    used[THRUST_SLOT] = fc.thrust_filter_hz > 0
    slot = np.full(N_SLOTS, -1, np.int64)
    slot[used] = np.arange(int(used.sum()))
    accel = np.array(fc.accel_max_rad_s2, float)
    accel_ctrl = np.zeros(3)
    if fc.structure == "ardupilot":
        for a, (lo, hi) in enumerate((_AP_ACCEL_RP_CTRL, _AP_ACCEL_RP_CTRL, _AP_ACCEL_Y_CTRL)):
            accel_ctrl[a] = min(max(accel[a] / 2.0, lo), hi) if accel[a] > 0 else 0.0
    if fc.structure == "emulated":
        torque_map = airframe.inertia
    else:
        torque_map = np.diag(torque_per_unit_nm(airframe, fc.structure))
    pid = fc.rate
    return FcParams(
        structure=STRUCTURE_CODE[fc.structure],
        companion_yaw=COMPANION_YAW_CODE[fc.companion_yaw],
        n_states=int(used.sum()),
        slot=slot,
        angle_p=np.array(fc.angle_p_1_s, float),
        shaping_gain=1.0 / max(fc.input_tc_s, 0.01) if shaping else 0.0,
        accel_max=accel,
        accel_ctrl=accel_ctrl,
        rate_max=np.array(fc.rate_max_rad_s, float),
        track_gain=float(fc.loop_rate_hz),
        kp=np.array([p.p for p in pid]),
        ki=np.array([p.i for p in pid]),
        kd=np.array([p.d for p in pid]),
        kff=np.array([p.ff for p in pid]),
        imax=np.array([p.imax for p in pid]),
        w_target=HZ * np.array([p.target_filter_hz for p in pid]),
        w_error=HZ * np.array([p.error_filter_hz for p in pid]),
        w_d=HZ * np.array([p.d_filter_hz for p in pid]),
        w_output=HZ * np.array([p.output_filter_hz for p in pid]),
        torque_map=np.ascontiguousarray(torque_map),
        max_tilt_rad=fc.max_tilt_rad,
        w_thrust=HZ * fc.thrust_filter_hz,
        angle_boost=fc.angle_boost,
        inertia_kg_m2=airframe.inertia,
        mixer_inv=np.linalg.inv(force_torque_map(airframe)),
        max_thrust_n=airframe.max_thrust_n,
        rotor_speed_min_rad_s=airframe.rotor_speed_min_rad_s,
        rotor_speed_max_rad_s=airframe.rotor_speed_max_rad_s,
    )


def state_names(fc: FcParams) -> tuple[str, ...]:
    """A name per FC state, e.g. ``fc.roll.integrator``."""
    names = [""] * fc.n_states
    for k in range(N_SLOTS):
        if fc.slot[k] >= 0:
            if k == THRUST_SLOT:
                names[fc.slot[k]] = "fc.thrust_filter"
            else:
                axis = ("roll", "pitch", "yaw")[k // SLOTS_PER_AXIS]
                names[fc.slot[k]] = f"fc.{axis}.{SLOT_NAMES[k % SLOTS_PER_AXIS]}"
    return tuple(names)


@njit(cache=True)
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _clamp(v, lo, hi):
    return min(max(v, lo), hi)


@njit(cache=True)
def _sqrt_controller(error, p, limit):
    """ArduPilot's sqrt_controller (AP_Math/control.cpp) without its per-step clamp."""
    if limit <= 0.0:
        return error * p
    if p <= 0.0:
        return math.copysign(math.sqrt(2.0 * limit * abs(error)), error)
    linear = limit / (p * p)
    if error > linear:
        return math.sqrt(2.0 * limit * (error - 0.5 * linear))
    if error < -linear:
        return -math.sqrt(2.0 * limit * (-error - 0.5 * linear))
    return error * p


@njit(cache=True)
def companion_setpoint(u, psi, rates, fc):
    """The setpoint quadpilot sends for design input u (attitude: roll pitch yaw_rate
    thrust; rates: p q r thrust) at heading psi, as this stack reads it."""
    sp = np.zeros(SETPOINT_SIZE)
    sp[SP_THRUST] = u[3]
    if rates:
        sp[SP_P], sp[SP_Q], sp[SP_R] = u[0], u[1], u[2]
        sp[SP_MODE] = MODE_RATES
        return sp
    sp[SP_ROLL], sp[SP_PITCH], sp[SP_YAW] = u[0], u[1], psi
    if fc.companion_yaw == 1:  # the lead: yaw target ahead by r / yaw angle P
        lead = u[2] / fc.angle_p[2] if fc.angle_p[2] > 0 else 0.0
        sp[SP_YAW] = _wrap(psi + _clamp(lead, -0.5, 0.5))
        sp[SP_MODE] = MODE_ATTITUDE
    else:
        sp[SP_R] = u[2]
        sp[SP_MODE] = MODE_ATTITUDE_YAW_RATE
    return sp


@njit(cache=True)
def fc_dynamics(x, s, sp, fc):
    """(ṡ, η_cmd): the FC state's derivative and the rotor speed commands (rad/s)."""
    sdot = np.zeros(fc.n_states)
    phi, theta = x[13], x[14]
    euler = x[13:16]
    rates = x[10:13]
    mode = sp[SP_MODE]
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    rate_target = np.zeros(3)
    if mode == MODE_RATES:
        for a in range(3):
            rate_target[a] = sp[SP_P + a]
            base = a * SLOTS_PER_AXIS
            if fc.slot[base + TARGET] >= 0:  # shaping follows the vehicle (no bump back)
                k, kr = fc.slot[base + TARGET], fc.slot[base + TARGET_RATE]
                sdot[k] = fc.track_gain * _wrap(euler[a] - s[k])
                sdot[kr] = -fc.track_gain * s[kr]
    else:
        desired = np.empty(3)
        desired[0], desired[1], desired[2] = sp[SP_ROLL], sp[SP_PITCH], sp[SP_YAW]
        if fc.structure == 1:  # ArduPilot: the lean angle scaled to ANGLE_MAX
            total = math.sqrt(desired[0] ** 2 + desired[1] ** 2)
            if total > fc.max_tilt_rad:
                desired[0] *= fc.max_tilt_rad / total
                desired[1] *= fc.max_tilt_rad / total
        else:
            desired[0] = _clamp(desired[0], -fc.max_tilt_rad, fc.max_tilt_rad)
            desired[1] = _clamp(desired[1], -fc.max_tilt_rad, fc.max_tilt_rad)
        yaw_rate_given = mode == MODE_ATTITUDE_YAW_RATE
        if fc.structure == 0:
            # Emulated: P on each Euler angle; yaw flies body_yaw_rate when it is given.
            for a in range(2):
                rate_target[a] = fc.angle_p[a] * (desired[a] - euler[a])
            if yaw_rate_given:
                rate_target[2] = sp[SP_R]
            else:
                rate_target[2] = fc.angle_p[2] * _wrap(desired[2] - euler[2])
        else:
            euler_error = np.empty(3)
            euler_ff = np.zeros(3)
            if yaw_rate_given:
                euler_ff[2] = sp[SP_R]
            for a in range(3):
                base = a * SLOTS_PER_AXIS
                if fc.slot[base + TARGET] >= 0:  # ArduPilot input shaping (input_shaping_angle)
                    target = s[fc.slot[base + TARGET]]
                    target_rate = s[fc.slot[base + TARGET_RATE]]
                    want = euler_ff[a] + _sqrt_controller(
                        _wrap(desired[a] - target), fc.shaping_gain, fc.accel_max[a]
                    )
                    if fc.rate_max[a] > 0:
                        want = _clamp(want, -fc.rate_max[a], fc.rate_max[a])
                    change = fc.track_gain * (want - target_rate)
                    if fc.accel_max[a] > 0:
                        change = _clamp(change, -fc.accel_max[a], fc.accel_max[a])
                    sdot[fc.slot[base + TARGET_RATE]] = change
                    sdot[fc.slot[base + TARGET]] = target_rate
                    euler_error[a] = _wrap(target - euler[a])
                    euler_ff[a] = target_rate
                else:
                    euler_error[a] = _wrap(desired[a] - euler[a])
            # Euler-angle errors and rates in body axes (exact at hover).
            body_error = np.empty(3)
            body_ff = np.empty(3)
            body_error[0] = euler_error[0] - st * euler_error[2]
            body_error[1] = cf * euler_error[1] + sf * ct * euler_error[2]
            body_error[2] = -sf * euler_error[1] + cf * ct * euler_error[2]
            body_ff[0] = euler_ff[0] - st * euler_ff[2]
            body_ff[1] = cf * euler_ff[1] + sf * ct * euler_ff[2]
            body_ff[2] = -sf * euler_ff[1] + cf * ct * euler_ff[2]
            for a in range(3):
                if fc.structure == 1:
                    correction = _sqrt_controller(body_error[a], fc.angle_p[a], fc.accel_ctrl[a])
                else:
                    correction = fc.angle_p[a] * body_error[a]
                rate_target[a] = correction + body_ff[a]
    for a in range(3):
        if fc.rate_max[a] > 0:
            rate_target[a] = _clamp(rate_target[a], -fc.rate_max[a], fc.rate_max[a])

    out = np.empty(3)
    for a in range(3):
        base = a * SLOTS_PER_AXIS
        k = fc.slot[base + T_FILTER]
        if k >= 0:
            target = s[k]
            sdot[k] = fc.w_target[a] * (rate_target[a] - target)
        else:
            target = rate_target[a]
        error = target - rates[a]
        k = fc.slot[base + E_FILTER]
        if k >= 0:
            sdot[k] = fc.w_error[a] * (error - s[k])
            error = s[k]
        d_term = 0.0
        k = fc.slot[base + D_FILTER]
        if k >= 0:
            if fc.structure == 2:  # PX4: D on the filtered derivative of the measured rate
                d_term = -fc.kd[a] * fc.w_d[a] * (rates[a] - s[k])
                sdot[k] = fc.w_d[a] * (rates[a] - s[k])
            else:  # ArduPilot AC_PID: D on the filtered derivative of the error
                d_term = fc.kd[a] * fc.w_d[a] * (error - s[k])
                sdot[k] = fc.w_d[a] * (error - s[k])
        i_term = 0.0
        k = fc.slot[base + INTEGRATOR]
        if k >= 0:
            i_term = _clamp(s[k], -fc.imax[a], fc.imax[a])
            grow = fc.ki[a] * error
            if (s[k] >= fc.imax[a] and grow > 0.0) or (s[k] <= -fc.imax[a] and grow < 0.0):
                grow = 0.0
            sdot[k] = grow
        value = fc.kp[a] * error + i_term + d_term + fc.kff[a] * target
        k = fc.slot[base + O_FILTER]
        if k >= 0:
            sdot[k] = fc.w_output[a] * (value - s[k])
            value = s[k]
        out[a] = value

    thrust = _clamp(sp[SP_THRUST], 0.0, 1.0)
    k = fc.slot[THRUST_SLOT]
    if k >= 0:
        sdot[k] = fc.w_thrust * (thrust - s[k])
        thrust = s[k]
    if fc.angle_boost:  # AC_AttitudeControl_Multi::get_throttle_boosted
        cos_tilt = ct * cf
        thrust = thrust * _clamp(10.0 * cos_tilt, 0.0, 1.0) / _clamp(cos_tilt, 0.1, 1.0)
    wrench = np.empty(4)
    wrench[0] = _clamp(thrust, 0.0, 1.0) * fc.max_thrust_n
    wrench[1:] = fc.torque_map @ out
    eta_sq = fc.mixer_inv @ wrench
    lo, hi = fc.rotor_speed_min_rad_s**2, fc.rotor_speed_max_rad_s**2
    eta = np.empty(4)
    for i in range(4):
        eta[i] = math.sqrt(_clamp(eta_sq[i], lo, hi))
    return sdot, eta


@njit(cache=True)
def fc_rest_state(x, sp, on_setpoint, fc):
    """The FC state at rest at x under setpoint sp, integrators empty and every filter
    settled on its input.  Shaped targets on the vehicle's attitude (ArduPilot's
    ``relax_attitude_controllers``, as on arming) or, ``on_setpoint``, on the
    setpoint's (the loop's equilibrium)."""
    s = np.zeros(fc.n_states)
    for a in range(3):
        k = fc.slot[a * SLOTS_PER_AXIS + TARGET]
        if k >= 0:
            s[k] = sp[SP_ROLL + a] if on_setpoint and sp[SP_MODE] != MODE_RATES else x[13 + a]
    k = fc.slot[THRUST_SLOT]
    if k >= 0:
        s[k] = _clamp(sp[SP_THRUST], 0.0, 1.0)
    # The filters form chains (target → error → derivative → output): one pass each.
    for _ in range(4):
        sdot, _eta = fc_dynamics(x, s, sp, fc)
        for a in range(3):
            base = a * SLOTS_PER_AXIS
            for slot, w in (
                (base + T_FILTER, fc.w_target[a]), (base + E_FILTER, fc.w_error[a]),
                (base + D_FILTER, fc.w_d[a]), (base + O_FILTER, fc.w_output[a]),
            ):  # fmt: skip
                k = fc.slot[slot]
                if k >= 0 and w > 0:
                    s[k] += sdot[k] / w
    return s
