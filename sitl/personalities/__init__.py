"""Every personality the SITL can take, by the name ``--personality`` uses."""

from sitl.personalities.ardupilot import ARDUPILOT
from sitl.personalities.generic import GENERIC
from sitl.personalities.px4 import PX4
from sitl.personality import Personality

PERSONALITIES: dict[str, Personality] = {p.name: p for p in (GENERIC, ARDUPILOT, PX4)}

__all__ = ["PERSONALITIES"]
