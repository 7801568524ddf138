"""The fault proxy itself: seeded decisions, each fault doing what it says."""

import select
import time

import pytest

from sitl.faultproxy import TO_COMPANION, TO_VEHICLE, FaultProxy, Faults, loopback_socket

N = 400
WAIT_S = 2.0


class _Peers:
    """A 'vehicle' socket behind the proxy and a 'companion' socket in front of it."""

    def __init__(self):
        self.vehicle, self.companion = loopback_socket(), loopback_socket()

    def close(self):
        self.vehicle.close()
        self.companion.close()


def _received(sock, until_s=WAIT_S):
    got, deadline = [], time.monotonic() + until_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([sock], [], [], 0.05)
        if ready:
            got.append((time.monotonic(), sock.recv(65535)))
        elif got and time.monotonic() - got[-1][0] > 0.3:
            break
    return got


def _through(faults: Faults, seed=3, spacing_s=0.0005):
    peers = _Peers()
    try:
        with FaultProxy(peers.vehicle.getsockname(), to_vehicle=faults, seed=seed) as proxy:
            sent = {}
            for k in range(N):
                sent[k] = time.monotonic()
                peers.companion.sendto(k.to_bytes(4, "little"), proxy.address)
                if spacing_s:
                    time.sleep(spacing_s)
            got = _received(peers.vehicle)
            stats = proxy.stats[TO_VEHICLE]
    finally:
        peers.close()
    return [(t, int.from_bytes(d, "little")) for t, d in got], sent, stats


def test_drops_are_seeded_and_near_their_probability():
    a, _, stats = _through(Faults(drop=0.3))
    b, _, _ = _through(Faults(drop=0.3))
    assert [k for _, k in a] == [k for _, k in b]  # the same datagrams lost
    assert stats.dropped == N - len(a)
    assert 0.2 < stats.dropped / N < 0.4


def test_delay_holds_every_datagram_back():
    got, sent, _ = _through(Faults(delay_s=0.05))
    assert len(got) == N
    assert min(t - sent[k] for t, k in got) >= 0.05


def test_jitter_reorders_and_duplicates_are_counted():
    got, _, stats = _through(Faults(jitter_s=0.02, duplicate=0.2), spacing_s=0.001)
    order = [k for _, k in got]
    assert order != sorted(order)  # late ones overtaken
    assert stats.duplicated == len(got) - N and 0.1 < stats.duplicated / N < 0.3


def test_a_cut_drops_everything_inside_its_window():
    got, sent, stats = _through(Faults(cuts=((0.1, 0.2),)), spacing_s=0.001)
    t0 = sent[0]
    assert stats.cut > 0 and len(got) == N - stats.cut
    assert not any(0.1 + 0.01 < sent[k] - t0 < 0.3 - 0.01 for _, k in got)


def test_only_the_chosen_messages_are_faulted_and_answers_come_back():
    peers = _Peers()
    try:
        faults = Faults(drop=1.0, only_ids=frozenset({30}))
        with FaultProxy(peers.vehicle.getsockname(), to_companion=faults) as proxy:
            peers.companion.sendto(b"hello", proxy.address)
            _, back_to = peers.vehicle.recvfrom(100)
            attitude = bytes([0xFD, 0, 0, 0, 0, 1, 1, 30, 0, 0])
            other = bytes([0xFD, 0, 0, 0, 0, 1, 1, 0, 0, 0])
            peers.vehicle.sendto(attitude, back_to)
            peers.vehicle.sendto(other, back_to)
            got = [d for _, d in _received(peers.companion)]
            stats = proxy.stats[TO_COMPANION]
    finally:
        peers.close()
    assert got == [other] and stats.dropped == 1


def test_bad_faults_are_refused():
    with pytest.raises(ValueError, match="probability"):
        Faults(drop=1.5)
