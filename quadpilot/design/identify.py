"""The flight controller's attitude loop identified from a flight, per axis.

From a log's setpoints (the attitude interface's roll, pitch, yaw-rate and
thrust commands, as quadpilot sent them) and measurements, sampled on the
loop's tick, four output-error fits (``scipy.optimize.least_squares``), each
model simulated exactly on the tick with its input held (zero-order hold) and
its delay sampled exactly (quadpilot.design.margins.delayed_zoh):

* roll and pitch: second order plus delay from the angle setpoint to the
  measured angle — the loop's angle P k_a and rate P ω_r (its own ωn² = k_a ω_r,
  2ζωn = ω_r) closed on the rigid body *with* the airframe's known motor lag τ_m
  and its lateral dynamics at hover inside it (damping, and the rotors' drag
  moment as the vehicle slides), and its latency τ:
  τ_m α̇ = ω_r (k_a φ_sp(t − τ) − k_a φ − φ̇) − α driving φ̈; plus an offset (a
  trim the loop holds).  A second order fitted without the motor lag inside the
  loop reads ωn and ζ 5-10 % high;
* yaw: first order plus delay from the yaw-rate command to the measured yaw
  rate: the rate loop P (u − r) + FF u on the body with the motor lag, the yaw
  damping and the rotors' spin-up reaction (which, on a small quadrotor, is
  tens of times the drag torque's response at first), reported also as its
  first-order equivalent K / (T s + 1)
  (K ≠ 1 where the stack flies the command through its own shaping, as
  ArduPilot does);
* thrust: from the normalized thrust command to the vertical acceleration,
  a_up = g (t' cos φ cos θ / t_hover − 1) with t' the command lagged by the
  loop's thrust filter τ_T and the motors' τ_m and delayed by τ, fitted on the
  vertical velocity one window
  (``THRUST_WINDOW_S``) at a time from the measured one; t_hover from the
  whole flight's momentum balance.

Each fit reports its variance accounted for, VAF = 1 − var(y − ŷ) / var(y),
and every parameter's standard deviation from the Jacobian at the optimum,
s² (JᵀJ)⁻¹ with s² the residual variance (white residuals assumed, so it is
a lower bound).  ``fc_loop_from_fits`` writes the fitted gains as the emulated
structure's loop (quadpilot.model.fc_loop), the delay the mean of the roll and
pitch latencies; that loop delays its thrust as much, so its thrust filter
takes only the rest of the thrust's own lag τ_T + τ (the low-frequency lag
kept: a filter on top of the whole delay would double-count it).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.optimize
import scipy.signal

from quadpilot.design.margins import delayed_zoh
from quadpilot.errors import UserError
from quadpilot.model import state as S
from quadpilot.model.airframe import GRAVITY_M_S2, Airframe
from quadpilot.model.fc_loop import FcLoop, RatePid, emulated
from quadpilot.model.frames import rotation_ned_frd

SETTLE_S = 1.0  # residuals from here on: the models start at rest on the first input
MIN_VAF = 0.6  # an axis fitted worse keeps the airframe's emulated default
THRUST_WINDOW_S = 1.0
MIN_SAMPLES = 500
MIN_EXCITATION_RAD = math.radians(0.2)  # setpoint std below this: nothing to fit
DELAY_MAX_S = 0.15


class IdentificationError(UserError, ValueError):
    """A log that cannot identify the loop (too short, no excitation, wrong interface)."""


@dataclasses.dataclass(frozen=True)
class AxisData:
    """A flight resampled on the loop's tick (SI; thrust normalized)."""

    dt_s: float
    roll_sp: np.ndarray
    pitch_sp: np.ndarray
    yaw_rate_sp: np.ndarray
    thrust_sp: np.ndarray
    phi: np.ndarray
    theta: np.ndarray
    rate_r: np.ndarray
    vz_up_m_s: np.ndarray  # vertical velocity, up positive
    u_m_s: np.ndarray  # body velocity, forward (FRD)
    v_m_s: np.ndarray  # body velocity, right


