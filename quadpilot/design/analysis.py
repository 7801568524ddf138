"""What a design report shows, computed once: structure, steps, margins, FC family.

``analyse(gains, airframe)`` gathers it into a ``DesignAnalysis``:

* controllability and observability (PBH) of the full model — the 16
  physical states and, on the attitude interface, the flight controller's
  loop states (the loop the design was made for, from its provenance) — and
  of the reduced design model;
* linear closed-loop steps of each tracked reference with the *continuous*
  servo on the reduced model and the runtime law's reference path,
  u = -K_x (x - I_rᵀ r) - K_I e_I - K_II e_II (quadpilot.control.servo), by
  python-control's ``step_response``: what the design intends before
  sampling and saturation;
* the stability margins at the plant input recorded in the provenance
  (quadpilot.design.margins) and, for an attitude design, the closed loop's
  spectral radius with every loop of the FC family (quadpilot.design.floors).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib

import control
import numpy as np

from quadpilot.design.floors import fc_family
from quadpilot.design.linearize import linearize
from quadpilot.design.lqservo import ServoWeights, augment, lq_servo, selection
from quadpilot.design.margins import closed_loop_radius
from quadpilot.design.reduce import (
    ModeReport,
    controllability_rank,
    observability_rank,
    pbh_modes,
)
from quadpilot.gainfile import Gains
from quadpilot.model import state as S
from quadpilot.model.airframe import RPM_TO_RAD_S, Airframe
from quadpilot.model.fc_loop import FcLoop, fc_loop_from_dict
from quadpilot.model.plant import Plant
from quadpilot.model.trim import trim

POSITION_STEP_M = 1.0
HEADING_STEP_RAD = math.radians(10.0)
RISE_LIMITS = (0.1, 0.9)  # rise time from 10 % to 90 % of the step
SETTLING_BAND = 0.02  # settled once within ±2 % of the step for good
STEP_SAMPLES = 2000
# Horizon: this many time constants of the slowest closed-loop pole, clipped.
HORIZON_TIME_CONSTANTS = 12.0
HORIZON_LIMITS_S = (10.0, 120.0)
REFERENCE_PATHS = {
    "runtime": "u = -K_x (x - I_rᵀ r) - K_I e_I - K_II e_II (quadpilot.control.servo)",
    "eq. 2": "u = -K_x x - K_I e_I - K_II e_II, r enters only through ė_I = r - I_r x",
}


@dataclasses.dataclass(frozen=True)
class StepResponse:
    """Closed-loop response to a step in one tracked reference."""

    name: str  # the stepped tracked state
    path: str  # key of REFERENCE_PATHS
    size: float  # SI (m or rad)
    t_s: np.ndarray
    tracked: np.ndarray  # (samples, tracked) deviations, SI
    input_fraction: np.ndarray  # (samples, inputs) input / saturation limit
    rise_time_s: float
    settling_time_s: float  # inf if not settled within the horizon
    overshoot_pct: float
    peak_inputs: np.ndarray  # max |input| per input, human units


@dataclasses.dataclass(frozen=True)
class DesignAnalysis:
    """Everything the report shows, computed once."""

    gains: Gains
    n_full: int
    ctrb_full: int
    obsv_full: int
    modes_full: list[ModeReport]
    n_reduced: int
    ctrb_reduced: int
    obsv_reduced: int
    modes_reduced: list[ModeReport]
    steps: list[StepResponse]
    family: list[tuple[str, float]]  # (FC loop, closed-loop spectral radius)

    @property
    def name(self) -> str:
        return self.gains.provenance.design_name


def input_scales(gains: Gains) -> list[tuple[float, str]]:
    """(factor, unit) turning each SI input into human units (RPM, °, °/s)."""
    if gains.interface == "direct":
        return [(1.0 / RPM_TO_RAD_S, "RPM")] * len(gains.input_names)
    return [_human_unit(u) for u in gains.input_units]


def _human_unit(unit: str) -> tuple[float, str]:
    return {
        "rad": (math.degrees(1.0), "°"),
        "rad/s": (math.degrees(1.0), "°/s"),
        "1": (1.0, "normalized"),
    }.get(unit, (1.0, unit))


def step_metrics(t_s: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """(rise, settling, overshoot %) of a response y normalised to a unit step."""
    lo, hi = (np.argmax(y >= level) if np.any(y >= level) else None for level in RISE_LIMITS)
    rise = math.inf if lo is None or hi is None else float(t_s[hi] - t_s[lo])
    outside = np.flatnonzero(np.abs(y - 1.0) > SETTLING_BAND)
    if outside.size == 0:
        settle = 0.0
    elif outside[-1] == y.size - 1:
        settle = math.inf
    else:
        settle = float(t_s[outside[-1] + 1])
    return rise, settle, max(0.0, float(y.max() - 1.0) * 100.0)


def step_responses(gains: Gains) -> list[StepResponse]:
    """Linear closed-loop steps of each tracked reference (continuous servo).

    Every design gets the runtime law's reference path; designs with
    integrators also get the paper's eq. 2 path, which has no proportional
    kick from r and so shows what the shift adds.  One continuous closed
    loop per path, from the references to [tracked outputs; inputs], stepped
    by ``control.step_response``.
    """
    A, B = gains.model.A, gains.model.B
    states = gains.state_indices
    tracked = tuple(S.STATE_NAMES.index(n) for n in gains.tracked_names)
    weights = gains.provenance.weights
    w = ServoWeights(**{**weights, "input_limits": tuple(weights["input_limits"])})
    K = lq_servo(A, B, states, tracked, gains.n_integrators, w).K
    n, p = A.shape[0], len(tracked)
    Ir = selection(tracked, states)
    Abar, Bbar = augment(A, B, Ir, gains.n_integrators)
    Acl = Abar - Bbar @ K
    slowest = np.min(np.abs(np.linalg.eigvals(Acl).real))
    horizon = float(np.clip(HORIZON_TIME_CONSTANTS / slowest, *HORIZON_LIMITS_S))
    t_s = np.linspace(0.0, horizon, STEP_SAMPLES + 1)
    integrator_rows = np.zeros((Abar.shape[0], p))
    integrator_rows[n : n + p] = np.eye(p) if gains.n_integrators >= 1 else 0.0
    kick = K[:, :n] @ Ir.T  # the runtime shift: u gets +K_x I_rᵀ r
    paths = ("runtime", "eq. 2") if gains.n_integrators >= 1 else ("runtime",)
    limits = np.asarray(weights["input_limits"], float)
    scales = np.array([f for f, _ in input_scales(gains)])
    sizes = np.array([HEADING_STEP_RAD if k == S.PSI else POSITION_STEP_M for k in tracked])
    C_out = np.vstack([np.hstack([Ir, np.zeros((p, Abar.shape[0] - n))]), -K])
    out = []
    for path in paths:
        Dr = kick if path == "runtime" else np.zeros_like(kick)
        sys = control.ss(Acl, (Bbar @ Dr + integrator_rows) * sizes, C_out,
                         np.vstack([np.zeros((p, p)), Dr * sizes]))  # fmt: skip
        resp = control.step_response(sys, T=t_s)
        for j, k in enumerate(tracked):
            y = resp.outputs[:p, j, :].T
            u = resp.outputs[p:, j, :].T
            rise, settle, overshoot = step_metrics(t_s, y[:, j] / sizes[j])
            out.append(
                StepResponse(
                    S.STATE_NAMES[k], path, float(sizes[j]), t_s, y, u / limits, rise, settle,
                    overshoot, np.abs(u).max(axis=0) * scales,
                )
            )  # fmt: skip
    return out


def design_fc_loop(gains: Gains) -> FcLoop | None:
    """The flight-controller loop an attitude design was made for (None: the airframe's
    emulated loop, or the direct interface)."""
    record = gains.provenance.fc_loop
    if gains.interface != "attitude" or not record.get("toml"):
        return None
    return fc_loop_from_dict(tomllib.loads(record["toml"]), "the gain file's fc_loop")


def full_model(gains: Gains, airframe: Airframe):
    """The full linear model the design started from (same trim and outputs)."""
    plant = Plant.from_airframe(airframe, design_fc_loop(gains))
    outputs = tuple(S.STATE_NAMES.index(n) for n in gains.output_names)
    return linearize(plant, trim(plant, gains.interface), output_states=outputs)


def family_stability(gains: Gains, airframe: Airframe) -> list[tuple[str, float]]:
    """(loop name, closed-loop spectral radius) for every loop of the FC family."""
    if gains.interface != "attitude":
        return []
    return [(fc.name, closed_loop_radius(gains, airframe, fc)) for fc in fc_family(airframe)]


def analyse(gains: Gains, airframe: Airframe) -> DesignAnalysis:
    if airframe.content_hash() != gains.airframe_hash:
        raise ValueError(
            f"report: gains were made for airframe {gains.provenance.airframe_name!r} "
            f"(sha256 {gains.airframe_hash[:12]}…), not {airframe.name!r}"
        )
    sys = full_model(gains, airframe)
    Af, Bf, Cf = (np.asarray(m) for m in (sys.A, sys.B, sys.C))
    A, B, C = gains.model.A, gains.model.B, gains.model.C
    return DesignAnalysis(
        gains,
        Af.shape[0], controllability_rank(Af, Bf), observability_rank(Af, Cf),
        pbh_modes(Af, Bf, Cf),
        A.shape[0], controllability_rank(A, B), observability_rank(A, C),
        pbh_modes(A, B, C),
        step_responses(gains),
        family_stability(gains, airframe),
    )  # fmt: skip
