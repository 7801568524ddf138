"""Nobody but quadpilot flies the vehicle (issue 19, item 4): MAVLink 2 signing end to
end, and the SITL's command-source policy even without it.

Each attack runs during a lockstep flight and is compared with the same flight
unattacked: refused traffic must leave the flight bit-identical (not one
setpoint, measurement or estimate differs), and be counted by reason.  At
the start of this work a system id 42 could force-disarm the SITL in flight,
switch it to LAND, stream setpoints and set its parameters, and signing
existed nowhere."""

import json
import logging
import math
import os
import secrets
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from quadpilot.autopilot import Autopilot, FlightState
from quadpilot.estimate.kalman import PAPER_INITIAL_ERROR
from quadpilot.flight import fly
from quadpilot.link.connection import CommandTimeout, NoHeartbeat, VehicleLink
from quadpilot.link.profiles import SITL
from quadpilot.link.signing import SigningKey, load_signing_key
from quadpilot.link.wire import FORCE_DISARM_MAGIC
from quadpilot.loop import FlightLoop
from sitl import authority
from sitl.authority import CLAIMING, CONTROLLED, OPEN, CommandAuthority, classify
from sitl.config import ConfigError, SitlConfig
from sitl.signing import signing_codec, signing_timestamp
from sitl.testing import running_sitl, statustexts
from sitl.wire import codec
from sitl.wire import mavlink as M

KEY = bytes(range(100, 132))
FLIGHT_S = 1.5
WALL_BOUND_S = 120.0
INJECT_TICKS = range(20, 40)
IDENTICAL_M = 1e-12
LAND, OFFBOARD = 3, 1  # the generic personality's custom modes
FOREIGN = 42
ANSWER_WAIT_S = 5.0
START_BOUND_S = 120.0  # the SITL process up (a loaded machine compiles slowly)
STOP_BOUND_S = 30.0  # ... and down after SIGINT
VISION_AT_LOOP_RATE = {"SR_VPOS_HZ": 100.0, "SR_ODOM_HZ": 100.0}
RECORD_COLUMNS = ("t_s", "meas_X", "meas_Y", "meas_Z", "sp_pitch", "sp_collective", "est_X")


def _key_file(tmp_path, key: bytes = KEY) -> str:
    path = tmp_path / "signing.key"
    path.write_text(key.hex() + "\n")
    return str(path)


def _config(clock: str = "lockstep", **kw) -> SitlConfig:
    return SitlConfig(connection="udpin:127.0.0.1:0", clock=clock, start="hover",
                      start_ned_m=(0.0, 0.0, -3.0), params=VISION_AT_LOOP_RATE, **kw)  # fmt: skip


def _secret_forms(key: bytes) -> tuple[str, ...]:
    return key.hex(), key.hex().upper(), repr(key), str(list(key)), key.hex()[:16]


class Sender:
    """A raw UDP MAVLink peer of the vehicle with its own codec (ids, key or none)."""

    def __init__(self, address, mav):
        self.address = address
        self.mav = mav
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.address)
        self.mav.seq = (self.mav.seq + 1) % 256

    def received(self, wait_s: float = 0.0) -> list:
        out, reader = [], codec(0, 0)  # reads signed and unsigned packets alike
        ready, _, _ = select.select([self.sock], [], [], wait_s)
        while ready:
            out.extend(reader.parse_buffer(self.sock.recv(65535)) or [])
            ready, _, _ = select.select([self.sock], [], [], 0)
        return out

    def close(self) -> None:
        self.sock.close()