@dataclasses.dataclass(frozen=True)
class Fit:
    """One axis: the model's parameters with their standard deviations, and its VAF."""

    axis: str
    names: tuple[str, ...]
    values: tuple[float, ...]
    std: tuple[float, ...]
    vaf: float  # 0..1
    samples: int

    def __getitem__(self, name: str) -> float:
        return self.values[self.names.index(name)]

    def std_of(self, name: str) -> float:
        return self.std[self.names.index(name)]


def _simulate(A, B, C, u: np.ndarray, dt_s: float, delay_s: float) -> np.ndarray:
    """y of ẋ = A x + B u(t − τ), y = C x, u held on the tick, from rest at u[0]
    (as a difference equation: ``scipy.signal.lfilter``)."""
    sys = delayed_zoh(A, B, C, dt_s, delay_s)
    num, den = scipy.signal.ss2tf(sys.A, sys.B, sys.C, sys.D)
    dc = float(np.polyval(num[0], 1.0) / np.polyval(den, 1.0))
    return scipy.signal.lfilter(num[0], den, u - u[0]) + dc * u[0]


def _angle_loop(angle_p: float, rate_p: float, body: np.ndarray, tau_m: float):
    """(A, B, C) of the angle loop on the rigid body, states [rate, angle, angular
    accel], inputs [setpoint, measured velocity]: ``body`` is the airframe's own
    [velocity, rate, angle] block at hover (``body_axes``: damping, and the rotors'
    drag moment as the vehicle slides, which enters with the velocity the log
    measured), the command ω_r (k_a (u − angle) − rate) lagged by the motors (τ_m)
    drives the rate.  On the bare rigid body: ωn² = k_a ω_r, 2ζωn = ω_r."""
    A = np.zeros((3, 3))
    A[:2, :2] = body[1:, 1:]
    A[0, 2] = 1.0
    A[2, 0], A[2, 1], A[2, 2] = -rate_p / tau_m, -rate_p * angle_p / tau_m, -1.0 / tau_m
    B = np.zeros((3, 2))
    B[2, 0] = rate_p * angle_p / tau_m
    B[:2, 1] = body[1:, 0]
    return A, B, np.array([[0.0, 1.0, 0.0]])


def _yaw_loop(rate_p: float, ff: float, damping: float, reaction: float, tau_m: float):
    """(A, B, C) of the yaw rate loop on the body, states [yaw rate, angular accel of the
    rotors' drag torque]: the command a_c = P (u − r) + FF u, the drag torque lagged by
    the motors, and the rotors' spin-up reacting on the body, +κ (a_c − a) with
    κ = J_r / (2 k_Q η₀ τ_m) (``yaw_reaction``; the rotors a positive torque speeds up
    turn the other way, so accelerating them pushes the body the same way)."""
    p = rate_p
    # ṙ = a − c r + κ (a_c − a), τ_m ȧ = a_c − a, a_c = −p r + (p + ff) u
    A = np.array([
        [-damping - reaction * p, 1.0 - reaction],
        [-p / tau_m, -1.0 / tau_m],
    ])  # fmt: skip
    B = np.array([[reaction * (p + ff)], [(p + ff) / tau_m]])
    return A, B, np.array([[1.0, 0.0]])


def yaw_reaction(airframe: Airframe) -> float:
    """κ: the rotors' spin-up reaction per unit of commanded yaw acceleration change, at
    hover (their angular momentum J_r η changes as the drag torque k_Q η² is changed)."""
    eta0 = math.sqrt(airframe.weight_n / (4 * airframe.thrust_coeff_n_per_rad2_s2))
    return airframe.rotor_inertia_kg_m2 / (
        2 * airframe.torque_coeff_nm_per_rad2_s2 * eta0 * airframe.motor_time_constant_s
    )


