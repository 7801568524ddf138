"""The real-time tier: each personality flown as a user flies it — the SITL and
`quadpilot preflight` / `quadpilot fly` as processes of their own over UDP on
127.0.0.1, on the wall clock, from the ground, with only the parameters preflight
names set.  Start-up races, lost ACKs, the PX4 4 ms ATTITUDE grid, ArduPilot's
spool-up and timing jitter are real here; nothing asserts wall time."""

import json
import subprocess
import sys
import time

import pytest
from conftest import ARDUPILOT_READY, GAINS_DIR, PX4_READY
from sitl_process import sitl_process

PARAMS = {"generic": {}, "ardupilot": ARDUPILOT_READY, "px4": PX4_READY}
INTERFACE = {"generic": "direct", "ardupilot": "attitude", "px4": "attitude"}
TAKEOFF_ALT_M = 2.0  # the spiral descends 1.1 m in its 20 s
SPIRAL_S = 20.0
SETTLE_S = 10.0  # the steady window starts 10 s into the trajectory
STEADY_RMS_MAX_M = 0.01
SATURATED_MAX = 0.05
HEADING_MAX_DEG = 5.0
PAUSE_S = 2.0  # between preflight and fly, as a person would
FLIGHT_BOUND_S = 240.0


def _quadpilot(*args: str, timeout_s: float = FLIGHT_BOUND_S):
    return subprocess.run([sys.executable, "-m", "quadpilot", *args], capture_output=True,
                          text=True, timeout=timeout_s)  # fmt: skip


def _param_args(personality):
    return [a for name, value in PARAMS[personality].items()
            for a in ("--param", f"{name}={value!r}")]  # fmt: skip


def _fly_args(personality, url):
    return [*_vehicle_args(personality, url), "--interface", INTERFACE[personality]]


def _vehicle_args(personality, url):
    vehicle = "sitl" if personality == "generic" else personality
    gains = GAINS_DIR / f"{INTERFACE[personality]}-2int.json"
    return ["--connect", url, "--vehicle", vehicle, "--gains", str(gains)]


@pytest.mark.parametrize("personality", ["generic", "ardupilot", "px4"])
def test_preflight_passes_then_the_spiral_flies_from_the_ground_and_lands(tmp_path, personality):
    with sitl_process(tmp_path / "sitl.log", "--personality", personality,
                      *_param_args(personality)) as (_, url):  # fmt: skip
        checks = _quadpilot("preflight", *_vehicle_args(personality, url))
        assert checks.returncode == 0, checks.stdout + checks.stderr
        time.sleep(PAUSE_S)
        flight = _quadpilot("fly", *_fly_args(personality, url), "--trajectory", "spiral",
                            "--duration", str(SPIRAL_S), "--takeoff-alt", str(TAKEOFF_ALT_M),
                            "--settle", str(SETTLE_S), "--log", str(tmp_path / "log"),
                            "--json")  # fmt: skip
    assert flight.returncode == 0, flight.stderr  # tracked to the end and touched down
    m = json.loads(flight.stdout)
    assert [tr["new"] for tr in m["transitions"]] == ["tracking", "landing", "done"]
    assert "touched down" in m["transitions"][1]["reason"]
    assert m["steady_rms_error_m"] <= STEADY_RMS_MAX_M
    assert m["saturated_fraction"] <= SATURATED_MAX
    assert max(m["input_saturated_fraction"]) <= SATURATED_MAX  # the yaw input among them
    assert m["max_yaw_error_deg"] <= HEADING_MAX_DEG


@pytest.mark.parametrize("personality", ["ardupilot", "px4"])
def test_hold_one_metre_up_takes_off_holds_and_lands(tmp_path, personality):
    with sitl_process(tmp_path / "sitl.log", "--personality", personality,
                      *_param_args(personality)) as (_, url):  # fmt: skip
        flight = _quadpilot("fly", *_fly_args(personality, url), "--trajectory", "hold:z=-1",
                            "--duration", "8", "--json")  # fmt: skip
    assert flight.returncode == 0, flight.stderr
    m = json.loads(flight.stdout)
    assert [tr["new"] for tr in m["transitions"]] == ["tracking", "landing", "done"]
    assert m["steady_max_error_m"] <= STEADY_RMS_MAX_M  # 5 s on: held within 1 cm
