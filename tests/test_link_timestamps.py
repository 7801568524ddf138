"""Sensor timestamps from a hostile or faulty link: spoofed jumps, restarts, floods.

The decoder's wall clock is injected (``clock``), so each case is exact.  At
aa49d5a one spoofed ATTITUDE with time_boot_ms + 4·10⁹ was accepted, flight
time jumped to 3,999,995 s and every genuine ATTITUDE after it was rejected
as out of order; every rejection and bad packet was its own warning line
(1,530 lines in one fuzzed flight).
"""

import logging

import pytest

from quadpilot.link.measurements import RESYNC_AFTER_S, MeasurementDecoder, Rejected
from quadpilot.link.throttle import WarningThrottle
from quadpilot.link.wire import mavlink as M

TICK_MS = 10
SPOOF_MS = 4_000_000_000


class _Clock:
    def __init__(self):
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def _att(t_ms):
    return M.MAVLink_attitude_message(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _stream(dec, clock, first_ms, n, *, tick_ms=TICK_MS):
    """Decode n genuine samples at real-time pace; the accepted times (s)."""
    out = []
    for i in range(n):
        clock.now_s += tick_ms * 1e-3
        out.append(dec.decode(_att(first_ms + i * tick_ms)).time_s)
    return out


def test_a_spoofed_forward_jump_is_rejected_and_does_not_poison_the_stream():
    clock = _Clock()
    dec = MeasurementDecoder(clock=clock)
    _stream(dec, clock, 1000, 10)
    with pytest.raises(Rejected) as exc:
        dec.decode(_att(1090 + SPOOF_MS))
    assert exc.value.reason == "time_jump"
    after = _stream(dec, clock, 1100, 10)
    assert after[0] == pytest.approx(1.1) and len(after) == 10
    assert dict(dec.rejected) == {"time_jump": 1} and not dec.resyncs


def test_a_real_gap_is_accepted_where_the_wall_clock_moved_as_much():
    """A 5 s link cut: the vehicle's clock and ours both moved 5 s."""
    clock = _Clock()
    dec = MeasurementDecoder(clock=clock)
    _stream(dec, clock, 1000, 3)
    clock.now_s += 5.0
    assert dec.decode(_att(6020)).time_s == pytest.approx(6.02)
    assert not dec.rejected


def test_a_stream_that_restarted_its_clock_is_taken_again_after_a_consistent_run():
    """The first sample was the spoofed one (or the vehicle rebooted): the genuine stream is
    behind it; after RESYNC_AFTER_S of wall time of consistent samples it is taken."""
    clock = _Clock()
    dec = MeasurementDecoder(clock=clock)
    dec.decode(_att(SPOOF_MS))
    rejected = accepted = 0
    for i in range(int(2 * RESYNC_AFTER_S * 1000 / TICK_MS)):
        clock.now_s += TICK_MS * 1e-3
        try:
            dec.decode(_att(1000 + i * TICK_MS))
            accepted += 1
        except Rejected as exc:
            assert exc.reason == "out_of_order"
            rejected += 1
    assert rejected == pytest.approx(RESYNC_AFTER_S * 1000 / TICK_MS, abs=1)
    assert accepted == rejected and dec.resyncs["ATTITUDE"] == 1


def test_reordered_and_duplicated_samples_are_rejected_and_counted():
    clock = _Clock()
    dec = MeasurementDecoder(clock=clock)
    order = [10, 20, 20, 40, 30, 50, 50, 60]  # duplicate, swap, duplicate
    kept = []
    for t_ms in order:
        clock.now_s += 0.01
        try:
            kept.append(dec.decode(_att(t_ms)).time_s)
        except Rejected:
            pass
    assert kept == pytest.approx([0.01, 0.02, 0.04, 0.05, 0.06])
    assert dict(dec.rejected) == {"duplicate": 2, "out_of_order": 1}


def test_warnings_are_one_line_per_kind_per_second_with_a_count(caplog):
    clock = _Clock()
    throttle = WarningThrottle(logging.getLogger("test.throttle"), clock=clock)
    with caplog.at_level(logging.WARNING, logger="test.throttle"):
        for _ in range(100):
            throttle.warn("dup", "duplicate %s", "ATTITUDE")
            throttle.warn("foreign", "foreign packet")
            clock.now_s += 0.005  # 100 of each in 0.5 s
        clock.now_s += 0.6
        throttle.warn("dup", "duplicate %s", "ATTITUDE")
    lines = [r.getMessage() for r in caplog.records]
    assert lines[:2] == ["duplicate ATTITUDE", "foreign packet"]
    assert len(lines) == 3 and lines[2].startswith("duplicate ATTITUDE (99 more like it")
