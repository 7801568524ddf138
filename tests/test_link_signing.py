"""MAVLink 2 signing on the link, against a pymavlink peer that signs.

At aa49d5a signing existed nowhere: anyone on the network could speak as
the vehicle, and ``VehicleLink`` took no key.
"""

import logging
import secrets
import time

import pytest
from fake_vehicle import ANY_STACK, FakeVehicle, poll_until, signed_codec

from quadpilot.link.connection import CommandTimeout, NoHeartbeat, VehicleLink
from quadpilot.link.signing import SigningKeyError, load_signing_key
from quadpilot.link.wire import mavlink as M

OPEN_S = 5.0
SHORT_S = 0.5
SIGNED_FLAG = 0x01
SEED_KEY = bytes(range(32))


def _key_file(tmp_path, key: bytes, form: str = "hex"):
    path = tmp_path / "signing.key"
    if form == "hex":
        path.write_text(key.hex() + "\n")
    else:
        path.write_bytes(key)
    return str(path)


@pytest.mark.parametrize("form", ["hex", "binary"])
def test_a_signed_link_commands_a_signed_vehicle(tmp_path, caplog, form):
    key = load_signing_key(_key_file(tmp_path, SEED_KEY, form))
    with caplog.at_level(logging.DEBUG), FakeVehicle(key=SEED_KEY) as fake:
        link = VehicleLink(fake.url, ANY_STACK, signing_key=key)
        link.open(heartbeat_timeout_s=OPEN_S)
        try:
            ack = link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            # The fake parses only correctly signed packets: it heard us, all of it signed.
            assert fake.commands() and all(raw[2] & SIGNED_FLAG for raw in fake.raw_received)
            assert fake.rx.signing.badsig_count == 0
        finally:
            link.close()
    secret_forms = (SEED_KEY.hex(), SEED_KEY.hex().upper(), repr(SEED_KEY), str(list(SEED_KEY)))
    text = "\n".join(r.getMessage() for r in caplog.records) + repr(link) + repr(key)
    assert not any(s in text for s in secret_forms)
    assert "signing on" in text  # logged, by the file's name only


def test_unsigned_and_wrongly_signed_packets_are_refused_and_counted(tmp_path):
    key = load_signing_key(_key_file(tmp_path, SEED_KEY))
    with FakeVehicle(key=SEED_KEY) as fake:
        link = VehicleLink(fake.url, ANY_STACK, signing_key=key)
        link.open(heartbeat_timeout_s=OPEN_S)
        try:
            spoof = M.MAVLink_attitude_message(5, 1.0, 1.0, 0, 0, 0, 0)
            fake.send(spoof, codec=signed_codec(None))  # unsigned, as the vehicle
            fake.send(spoof, codec=signed_codec(secrets.token_bytes(32), link_id=7))
            fake.send(M.MAVLink_attitude_message(6, 0.1, 0, 0, 0, 0, 0))
            got = poll_until(link, lambda: link.stats.unsigned + link.stats.bad_signature >= 2
                              and link.stats.received >= 2)  # fmt: skip
            attitudes = [m for m in got if m.get_type() == "ATTITUDE"]
            assert [m.time_boot_ms for m in attitudes] == [6]
            assert (link.stats.unsigned, link.stats.bad_signature) == (1, 1)
        finally:
            link.close()


def test_a_forged_far_future_packet_does_not_lock_the_vehicle_out(tmp_path):
    """pymavlink records a stream's timestamp before it compares signatures; with that
    order one forged packet under the vehicle's ids, dated months ahead, makes every
    genuine packet after it look replayed."""
    key = load_signing_key(_key_file(tmp_path, SEED_KEY))
    with FakeVehicle(key=SEED_KEY) as fake:
        link = VehicleLink(fake.url, ANY_STACK, signing_key=key)
        link.open(heartbeat_timeout_s=OPEN_S)
        try:
            forger = signed_codec(secrets.token_bytes(32))  # the vehicle's ids and link id
            forger.signing.timestamp = fake.mav.signing.timestamp + 10**12  # 4 months on
            fake.send(M.MAVLink_attitude_message(5, 1.0, 1.0, 0, 0, 0, 0), codec=forger)
            fake.send(M.MAVLink_attitude_message(6, 0.1, 0, 0, 0, 0, 0))
            got, deadline = [], time.monotonic() + OPEN_S
            while time.monotonic() < deadline and 6 not in _attitude_stamps(got):
                got += link.poll(0.05)
        finally:
            link.close()
    assert link.stats.bad_signature == 1
    assert _attitude_stamps(got) == [6]


def _attitude_stamps(msgs) -> list[int]:
    return [m.time_boot_ms for m in msgs if m.get_type() == "ATTITUDE"]


def test_an_unsigned_vehicle_is_not_taken_for_ours(tmp_path):
    """With a key, a vehicle that does not sign never identifies; the error says why."""
    key = load_signing_key(_key_file(tmp_path, SEED_KEY))
    with FakeVehicle() as fake:
        link = VehicleLink(fake.url, ANY_STACK, signing_key=key)
        try:
            with pytest.raises(NoHeartbeat, match="signing refused"):
                link.open(heartbeat_timeout_s=SHORT_S)
        finally:
            link.close()


def test_a_signed_vehicle_ignores_an_unsigned_link():
    with FakeVehicle(key=SEED_KEY) as fake:
        link = VehicleLink(fake.url, ANY_STACK)  # no key: our packets are unsigned
        link.open(heartbeat_timeout_s=OPEN_S)  # pymavlink without a key reads signed ones
        try:
            with pytest.raises(CommandTimeout):
                link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=1.0)
            assert not fake.commands()
        finally:
            link.close()


@pytest.mark.parametrize(
    ("content", "expected"),
    [(b"\x00" * 31, "31 bytes"), (b"ab" * 40, "80 bytes"), (b"zz" * 32, "64 bytes"),
     (b"x" * 1000, "more than")],
)  # fmt: skip
def test_a_bad_key_file_is_one_line_that_never_shows_its_content(tmp_path, content, expected):
    path = tmp_path / "bad.key"
    path.write_bytes(content)
    with pytest.raises(SigningKeyError) as exc:
        load_signing_key(str(path))
    text = str(exc.value)
    assert expected in text and str(path) in text and "\n" not in text
    assert content.decode("latin-1") not in text
    with pytest.raises(SigningKeyError, match="No such file"):
        load_signing_key(str(tmp_path / "missing.key"))