def _takeover(t_s: float) -> list:
    """Every way to take the vehicle: disarm (forced too), LAND, parameters, setpoints."""
    flipped = [math.cos(1.0), math.sin(1.0), 0.0, 0.0]  # 115° of roll
    return [
        M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, FORCE_DISARM_MAGIC, 0, 0, 0, 0, 0
        ),  # fmt: skip
        M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0
        ),  # fmt: skip
        M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LAND, 0, 0, 0, 0, 0
        ),  # fmt: skip
        M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LAND),
        M.MAVLink_command_int_message(1, 1, 0, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0, 0),
        M.MAVLink_param_set_message(1, 1, b"SP_TIMEOUT_S", 0.05, M.MAV_PARAM_TYPE_REAL32),
        M.MAVLink_param_set_message(1, 1, b"SR_VPOS_HZ", 0.0, M.MAV_PARAM_TYPE_REAL32),
        M.MAVLink_set_attitude_target_message(0, 1, 1, 3, flipped, 0, 0, 0, 0.0),
        M.MAVLink_set_actuator_control_target_message(round(t_s * 1e6), 0, 1, 1, [0.0] * 8),
        M.MAVLink_manual_control_message(1, 0, 0, 0, 0, 0),
        M.MAVLink_set_gps_global_origin_message(1, 100_000_000, 100_000_000, 0, 0),
        M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, -1, 0, 0, 0, 0, 0
        ),  # fmt: skip
        M.MAVLink_request_data_stream_message(1, 1, 0, 0, 0),
    ]


COMMANDS_IN_TAKEOVER = 6  # COMMAND_LONG/INT and SET_MODE: each answered DENIED


def _fly(config, gains, key: SigningKey | None = None, on_tick=None):
    """A lockstep flight of FLIGHT_S from the paper's initial error; (server, link, loop,
    what the vehicle had at the end: armed, mode, SP_TIMEOUT_S, SR_VPOS_HZ)."""
    with running_sitl(config) as (server, _):
        host, port = server.address
        link = VehicleLink(f"udpout:{host}:{port}", SITL, signing_key=key)
        link.open(heartbeat_timeout_s=10.0)
        try:
            autopilot = Autopilot(gains, "spiral", initial_offset=PAPER_INITIAL_ERROR)
            loop = FlightLoop(link, autopilot, on_tick=lambda lp: on_tick(server, lp)
                              if on_tick else None)  # fmt: skip
            loop.start()
            loop.run(FLIGHT_S, WALL_BOUND_S)
            v = server.vehicle
            state = (v.armed, v.mode.name, server.params["SP_TIMEOUT_S"],
                     server.params["SR_VPOS_HZ"])  # fmt: skip
            loop.finish()
        finally:
            link.close()
    return server, link, loop, state


def _assert_identical(clean, attacked) -> None:
    """Every tracking tick the same to the bit, both tracked to the end and landed.  (The
    landing after it is left out: there the loop also acts on wall-clock timeouts, so on
    a loaded machine it need not repeat to the bit.)"""
    a, b = clean.record(), attacked.record()
    ta, tb = a.state == "tracking", b.state == "tracking"
    assert ta.sum() >= FLIGHT_S * 100 - 1 and tb.sum() == ta.sum()
    for key in RECORD_COLUMNS:
        np.testing.assert_allclose(b.columns[key][tb], a.columns[key][ta], rtol=0,
                                   atol=IDENTICAL_M)  # fmt: skip
    assert attacked.tracked_to_end and clean.tracked_to_end
    assert attacked.state == clean.state == FlightState.DONE


def test_a_signed_flight_flies_and_the_key_is_never_logged(tmp_path, caplog, committed_gains):
    key = load_signing_key(_key_file(tmp_path))
    gains = committed_gains("direct-2int")
    with caplog.at_level(logging.DEBUG):
        server, link, loop, state = _fly(_config(signing_key=key), gains, key)
    _, _, plain, _ = _fly(_config(), gains)
    _assert_identical(plain, loop)  # signing changes nothing in the flight
    assert state == (True, "OFFBOARD", 0.5, 100.0)
    assert (link.stats.unsigned, link.stats.bad_signature) == (0, 0)
    assert link.stats.received > 100  # it read the signed vehicle all along
    # Only the in-process test client's greeting came unsigned; every packet of ours was signed.
    assert server.bad.refusals == {"unsigned": 1, "bad_signature": 0, "not_in_control": 0}
    text = "\n".join(r.getMessage() for r in caplog.records) + repr(key) + repr(server.config)
    assert not any(s in text for s in _secret_forms(KEY))
    assert "signing on (key from" in text and "unsigned 1" in text  # the exit summary


