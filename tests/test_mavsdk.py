"""MAVSDK-Python, the SDK people fly PX4 with, against the px4 personality in real time.

A MAVSDK script (tests/mavsdk_flight.py, a child process: a call stuck in the
native library ends when the process is killed) starts offboard with attitude
setpoints, arms, climbs, holds, lands with ``action.land()`` and reads
position, attitude quaternion, landed state, health, battery, armed state and
flight mode the whole time.  Each is checked to arrive and to mean what it
says.

The same MAVSDK, as a ground station that only watches (tests/mavsdk_watch.py),
follows a ``quadpilot fly`` flight of the px4 personality from the ground: the
flight tracks within the real-time tier's bound, and the watcher reads the
position, attitude, armed state, mode and landed state throughout.
"""

import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from conftest import MODEL_HOVER, PX4_READY, start_realtime_sitl
from sitl_process import sitl_process
from test_realtime_flights import STEADY_RMS_MAX_M, _fly_args, _param_args, _quadpilot

from sitl.client import SitlClient
from sitl.wire import mavlink as M

pytest.importorskip("mavsdk", minversion="4", reason="MAVSDK-Python 4 (pip install '.[test]')")

SCRIPT = Path(__file__).with_name("mavsdk_flight.py")
WATCH_SCRIPT = Path(__file__).with_name("mavsdk_watch.py")
SCRIPT_BOUND_S = 300.0  # the script's own waits are bounded far below this
ORIGIN = (473977420, 85455940, 488000)  # degE7, degE7, mm AMSL
CLIMB_TO_M = 1.5  # mavsdk_flight.CLIMB_TO_M


def _dedup(values: list) -> list:
    return [v for i, v in enumerate(values) if i == 0 or values[i - 1] != v]


def _between(samples: list, t0: float, t1: float) -> list:
    return [v for t, v in samples if t0 <= t <= t1]


def _record(out: Path, log: str) -> dict:
    """A MAVSDK script's samples by topic, its steps as {name: time}; its error fails."""
    assert out.exists(), f"the MAVSDK script wrote no record:\n{log[-3000:]}"
    record = json.loads(out.read_text())
    assert record["error"] is None, f"{record['error']}\n{log[-3000:]}"
    samples = record["samples"]
    samples["steps"] = {name: t for t, name in samples.pop("step")}
    return samples


