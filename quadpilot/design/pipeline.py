"""The offline gain pipeline: trim → linearize → reduce → LQ servo → Kalman → Gains.

One pure function per design, so ``quadpilot gains`` and the tests build
exactly the same thing.  Designs are named ``<interface>-<n>int[-heading]``.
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
from quadpilot.design.reduce import delete, full_model, reduce_paper
from quadpilot.gainfile import Gains, KalmanGains, LinearModel, Provenance, ServoGains
from quadpilot.model import state as S
from quadpilot.model.airframe import RPM_TO_RAD_S, Airframe
from quadpilot.model.inputs import (
    ATTITUDE_SETPOINT_NAMES,
    ATTITUDE_SETPOINT_UNITS,
    PILOT_COMMAND_NAMES,
)
from quadpilot.model.plant import Plant
from quadpilot.model.trim import trim

DEFAULT_LOOP_RATE_HZ = 100.0

# Bryson input limits per interface: the paper's ±1000 RPM per pilot command;
# for attitude setpoints the paper's 5° tilt bound, a gentle yaw rate and a
# thrust band of ±0.1 around hover.
INPUT_LIMITS = {
    "direct": (1000.0 * RPM_TO_RAD_S,) * 4,
    "attitude": (math.radians(5.0), math.radians(5.0), math.radians(10.0), 0.1),
}
# Design models: "reduced" is the paper's 11 states (12 with ψ), the rotor speeds
# residualized; "rotors" keeps the four rotor speeds and their 5 ms lag (15 / 16
# states).  Each interface has a default; the direct interface's paper model stays
# designed as ``direct-<n>int-paper``, the reproduction of the paper itself.
MODELS = ("reduced", "rotors")
DESIGN_MODEL = {"direct": "rotors", "attitude": "reduced"}
# Weights tuned on the descending spiral (see scripts/reproduce_paper.py), per
# (interface, model).
# * direct, rotors: stiffer position and integrator weights lower the
#   noise budget, and on the 11-state model they chatter on the ±1000 RPM limits
#   because of the motor lag it drops; keeping the rotors removes that.  The inputs
#   are weighted as if limited to ±50 RPM (input_weight_scale 0.05; saturation stays
#   at ±1000 RPM): at the Bryson ±1000 RPM the discrete LQ sits in its cheap-control
#   limit, where the loop has an input gain margin ≈ 1.3.  With the filter's input
#   recovery below: linear noise budget 1.38 cm (paper model 3.26), margins at the
#   plant input ≥ 7.8× gain / 41° phase.
# * direct, reduced: the paper's model.  The yaw-rate limit is relaxed from the
#   paper's 2 °/s to 20 °/s: at 2 °/s the yaw loop gain per 10 ms tick is ≈ 1 and
#   the motor lag the model leaves out makes it diverge (10 °/s is marginal).
# * attitude, reduced: the paper's weights.
TUNED = {
    ("direct", "rotors"): dict(
        position_weight=1.0e6, e_i_weight=3.0e4, e_ii_weight=3.0e7,
        rate_limit_rad_s=math.radians(10.0), yaw_rate_limit_rad_s=math.radians(20.0),
        input_weight_scale=0.05,
    ),
    ("direct", "reduced"): dict(
        position_weight=1.0, e_i_weight=3.0e4, e_ii_weight=3.0e6,
        yaw_rate_limit_rad_s=math.radians(20.0),
    ),
    ("attitude", "reduced"): dict(position_weight=1.0, e_i_weight=3.0e4, e_ii_weight=3.0e6),
}  # fmt: skip
# Loop transfer recovery (NoiseModel.input_recovery_std, rad/s/√s) per model: without
# it the Kalman filter caps the input gain margin of the rotors design near 2.
INPUT_RECOVERY_STD = {"rotors": 1.0, "reduced": 0.0}


def default_weights(interface: str, model: str | None = None) -> ServoWeights:
    model = model or DESIGN_MODEL[interface]
    if (interface, model) not in TUNED:
        raise ValueError(f"no tuned weights for the {interface} interface on the {model} "
                         "model: pass weights")  # fmt: skip
    return ServoWeights(input_limits=INPUT_LIMITS[interface], **TUNED[interface, model])


def model_of(gains: Gains) -> str:
    """The design model of a gain file: are the rotor speeds among its states?"""
    return "rotors" if S.ETA1 in gains.state_indices else "reduced"


# Name suffix of a design on a model that is not its interface's default.
MODEL_SUFFIX = {"reduced": "-paper", "rotors": "-rotors"}


def design_name(interface: str, n_integrators: int, heading: bool, model: str | None = None) -> str:
    name = f"{interface}-{n_integrators}int" + ("-heading" if heading else "")
    model = model or DESIGN_MODEL[interface]
    return name + ("" if model == DESIGN_MODEL[interface] else MODEL_SUFFIX[model])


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
) -> Gains:
    """Run the whole pipeline for one design."""
    if interface not in INPUT_LIMITS:
        raise ValueError(f"interface must be 'direct' or 'attitude', got {interface!r}")
    if not (math.isfinite(loop_rate_hz) and loop_rate_hz > 0):
        raise ValueError(f"loop rate must be positive, got {loop_rate_hz!r} Hz")
    model = model or DESIGN_MODEL[interface]
    if model not in MODELS:
        raise ValueError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
    weights = weights or default_weights(interface, model)
    noise = noise or NoiseModel(input_recovery_std=INPUT_RECOVERY_STD[model])
    dt_s = 1.0 / loop_rate_hz
    plant = Plant.from_airframe(airframe)
    tr = trim(plant, interface)
    outputs = S.OUTPUT_STATES + ((S.PSI,) if heading else ())
    sys16 = linearize(plant, tr, output_states=outputs)
    if model == "reduced":  # the paper's 11 (12) states: rotors residualized
        red = reduce_paper(sys16, keep_heading=heading)
    else:  # 15 (16) states: rotor speeds and their 5 ms lag kept
        red = full_model(sys16) if heading else delete(full_model(sys16), (S.PSI,))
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
    return Gains(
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
        ),
    )