def test_fly_takes_the_signing_key_through_to_the_link(tmp_path, committed_gains):
    key = load_signing_key(_key_file(tmp_path))
    with running_sitl(_config(signing_key=key)) as (server, _):
        host, port = server.address
        result = fly(f"udpout:{host}:{port}", committed_gains("direct-2int"), "spiral",
                     duration_s=FLIGHT_S, signing_key=key,
                     initial_offset=PAPER_INITIAL_ERROR)  # fmt: skip
        with pytest.raises(NoHeartbeat, match="signing refused"):
            fly(f"udpout:{host}:{port}", committed_gains("direct-2int"), "spiral",
                duration_s=FLIGHT_S, signing_key=SigningKey(secrets.token_bytes(32)))  # fmt: skip
    assert result.tracked_to_end
    assert server.bad.refusals["not_in_control"] == 0 and server.bad.refusals["bad_signature"] > 0


def test_unsigned_and_wrongly_signed_commands_and_setpoints_change_nothing(
    tmp_path, committed_gains
):
    key = load_signing_key(_key_file(tmp_path))
    gains = committed_gains("direct-2int")
    sent = {"unsigned": 0, "bad_signature": 0}
    senders = {}

    def attack(server, loop):
        if loop.ticks - 1 not in INJECT_TICKS:
            return
        if not senders:
            link_id = loop.link._conn.mav.signing.link_id  # quadpilot's signed stream
            own = loop.link.own_id
            future = signing_codec(*own, SigningKey(secrets.token_bytes(32)))
            future.signing.link_id = link_id
            future.signing.timestamp = signing_timestamp() + 10**12  # 4 months ahead
            replayed = signing_codec(FOREIGN, 190, key)  # our key, a recording 2 min old
            replayed.signing.timestamp = signing_timestamp(time.time() - 120)
            senders.update({
                "unsigned as us": (Sender(server.address, codec(*own)), "unsigned"),
                "unsigned foreign": (Sender(server.address, codec(FOREIGN, 190)), "unsigned"),
                "other key": (Sender(server.address, signing_codec(
                    FOREIGN, 190, SigningKey(secrets.token_bytes(32)))), "bad_signature"),
                "other key as us, far ahead": (Sender(server.address, future), "bad_signature"),
                "replayed": (Sender(server.address, replayed), "bad_signature"),
            })  # fmt: skip
        for sender, reason in senders.values():
            for msg in _takeover(loop.t_s):
                sender.send(msg)
                sent[reason] += 1

    try:
        _, _, clean, _ = _fly(_config(signing_key=key), gains, key)
        server, link, attacked, state = _fly(_config(signing_key=key), gains, key, attack)
    finally:
        for sender, _ in senders.values():
            sender.close()
    _assert_identical(clean, attacked)
    assert state == (True, "OFFBOARD", 0.5, 100.0)  # armed, its mode, its parameters
    refused = server.bad.refusals
    assert refused["unsigned"] == sent["unsigned"] + 1  # + the test client's greeting
    assert refused["bad_signature"] == sent["bad_signature"]
    assert refused["not_in_control"] == 0  # signing refused them before the policy saw them


