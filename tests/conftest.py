"""Fixtures shared by the test files: the shipped airframe, the committed gain
files (found relative to the repository, not the working directory) and a
lockstep SITL on 127.0.0.1 with its URL."""

import contextlib
from pathlib import Path

import pytest

from quadpilot.gainfile import load_gains
from quadpilot.model.airframe import load_airframe
from sitl.config import SitlConfig
from sitl.testing import running_sitl

REPO = Path(__file__).resolve().parent.parent
GAINS_DIR = REPO / "gains"
SITL_START_Z_M = -3.0  # hover start: high enough that no test trajectory reaches the ground
# The model's normalized hover thrust, which the vehicle's hover parameter must match.
MODEL_HOVER = float(load_gains(GAINS_DIR / "attitude-2int.json").trim_u[3])
# Parameters that make each personality ready to fly our attitude setpoints on vision
# (their defaults are the real stacks': PX4 EKF2_EV_CTRL 0 fuses no vision, hover 0.5;
# ArduPilot reads thrust as a climb rate, has no vision source, GPS on, hover 0.39).
PX4_READY = {"EKF2_EV_CTRL": 3, "MPC_THR_HOVER": MODEL_HOVER}
ARDUPILOT_VISION = {"VISO_TYPE": 1, "EK3_SRC1_POSXY": 6, "GPS1_TYPE": 0, "EK3_SRC1_VELXY": 0,
                    "EK3_SRC1_VELZ": 0, "MOT_THST_HOVER": MODEL_HOVER}  # fmt: skip
ARDUPILOT_READY = {**ARDUPILOT_VISION, "GUID_OPTIONS": 8}


@pytest.fixture(scope="session")
def airframe():
    return load_airframe()


@pytest.fixture(scope="session")
def committed_gains(airframe):
    """A committed gain file by design name ("direct-2int"), checked against the airframe."""
    cache = {}

    def load(name: str):
        if name not in cache:
            cache[name] = load_gains(
                GAINS_DIR / f"{name}.json", airframe_hash=airframe.content_hash()
            )
        return cache[name]

    return load


def _sitl_on(clock: str):
    @contextlib.contextmanager
    def start(personality: str = "generic", start_z_m: float = SITL_START_Z_M,
              on_ground: bool = False, **params):  # fmt: skip
        config = SitlConfig(
            connection="udpin:127.0.0.1:0", clock=clock,
            start="ground" if on_ground else "hover",
            start_ned_m=(0.0, 0.0, 0.0 if on_ground else start_z_m),
            personality=personality, params=params,
        )  # fmt: skip
        with running_sitl(config) as (server, client):
            host, port = server.address
            yield server, client, f"udpout:{host}:{port}"

    return start


# ``realtime_sitl`` for a fixture of wider scope (one flight read by several tests).
start_realtime_sitl = _sitl_on("realtime")


@pytest.fixture
def lockstep_sitl():
    """``with lockstep_sitl(personality="generic", **params) as (server, client, url)``:
    a lockstep SITL hovering at SITL_START_Z_M (``on_ground=True``: resting on the
    ground), its client and the URL to fly it."""
    return _sitl_on("lockstep")


@pytest.fixture
def realtime_sitl():
    """As ``lockstep_sitl``, on the wall clock: start-up races, lost packets and timing
    jitter are real."""
    return start_realtime_sitl