def _fit(axis, names, x0, lower, upper, residual, y) -> Fit:
    res = scipy.optimize.least_squares(residual, x0, bounds=(lower, upper), x_scale="jac")
    dof = max(res.fun.size - len(x0), 1)
    s2 = float(res.fun @ res.fun) / dof
    try:
        cov = s2 * np.linalg.inv(res.jac.T @ res.jac)
        std = tuple(float(math.sqrt(max(v, 0.0))) for v in np.diag(cov))
    except np.linalg.LinAlgError:
        std = (math.inf,) * len(x0)
    vaf = 1.0 - float(np.var(res.fun)) / float(np.var(y))
    return Fit(axis, names, tuple(float(v) for v in res.x), std, vaf, res.fun.size)


def _check_excitation(name: str, u: np.ndarray, threshold: float) -> None:
    if float(np.std(u)) < threshold:
        raise IdentificationError(
            f"{name}: the setpoint barely moves (std {np.std(u):.3g}): fly with more "
            "excitation (noise, a chirp or steps) to identify the loop"
        )


def fit_attitude_axis(axis: str, u: np.ndarray, velocity: np.ndarray, y: np.ndarray,
                      dt_s: float, body: np.ndarray, tau_m: float) -> Fit:  # fmt: skip
    """The angle loop plus delay from setpoint u (and the measured body velocity along
    the axis) to angle y (module docstring)."""
    _check_excitation(axis, u, MIN_EXCITATION_RAD)
    k0 = int(SETTLE_S / dt_s)

    def residual(p):
        k_a, w_r, tau, offset = p
        A, B, C = _angle_loop(k_a, w_r, body, tau_m)
        y_sp = _simulate(A, B[:, [0]], C, u, dt_s, tau)  # the flight controller's latency
        y_v = _simulate(A, B[:, [1]], C, velocity, dt_s, 0.0)  # physics: no latency
        return (y_sp + y_v + offset - y)[k0:]

    fit = _fit(axis, ("angle_p_1_s", "rate_p_1_s", "delay_s", "offset_rad"),
               [5.0, 20.0, 0.01, 0.0], [0.1, 0.5, 0.0, -0.5], [100.0, 500.0, DELAY_MAX_S, 0.5],
               residual, y[k0:])  # fmt: skip
    return _with_second_order(fit)


def _with_second_order(fit: Fit) -> Fit:
    """The loop's own ωn = √(k_a ω_r) and ζ = ω_r / (2 ωn) appended (their std from the
    first-order propagation of k_a's and ω_r's)."""
    k_a, w_r = fit["angle_p_1_s"], fit["rate_p_1_s"]
    sk, sw = fit.std_of("angle_p_1_s"), fit.std_of("rate_p_1_s")
    wn = math.sqrt(k_a * w_r)
    zeta = w_r / (2 * wn)
    s_wn = 0.5 * wn * math.hypot(sk / k_a, sw / w_r)
    s_zeta = 0.5 * zeta * math.hypot(sk / k_a, sw / w_r)
    return dataclasses.replace(
        fit, names=fit.names + ("wn_rad_s", "zeta"), values=fit.values + (wn, zeta),
        std=fit.std + (s_wn, s_zeta),
    )  # fmt: skip


def fit_yaw(u: np.ndarray, y: np.ndarray, dt_s: float, damping: float, reaction: float,
            tau_m: float) -> Fit:  # fmt: skip
    """The yaw rate loop plus delay from the yaw-rate command u to the yaw rate y, with
    its first-order equivalents K = (P + FF) / (P + c) and T = 1 / (P + c) appended."""
    _check_excitation("yaw", u, MIN_EXCITATION_RAD)
    k0 = int(SETTLE_S / dt_s)

    def residual(p):
        rate_p, ff, tau, offset = p
        model = _yaw_loop(rate_p, ff, damping, reaction, tau_m)
        return (_simulate(*model, u, dt_s, tau) + offset - y)[k0:]

    fit = _fit("yaw", ("rate_p_1_s", "ff_1_s", "delay_s", "offset_rad_s"),
               [5.0, 0.0, 0.01, 0.0], [0.1, 0.0, 0.0, -1.0], [200.0, 200.0, DELAY_MAX_S, 1.0],
               residual, y[k0:])  # fmt: skip
    p, ff = fit["rate_p_1_s"], fit["ff_1_s"]
    return dataclasses.replace(fit, names=fit.names + ("gain", "time_constant_s"),
                               values=fit.values + ((p + ff) / (p + damping), 1 / (p + damping)),
                               std=fit.std + (math.nan, math.nan))  # fmt: skip


