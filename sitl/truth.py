"""Ground truth on the wire: the simulator's own state, for metrics only.

DEBUG_FLOAT_ARRAY (#350, MAVLink 2) named ``TRUTH``, array_id 1, time_usec =
simulated time, data[0:12] = X Y Z (NED, m), u v w (body FRD, m/s), φ θ ψ
(rad), P Q R (body FRD, rad/s) of the model state at the tick, noise-free
and never delayed or dropped; data[12:] = 0.  Sent every tick just before
ATTITUDE.  No flight controller sends it (ArduPilot's own SITL sends its
truth as SIMSTATE, with positions in degE7 — a centimetre, too coarse for
millimetre metrics), and quadpilot never reads it for control: only the
flight log's ``truth_`` columns take it (the contract: ``quadpilot.link.truth``).
"""

from __future__ import annotations

from quadpilot.link.truth import TRUTH_ARRAY_ID, TRUTH_NAME, TRUTH_ORDER
from quadpilot.model import state as S
from sitl.vehicle import Vehicle
from sitl.wire import mavlink

_LENGTH = 58  # DEBUG_FLOAT_ARRAY.data
_INDEX = [S.STATE_NAMES.index(name) for name in TRUTH_ORDER]  # model state -> TRUTH_ORDER
_PADDING = [0.0] * (_LENGTH - len(TRUTH_ORDER))


def truth_message(t_s: float, vehicle: Vehicle):
    data = vehicle.x[_INDEX].tolist() + _PADDING
    return mavlink.MAVLink_debug_float_array_message(
        round(t_s * 1e6), TRUTH_NAME.encode(), TRUTH_ARRAY_ID, data
    )
