"""The offline gain pipeline: trim → linearize → reduce → LQ servo → Kalman → Gains.

One pure function per design, so ``quadpilot gains`` and the tests build
exactly the same thing.  Names, models and tunings: quadpilot.design.names.
"""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import scipy

from quadpilot.design.kalman import NoiseModel, kalman_design
from quadpilot.design.linearize import linearize
from quadpilot.design.lqservo import ServoWeights, lq_servo
from quadpilot.design.names import (
    DEFAULT_LOOP_RATE_HZ,
    DESIGN_MODEL,
    MODELS,
    TUNINGS,
    design_name,
)
from quadpilot.design.reduce import delete, fc_states, full_model, reduce_paper, residualize
from quadpilot.gainfile import Gains, KalmanGains, LinearModel, Provenance, ServoGains
from quadpilot.model import state as S
from quadpilot.model.airframe import RPM_TO_RAD_S, Airframe
from quadpilot.model.fc_loop import FcLoop, emulated, fc_loop_toml
from quadpilot.model.inputs import (
    ATTITUDE_SETPOINT_NAMES,
    ATTITUDE_SETPOINT_UNITS,
    PILOT_COMMAND_NAMES,
)
from quadpilot.model.plant import Plant
from quadpilot.model.trim import trim

# Bryson input limits per interface: the paper's ±1000 RPM per pilot command;
# for attitude setpoints the paper's 5° tilt bound, a gentle yaw rate and a
# thrust band of ±0.1 around hover (the "bryson" tuning, kept for comparison).
INPUT_LIMITS = {
    "direct": (1000.0 * RPM_TO_RAD_S,) * 4,
    "attitude": (math.radians(5.0), math.radians(5.0), math.radians(10.0), 0.1),
}
# Weights tuned on the descending spiral (see scripts/reproduce_paper.py), per
# (interface, model, tuning): the servo weights, the saturation limits and the
# Kalman filter's loop transfer recovery (NoiseModel.input_recovery_std, input
# units/√s, fictitious, not flown).
# * direct, rotors: stiffer position and integrator weights lower the
#   noise budget, and on the 11-state model they chatter on the ±1000 RPM limits
#   because of the motor lag it drops; keeping the rotors removes that.  The inputs
#   are weighted as if limited to ±50 RPM (input_weight_scale 0.05; saturation stays
#   at ±1000 RPM): at the Bryson ±1000 RPM the discrete LQ sits in its cheap-control
#   limit, where the loop has an input gain margin ≈ 1.3.  Input recovery 1: without
#   it the Kalman filter caps the input gain margin near 2.  Linear noise budget
#   1.38 cm (paper model 3.26), margins at the plant input ≥ 7.8× gain / 41° phase.
# * direct, reduced: the paper's model.  The yaw-rate limit is relaxed from the
#   paper's 2 °/s to 20 °/s: at 2 °/s the yaw loop gain per 10 ms tick is ≈ 1 and
#   the motor lag the model leaves out makes it diverge (10 °/s is marginal).
# * attitude, reduced, bryson: the paper's weights; 12° of phase at the plant input,
#   unstable with ArduPilot's and PX4's loops (its report).
# * attitude, reduced, default: made robust to the flight controller.  A
#   little input recovery (0.03) moves the roll/pitch crossover from ≈ 250 rad/s, where
#   the gyro feedthrough met every loop's lag, down to ≈ 20 rad/s; P Q and R weighted
#   at 40 and 20 °/s take the rate feedback off the flight controller's own rate loop.
#   Position weighted hard and the double integrator soft (the spiral still settles
#   under 1 cm) for the paper's noise; saturation at ±25° tilt, ±50 °/s yaw rate and a
#   ±0.375 thrust band (mass 0.7-1.3×), weighted as ±8°, ±16 °/s, ±0.12.  Holding the
#   heading, ψ's integrators are weighted 10⁻⁶ of the positions' and R at 60 °/s: the
#   positions' integrator weights on ψ put a yaw crossover near 140 rad/s (8° of phase).
_ATTITUDE_ROBUST_LIMITS = (math.radians(25.0), math.radians(25.0), math.radians(50.0), 0.375)
TUNED = {
    ("direct", "rotors", "default"): dict(
        position_weight=1.0e6, e_i_weight=3.0e4, e_ii_weight=3.0e7,
        rate_limit_rad_s=math.radians(10.0), yaw_rate_limit_rad_s=math.radians(20.0),
        input_weight_scale=0.05, input_limits=INPUT_LIMITS["direct"], input_recovery_std=1.0,
    ),
    ("direct", "reduced", "default"): dict(
        position_weight=1.0, e_i_weight=3.0e4, e_ii_weight=3.0e6,
        yaw_rate_limit_rad_s=math.radians(20.0), input_limits=INPUT_LIMITS["direct"],
        input_recovery_std=0.0,
    ),
    ("attitude", "reduced", "bryson"): dict(
        position_weight=1.0, e_i_weight=3.0e4, e_ii_weight=3.0e6,
        input_limits=INPUT_LIMITS["attitude"], input_recovery_std=0.0,
    ),
    ("attitude", "reduced", "default"): dict(
        position_weight=1.0e4, e_i_weight=1.0e5, e_ii_weight=1.0e6,
        rate_limit_rad_s=math.radians(40.0), yaw_rate_limit_rad_s=math.radians(20.0),
        input_weight_scale=0.32, input_limits=_ATTITUDE_ROBUST_LIMITS,
        input_recovery_std=0.03,
    ),
}  # fmt: skip
# What a heading design changes, per (interface, model, tuning).
HEADING_TUNED = {
    ("attitude", "reduced", "default"): dict(
        yaw_rate_limit_rad_s=math.radians(60.0), heading_integrator_scale=1e-6
    ),
}