def hover_thrust(data: AxisData) -> float:
    """t_hover from the momentum balance: Σ a_up dt = Δv_up with a_up as in the module
    docstring (lag and delay do not change the sum)."""
    tc = data.thrust_sp * np.cos(data.phi) * np.cos(data.theta)
    dt, n = data.dt_s, data.thrust_sp.size
    dv = float(data.vz_up_m_s[-1] - data.vz_up_m_s[0])
    return GRAVITY_M_S2 * float(np.sum(tc)) * dt / (GRAVITY_M_S2 * n * dt + dv)


def _thrust_lags(tc_s: float, tau_m: float):
    """The flight controller's thrust filter (τ_T) in series with the motor lag."""
    A = np.array([[-1.0 / tc_s, 0.0], [1.0 / tau_m, -1.0 / tau_m]])
    return A, np.array([[1.0 / tc_s], [0.0]]), np.array([[0.0, 1.0]])


def fit_thrust(data: AxisData, tau_m: float) -> Fit:
    """The thrust filter and delay, on the vertical velocity window by window (the
    motor lag known); t_hover from ``hover_thrust``."""
    _check_excitation("thrust", data.thrust_sp, 1e-4)
    t_h = hover_thrust(data)
    dt = data.dt_s
    tilt = np.cos(data.phi) * np.cos(data.theta)
    w = int(THRUST_WINDOW_S / dt)
    k0 = int(SETTLE_S / dt)
    starts = np.arange(k0, data.thrust_sp.size - w, w)

    def residual(p):
        tc, tau = p
        lagged = _simulate(*_thrust_lags(tc, tau_m), data.thrust_sp, dt, tau)
        accel = GRAVITY_M_S2 * (lagged * tilt / t_h - 1.0)
        out = []
        for k in starts:
            v = data.vz_up_m_s[k] + np.concatenate([[0.0], np.cumsum(accel[k : k + w - 1]) * dt])
            out.append(v - data.vz_up_m_s[k : k + w])
        return np.concatenate(out)

    # Each window starts from the measured (noisy) velocity: its error is common to
    # the window and left in the residuals.
    y = np.concatenate([data.vz_up_m_s[k : k + w] - data.vz_up_m_s[k] for k in starts])
    fit = _fit("thrust", ("time_constant_s", "delay_s"), [0.02, 0.01], [0.001, 0.0],
               [1.0, DELAY_MAX_S], residual, y)  # fmt: skip
    return dataclasses.replace(fit, names=fit.names + ("hover_thrust",),
                               values=fit.values + (t_h,), std=fit.std + (math.nan,))  # fmt: skip


def axis_data(t_s: np.ndarray, setpoints: dict[str, np.ndarray], meas: dict[str, np.ndarray]):
    """``AxisData`` from a tick-sampled flight: setpoints roll pitch yaw_rate thrust,
    measurements phi theta psi R, the body velocity u v w and, if given, vz_up (m/s,
    up; else from the body velocity and the attitude)."""
    if t_s.size < 2:
        raise IdentificationError(f"only {t_s.size} ticks: nothing to identify")
    dt = float(np.median(np.diff(t_s)))
    if "vz_up" in meas:
        vz_up = np.asarray(meas["vz_up"], float)
    else:
        vel_frd = np.column_stack([meas["u"], meas["v"], meas["w"]])
        vz_up = np.empty(t_s.size)
        for k in range(t_s.size):
            rot = rotation_ned_frd(meas["phi"][k], meas["theta"][k], meas["psi"][k])
            vz_up[k] = -(rot[2] @ vel_frd[k])
    return AxisData(
        dt_s=dt, roll_sp=setpoints["roll"], pitch_sp=setpoints["pitch"],
        yaw_rate_sp=setpoints["yaw_rate"], thrust_sp=setpoints["thrust"], phi=meas["phi"],
        theta=meas["theta"], rate_r=meas["R"], vz_up_m_s=vz_up, u_m_s=meas["u"],
        v_m_s=meas["v"],
    )  # fmt: skip


