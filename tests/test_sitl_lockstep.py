"""Lockstep is deterministic for a seed, and bad traffic changes nothing.

Fuzz: more than 10,000 random or corrupted packets — random bytes, valid
packets with a flipped byte (bad CRC), truncated packets, unknown message ids,
setpoints with non-finite or out-of-range fields, invalid commands and
parameter sets, setpoints for another vehicle — are interleaved with the
valid setpoints, from the flying client and from a second client; the
trajectory must equal a clean run's bit for bit.
"""

import math
import subprocess
import sys

import numpy as np

from quadpilot.model.frames import quaternion_from_euler
from sitl.client import CLIENT_SYSTEM_ID, SitlClient
from sitl.config import SitlConfig
from sitl.testing import fly_lockstep, running_sitl
from sitl.wire import codec
from sitl.wire import mavlink as M

SEED = 7
FLIGHT_S = 3.0
FUZZ_PER_TICK = 35  # x 300 ticks = 10,500 packets
MIN_FUZZ_PACKETS = 10_000
RECORDED = ("ATTITUDE", "LOCAL_POSITION_NED", "VISION_POSITION_ESTIMATE", "ODOMETRY")


def _config(seed=SEED, noise="paper", wind="paper"):
    return SitlConfig(
        connection="udpin:127.0.0.1:0", clock="lockstep", start="hover",
        start_ned_m=(0.0, 0.0, -1.0), seed=seed, noise=noise, wind=wind,
    )  # fmt: skip


def _manoeuvre(t_s):
    """A roll/pitch wobble at hover thrust: enough motion to show any difference."""
    q = quaternion_from_euler(0.05 * math.sin(3 * t_s), 0.05 * math.cos(2 * t_s), 0.0)
    return M.MAVLink_set_attitude_target_message(0, 1, 1, 3, list(q), 0, 0, 0.1, 0.3432)


def _fly(config, extra_factory=None):
    with running_sitl(config) as (server, client):
        client.wait("HEARTBEAT")
        client.arm()
        client.set_mode(1)
        extra = None if extra_factory is None else extra_factory(server, client)
        msgs = fly_lockstep(client, _manoeuvre, FLIGHT_S, extra=extra)
        alive = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYS_STATUS)
        status = client.wait("SYS_STATUS")
        stats = (server.bad.total, server.vehicle.armed, alive.result, status)
    track = [m.to_dict() for m in msgs if m.get_type() in RECORDED]
    return track, stats


