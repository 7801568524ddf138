"""ArduPilot and PX4 profiles against the SITL personalities over UDP on 127.0.0.1,
in lockstep: from the ground, take-off, the spiral with the attitude interface and
landing, the mode each enters, the
GUID_OPTIONS trap (preflight names the fix, fly refuses, forcing flies thrust as climb rate),
PX4's OFFBOARD pre-stream; and the thrust and yaw mapping on their own."""

import dataclasses
import math

import numpy as np
import pytest
from conftest import ARDUPILOT_READY, ARDUPILOT_VISION, PX4_READY

from quadpilot.autopilot import Autopilot, FlightState
from quadpilot.errors import UserError
from quadpilot.estimate.kalman import PAPER_INITIAL_ERROR
from quadpilot.flight import fly
from quadpilot.link.adapter import SetpointAdapter
from quadpilot.link.connection import CommandFailed, VehicleLink
from quadpilot.link.profiles import ARDUPILOT, PX4, SITL, px4_custom_mode, thrust_scale
from quadpilot.link.setpoints import encode
from quadpilot.link.startup import StartupConfig, start_vehicle
from quadpilot.loop import FlightLoop, LoopConfig
from quadpilot.model.inputs import attitude_loop_params
from quadpilot.preflight import run_preflight
from quadpilot.reference.plan import Takeoff
from sitl.setpoints import from_attitude_target
from sitl.wire import codec

DURATION_S = 30.0
FORCED_S = 6.0
TRANSIENT_MAX_S = 4.0  # the paper's "≈ 4 s"
STEADY_MAX_ERROR_M = 0.01  # the paper's "< 1 cm"
WALL_BOUND_S = 120.0
TAKEOFF_ALT_M = 2.0  # the spiral descends 1.45 m in 30 s
FLOAT32_TOL = 1e-6
PARAMS = {"ardupilot": ARDUPILOT_READY, "px4": PX4_READY}
PROFILE = {"ardupilot": ARDUPILOT, "px4": PX4}


@pytest.fixture(scope="module")
def gains(committed_gains):
    return committed_gains("attitude-2int")


def _yaw_gain(airframe):
    return attitude_loop_params(airframe).angle_gain_1_s


def _config(airframe):
    return LoopConfig(startup=StartupConfig(yaw_gain_1_s=_yaw_gain(airframe)))


def _fly(url, profile, gains, airframe, duration_s, **kw):
    seen = {"modes": set()}

    def on_tick(loop):
        seen["modes"].add(loop.link.status.custom_mode)
        seen["thrust_scale"] = loop.adapter.thrust_scale

    result = fly(url, gains, "spiral", vehicle=profile, duration_s=duration_s,
                 config=_config(airframe), initial_offset=PAPER_INITIAL_ERROR, on_tick=on_tick,
                 preflight_window_s=0.0, **kw)  # fmt: skip
    return result, seen


# Real flights start on the ground: PX4 enters OFFBOARD only on a live setpoint stream
# and arms there; ArduPilot gives no thrust for ≈ 3 s after arming (the profile's
# lift-off delay, measured), so the take-off waits that long on the ground.
@pytest.mark.parametrize("name", ["ardupilot", "px4"])
def test_each_profile_takes_off_enters_its_mode_flies_the_spiral_and_lands(
    airframe, gains, lockstep_sitl, name
):
    profile = PROFILE[name]
    takeoff = Takeoff(altitude_m=TAKEOFF_ALT_M, ground_wait_s=profile.liftoff_delay_s)
    with lockstep_sitl(name, on_ground=True, **PARAMS[name]) as (server, _, url):
        result, seen = _fly(url, profile, gains, airframe, DURATION_S, takeoff=takeoff)
        armed = server.vehicle.armed
    m = result.record.metrics()
    assert result.record.metrics_source == "truth"
    assert m.transient_s <= TRANSIENT_MAX_S
    assert m.steady_max_error_m < STEADY_MAX_ERROR_M
    assert result.tracked_to_end and result.landed  # our descent touched down
    assert profile.setpoint_custom_mode in seen["modes"]  # the heartbeat showed the setpoint mode
    assert result.state == FlightState.DONE and not armed  # landed in its land mode, disarmed
    assert seen["thrust_scale"] == pytest.approx(1.0, abs=FLOAT32_TOL)