def identify(data: AxisData, airframe: Airframe) -> dict[str, Fit]:
    """All four fits (module docstring)."""
    if data.roll_sp.size < MIN_SAMPLES:
        raise IdentificationError(
            f"only {data.roll_sp.size} ticks: need at least {MIN_SAMPLES} "
            f"({MIN_SAMPLES * data.dt_s:g} s) of flight to identify the loop"
        )
    tau_m = airframe.motor_time_constant_s
    roll, pitch, yaw_damping = body_axes(airframe)
    dt = data.dt_s
    return {
        "roll": fit_attitude_axis("roll", data.roll_sp, data.v_m_s, data.phi, dt, roll, tau_m),
        "pitch": fit_attitude_axis(
            "pitch", data.pitch_sp, data.u_m_s, data.theta, dt, pitch, tau_m
        ),  # fmt: skip
        "yaw": fit_yaw(
            data.yaw_rate_sp, data.rate_r, dt, yaw_damping, yaw_reaction(airframe), tau_m
        ),  # fmt: skip
        "thrust": fit_thrust(data, tau_m),
    }


def body_axes(airframe: Airframe) -> tuple[np.ndarray, np.ndarray, float]:
    """The airframe at hover with its rotors held (the direct interface's linearization):
    the roll [v, P, φ] and pitch [u, Q, θ] blocks, and the yaw damping −∂Ṙ/∂R."""
    from quadpilot.design.linearize import jacobians
    from quadpilot.model.plant import Plant
    from quadpilot.model.trim import hover_trim

    plant = Plant.from_airframe(airframe)
    tr = hover_trim(plant, "direct")
    A, _ = jacobians(plant, "direct", tr.x, tr.u)
    roll, pitch = [S.V, S.P, S.PHI], [S.U, S.Q, S.THETA]
    return A[np.ix_(roll, roll)], A[np.ix_(pitch, pitch)], float(-A[S.R, S.R])


def kept_defaults(fits: dict[str, Fit]) -> tuple[str, ...]:
    """Axes whose fit is too poor (VAF < MIN_VAF) to replace the airframe's default."""
    return tuple(axis for axis, f in fits.items() if f.vaf < MIN_VAF)


def fc_loop_from_fits(fits: dict[str, Fit], airframe: Airframe, name: str) -> FcLoop:
    """The emulated-structure loop that flies like the fits (module docstring); an axis
    in ``kept_defaults`` keeps the airframe's emulated loop."""
    base = emulated(airframe)
    poor = kept_defaults(fits)
    angle, rate = list(base.angle_p_1_s[:2]), list(base.rate)
    for k, axis in enumerate(("roll", "pitch")):
        if axis not in poor:
            angle[k] = fits[axis]["angle_p_1_s"]
            rate[k] = RatePid(fits[axis]["rate_p_1_s"])
    if "yaw" not in poor:
        rate[2] = RatePid(fits["yaw"]["rate_p_1_s"], ff=fits["yaw"]["ff_1_s"])
    delays = [fits[a]["delay_s"] for a in ("roll", "pitch") if a not in poor]
    delay = float(np.mean(delays)) if delays else base.delay_s
    tc = 0.0
    if "thrust" not in poor:
        tc = max(fits["thrust"]["time_constant_s"] + fits["thrust"]["delay_s"] - delay, 0.0)
    return dataclasses.replace(
        base, name=name, source="quadpilot identify", angle_p_1_s=(angle[0], angle[1], angle[0]),
        rate=tuple(rate), thrust_filter_hz=1.0 / (2 * math.pi * tc) if tc > 2e-3 else 0.0,
        delay_s=delay,
    )  # fmt: skip