def test_a_foreign_system_cannot_disarm_land_set_parameters_or_inject_setpoints(
    committed_gains, caplog
):
    gains = committed_gains("direct-2int")
    attacker: list[Sender] = []
    seen: list = []
    sent = [0]

    def attack(server, loop):
        if attacker:
            seen.extend(attacker[0].received())  # every tick: its socket never overflows
        if loop.ticks - 1 not in INJECT_TICKS:
            return
        if not attacker:
            attacker.append(Sender(server.address, codec(FOREIGN, 190)))
        for msg in _takeover(loop.t_s):
            attacker[0].send(msg)
            sent[0] += 1

    try:
        _, _, clean, _ = _fly(_config(), gains)
        with caplog.at_level(logging.DEBUG):
            server, link, attacked, state = _fly(_config(), gains, on_tick=attack)
        deadline = time.monotonic() + ANSWER_WAIT_S
        acks = lambda: [m for m in seen if m.get_type() == "COMMAND_ACK"]  # noqa: E731
        while len(acks()) < COMMANDS_IN_TAKEOVER * len(INJECT_TICKS) and (
            time.monotonic() < deadline
        ):
            seen.extend(attacker[0].received(0.1))
    finally:
        for a in attacker:
            a.close()
    _assert_identical(clean, attacked)
    assert state == (True, "OFFBOARD", 0.5, 100.0)
    assert server.authority.controller == link.own_id[0]
    assert server.bad.refusals["not_in_control"] == sent[0]
    answers = acks()
    assert len(answers) == COMMANDS_IN_TAKEOVER * len(INJECT_TICKS)
    assert {a.result for a in answers} == {M.MAV_RESULT_DENIED}
    assert {a.target_system for a in answers} == {FOREIGN}
    # Neither the attacker nor the log learns the force-disarm value.
    text = statustexts(seen) + [r.getMessage() for r in caplog.records]
    assert not any(str(FORCE_DISARM_MAGIC) in t for t in text)


def test_reading_stays_open_to_every_system_while_another_flies():
    with running_sitl(_config(clock="realtime")) as (server, client):
        client.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 3, [1, 0, 0, 0], 0, 0, 0, 0))
        assert client.arm().result == M.MAV_RESULT_ACCEPTED  # 255 controls now
        gcs = Sender(server.address, codec(FOREIGN, 190))
        try:
            gcs.send(M.MAVLink_param_request_read_message(1, 1, b"SP_TIMEOUT_S", -1))
            gcs.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                                    0, 0, 0, 0, 0, 0))  # fmt: skip
            gcs.send(M.MAVLink_param_set_message(1, 1, b"NOISE_POS_M", 0.001, 9))  # the world
            got, deadline = [], time.monotonic() + ANSWER_WAIT_S
            while time.monotonic() < deadline and not (
                {"PARAM_VALUE", "AUTOPILOT_VERSION", "COMMAND_ACK"} <= {m.get_type() for m in got}
            ):
                got += gcs.received(0.1)
            until = time.monotonic() + 0.5
            while time.monotonic() < until:  # and the telemetry every client gets
                got += gcs.received(0.1)
        finally:
            gcs.close()
        noise = server.params["NOISE_POS_M"]
    kinds = {m.get_type() for m in got}
    assert {"PARAM_VALUE", "AUTOPILOT_VERSION", "ATTITUDE"} <= kinds
    ack = next(m for m in got if m.get_type() == "COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_ACCEPTED and noise == pytest.approx(0.001)
    assert server.bad.refusals["not_in_control"] == 0


def test_allow_sysid_lets_a_named_second_system_command():
    with running_sitl(_config(clock="realtime", allow_sysids=(FOREIGN,))) as (server, client):
        client.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 3, [1, 0, 0, 0], 0, 0, 0, 0))
        assert client.arm().result == M.MAV_RESULT_ACCEPTED
        assert client.set_mode(OFFBOARD).result == M.MAV_RESULT_ACCEPTED
        senders = {n: Sender(server.address, codec(n, 190)) for n in (FOREIGN, FOREIGN + 1)}
        results = {}
        try:
            for n, sender in senders.items():
                sender.send(M.MAVLink_command_long_message(
                    1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LAND,
                    0, 0, 0, 0, 0))  # fmt: skip
                deadline = time.monotonic() + ANSWER_WAIT_S
                while n not in results and time.monotonic() < deadline:
                    acks = [m for m in sender.received(0.1) if m.get_type() == "COMMAND_ACK"]
                    if acks:
                        results[n] = acks[0].result
                        if n == FOREIGN:
                            mode = server.vehicle.mode.name
        finally:
            for sender in senders.values():
                sender.close()
    assert results == {FOREIGN: M.MAV_RESULT_ACCEPTED, FOREIGN + 1: M.MAV_RESULT_DENIED}
    assert mode == "LAND"
    assert server.authority.controller == 255  # the allowed system did not take control


