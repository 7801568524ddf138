"""The flight loop against the built-in SITL over UDP on 127.0.0.1, in lockstep:
the paper's spiral over MAVLink as well as in one process, the failsafes (the
vision hold's braking also on the wall clock), and bad traffic that changes
nothing."""

import math
import re
import socket

import numpy as np
import pytest
from conftest import REPO

from quadpilot.autopilot import Autopilot, FlightState, SupervisorLimits, level_hold
from quadpilot.autopilot.supervisor import DEFAULT_LIMITS
from quadpilot.closedloop import simulate_closed_loop
from quadpilot.estimate.kalman import PAPER_INITIAL_ERROR
from quadpilot.link.connection import VehicleLink
from quadpilot.link.profiles import SITL
from quadpilot.loop import FlightLoop
from quadpilot.reference.spec import parse_trajectory
from sitl.config import SitlConfig
from sitl.faultproxy import TO_COMPANION, TO_VEHICLE, FaultProxy, message_id
from sitl.testing import running_sitl
from sitl.wire import codec
from sitl.wire import mavlink as M

DURATION_S = 30.0
TRANSIENT_MAX_S = 4.0  # the paper's "≈ 4 s"
STEADY_MAX_ERROR_M = 0.01  # the paper's "< 1 cm"
AGREE_M = 0.002  # MAVLink flight vs in-process simulation
AGREE_TRANSIENT_S = 0.02  # two ticks
WALL_BOUND_S = 120.0
DROPOUT_AT_S = 2.0
LOSS_AFTER_TICKS = 100
SHORT_S = 1.5
INJECT_TICKS = range(20, 40)
IDENTICAL_M = 1e-12  # bad traffic must not change one bit of the flight
SEED = 6


def _url(address):
    host, port = address
    return f"udpout:{host}:{port}"


def _gains(committed_gains, interface):
    return committed_gains(f"{interface}-2int")


def _autopilot(gains, limits=DEFAULT_LIMITS):
    return Autopilot(gains, "spiral", limits=limits, initial_offset=PAPER_INITIAL_ERROR)


def _loop(url, gains, limits=DEFAULT_LIMITS, on_tick=None):
    link = VehicleLink(url, SITL)
    link.open(heartbeat_timeout_s=10.0)
    loop = FlightLoop(link, _autopilot(gains, limits), on_tick=on_tick)
    loop.start()
    return link, loop


# The vision system at the loop rate, as the in-process simulation measures every tick.
VISION_AT_LOOP_RATE = {"SR_VPOS_HZ": 100.0, "SR_ODOM_HZ": 100.0}


def _fly(lockstep_sitl, gains, duration_s, on_tick=None, **params):
    with lockstep_sitl(**VISION_AT_LOOP_RATE, **params) as (_, _, url):
        link, loop = _loop(url, gains, on_tick=on_tick)
        try:
            loop.run(duration_s, WALL_BOUND_S)
            loop.finish()
        finally:
            link.close()
    return link, loop


@pytest.mark.parametrize("interface", ["direct", "attitude"])
def test_spiral_over_mavlink_meets_the_paper_and_matches_in_process(
    committed_gains, lockstep_sitl, airframe, interface
):
    gains = _gains(committed_gains, interface)
    _, loop = _fly(lockstep_sitl, gains, DURATION_S)
    flown = loop.record()
    m = flown.metrics()
    spiral = parse_trajectory("spiral", start_ned_m=(0.0, 0.0, 0.0))
    sim = simulate_closed_loop(gains, spiral, duration_s=DURATION_S, airframe=airframe)
    ms = sim.metrics()
    assert m.transient_s <= TRANSIENT_MAX_S
    assert m.steady_max_error_m < STEADY_MAX_ERROR_M
    assert abs(m.transient_s - ms.transient_s) <= AGREE_TRANSIENT_S
    assert abs(m.steady_max_error_m - ms.steady_max_error_m) <= AGREE_M
    assert abs(m.steady_rms_error_m - ms.steady_rms_error_m) <= AGREE_M
    # Tick by tick: the same ticks, the same position error.
    tracking = flown.state == "tracking"
    t = flown.columns["t_s"][tracking]
    assert len(t) == len(sim.t_s)
    np.testing.assert_allclose(t, sim.t_s, atol=1e-9)
    err = np.linalg.norm(flown.series("meas_", "XYZ") - flown.series("ref_", "XYZ"), axis=1)
    assert np.max(np.abs(err[tracking] - sim.position_error_m)) <= AGREE_M
    assert loop.state == FlightState.DONE  # landed and disarmed at the end
    assert loop.tracked_to_end and loop.result().end_reason is None