def test_ardupilot_default_guid_options_fails_preflight_refuses_and_forced_reads_thrust_as_climb(
    airframe, gains, lockstep_sitl
):
    with lockstep_sitl("ardupilot", **ARDUPILOT_VISION) as (server, _, url):
        link = VehicleLink(url, ARDUPILOT)
        link.open()
        try:
            checks = {c.name: c for c in run_preflight(link, gains, vehicle="ardupilot",
                                                       window_s=0.0)}  # fmt: skip
        finally:
            link.close()
        assert checks["GUID_OPTIONS"].passed is False
        assert checks["GUID_OPTIONS"].fix == "set GUID_OPTIONS 8"
        assert [n for n, c in checks.items() if c.passed is False] == ["GUID_OPTIONS"]
        with pytest.raises(UserError, match="preflight failed"):
            _fly(url, ARDUPILOT, gains, airframe, FORCED_S)
        assert not server.vehicle.armed and server.vehicle.mode.name == "STABILIZE"
        result, seen = _fly(url, ARDUPILOT, gains, airframe, FORCED_S, force=True)
    assert ARDUPILOT.setpoint_custom_mode in seen["modes"]
    # Read as a climb rate, thrust follows the descending spiral only well above the hover
    # thrust (0.5 holds the height); the attitude design's thrust integrator finds that
    # level, so forced it still tracks.
    flown = result.record
    tracking = flown.state == "tracking"
    t_s, thrust = flown.columns["t_s"][tracking], flown.columns["sp_thrust"][tracking]
    settled = np.median(thrust[t_s > t_s[-1] - 1.0])
    assert float(gains.trim_u[3]) + 0.05 < settled < 0.5
    assert flown.metrics().transient_s is not None


def test_px4_refuses_offboard_without_the_prestream_and_the_profile_gets_it(
    airframe, gains, lockstep_sitl
):
    no_prestream = dataclasses.replace(PX4, prestream_s=0.0)
    startup = _config(airframe).startup
    with lockstep_sitl("px4", **PX4_READY) as (server, _, url):
        link = VehicleLink(url, no_prestream)
        link.open()
        try:
            # OFFBOARD is always allowed disarmed; arming there needs a live setpoint stream
            with pytest.raises(CommandFailed, match="ARM_DISARM refused .*TEMPORARILY_REJECTED"):
                start_vehicle(link, gains, startup)
            assert not server.vehicle.armed
        finally:
            link.close()
        link = VehicleLink(url, PX4)
        link.open()
        try:
            loop = FlightLoop(link, Autopilot(gains, "spiral"), _config(airframe))
            loop.start()
            assert server.vehicle.mode.name == "OFFBOARD"
            assert loop.run(0.5, WALL_BOUND_S) == FlightState.TRACKING
            loop.finish()
            loop.close()
        finally:
            link.close()


def test_thrust_maps_our_hover_onto_the_vehicles_and_clips(gains):
    model_hover = float(gains.trim_u[3])
    adapter = SetpointAdapter(PX4, "attitude", gains.input_row, thrust_scale(0.35, model_hover))
    sp = adapter.setpoint(gains.trim_u, 0.0)
    assert sp.values[3] == pytest.approx(0.35)
    assert adapter.setpoint([0, 0, 0, 1.0], 0.0).values[3] == 1.0  # clipped, never > 1
    assert thrust_scale(None, model_hover) == 1.0


def test_ardupilot_yaw_goes_into_the_quaternion_and_px4_uses_the_rate(airframe, gains):
    gain, rows = _yaw_gain(airframe), gains.input_row
    yaw_rate, heading = 0.1, 0.3
    ardupilot = SetpointAdapter(ARDUPILOT, "attitude", rows, 1.0, gain)
    ap = ardupilot.setpoint([0, 0, yaw_rate, 0.4], heading)
    back = from_attitude_target(_wire(encode(ap, (1, 1))))
    assert back.yaw_rad == pytest.approx(heading + yaw_rate / gain, abs=FLOAT32_TOL)
    # The controller's yaw loop, k·(target − heading), turns at the commanded rate.
    assert gain * (back.yaw_rad - heading) == pytest.approx(yaw_rate, rel=1e-5)
    px4 = SetpointAdapter(PX4, "attitude", rows).setpoint([0, 0, yaw_rate, 0.4], heading)
    back = from_attitude_target(_wire(encode(px4, (1, 1))))
    assert back.yaw_rad is None and back.values[2] == pytest.approx(yaw_rate, abs=FLOAT32_TOL)
    big = ardupilot.setpoint([0, 0, 100.0, 0.4], 0.0)
    assert big.heading_rad == pytest.approx(0.5)  # lead clipped


def test_profiles_encode_the_custom_modes():
    assert px4_custom_mode(6) == PX4.setpoint_custom_mode == 6 << 16
    assert PX4.mode_name(px4_custom_mode(4, 6)) == "AUTO.LAND"
    assert ARDUPILOT.setpoint_custom_mode == 4 and ARDUPILOT.mode_name(9) == "LAND"
    assert not ARDUPILOT.supports("direct") and not PX4.supports("direct")
    assert SITL.supports("direct") and math.isclose(PX4.prestream_s, 1.5)


def _wire(msg):
    """The message as the vehicle sees it: packed, then decoded (float32 fields)."""
    return codec(255, 0).decode(bytearray(msg.pack(codec(1, 191))))
