"""`quadpilot preflight` against the SITL personalities over UDP on 127.0.0.1
(realtime, on the ground): a ready vehicle passes every check, and each check
is made to fail by one wrong setting, with the exact fix in its row."""

import pytest
from conftest import ARDUPILOT_READY, GAINS_DIR, MODEL_HOVER, PX4_READY

from quadpilot.cli import main
from quadpilot.link.connection import VehicleLink
from quadpilot.link.profiles import SITL
from quadpilot.preflight import PreflightTimeouts, all_passed, run_preflight
from sitl.config import SitlConfig
from sitl.testing import running_sitl

WINDOW_S = 0.5  # vehicle seconds of streams: 50 ATTITUDE at the 100 Hz loop rate
POSITION_FIX = ("see the vision settings above; the vision system must be sending; after "
                "setting VISO_TYPE or GPS1_TYPE, reboot the flight controller")  # fmt: skip
STALE_LATENCY_MS = 700.0  # older than the decoder's 0.5 s once it arrives
STALE_WINDOW_S = 1.2  # long enough for the delayed vision to arrive
# A SITL answers at once: a missing position shows within half a second of wall time.
QUICK = PreflightTimeouts(position_s=0.5, stream_extra_s=3.0)
ANY_STACK = SITL.__class__(**{**SITL.__dict__, "autopilot": None})


@pytest.fixture(scope="module")
def gains(committed_gains):
    return committed_gains("attitude-2int")


def _preflight(gains, personality, params, vehicle=None, window_s=WINDOW_S, gain_file=None):
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock="realtime",
                        personality=personality, params=params)  # fmt: skip
    with running_sitl(config) as (server, _):
        host, port = server.address
        link = VehicleLink(f"udpout:{host}:{port}", ANY_STACK)
        link.open()
        try:
            checks = run_preflight(link, gain_file or gains, vehicle=vehicle, window_s=window_s,
                                   timeouts=QUICK)  # fmt: skip
        finally:
            link.close()
        armed = server.vehicle.armed
    assert not armed  # preflight never arms
    return {c.name: c for c in checks}


def _failed(checks):
    return {name: c.fix for name, c in checks.items() if c.passed is False}


@pytest.mark.parametrize("personality,params", [("ardupilot", ARDUPILOT_READY), ("px4", PX4_READY)])
def test_a_ready_vehicle_passes_every_check(gains, personality, params):
    checks = _preflight(gains, personality, params, vehicle=personality)
    assert all_passed(checks.values()), _failed(checks)
    assert all(c.passed for c in checks.values())  # nothing skipped with a window
    assert "ATTITUDE stream" in checks and "vision vs attitude" in checks


@pytest.mark.parametrize(
    "personality,params,failed",
    [
        ("ardupilot", {**ARDUPILOT_READY, "GUID_OPTIONS": 0},
         {"GUID_OPTIONS": "set GUID_OPTIONS 8"}),
        ("ardupilot", {**ARDUPILOT_READY, "GUID_TIMEOUT": 0.2},
         {"GUID_TIMEOUT": "set GUID_TIMEOUT 3"}),
        ("px4", {**PX4_READY, "COM_OF_LOSS_T": 10.0}, {"COM_OF_LOSS_T": "set COM_OF_LOSS_T 1"}),
        ("px4", {**PX4_READY, "EKF2_EV_CTRL": 4}, {"EKF2_EV_CTRL": "set EKF2_EV_CTRL 7"}),
        ("ardupilot", {"GUID_OPTIONS": 8, "MOT_THST_HOVER": MODEL_HOVER},
         {"VISO_TYPE": "set VISO_TYPE 1", "EK3_SRC1_POSXY": "set EK3_SRC1_POSXY 6",
          "EK3_SRC1_VELXY": "set EK3_SRC1_VELXY 0", "EK3_SRC1_VELZ": "set EK3_SRC1_VELZ 0",
          "GPS1_TYPE": "set GPS1_TYPE 0", "position": POSITION_FIX}),
        ("ardupilot", {**ARDUPILOT_READY, "EK3_SRC1_POSZ": 3},
         {"EK3_SRC1_POSZ": "set EK3_SRC1_POSZ 1", "position": POSITION_FIX}),
        ("ardupilot", {**ARDUPILOT_READY, "MOT_THST_HOVER": 0.39},
         {"MOT_THST_HOVER": "set MOT_THST_HOVER to the measured hover thrust (0.344 is the "
                            "model's; within 0.95..1.05 of it), or fix the airframe file"}),
        ("px4", {"EKF2_EV_CTRL": 3}, {"MPC_THR_HOVER": "set MPC_THR_HOVER to the measured "
         "hover thrust (0.344 is the model's; within 0.95..1.05 of it), or fix the airframe file"}),
    ],
)  # fmt: skip
def test_each_parameter_check_fails_with_its_fix(gains, personality, params, failed):
    checks = _preflight(gains, personality, params, window_s=0.0)
    assert _failed(checks) == failed
    assert all(c.passed is None for n, c in checks.items() if "stream" in n or "vs" in n)