def _acked(sender: Sender, wait_s: float = ANSWER_WAIT_S) -> int | None:
    """Send a read-only REQUEST_MESSAGE; its COMMAND_ACK result, or None if unanswered
    within ``wait_s``."""
    while sender.received():
        pass  # the telemetry so far: an ACK in the socket's buffer is this request's
    sender.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                               M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                               0, 0, 0, 0, 0, 0))  # fmt: skip
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        acks = [m for m in sender.received(0.1) if m.get_type() == "COMMAND_ACK"]
        if acks:
            return acks[0].result
    return None


def test_setup_signing_changes_the_key_for_the_controller_only(caplog):
    old, new = SigningKey(KEY), SigningKey(secrets.token_bytes(32))
    with (caplog.at_level(logging.DEBUG),
          running_sitl(_config(clock="realtime", signing_key=old)) as (server, _)):  # fmt: skip
        pilot = Sender(server.address, signing_codec(255, 190, old))
        foreign = Sender(server.address, codec(FOREIGN, 190))
        try:
            pilot.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 3, [1, 0, 0, 0], 0, 0,
                                                             0, 0))  # fmt: skip
            assert _acked(pilot) == M.MAV_RESULT_ACCEPTED
            foreign.send(M.MAVLink_setup_signing_message(1, 1, list(bytes(32)), 0))  # "off"
            assert _acked(pilot) == M.MAV_RESULT_ACCEPTED and server.transport.signed
            stamp = signing_timestamp() + 1000
            pilot.send(M.MAVLink_setup_signing_message(1, 1, list(new.secret), stamp))
            assert _acked(pilot, wait_s=1.0) is None  # our old key is refused now
            pilot.mav.signing.secret_key = new.secret
            pilot.mav.signing.timestamp = stamp + 1
            rotated = _acked(pilot)
            pilot.send(M.MAVLink_setup_signing_message(1, 1, list(bytes(32)), 0))
            assert _acked(foreign) == M.MAV_RESULT_ACCEPTED  # off: unsigned reads work
            signed_after = server.transport.signed
        finally:
            pilot.close()
            foreign.close()
    assert rotated == M.MAV_RESULT_ACCEPTED and not signed_after
    assert server.bad.refusals["unsigned"] >= 1 and server.bad.refusals["bad_signature"] >= 1
    text = "\n".join(r.getMessage() for r in caplog.records)
    assert "key from SETUP_SIGNING from system 255" in text and "signing off" in text
    assert not any(s in text for forms in (_secret_forms(KEY), _secret_forms(new.secret))
                   for s in forms)  # fmt: skip


def test_a_configuring_ground_station_does_not_take_control_and_a_silent_one_loses_it():
    now = [0.0]
    auth = CommandAuthority(clock=lambda: now[0])
    param_set = M.MAVLink_param_set_message(1, 1, b"SP_TIMEOUT_S", 1.0, 9)
    arm = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0,
                                         0, 0, 0, 0)  # fmt: skip
    request = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 1, 0, 0, 0,
                                             0, 0, 0)  # fmt: skip
    assert classify("PARAM_SET", param_set, "SP_TIMEOUT_S") == CONTROLLED
    assert classify("PARAM_SET", param_set, "VIS_DROP_PCT") == OPEN
    assert classify("COMMAND_LONG", arm) == CLAIMING
    assert classify("COMMAND_LONG", request) == OPEN
    assert classify("HEARTBEAT", None) == OPEN
    assert auth.permits(255, CONTROLLED) and auth.controller is None  # the GCS configures
    assert auth.permits(1, CLAIMING) and auth.controller == 1  # the companion arms
    assert not auth.permits(255, CONTROLLED) and not auth.permits(255, CLAIMING)
    assert auth.permits(255, OPEN)
    now[0] += authority.CONTROLLER_SILENT_S / 2
    auth.heard(1)
    now[0] += authority.CONTROLLER_SILENT_S / 2 + 1.0
    assert not auth.permits(255, CLAIMING)  # heard half-way: still in control
    now[0] += authority.CONTROLLER_SILENT_S + 1.0
    assert auth.permits(255, CLAIMING) and auth.controller == 255  # the GCS takes over


