"""quadpilot as it was at aa49d5a, run unmodified against the personalities, fails
the ways the real PX4 and ArduPilot made it fail (issue 13, "what quadpilot
aa49d5a did against it"), so the personalities cannot drift back to agreeing
with our code: the refused VISION_* stream requests abort preflight, INT32
parameters read as ≈ 1e-45, the origin is answered once, and REQUEST_MESSAGE
ATTITUDE is denied without a new sample.  The old package is extracted with
``git archive`` and runs in a subprocess against the SITL in this process."""

import json
import os
import subprocess
import sys
import tarfile

import pytest

from sitl.config import SitlConfig
from sitl.testing import running_sitl

OLD_COMMIT = "aa49d5a"
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TIMEOUT_S = 120.0
ARDUPILOT_READY = {"GUID_OPTIONS": 8, "VISO_TYPE": 1, "EK3_SRC1_POSXY": 6,
                   "EK3_SRC1_VELXY": 0, "EK3_SRC1_VELZ": 0}  # fmt: skip

# Old quadpilot's link, one probe per line of output (JSON).
PROBE = r"""
import json, sys
from quadpilot.link.connection import CommandFailed, LinkError, VehicleLink
from quadpilot.link.profiles import SITL
url, probe = sys.argv[1], sys.argv[2]
link = VehicleLink(url, SITL.__class__(**{**SITL.__dict__, "autopilot": None}))
link.open()
try:
    if probe == "int32":
        print(json.dumps({"EKF2_EV_CTRL": link.read_param("EKF2_EV_CTRL")}))
    elif probe == "origin":
        link.set_origin()
        try:
            link.set_origin()
            print(json.dumps({"second": "answered"}))
        except LinkError as exc:
            print(json.dumps({"second": str(exc)}))
    elif probe == "request":
        try:
            link.request_message("ATTITUDE")
            print(json.dumps({"request": "accepted"}))
        except CommandFailed as exc:
            print(json.dumps({"request": str(exc)}))
finally:
    link.close()
"""


@pytest.fixture(scope="module")
def old_tree(tmp_path_factory):
    """aa49d5a's quadpilot package and gain files, extracted."""
    root = tmp_path_factory.mktemp("aa49d5a")
    archive = root / "old.tar"
    try:
        with open(archive, "wb") as f:
            subprocess.run(["git", "-C", REPO, "archive", OLD_COMMIT, "quadpilot", "gains"],
                           stdout=f, check=True, timeout=60)  # fmt: skip
    except (OSError, subprocess.CalledProcessError) as exc:
        pytest.skip(f"git archive {OLD_COMMIT} unavailable: {exc}")
    with tarfile.open(archive) as tar:
        tar.extractall(root, filter="data")
    return root


def _old(old_tree, args):
    env = {**os.environ, "PYTHONPATH": str(old_tree)}
    return subprocess.run([sys.executable, *args], cwd=old_tree, env=env, capture_output=True,
                          text=True, timeout=TIMEOUT_S)  # fmt: skip


def _url(server):
    host, port = server.address
    return f"udpout:{host}:{port}"


@pytest.mark.parametrize(
    ("personality", "params", "refusal"),
    [("px4", {"EKF2_EV_CTRL": 3}, "MAV_RESULT_FAILED"),
     ("ardupilot", ARDUPILOT_READY, "MAV_RESULT_DENIED")],
)  # fmt: skip
def test_old_preflight_aborts_on_the_refused_vision_stream_request(old_tree, personality, params,
                                                                  refusal):  # fmt: skip
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock="realtime",
                        personality=personality, params=params)  # fmt: skip
    with running_sitl(config) as (server, _):
        run = _old(old_tree, ["-m", "quadpilot", "preflight", "--connect", _url(server),
                              "--vehicle", personality, "--gains", "gains/attitude-2int.json",
                              "--window", "0.5"])  # fmt: skip
    assert run.returncode != 0
    assert f"MAV_CMD_SET_MESSAGE_INTERVAL refused by the vehicle: {refusal}" in run.stderr
    assert "PASS" not in run.stdout + run.stderr  # aborted before its table


def _probe(old_tree, server, probe):
    run = _old(old_tree, ["-c", PROBE, _url(server), probe])
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_old_link_reads_px4_int32_parameters_as_denormal_floats(old_tree):
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock="realtime", personality="px4",
                        params={"EKF2_EV_CTRL": 3})  # fmt: skip
    with running_sitl(config) as (server, _):
        value = _probe(old_tree, server, "int32")["EKF2_EV_CTRL"]
    assert 0 < value < 1e-44  # the int32 3 read as a float: 4.2e-45


def test_old_link_waits_in_vain_for_a_second_origin_from_ardupilot(old_tree):
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock="realtime",
                        personality="ardupilot", params=ARDUPILOT_READY)  # fmt: skip
    with running_sitl(config) as (server, _):
        second = _probe(old_tree, server, "origin")["second"]
    assert second.startswith("no GPS_GLOBAL_ORIGIN")


def test_old_start_up_request_for_attitude_is_denied_by_px4_in_lockstep(old_tree):
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock="lockstep", personality="px4",
                        start="hover", start_ned_m=(0.0, 0.0, -1.0))  # fmt: skip
    with running_sitl(config) as (server, _):
        request = _probe(old_tree, server, "request")["request"]
    assert request == "MAV_CMD_REQUEST_MESSAGE refused by the vehicle: MAV_RESULT_DENIED"