@pytest.mark.parametrize("param", ["MOT_THST_HOVER"])
def test_hover_thrust_far_from_the_model_fails(gains, param):
    checks = _preflight(gains, "ardupilot", {**ARDUPILOT_READY, param: 0.13}, window_s=0.0)
    assert list(_failed(checks)) == [param]
    assert checks[param].fix.startswith(f"set {param} to the measured hover thrust")


def test_wrong_vehicle_and_wrong_interface_fail_the_identity_check(committed_gains, gains):
    checks = _preflight(gains, "px4", {}, vehicle="ardupilot", window_s=0.0)
    assert _failed(checks) == {"autopilot": "--vehicle px4"}
    direct = committed_gains("direct-2int")
    checks = _preflight(gains, "ardupilot", ARDUPILOT_READY, window_s=0.0, gain_file=direct)
    assert _failed(checks) == {"autopilot": "a gain file for attitude"}


@pytest.mark.parametrize(
    "params,failed",
    [
        (
            {**PX4_READY, "VIS_DROP_PCT": 80.0},  # 50 Hz vision at 10 Hz, need 25
            {"VISION_POSITION_ESTIMATE stream", "ODOMETRY stream"},
        ),
        ({**PX4_READY, "NOISE_ANG_DEG": 10.0}, {"vision vs attitude"}),
    ],
)
def test_each_stream_check_fails(gains, params, failed):
    checks = _preflight(gains, "px4", params)
    assert set(_failed(checks)) == failed


def test_stale_vision_fails_as_bad_timestamps(gains):
    checks = _preflight(gains, "px4", {**PX4_READY, "VIS_LATENCY_MS": STALE_LATENCY_MS},
                        window_s=STALE_WINDOW_S)  # fmt: skip
    # Rejected vision leaves nothing to compare with the attitude either.
    assert set(_failed(checks)) == {"VISION_POSITION_ESTIMATE stream", "ODOMETRY stream",
                                    "vision vs attitude"}  # fmt: skip
    row = checks["VISION_POSITION_ESTIMATE stream"]
    assert "bad timestamps" in row.detail and row.fix.startswith("timestamps must increase")


def test_command_exits_nonzero_and_prints_the_fix(capsys):
    params = {**ARDUPILOT_READY, "GUID_OPTIONS": 0}
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock="realtime",
                        personality="ardupilot", params=params)  # fmt: skip
    with running_sitl(config) as (server, _):
        host, port = server.address
        code = main(["preflight", "--connect", f"udpout:{host}:{port}", "--vehicle", "ardupilot",
                     "--gains", str(GAINS_DIR / "attitude-2int.json"), "--window",
                     str(WINDOW_S)])  # fmt: skip
    out = capsys.readouterr()
    assert code == 1
    assert "FAIL  GUID_OPTIONS" in out.err and "-> fix: set GUID_OPTIONS 8" in out.err
    assert out.out.strip() == "preflight: FAILED"