def _tuned(interface: str, model: str, tuning: str) -> dict:
    if (interface, model, tuning) not in TUNED:
        raise ValueError(f"no {tuning} weights for the {interface} interface on the {model} "
                         "model: pass weights")  # fmt: skip
    return TUNED[interface, model, tuning]


def default_weights(
    interface: str, model: str | None = None, tuning: str = "default", heading: bool = False
) -> ServoWeights:
    """The tuned servo weights (with their saturation limits) of a design."""
    model = model or DESIGN_MODEL[interface]
    tuned = dict(_tuned(interface, model, tuning))
    tuned.pop("input_recovery_std")
    if heading:
        tuned.update(HEADING_TUNED.get((interface, model, tuning), {}))
    return ServoWeights(**tuned)


def default_noise(interface: str, model: str | None = None, tuning: str = "default"):
    """The paper's noise model with the design's loop transfer recovery."""
    tuned = _tuned(interface, model or DESIGN_MODEL[interface], tuning)
    return NoiseModel(input_recovery_std=tuned["input_recovery_std"])


def model_of(gains: Gains) -> str:
    """The design model of a gain file: are the rotor speeds among its states?"""
    return "rotors" if S.ETA1 in gains.state_indices else "reduced"


def design_gains(
    airframe: Airframe,
    *,
    interface: str = "direct",
    n_integrators: int = 2,
    heading: bool = False,
    loop_rate_hz: float = DEFAULT_LOOP_RATE_HZ,
    weights: ServoWeights | None = None,
    noise: NoiseModel | None = None,
    model: str | None = None,
    tuning: str = "default",
    fc_loop: FcLoop | None = None,
    margins: bool = True,
) -> Gains:
    """Run the whole pipeline for one design.

    The attitude interface is linearized through ``fc_loop`` (default: the
    airframe's emulated loop), whose own states are residualized with the
    rotors'.  With ``margins`` the provenance records the design's stability
    margins at the plant input (quadpilot.design.margins) on that loop.
    """
    if interface not in INPUT_LIMITS:
        raise ValueError(f"interface must be 'direct' or 'attitude', got {interface!r}")
    if not (math.isfinite(loop_rate_hz) and loop_rate_hz > 0):
        raise ValueError(f"loop rate must be positive, got {loop_rate_hz!r} Hz")
    model = model or DESIGN_MODEL[interface]
    if model not in MODELS:
        raise ValueError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
    if tuning not in TUNINGS:
        raise ValueError(f"tuning must be one of {', '.join(TUNINGS)}, got {tuning!r}")
    weights = weights or default_weights(interface, model, tuning, heading)
    noise = noise or default_noise(interface, model, tuning)
    dt_s = 1.0 / loop_rate_hz
    fc_loop = (fc_loop or emulated(airframe)) if interface == "attitude" else None
    # The design model residualizes the flight controller's states; its rate
    # integrators, which act below the loop's corner and have no fast equilibrium, are
    # left out (the margins keep them).
    design_plant = Plant.from_airframe(airframe, fc_loop and fc_loop.without_integrators())
    tr = trim(design_plant, interface)
    outputs = S.OUTPUT_STATES + ((S.PSI,) if heading else ())
    sys16 = linearize(design_plant, tr, output_states=outputs)
    if model == "reduced":  # the paper's 11 (12) states: rotors residualized
        red = reduce_paper(sys16, keep_heading=heading)
    else:  # 15 (16) states: rotor speeds and their 5 ms lag kept
        full = full_model(sys16)
        if fc_states(full):
            full = residualize(full, fc_states(full))
        red = full if heading else delete(full, (S.PSI,))
    A, B, C, D = (np.asarray(m) for m in (red.sys.A, red.sys.B, red.sys.C, red.sys.D))
    states = red.state_indices
    tracked = (S.X, S.Y, S.Z) + ((S.PSI,) if heading else ())
    cont = lq_servo(A, B, states, tracked, n_integrators, weights)
    disc = lq_servo(A, B, states, tracked, n_integrators, weights, dt_s=dt_s)
    Kx, KI, KII = disc.split(len(states))
    output_names = tuple(S.STATE_NAMES[k] for k in outputs)
    kf = kalman_design(A, B, C, states, output_names, noise, dt_s)
    if interface == "direct":
        input_names, input_units = PILOT_COMMAND_NAMES, ("rad/s",) * 4
    else:
        input_names, input_units = ATTITUDE_SETPOINT_NAMES, ATTITUDE_SETPOINT_UNITS
    gains = Gains(
        interface=interface,
        n_integrators=n_integrators,
        heading=heading,
        loop_rate_hz=float(loop_rate_hz),
        state_indices=states,
        state_names=red.state_names,
        state_units=red.state_units,
        input_names=input_names,
        input_units=input_units,
        output_names=output_names,
        output_units=tuple(S.STATE_UNITS[k] for k in outputs),
        tracked_names=tuple(S.STATE_NAMES[k] for k in tracked),
        trim_x=tr.x,
        trim_u=tr.u,
        model=LinearModel(A=A, B=B, C=C, D=D, Phi=kf.Phi, Gamma=kf.Gamma),
        servo=ServoGains(
            Kx=Kx, KI=KI, KII=KII, input_limits=weights.input_limits, Q=disc.Q, R=disc.R
        ),  # fmt: skip
        kalman=KalmanGains(
            Qd=kf.Qd,
            Rd=kf.Rd,
            K=kf.K_filter,
            P_posterior=kf.P_posterior,
            P_prior=kf.P_prior,
            L_predictor=kf.L_predictor,
            G=kf.G,
            W=kf.W,
            V=kf.V,
            L_continuous=kf.L_continuous,
        ),  # fmt: skip
        provenance=Provenance(
            airframe_name=airframe.name,
            airframe_hash=airframe.content_hash(),
            weights=dataclasses.asdict(weights),
            noise=dataclasses.asdict(noise),
            poles={
                "open_loop_full": list(np.linalg.eigvals(np.asarray(sys16.A))),
                "open_loop_reduced": list(np.linalg.eigvals(A)),
                "servo_continuous": list(cont.poles),
                "servo_discrete": list(disc.poles),
                "observer_continuous": list(kf.poles_continuous),
                "observer_discrete": list(kf.poles_discrete),
            },
            versions={
                "numpy": np.__version__,
                "scipy": scipy.__version__,
                "control": control.__version__,
            },  # fmt: skip
            design_name=design_name(interface, n_integrators, heading, model, tuning),
            fc_loop=_fc_loop_record(fc_loop) if fc_loop else {},
        ),
    )
    if not margins:
        return gains
    from quadpilot.design.margins import design_margins

    record = design_margins(gains, airframe, fc_loop).to_dict()
    return dataclasses.replace(
        gains, provenance=dataclasses.replace(gains.provenance, margins=record)
    )


def _fc_loop_record(fc: FcLoop) -> dict:
    """The FC loop a design was made for: its name and the file that recreates it."""
    return {"name": fc.name, "structure": fc.structure, "toml": fc_loop_toml(fc)}