def test_vision_dropout_holds_then_lands_and_disarms(committed_gains, lockstep_sitl):
    gains = _gains(committed_gains, "direct")
    with lockstep_sitl() as (server, client, url):
        link, loop = _loop(url, gains)
        try:
            loop.run(DROPOUT_AT_S, WALL_BOUND_S)
            client.send(M.MAVLink_param_set_message(1, 1, b"VIS_DROP_PCT", 100.0, 9))
            state = loop.run(math.inf, WALL_BOUND_S)
            loop.finish()
        finally:
            link.close()
        armed, z_m = server.vehicle.armed, float(server.vehicle.x[2])
    S = FlightState
    assert state == S.DONE
    assert [tr.new for tr in loop.transitions[1:]] == [S.VISION_HOLD, S.LANDING, S.DONE]
    hold, land = loop.transitions[1:3]
    assert "no vision" in hold.reason
    cfg = loop.autopilot.limits
    assert (
        DROPOUT_AT_S + cfg.vision_timeout_s
        <= hold.t_s
        <= DROPOUT_AT_S + cfg.vision_timeout_s + 0.05
    )
    assert land.t_s - hold.t_s == pytest.approx(cfg.hold_s, abs=0.011)
    # During the level hold the vehicle stayed level (it did not tumble).
    held = loop.record()
    in_hold = held.state == S.VISION_HOLD
    assert np.max(np.abs(held.columns["meas_phi"][in_hold])) < math.radians(10)
    assert not armed and z_m == 0.0
    # ... and the result names what ended the flight (`fly` / `demo` exit 1 on it)
    assert not loop.tracked_to_end and "no vision" in loop.result().end_reason


HOVER_ERROR = 0.08  # the vehicle is 8 % heavier than the design's model
HOLD_TEST_S = 3.0
TEST_CLIENT_SYSID = 255  # the fixture client's system id, allowed to set parameters here