def _ctrl_c_as_in_a_terminal() -> None:
    """In the child before exec: SIGINT delivered and default, as a terminal's foreground
    process has it, whatever the test process inherited (a worker of the suite's may have
    it ignored or blocked, and exec keeps both)."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_the_sitl_command_signs_refuses_and_summarizes_without_the_key(tmp_path):
    """`quadpilot sitl --signing-key` as a process: a signed link connects, an unsigned
    one's commands are refused, and the exit summary counts them; the key is in no
    output."""
    path = _key_file(tmp_path)
    ready = tmp_path / "ready.json"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "quadpilot", "sitl", "--connect", "udpin:127.0.0.1:0",
         "--signing-key", path, "--ready-file", str(ready), "--allow-sysid", "7"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        preexec_fn=_ctrl_c_as_in_a_terminal,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + START_BOUND_S
        while not ready.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ready.exists(), f"the SITL did not start within {START_BOUND_S:g} s"
        record = json.loads(ready.read_text())
        url = f"udpout:127.0.0.1:{record['address'][1]}"
        request = (M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        with VehicleLink(url, SITL, signing_key=load_signing_key(path)) as signed:
            signed.open(heartbeat_timeout_s=10.0)
            answer = signed.command(*request)
        with VehicleLink(url, SITL) as unsigned:  # reads the vehicle: signing does not hide
            unsigned.open(heartbeat_timeout_s=10.0)
            with pytest.raises(CommandTimeout):  # but its commands go unanswered
                unsigned.command(*request)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=STOP_BOUND_S)
        except subprocess.TimeoutExpired:
            proc.kill()  # never left running, whatever failed
            proc.communicate()
            raise
    assert record["signed"] is True and answer.result == M.MAV_RESULT_ACCEPTED
    assert "signing on (key from" in err and "commands also taken from system 7" in err
    summary = [line for line in err.splitlines() if "refused:" in line]
    assert summary and "unsigned 0" not in summary[-1]  # the unsigned link's packets
    assert not any(s in out + err for s in _secret_forms(KEY))


def test_quadpilot_fly_with_the_key_flies_a_signed_sitl(tmp_path):
    path = _key_file(tmp_path)
    gains = Path(__file__).resolve().parent.parent / "gains" / "direct-2int.json"
    with running_sitl(_config(signing_key=load_signing_key(path))) as (server, _):
        done = subprocess.run(
            [sys.executable, "-m", "quadpilot", "fly", "--connect",
             f"udpout:127.0.0.1:{server.address[1]}", "--signing-key", path, "--gains",
             str(gains), "--duration", f"{FLIGHT_S:g}", "--preflight-window", "0", "--start",
             "hover", "--json"],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        refused = server.bad.refusals
    assert done.returncode == 0, done.stderr  # tracked to its end
    assert isinstance(json.loads(done.stdout), dict)  # the metrics, as one JSON object
    assert refused == {"unsigned": 1, "bad_signature": 0, "not_in_control": 0}  # our client
    assert not any(s in done.stdout + done.stderr for s in _secret_forms(KEY))


@pytest.mark.parametrize("command", ["sitl", "fly", "preflight"])
def test_a_bad_key_file_is_one_line(tmp_path, command):
    bad = tmp_path / "key"
    bad.write_bytes(b"0123")
    args = [sys.executable, "-m", "quadpilot", command, "--signing-key", str(bad)]
    if command != "sitl":
        args += ["--connect", "udpout:127.0.0.1:9"]
    run = subprocess.run(args, capture_output=True, text=True, timeout=60.0)
    assert run.returncode == 2
    lines = [line for line in run.stderr.splitlines() if "error:" in line]
    assert len(lines) == 1 and "signing key" in lines[0] and "Traceback" not in run.stderr


def test_an_allowed_system_id_outside_1_to_255_is_refused():
    with pytest.raises(ConfigError, match="allowed system id 0"):
        SitlConfig(allow_sysids=(0,))