class _Fuzzer:
    """Seeded bad packets; ``counted`` tallies those that must show as refused."""

    def __init__(self, server, flyer: SitlClient, seed: int):
        self.rng = np.random.default_rng(seed)
        # As the flying system: a stranger's packets are refused before their values are
        # read (sitl/authority.py, tests/test_sitl_security.py).
        self.mav = codec(CLIENT_SYSTEM_ID, 1)
        self.flyer = flyer
        self.intruder = SitlClient(server.address)
        self.intruder.open()
        self.sent = 0
        self.counted = 0

    def _valid(self):
        q = [1.0, 0.0, 0.0, 0.0]
        choices = [
            lambda: M.MAVLink_set_attitude_target_message(0, 1, 1, 3, q, 0, 0, 0, 0.9),
            lambda: M.MAVLink_set_actuator_control_target_message(
                0, 0, 1, 1, [1, 0, 0, 1, 0, 0, 0, 0]
            ),
            lambda: M.MAVLink_command_long_message(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0),
            lambda: M.MAVLink_param_set_message(1, 1, b"SP_TIMEOUT_S", 0.05, 9),
        ]
        return choices[self.rng.integers(len(choices))]().pack(self.mav)

    def _bad_values(self):
        r = self.rng
        nan, inf = math.nan, math.inf
        bad = [
            M.MAVLink_set_attitude_target_message(0, 1, 1, 3, [nan, 0, 0, 0], 0, 0, 0, 0.5),
            M.MAVLink_set_attitude_target_message(0, 1, 1, 3, [2.0, 0, 0, 0], 0, 0, 0, 0.5),
            M.MAVLink_set_attitude_target_message(0, 1, 1, 3, [1, 0, 0, 0], 0, 0, 0, 1.5),
            M.MAVLink_set_attitude_target_message(0, 1, 1, 3, [1, 0, 0, 0], 0, 0, inf, 0.5),
            M.MAVLink_set_attitude_target_message(0, 1, 1, 128, [1, 0, 0, 0], 99, 0, 0, 0.5),
            M.MAVLink_set_attitude_target_message(0, 1, 1, 8, [1, 0, 0, 0], 0, 0, 0, 0.5),
            M.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, [nan, 0, 0, 0, 0, 0, 0, 0]),
            M.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, [0, 0, 0, 50, 0, 0, 0, 0]),
            M.MAVLink_set_actuator_control_target_message(0, 2, 1, 1, [0, 0, 0, 0, 0, 0, 0, 0]),
            M.MAVLink_command_long_message(1, 1, 400, 0, nan, 0, 0, 0, 0, 0, 0),
            M.MAVLink_command_long_message(1, 1, 511, 0, 30, nan, 0, 0, 0, 0, 0),
            M.MAVLink_param_set_message(1, 1, b"SP_TIMEOUT_S", nan, 9),
        ]
        return bad[r.integers(len(bad))].pack(self.mav)

    def _refused(self):
        """Valid requests the vehicle refuses and answers: no bad packets (issue 16)."""
        refused = [
            M.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, 9),
            M.MAVLink_param_set_message(1, 1, b"HOVER_THRUST", -3.0, 9),
        ]
        return refused[self.rng.integers(len(refused))].pack(self.mav)

    def packet(self) -> tuple[bytes, bool]:
        r = self.rng
        kind = r.integers(7)
        if kind == 0:  # random bytes, sometimes with a MAVLink 2 start marker
            data = bytearray(r.integers(0, 256, r.integers(1, 300), dtype=np.uint8).tobytes())
            if r.random() < 0.5:
                data[0] = M.PROTOCOL_MARKER_V2
            return bytes(data), True
        if kind == 1:  # one byte flipped (bad CRC or a broken header)
            data = bytearray(self._valid())
            i = int(r.integers(len(data)))
            data[i] ^= int(r.integers(1, 256))
            return bytes(data), True
        if kind == 2:  # truncated
            data = self._valid()
            return data[: int(r.integers(1, len(data) - 1))], True
        if kind == 3:  # unknown message id, correct framing
            payload = r.integers(0, 256, 8, dtype=np.uint8).tobytes()
            header = bytes([M.PROTOCOL_MARKER_V2, len(payload), 0, 0, 0, 200, 1, 0x50, 0xC3, 0])
            return header + payload + b"\x00\x00", True
        if kind in (4, 5):  # valid framing, refused values
            return self._bad_values(), True
        if kind == 6 and r.random() < 0.5:
            return self._refused(), False
        # a setpoint for vehicle 7, valid otherwise: ignored, not an error
        msg = M.MAVLink_set_attitude_target_message(0, 7, 1, 3, [1, 0, 0, 0], 0, 0, 0, 1.0)
        return msg.pack(self.mav), False

    def __call__(self):
        for _ in range(FUZZ_PER_TICK):
            data, counted = self.packet()
            (self.flyer if self.rng.random() < 0.5 else self.intruder).send_bytes(data)
            self.sent += 1
            self.counted += counted


def test_same_seed_same_telemetry_and_another_seed_differs():
    a, _ = _fly(_config())
    b, _ = _fly(_config())
    c, _ = _fly(_config(seed=SEED + 1))
    assert len(a) > 100 * FLIGHT_S
    assert a == b
    assert a != c


def test_fuzz_leaves_vehicle_and_trajectory_unchanged():
    clean, clean_stats = _fly(_config())
    fuzzers = []

    def make(server, client):
        fuzzers.append(_Fuzzer(server, client, SEED))
        return fuzzers[0]

    try:
        fuzzed, (bad_total, armed, alive, status) = _fly(_config(), make)
    finally:
        for f in fuzzers:
            f.intruder.close()
    assert fuzzers[0].sent >= MIN_FUZZ_PACKETS
    assert fuzzed == clean
    assert armed and alive == M.MAV_RESULT_ACCEPTED
    assert clean_stats[0] == 0
    assert bad_total >= fuzzers[0].counted
    assert status.errors_comm == min(bad_total, 65535)
    assert status.errors_count1 + status.errors_count2 + status.errors_count3 > 0
    assert status.errors_count4 > 0


def test_the_sitl_compiles_its_physics_before_it_listens():
    """In a fresh process (numba compiles or loads each kernel at its first call), a
    started server has every physics kernel ready: its first tick cannot stall."""
    script = """
from quadpilot.model import dynamics, plant
from sitl.config import SitlConfig
from sitl.server import SitlServer
kernels = (plant._advance_motor, plant._advance_fc, dynamics.state_derivative)
server = SitlServer(SitlConfig(connection="udpin:127.0.0.1:0", clock="lockstep"))
assert not any(k.signatures for k in kernels[:2]), "stepped before start"
server.start()
server.close()
assert all(k.signatures for k in kernels), [k.signatures for k in kernels]
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