def _end(proc: subprocess.Popen) -> str:
    """The script's output once it has ended (killed if it outlives its bound)."""
    try:
        log, _ = proc.communicate(timeout=SCRIPT_BOUND_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return log


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """The MAVSDK flight's record: every telemetry sample and step, by topic."""
    out = tmp_path_factory.mktemp("mavsdk") / "flight.json"
    with start_realtime_sitl("px4", on_ground=True, **PX4_READY) as (server, client, _url):
        # a vision-only PX4 has a global position once the companion sets the EKF origin
        client.send(M.MAVLink_set_gps_global_origin_message(1, *ORIGIN, 0))
        host, port = server.address
        proc = subprocess.Popen(
            [sys.executable, str(SCRIPT), f"udpout://{host}:{port}", str(out), str(MODEL_HOVER)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        log = _end(proc)
    return _record(out, log)


def test_the_flight_ran_every_step(flight):
    steps = flight["steps"]
    order = ["connected", "offboard", "armed", "climbed", "held", "landing", "disarmed"]
    assert [s for s in steps if s in order] == order


def test_position_is_global_and_follows_the_climb(flight):
    steps, position = flight["steps"], flight["position"]
    assert len(position) > 100
    lat, lon = ORIGIN[0] * 1e-7, ORIGIN[1] * 1e-7
    for _t, (lat_deg, lon_deg, alt_m, rel_m) in position:
        assert abs(lat_deg - lat) < 1e-4 and abs(lon_deg - lon) < 1e-4  # within ~10 m
        assert abs(alt_m - (ORIGIN[2] * 1e-3 + rel_m)) < 0.5  # home on the ground at the origin
    held = _between(position, steps["climbed"], steps["held"])
    assert held, "no position during the hold"
    assert all(abs(rel_m - CLIMB_TO_M) < 0.6 for *_, rel_m in held)
    assert abs(position[-1][1][3]) < 0.3  # back on the ground


def test_attitude_quaternion_is_a_unit_rotation_near_level(flight):
    quats = [q for _t, q in flight["attitude_quaternion"]]
    assert len(quats) > 100
    for w, x, y, z in quats:
        assert abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0) < 1e-3
        tilt_rad = 2.0 * math.asin(min(1.0, math.hypot(x, y)))  # level setpoints: small tilt
        assert tilt_rad < math.radians(10.0)


def test_landed_state_goes_ground_air_ground(flight):
    states = _dedup([s for _t, s in flight["landed_state"]])
    assert states[0] == "ON_GROUND" and states[-1] == "ON_GROUND"
    assert "IN_AIR" in states
    assert set(states) <= {"ON_GROUND", "IN_AIR", "LANDING"}
    assert "LANDING" not in states[: states.index("IN_AIR")]


def test_health_says_armable_with_a_local_position_before_arming(flight):
    before = _between(flight["health"], 0.0, flight["steps"]["armed"])
    assert before
    assert before[-1]["local_position_ok"] and before[-1]["armable"]


def test_battery_is_a_measured_4s_pack(flight):
    battery = flight["battery"]
    assert len(battery) >= 5
    for _t, (voltage_v, remaining_pct) in battery:
        assert 13.0 < voltage_v < 17.0  # 4S LiPo; 65.535 V would be UINT16_MAX, "not sent"
        assert 0.0 < remaining_pct <= 100.0


def test_armed_and_flight_mode_follow_the_script(flight):
    assert _dedup([a for _t, a in flight["armed"]]) == [False, True, False]
    modes = _dedup([m for _t, m in flight["flight_mode"]])
    assert modes[0] == "HOLD"  # PX4 boots in AUTO.LOITER
    assert modes.index("OFFBOARD") < modes.index("LAND")


def test_parameters_read_with_their_types(flight):
    assert flight["EKF2_EV_CTRL"][0][1] == PX4_READY["EKF2_EV_CTRL"]
    assert abs(flight["MPC_THR_HOVER"][0][1] - MODEL_HOVER) < 1e-6


WATCH_GAP_S = {  # the longest silence of a topic that still counts as "the whole time"
    "position": 1.0, "attitude_quaternion": 1.0,  # 50 Hz streams
    "landed_state": 2.0,  # EXTENDED_SYS_STATE, 5 Hz
    "armed": 3.0, "flight_mode": 3.0,  # HEARTBEAT, 1 Hz
}  # fmt: skip


@pytest.fixture(scope="module")
def watched(tmp_path_factory):
    """A ``quadpilot fly`` hold from the ground (test_realtime_flights' hold), MAVSDK
    watching as a ground station: (the flight's metrics, the watcher's record)."""
    tmp = tmp_path_factory.mktemp("mavsdk_watch")
    out = tmp / "watch.json"
    with sitl_process(tmp / "sitl.log", "--personality", "px4",
                      *_param_args("px4")) as (_, url):  # fmt: skip
        port = int(url.rsplit(":", 1)[1])
        origin = SitlClient(("127.0.0.1", port))  # the EKF origin, as a GCS user sets it
        origin.open()
        origin.send(M.MAVLink_set_gps_global_origin_message(1, *ORIGIN, 0))
        origin.close()
        proc = subprocess.Popen(
            [sys.executable, str(WATCH_SCRIPT), f"udpout://127.0.0.1:{port}", str(out)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        flight = None
        watchdog = threading.Timer(SCRIPT_BOUND_S, proc.kill)  # ends a read of a stuck script
        watchdog.start()
        try:
            for line in proc.stdout:
                if line.strip() == "watching":
                    flight = _quadpilot("fly", *_fly_args("px4", url), "--trajectory",
                                        "hold:z=-1", "--duration", "8", "--json")  # fmt: skip
                    break
        finally:
            watchdog.cancel()
            log = _end(proc)  # closes its input: the watcher stops
    record = _record(out, log)
    assert flight is not None, f"MAVSDK never started watching:\n{log[-3000:]}"
    return flight, record


def _flight_window(record) -> tuple[float, float]:
    """From the arming to the disarm, as the watcher saw them (armed once, then disarmed)."""
    armed = record["armed"]
    assert _dedup([a for _t, a in armed]) == [False, True, False]
    t_arm = next(t for t, a in armed if a)
    t_disarm = next(t for t, a in armed if t > t_arm and not a)
    return t_arm, t_disarm


def test_a_watched_flight_tracks_as_well_as_alone(watched):
    flight, _ = watched
    assert flight.returncode == 0, flight.stderr
    m = json.loads(flight.stdout)
    assert [tr["new"] for tr in m["transitions"]] == ["tracking", "landing", "done"]
    assert "touched down" in m["transitions"][1]["reason"]  # no failsafe on the way
    assert m["steady_max_error_m"] <= STEADY_RMS_MAX_M  # test_realtime_flights' hold bound


def test_the_watcher_reads_every_topic_the_whole_flight(watched):
    _, record = watched
    t_arm, t_disarm = _flight_window(record)
    for topic, gap_s in WATCH_GAP_S.items():
        times = [t_arm] + [t for t, _ in record[topic] if t_arm < t < t_disarm] + [t_disarm]
        longest_s = max(b - a for a, b in zip(times, times[1:]))
        assert longest_s <= gap_s, f"{topic}: silent for {longest_s:.2f} s in the flight"


def test_the_watcher_sees_offboard_in_the_air_and_the_hold_height(watched):
    _, record = watched
    t_arm, t_disarm = _flight_window(record)
    modes = _dedup([m for _t, m in record["flight_mode"]])
    assert modes[0] == "HOLD"  # PX4 boots in AUTO.LOITER
    armed_modes = _dedup(_between(record["flight_mode"], t_arm, t_disarm))
    assert armed_modes[0] == "OFFBOARD" and armed_modes[1:] in ([], ["LAND"])
    states = _dedup([s for _t, s in record["landed_state"]])
    assert states[0] == "ON_GROUND" and states[-1] == "ON_GROUND" and "IN_AIR" in states
    heights_m = [rel_m for *_, rel_m in _between(record["position"], t_arm, t_disarm)]
    assert abs(max(heights_m) - 1.0) < 0.2  # hold:z=-1, the ground at z = 0
    for w, x, y, z in _between(record["attitude_quaternion"], t_arm, t_disarm):
        assert abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0) < 1e-3
        assert 2.0 * math.asin(min(1.0, math.hypot(x, y))) < math.radians(10.0)
