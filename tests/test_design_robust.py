"""The default attitude designs made robust to the flight controller (issue 15): the
floors on the linear model, and nonlinear flights — in one process and against the
SITL over MAVLink — with every loop of the FC family, mass 0.7-1.3×, and the
paper's noise."""

import dataclasses

import numpy as np
import pytest

from quadpilot.autopilot import Autopilot
from quadpilot.closedloop import NoiseSettings, simulate_closed_loop
from quadpilot.design.analysis import family_stability
from quadpilot.design.floors import fc_family, margin_failures
from quadpilot.estimate.kalman import PAPER_INITIAL_ERROR
from quadpilot.gainfile import load_gains
from quadpilot.link.connection import VehicleLink
from quadpilot.link.profiles import SITL
from quadpilot.loop import FlightLoop
from quadpilot.model.airframe import load_airframe
from quadpilot.model.fc_loop import ardupilot, builtin, fc_loop_toml, px4
from sitl.config import SitlConfig
from sitl.testing import running_sitl

DEFAULTS = ("attitude-0int", "attitude-1int", "attitude-2int", "attitude-2int-heading")
SPIRAL_S = 20.0
NOISE_S = 60.0
SETTLE_S = 5.0
TRANSIENT_MAX_S = 4.0  # the paper's "≈ 4 s"
STEADY_MAX_ERROR_M = 0.01  # the paper's "< 1 cm"
NOISE_RMS_MAX_M = 0.02  # issue 15: steady rms ≤ 2 cm under the paper's noise
SATURATED_MAX = 0.10  # ... with roll/pitch saturated at most 10 % of the time
MASS_SCALES = (0.7, 1.3)
SITL_LOOPS = (("px4", dict(rate=0.5)), ("ardupilot", dict(angle=1.5)))
WALL_BOUND_S = 120.0


@pytest.fixture(scope="module")
def airframe():
    return load_airframe()


@pytest.fixture(scope="module")
def gains(airframe):
    return load_gains("gains/attitude-2int.json", airframe_hash=airframe.content_hash())


def roll_pitch_saturated(record) -> float:
    du = np.abs(record.u - record.trim_u)[:, :2]
    return float(np.mean(np.any(du >= record.input_limits[:2] * (1 - 1e-9), axis=1)))


@pytest.mark.parametrize("name", DEFAULTS)
def test_committed_default_attitude_designs_meet_the_floors(airframe, name):
    g = load_gains(f"gains/{name}.json", airframe_hash=airframe.content_hash())
    assert margin_failures(g.provenance.margins) == []
    radii = dict(family_stability(g, airframe))
    assert len(radii) == len(fc_family(airframe)) and max(radii.values()) < 1.0


def test_the_former_design_fails_them(airframe):
    g = load_gains("gains/attitude-2int-bryson.json", airframe_hash=airframe.content_hash())
    assert margin_failures(g.provenance.margins)
    radii = dict(family_stability(g, airframe))
    assert radii["ardupilot"] > 1.0 and radii["px4"] > 1.0


@pytest.mark.parametrize("index", range(21), ids=lambda i: f"family{i}")
def test_spiral_with_every_loop_of_the_family(airframe, gains, index):
    fc = fc_family(airframe)[index]
    rec = simulate_closed_loop(gains, "spiral", duration_s=SPIRAL_S, airframe=airframe,
                               fc_loop=fc)  # fmt: skip
    m = rec.metrics()
    assert rec.tracked_to_end, fc.name
    assert m.transient_s is not None and m.transient_s <= TRANSIENT_MAX_S, fc.name
    assert m.steady_max_error_m < STEADY_MAX_ERROR_M, fc.name


@pytest.mark.parametrize("mass", MASS_SCALES)
@pytest.mark.parametrize("loop", ["emulated", "ardupilot", "px4"])
def test_spiral_with_the_mass_off_by_30_percent(airframe, gains, mass, loop):
    rec = simulate_closed_loop(gains, "spiral", duration_s=SPIRAL_S,
                               airframe=airframe.scaled(mass=mass),
                               fc_loop=builtin(loop, airframe))  # fmt: skip
    m = rec.metrics()
    assert m.transient_s is not None and m.transient_s <= TRANSIENT_MAX_S
    assert m.steady_max_error_m < STEADY_MAX_ERROR_M


@pytest.mark.parametrize(
    ("loop", "seed"),
    [("emulated", 0), ("emulated", 1), ("px4", 0), ("px4", 1), ("ardupilot-unlimited", 0)],
)
def test_paper_noise_floor(airframe, gains, loop, seed):
    """≤ 2 cm rms with ≤ 10 % of roll/pitch saturated.  ArduPilot only with its input
    shaping's acceleration limits off (ATC_ACCEL_R_MAX = ATC_ACCEL_P_MAX = 0): at the
    defaults (1100 °/s²) the shaped target cannot follow the noise-driven commands."""
    if loop == "ardupilot-unlimited":
        fc = dataclasses.replace(ardupilot(), accel_max_rad_s2=(0.0, 0.0, 0.0))
    else:
        fc = builtin(loop, airframe)
    rec = simulate_closed_loop(gains, "spiral", duration_s=NOISE_S, airframe=airframe,
                               noise=NoiseSettings.paper(gains, seed), fc_loop=fc)  # fmt: skip
    assert rec.tracked_to_end
    assert rec.metrics(settle_s=SETTLE_S).steady_rms_error_m <= NOISE_RMS_MAX_M
    assert roll_pitch_saturated(rec) <= SATURATED_MAX


@pytest.mark.parametrize(("loop", "scale"), SITL_LOOPS, ids=[n for n, _ in SITL_LOOPS])
def test_spiral_over_mavlink_with_an_fc_loop_file(airframe, gains, tmp_path, loop, scale):
    """The SITL flies SET_ATTITUDE_TARGET through an FC-loop file (``--fc-loop FILE``)."""
    path = tmp_path / "loop.toml"
    path.write_text(fc_loop_toml(builtin(loop, airframe).scaled(**scale)))
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock="lockstep", start="hover",
                        start_ned_m=(0.0, 0.0, -3.0), fc_loop=str(path))  # fmt: skip
    with running_sitl(config) as (server, _):
        assert server.plant.fc_loop.structure == loop
        host, port = server.address
        link = VehicleLink(f"udpout:{host}:{port}", SITL)
        link.open(heartbeat_timeout_s=10.0)
        autopilot = Autopilot(gains, "spiral", initial_offset=PAPER_INITIAL_ERROR)
        loop_ = FlightLoop(link, autopilot)
        try:
            loop_.start()
            loop_.run(SPIRAL_S, WALL_BOUND_S)
            loop_.finish()
        finally:
            link.close()
    m = loop_.record().metrics()
    assert m.transient_s is not None and m.transient_s <= TRANSIENT_MAX_S
    assert m.steady_max_error_m < STEADY_MAX_ERROR_M


def test_the_family_holds_the_stated_loops(airframe):
    """Issue 15's family: the emulated, ArduPilot-like and PX4-like loops, each with
    every bandwidth at ½× and 1.5×."""
    family = fc_family(airframe)
    assert len(family) == 3 * (1 + 3 * 2)
    assert builtin("emulated", airframe) in family and ardupilot() in family and px4() in family
    assert px4().scaled(yaw=0.5) in family and ardupilot().scaled(rate=1.5) in family
