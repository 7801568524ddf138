"""The simulator's ground truth on the wire, read for the flight log only.

Our SITL sends DEBUG_FLOAT_ARRAY (#350) named ``TRUTH``, array_id 1,
time_usec = simulated time, data[0:12] = the model state in ``TRUTH_ORDER``
(NED m, body FRD m/s, rad, body FRD rad/s), noise-free, just before each
ATTITUDE (``sitl.truth`` sends it).  No flight controller sends it.  The
flight loop writes it to the log's ``truth_`` columns so a SITL flight's
metrics measure where the vehicle was, not where vision said; the autopilot
never sees it.
"""

from __future__ import annotations

TRUTH_NAME = "TRUTH"
TRUTH_ARRAY_ID = 1
TRUTH_ORDER = ("X", "Y", "Z", "u", "v", "w", "phi", "theta", "psi", "P", "Q", "R")


def is_truth(msg) -> bool:
    """Is ``msg`` the simulator's ground truth (not a stream of the stack's)?"""
    return msg.get_type() == "DEBUG_FLOAT_ARRAY" and msg.array_id == TRUTH_ARRAY_ID


def truth_values(msg) -> dict[str, float] | None:
    """The state a TRUTH message carries, by name; None for any other message."""
    if not is_truth(msg) or msg.name != TRUTH_NAME:
        return None
    return dict(zip(TRUTH_ORDER, (float(v) for v in msg.data[: len(TRUTH_ORDER)]), strict=True))
