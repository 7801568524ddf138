"""A sensor reading as the autopilot takes it: a tagged, checked ``Measurement``.

Produced by the link's decoders (``quadpilot.link.measurements``) from MAVLink
messages and by the in-process simulation from the true state; consumed by
``quadpilot.autopilot``, which needs nothing of MAVLink.  Values are SI, in
the frames of ``quadpilot.model.state`` (position NED, velocity and rates
body FRD), named like its states.
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType

ATTITUDE, POSITION, VELOCITY = "attitude", "vision_position", "body_velocity"
KIND_OF = {  # state name -> the kind of measurement that carries it
    **dict.fromkeys(("phi", "theta", "psi", "P", "Q", "R"), ATTITUDE),
    **dict.fromkeys(("X", "Y", "Z"), POSITION),
    **dict.fromkeys(("u", "v", "w"), VELOCITY),
}


@dataclasses.dataclass(frozen=True)
class Measurement:
    """Named values (SI, NED/FRD) of one message, stamped with the sender's time."""

    kind: str  # ATTITUDE | POSITION | VELOCITY
    time_s: float
    values: MappingProxyType  # name -> float, names from quadpilot.model.state

    def __post_init__(self):
        object.__setattr__(self, "values", MappingProxyType(dict(self.values)))