def _hold_drift(committed_gains, tmp_path, clock: str, vehicle_velocity: bool):
    """A "hold" flight whose vision stops at DROPOUT_AT_S, held level for HOLD_TEST_S by
    the attitude design on a vehicle HOVER_ERROR heavier than designed for: the truth's
    height change over the hold and its vertical speed at the end (m, m/s)."""
    gains = _gains(committed_gains, "attitude")
    shipped = (REPO / "quadpilot" / "airframes" / "hummingbird.toml").read_text()
    heavier = tmp_path / "heavier.toml"
    heavier.write_text(re.sub(r"mass_kg = ([0-9.]+)",
                              lambda m: f"mass_kg = {float(m[1]) * (1 + HOVER_ERROR):.4f}",
                              shipped))  # fmt: skip
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock=clock, start="hover",
                        start_ned_m=(0.0, 0.0, -3.0), airframe_path=str(heavier),
                        allow_sysids=(TEST_CLIENT_SYSID,))  # fmt: skip
    with running_sitl(config) as (server, client):
        link = VehicleLink(_url(server.address), SITL)
        link.open(heartbeat_timeout_s=10.0)
        autopilot = Autopilot(gains, "hold", limits=SupervisorLimits(hold_s=HOLD_TEST_S))
        loop = FlightLoop(link, autopilot)
        try:
            loop.start()
            loop.run(DROPOUT_AT_S, WALL_BOUND_S)
            client.send(M.MAVLink_param_set_message(1, 1, b"VIS_DROP_PCT", 100.0, 9))
            if not vehicle_velocity:  # the vehicle stops its own velocity estimate too
                client.send(M.MAVLink_param_set_message(1, 1, b"SR_LPOS_HZ", 0.0, 9))
            loop.run(math.inf, WALL_BOUND_S)
            loop.finish()
        finally:
            link.close()
    flown = loop.record()
    hold = flown.state == FlightState.VISION_HOLD
    assert hold.sum() >= 0.9 * HOLD_TEST_S / gains.dt_s  # the whole hold was flown
    z, w = flown.columns["truth_Z"][hold], flown.columns["truth_w"][hold]
    return float(z[-1] - z[0]), float(abs(w[-1]))


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_the_vision_hold_brakes_the_vertical_velocity_of_a_hover_error(
    committed_gains, tmp_path, clock
):
    """On a vehicle 8 % heavier than designed, after 2 s of tracking to learn it, the
    level hold braking the vehicle's own vertical velocity (LOCAL_POSITION_NED.vz)
    moves less than half as far in 3 s as the learned thrust alone, and ends it below
    the speed an 8 % error leaves in the braking loop (ε g τ), the other faster."""
    braked_m, braked_speed = _hold_drift(committed_gains, tmp_path, clock, True)
    free_m, free_speed = _hold_drift(committed_gains, tmp_path, clock, False)
    bound_m_s = HOVER_ERROR * 9.81 * level_hold.VELOCITY_TIME_CONSTANT_S
    assert abs(braked_m) <= 0.5 * abs(free_m), (braked_m, free_m)
    assert braked_speed <= bound_m_s and free_speed >= 2 * braked_speed, (
        braked_speed, free_speed)  # fmt: skip


def test_estimate_outside_the_box_lands_and_disarms(committed_gains, lockstep_sitl):
    """The spiral leaves a 0.2 m box within seconds: land, then done when disarmed."""
    box_m = 0.2
    limits = SupervisorLimits(box_half_m=box_m)
    with lockstep_sitl() as (server, _, url):
        link, loop = _loop(url, _gains(committed_gains, "direct"), limits)
        try:
            state = loop.run(DURATION_S, WALL_BOUND_S)
        finally:
            link.close()
        armed = server.vehicle.armed
    assert state == FlightState.DONE and not armed
    assert [tr.new for tr in loop.transitions[1:]] == [FlightState.LANDING, FlightState.DONE]
    assert f"outside the ±{box_m:g} m box" in loop.transitions[1].reason
    flown = loop.record()
    t_land = loop.transitions[1].t_s
    before = flown.columns["t_s"] < t_land
    offset = np.abs(flown.series("est_", "XYZ") - flown.series("est_", "XYZ")[0]).max(axis=1)
    assert np.max(offset[before]) <= box_m + 0.01  # not before it left the box
    assert offset[np.argmax(~before)] > box_m - 0.01  # but as soon as it did


_SETPOINT_IDS = (M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET)


