"""The command protocol over real UDP: resends, ACK matching, progress, duplicates, refusals.

At aa49d5a ``VehicleLink.command`` sent each COMMAND_LONG once and took the
first COMMAND_ACK whose ``command`` matched — from any target, IN_PROGRESS
included, a duplicate of an earlier answer included; a refusal was always
fatal, and COMMAND_LONGs the vehicle sent us were passed to the caller
unanswered.  The fake vehicle (``fake_vehicle``) plays each case.
"""

import logging
import socket
import threading
import time

import pytest
from fake_vehicle import LoseFirst, gcs_ack_then_denied, linked, poll_until

from quadpilot.link.connection import (
    RECEIVE_BUFFER_BYTES,
    CommandRefused,
    CommandTimeout,
)
from quadpilot.link.wire import mavlink as M

OPEN_S = 5.0
LATE_S = 0.8  # longer than the first resend wait (0.5 s)
ARM, MODE = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE


def _later(delay_s, fn, *args):
    threading.Timer(delay_s, fn, args).start()


def test_a_lost_ack_is_recovered_by_resending_with_confirmation():
    """aa49d5a: one lost ACK aborted start-up (2 of 4 clean real-time starts)."""
    lose_first = LoseFirst()
    with linked(on_command=lose_first) as (fake, link):
        ack = link.command(ARM, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert lose_first.confirmations == [0, 1] and link.stats.resends == 1


def test_no_ack_at_all_is_a_bounded_timeout_after_every_resend():
    with linked(on_command=lambda fake, cmd: True) as (fake, link):
        with pytest.raises(CommandTimeout, match="no COMMAND_ACK"):
            link.command(ARM, 1, timeout_s=2.0)
        confirmations = [m.confirmation for m in fake.commands(ARM)]
        assert confirmations == [0, 1, 2]  # sent at 0, 0.5, 1.5 s: the back-off


def test_an_ack_to_another_client_is_not_ours():
    """The SITL sent every ACK to every client; a GCS's ACCEPTED was taken as ours."""
    with linked(on_command=gcs_ack_then_denied) as (fake, link):
        with pytest.raises(CommandRefused, match="DENIED") as exc:
            link.command(ARM, 1)
        assert exc.value.ack.result == M.MAV_RESULT_DENIED
        assert link.stats.acks_not_ours == 1


def test_in_progress_waits_for_the_final_ack_without_resending():
    """aa49d5a took IN_PROGRESS for the answer and failed the command.  The final ACK comes
    after the caller's timeout: progress ACKs extend the wait."""

    def slow(fake, cmd):
        fake.ack(cmd, M.MAV_RESULT_IN_PROGRESS, progress=10)
        _later(LATE_S, fake.ack, cmd, M.MAV_RESULT_ACCEPTED)
        return True

    with linked(on_command=slow) as (fake, link):
        assert link.command(ARM, 1, timeout_s=LATE_S / 2).result == M.MAV_RESULT_ACCEPTED
        assert len(fake.commands(ARM)) == 1 and link.stats.resends == 0


def test_a_duplicate_ack_is_not_the_answer_to_a_later_command():
    """aa49d5a read the duplicate ACCEPTED of the first command, queued in the socket, as
    the answer to the second, which the vehicle refused."""
    answers = {0: M.MAV_RESULT_ACCEPTED, 1: M.MAV_RESULT_DENIED}
    count = []

    def twice_then_refuse(fake, cmd):
        n = len(count)
        count.append(cmd)
        if n == 0:  # answered twice, as PX4 answers DO_SET_MODE
            fake.ack(cmd, answers[0])
            fake.ack(cmd, answers[0])
        else:
            _later(0.1, fake.ack, cmd, answers[1])
        return True

    with linked(on_command=twice_then_refuse) as (fake, link):
        assert link.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
        time.sleep(0.3)  # the duplicate is now waiting in the socket
        with pytest.raises(CommandRefused, match="DENIED"):
            link.command(M.MAV_CMD_NAV_LAND)
        assert link.stats.stale_acks == 1


def test_px4s_second_do_set_mode_ack_is_the_real_answer():
    """PX4 v1.16.2 ACKs DO_SET_MODE ACCEPTED on receipt, then the commander's result (PX4
    PR #27343).  aa49d5a took the first: a refused OFFBOARD looked accepted."""

    def px4_mode(fake, cmd):
        if cmd.command != MODE:
            return False
        fake.ack(cmd, M.MAV_RESULT_ACCEPTED)  # mavlink_receiver
        real = M.MAV_RESULT_TEMPORARILY_REJECTED if cmd.param2 == 6 else M.MAV_RESULT_ACCEPTED
        fake.ack(cmd, real)  # the commander (a cycle later on PX4; here at once, for a loaded CI)
        return True

    with linked(autopilot=M.MAV_AUTOPILOT_PX4, on_command=px4_mode) as (fake, link):
        with pytest.raises(CommandRefused, match="TEMPORARILY_REJECTED"):
            link.command(MODE, 1, 6)  # OFFBOARD without a setpoint stream
        assert link.command(ARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert link.command(MODE, 1, 3).result == M.MAV_RESULT_ACCEPTED
        assert link.stats.stale_acks == 0
        assert link.last_ack(MODE).result == M.MAV_RESULT_ACCEPTED


def test_an_optional_refusal_is_a_warning_naming_what_is_missing(caplog):
    """aa49d5a: the refused VISION_* stream request aborted preflight and start-up."""

    def no_vision(fake, cmd):
        if cmd.command == M.MAV_CMD_SET_MESSAGE_INTERVAL and int(cmd.param1) == 102:
            fake.ack(cmd, M.MAV_RESULT_FAILED)  # PX4: the FC does not produce vision
            return True
        return False

    with linked(on_command=no_vision) as (fake, link):
        with caplog.at_level(logging.WARNING, logger="quadpilot.link"):
            ok = link.set_message_rate("VISION_POSITION_ESTIMATE", 50, optional=True)
        assert ok is False and link.stats.optional_refused == 1
        lines = [r.getMessage() for r in caplog.records]
        assert any("VISION_POSITION_ESTIMATE at 50 Hz" in t and "FAILED" in t for t in lines)
        assert link.set_message_rate("ATTITUDE", 100) is True
        with pytest.raises(CommandRefused):
            link.set_message_rate("VISION_POSITION_ESTIMATE", 50)


def test_commands_the_vehicle_sends_us_are_answered_and_never_reach_the_caller():
    """PX4 sends gimbal-manager COMMAND_LONGs (1000, 1001) during landing; aa49d5a passed
    them on unanswered."""
    with linked() as (fake, link):
        own = link.own_id
        fake.send(M.MAVLink_command_long_message(*own, 1000, 0, 0, 0, 0, 0, 0, 0, 0))
        fake.send(M.MAVLink_command_long_message(0, 0, 1001, 0, 0, 0, 0, 0, 0, 0, 0))
        got = []
        deadline = time.monotonic() + OPEN_S
        while link.stats.commands_in < 2 and time.monotonic() < deadline:
            got += link.poll(0.1)
        assert link.stats.commands_in == 2
        assert not [m for m in got if m.get_type() == "COMMAND_LONG"]
        assert fake.wait_until(lambda: any(
            m.get_type() == "COMMAND_ACK" for m in fake.received))  # fmt: skip
        acks = [m for m in fake.received if m.get_type() == "COMMAND_ACK"]
        assert [(a.command, a.result) for a in acks] == [(1000, M.MAV_RESULT_UNSUPPORTED)]


def _rmem_max() -> int:
    try:
        with open("/proc/sys/net/core/rmem_max") as f:
            return int(f.read())
    except OSError:
        return 0


QUEUED = 1500  # 3.7 s of PX4's ≈ 400 messages/s; the default buffer holds 256


@pytest.mark.skipif(_rmem_max() < RECEIVE_BUFFER_BYTES,
                    reason="net.core.rmem_max below the buffer the link asks for")  # fmt: skip
def test_a_pause_in_reading_loses_nothing_that_queued():
    """aa49d5a left SO_RCVBUF at its default (256 datagrams here): after a 1.4 s pause
    between preflight and start-up the socket was full and the kernel dropped the ACK."""
    with linked() as (fake, link):
        fake.heartbeats = False
        while link.poll(0.2):  # empty the queue, then stop reading: the pause
            pass
        blaster = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        packet = M.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0)
        codec = M.MAVLink(None, 1, 1)
        for i in range(QUEUED):
            packet.time_boot_ms = i + 1
            blaster.sendto(bytes(packet.pack(codec)), link.local_address)
        blaster.close()
        assert link.command(ARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert link.stats.resends == 0  # the ACK behind the backlog was not dropped
        got = []
        while msgs := link.poll(0.2):
            got += [m.time_boot_ms for m in msgs if m.get_type() == "ATTITUDE"]
        assert got == list(range(1, QUEUED + 1))  # the backlog kept, in order, for the caller


def test_begin_command_is_resent_by_poll_and_answered_without_blocking():
    """For the flight loop's landing: the tick keeps running while poll resends the command
    with its confirmation and takes its ACK.  aa49d5a's land() blocked the tick for the ACK
    and sent once."""
    lose_first = LoseFirst()
    with linked(on_command=lose_first) as (fake, link):
        tx = link.begin_command(M.MAV_CMD_NAV_LAND)
        assert not tx.done  # returned at once
        got = poll_until(link, lambda: tx.done or tx.expired)
        assert tx.done and tx.answer.result == M.MAV_RESULT_ACCEPTED
        assert lose_first.confirmations == [0, 1] and link.stats.resends == 1
        assert not [m for m in got if m.get_type() == "COMMAND_ACK"]  # taken, not passed on


def test_begin_command_expires_after_every_resend():
    with linked(on_command=lambda fake, cmd: True) as (fake, link):
        tx = link.begin_command(M.MAV_CMD_NAV_LAND, timeout_s=1.0)
        poll_until(link, lambda: tx.done or tx.expired)
        assert tx.expired and tx.answer is None
        assert [m.confirmation for m in fake.commands()] == [0, 1]  # at 0 and 0.5 s


def test_send_command_acks_reach_poll_but_not_a_gcs_ack():
    """A caller that resends on its own (send_command) gets its ACK from poll."""
    with linked(on_command=gcs_ack_then_denied) as (fake, link):
        link.send_command(M.MAV_CMD_NAV_LAND)
        acks = []
        deadline = time.monotonic() + OPEN_S
        while not acks and time.monotonic() < deadline:
            acks += [m for m in link.poll(0.05) if m.get_type() == "COMMAND_ACK"]
        assert [a.result for a in acks] == [M.MAV_RESULT_DENIED]
        assert link.stats.acks_not_ours == 1
