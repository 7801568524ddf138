"""The robustness a committed design must show: margin floors and the FC-loop family.

``quadpilot gains --check`` fails a design below these floors: at
the plant input, every channel's phase margin ≥ 35° and gain margin ≥ 2×,
and the loop stable with ≥ 20 ms of extra delay on every input at once; an
attitude design also stable with every flight-controller loop in
``fc_family`` — the emulated, ArduPilot-like and PX4-like loops, each with
its angle, rate and yaw-rate bandwidths at ½× and 1.5×.  The paper's own
designs (``-paper``) and the designs kept for comparison (``-bryson``) are
reproductions, not defaults: they are reported, not held to the floors.
"""

from __future__ import annotations

import math

from quadpilot.model.airframe import Airframe
from quadpilot.model.fc_loop import FcLoop, ardupilot, emulated, px4

PHASE_MARGIN_MIN_DEG = 35.0
GAIN_MARGIN_MIN = 2.0
DELAY_MARGIN_MIN_S = 0.020
BANDWIDTH_FACTORS = (0.5, 1.5)
EXEMPT_SUFFIXES = ("-paper", "-bryson")


def held_to_floors(design_name: str) -> bool:
    return not design_name.endswith(EXEMPT_SUFFIXES)


def fc_family(airframe: Airframe) -> tuple[FcLoop, ...]:
    """The loops an attitude design must be stable with (module docstring)."""
    out = []
    for fc in (emulated(airframe), ardupilot(), px4()):
        out.append(fc)
        for knob in ("angle", "rate", "yaw"):
            out += [fc.scaled(**{knob: f}) for f in BANDWIDTH_FACTORS]
    return tuple(out)


def margin_failures(margins: dict) -> list[str]:
    """What in a ``Margins.to_dict()`` record is below the floors (empty: none)."""
    out = []
    if not margins.get("closed_loop_stable", False):
        return ["the closed loop is unstable"]
    for c in margins["channels"]:
        pm, gm = c["phase_margin_deg"], c["gain_margin"]
        if pm is not None and pm < PHASE_MARGIN_MIN_DEG:
            out.append(f"{c['name']} phase margin {pm:.1f}° < {PHASE_MARGIN_MIN_DEG:g}°")
        if gm is not None and gm < GAIN_MARGIN_MIN:
            out.append(f"{c['name']} gain margin {gm:.2f}× < {GAIN_MARGIN_MIN:g}×")
    delay = margins["uniform_delay_margin_s"]
    delay = math.inf if delay is None else delay
    if delay < DELAY_MARGIN_MIN_S:
        out.append(f"delay margin {delay * 1e3:.1f} ms < {DELAY_MARGIN_MIN_S * 1e3:g} ms")
    return out