def test_attitude_loss_stops_commands_and_the_vehicle_failsafe_acts(committed_gains, lockstep_sitl):
    gains = _gains(committed_gains, "attitude")
    seen = {"attitude": 0, "setpoints": 0}

    def attitude_lost(data):  # the vehicle's ATTITUDE stream, from the LOSS_AFTER_TICKS'th
        if message_id(data) != M.MAVLINK_MSG_ID_ATTITUDE:
            return data
        seen["attitude"] += 1
        return None if seen["attitude"] > LOSS_AFTER_TICKS else data

    def count_setpoints(data):
        seen["setpoints"] += message_id(data) in _SETPOINT_IDS
        return data

    params = {"LOCKSTEP_WAIT_S": 0.002, "FS_LAND_DELAY_S": 0.2, "LAND_SPEED_M_S": 2.0}
    limits = SupervisorLimits(attitude_timeout_s=0.2)
    rewrite = {TO_COMPANION: attitude_lost, TO_VEHICLE: count_setpoints}
    with (
        lockstep_sitl(**params) as (server, _, _),
        FaultProxy(server.address, rewrite=rewrite) as proxy,
    ):
        link = VehicleLink(proxy.url, SITL)
        link.open(heartbeat_timeout_s=10.0)
        try:
            loop = FlightLoop(link, _autopilot(gains, limits))
            loop.start()
            state = loop.run(math.inf, WALL_BOUND_S)
            loop.finish()
        finally:
            link.close()
        armed = server.vehicle.armed
    lost = [tr for tr in loop.transitions if tr.new == FlightState.ATTITUDE_LOST]
    assert len(lost) == 1 and "no ATTITUDE" in lost[0].reason
    assert loop.setpoints_sent == LOSS_AFTER_TICKS  # each forwarded ATTITUDE answered once
    # ... and nothing else but start-up's one hover setpoint: none after the loss
    assert seen["setpoints"] == LOSS_AFTER_TICKS + 1
    assert state == FlightState.DONE and not armed  # the SITL's failsafe landed, disarmed it


def test_bad_traffic_changes_nothing_and_is_counted(committed_gains, lockstep_sitl):
    gains = _gains(committed_gains, "direct")
    rng = np.random.default_rng(SEED)
    own, foreign = codec(1, 197), codec(7, 1)  # the vision system's component, a stranger
    injector = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = {"junk": 0, "bad_crc": 0, "non_finite": 0, "foreign": 0, "replayed": 0}

    def inject(loop):
        if loop.ticks - 1 not in INJECT_TICKS:
            return
        t_us = round((loop.t_s) * 1e6)
        to = loop.link.local_address
        injector.sendto(bytes(rng.integers(0, 256, 40, dtype=np.uint8)).lstrip(b"\xfd\xfe"), to)
        good = M.MAVLink_vision_position_estimate_message(t_us, 5.0, 5.0, -5.0, 0, 0, 0)
        packet = bytearray(good.pack(own))
        packet[-1] ^= 0xFF
        injector.sendto(bytes(packet), to)
        nan = M.MAVLink_vision_position_estimate_message(t_us + 1, math.nan, 0, -3, 0, 0, 0)
        injector.sendto(nan.pack(own), to)
        injector.sendto(good.pack(foreign), to)
        injector.sendto(M.MAVLink_attitude_message(0, 1.0, 1.0, 0, 9, 9, 9).pack(foreign), to)
        replay = M.MAVLink_vision_position_estimate_message(t_us, 1.0, 1.0, -1.0, 0, 0, 0)
        injector.sendto(replay.pack(own), to)
        for key, n in (("junk", 1), ("bad_crc", 1), ("non_finite", 1), ("foreign", 2),
                       ("replayed", 1)):  # fmt: skip
            sent[key] += n

    try:
        clean_link, clean = _fly(lockstep_sitl, gains, SHORT_S)
        link, dirty = _fly(lockstep_sitl, gains, SHORT_S, on_tick=inject)
    finally:
        injector.close()
    a, b = clean.record(), dirty.record()
    for key in ("t_s", "meas_X", "meas_Y", "meas_Z", "sp_pitch", "sp_collective", "est_X"):
        assert key in a.columns
        np.testing.assert_allclose(b.columns[key], a.columns[key], rtol=0, atol=IDENTICAL_M)
    assert b.metrics() == a.metrics()
    assert link.stats.foreign - clean_link.stats.foreign == sent["foreign"]
    assert link.stats.garbage >= sent["junk"] + sent["bad_crc"]
    rej = dirty.decoder.rejected
    assert rej["non_finite"] == sent["non_finite"]
    assert rej["duplicate"] + rej["out_of_order"] + rej["stale"] == sent["replayed"]
    assert clean.decoder.rejected.total() == 0 and clean_link.stats.garbage == 0
