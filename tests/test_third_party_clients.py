"""Ground stations people use, against the personalities: MAVProxy, driven on its stdin.

MAVProxy reads each personality's HEARTBEAT and shows the stack's mode names,
fetches every parameter, sets one, changes modes, arms, takes off and lands,
and is answered or refused as the real stack would answer it; it also watches a
``quadpilot fly`` flight as a second client without disturbing it.  Each step
waits for MAVProxy's own output line.

PX4 and MAVProxy: ``mode LAND`` fails inside MAVProxy ("required argument is
not a float": pymavlink's PX4 mode map holds (base, main, sub) tuples, which
MAVProxy's mode command passes on as one number), against a real PX4 as well;
``long DO_SET_MODE 1 4 6`` (main mode AUTO 4, sub mode LAND 6, as PX4's
DO_SET_MODE reads them) is the way that works.
"""

import json
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import ARDUPILOT_VISION, PX4_READY
from sitl_process import sitl_process
from test_realtime_flights import STEADY_RMS_MAX_M, _fly_args, _param_args, _quadpilot

from quadpilot.model import state as S
from sitl.wire import mavlink as M

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
pytestmark = pytest.mark.skipif(
    not Path(MAVPROXY).exists(), reason="MAVProxy is not installed (pip install '.[test]')"
)
WAIT_S = 60.0  # generous: MAVProxy loads ~30 modules on a loaded 2-core machine
ORIGIN = (473977420, 85455940, 488000)  # degE7, degE7, mm AMSL
TAKEOFF_M = 2.0


class MavProxy:
    """mavproxy.py as a child: send a command line, wait for a line matching a pattern."""

    def __init__(self, url: str, tmp_path: Path, nice: int = 0):
        """``nice``: its scheduling priority lowered by this much."""
        self.proc = subprocess.Popen(
            [sys.executable, MAVPROXY, f"--master={url}", "--source-system=255", "--no-state",
             f"--state-basedir={tmp_path}", "--logfile", str(tmp_path / "mav.tlog")],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            cwd=tmp_path, preexec_fn=(lambda: os.nice(nice)) if nice else None,
        )  # fmt: skip
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float = WAIT_S) -> re.Match:
        deadline = time.monotonic() + timeout_s
        rx = re.compile(pattern)
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            self.seen.append(line)
            m = rx.search(line)
            if m:
                return m
        tail = "\n".join(self.seen[-40:])
        raise AssertionError(f"MAVProxy never printed /{pattern}/; its last lines:\n{tail}")

    def expect_all(self, patterns: list[str], timeout_s: float = WAIT_S) -> None:
        """Each pattern in some line, in any order (also in lines already seen)."""
        missing = [p for p in patterns if not any(re.search(p, line) for line in self.seen)]
        deadline = time.monotonic() + timeout_s
        while missing:
            rest = max(0.0, deadline - time.monotonic())
            line = self.expect("|".join(f"(?:{p})" for p in missing), rest).string
            missing = [p for p in missing if not re.search(p, line)]

    def param_becomes(self, name: str, value: float, timeout_s: float = WAIT_S) -> None:
        """``param show`` until MAVProxy's copy (updated by the vehicle's PARAM_VALUE) is
        ``value``: a set is answered asynchronously."""
        deadline = time.monotonic() + timeout_s
        shown = None
        while time.monotonic() < deadline:
            self.send(f"param show {name}")
            shown = float(self.expect(rf"(?:^|\s){name}\s+(-?[\d.]+(?:e[-+]?\d+)?)").group(1))
            if abs(shown - value) < 1e-6:
                return
        raise AssertionError(f"{name} stayed {shown}, never {value}")

    def close(self) -> None:
        """End of its input ends MAVProxy ("exit" only with ``requireexit`` set)."""
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
                self.proc.wait(WAIT_S)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(WAIT_S)


def _height_m(server) -> float:
    """The SITL vehicle's true height above the ground (the flight MAVProxy commanded)."""
    return -float(server.vehicle.x[S.Z])


def _connected(mp, server, boot_mode: str) -> None:
    """MAVProxy found the vehicle in its boot mode and fetched every parameter."""
    mp.expect(r"Detected vehicle 1:1")
    mp.expect(rf"Mode {boot_mode}")
    got = int(mp.expect(r"Received (\d+) parameters").group(1))
    assert got == len(server.personality.params)


def _mavproxy(server, tmp_path):
    host, port = server.address
    return MavProxy(f"udpout:{host}:{port}", tmp_path)


def test_mavproxy_on_ardupilot_refuses_without_position_then_takes_off_and_lands(
    realtime_sitl, tmp_path
):
    with realtime_sitl("ardupilot", on_ground=True, **ARDUPILOT_VISION) as (server, client, _):
        mp = _mavproxy(server, tmp_path)
        try:
            _connected(mp, server, "STABILIZE")
            mp.send("param set FS_EKF_THRESH 0.9")
            mp.param_becomes("FS_EKF_THRESH", 0.9)
            mp.send("mode GUIDED")
            mp.expect(r"Mode GUIDED")
            # vision but no origin yet: no position estimate, ArduPilot's refusal
            mp.send("arm throttle")
            mp.expect(r"Need Position Estimate")
            mp.expect(r"COMPONENT_ARM_DISARM: FAILED")
            mp.send("status SYS_STATUS")
            mp.expect(r"SYS_STATUS \{onboard_control_sensors_present : \d+")
            client.send(M.MAVLink_set_gps_global_origin_message(1, *ORIGIN, 0))
            mp.expect(r"EKF3 IMU0 is using external nav data")
            mp.send("arm throttle")
            mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
            mp.send(f"takeoff {TAKEOFF_M:g}")
            mp.expect(r"NAV_TAKEOFF: ACCEPTED")
            deadline = time.monotonic() + WAIT_S
            while (height_m := _height_m(server)) < TAKEOFF_M - 0.2:
                assert time.monotonic() < deadline, f"climbed only to {height_m} m"
                time.sleep(0.2)
            time.sleep(2.0)  # holding there
            assert abs(_height_m(server) - TAKEOFF_M) < 0.3
            mp.send("mode LAND")
            mp.expect(r"Mode LAND")
            mp.expect(r"DISARMED")  # ArduCopter disarms 2 s after touching down in LAND
            assert abs(_height_m(server)) < 0.05
        finally:
            mp.close()
    assert not any("Traceback" in line for line in mp.seen)
    assert not any("fence breach" in line for line in mp.seen)  # no fence: no breach


def test_mavproxy_on_px4_refuses_arming_without_global_position_and_lands(realtime_sitl, tmp_path):
    with realtime_sitl("px4", **PX4_READY) as (server, _client, _url):
        mp = _mavproxy(server, tmp_path)
        try:
            _connected(mp, server, "LOITER")  # PX4 boots in Hold, AUTO.LOITER
            mp.send("param set COM_OF_LOSS_T 2")
            mp.param_becomes("COM_OF_LOSS_T", 2.0)
            mp.send("status SYS_STATUS")
            mp.expect(r"SYS_STATUS \{onboard_control_sensors_present : \d+")
            # Hold needs a global position, which vision alone does not give: PX4's refusal
            mp.send("arm throttle")
            mp.expect(r"Arming denied: Resolve system health failures first")
            mp.expect(r"COMPONENT_ARM_DISARM: TEMPORARILY_REJECTED")
            mp.send("long DO_SET_MODE 1 4 6")  # see the module docstring
            mp.expect(r"Mode LAND")
        finally:
            mp.close()
        assert not any("Traceback" in line for line in mp.seen)
    assert not any("FTP: request timed out" in line for line in mp.seen)  # PX4's NAK came


def test_mavproxy_watches_a_quadpilot_flight_without_disturbing_it(tmp_path):
    """A second client that only watches, with the modules users run (its defaults:
    wp, fence, rally, ftp, ...): the flight tracks as well as alone (the bound of
    test_realtime_flights' hold) and MAVProxy sees the arming, OFFBOARD and the disarm.

    MAVProxy runs at a lower priority: a ground station is another computer, and what
    it costs the flight here is CPU, measured on this 2-core machine at loads 3-6.
    Its default modules take ~7 s of a core per flight (~20 %; 4.5 s with only its
    param module).  At the same priority 6 of 22 flights failed or strayed (4 of them
    with a core kept busy): the flight process went 0.5-0.9 s without reading its
    link (its main thread in its own code, not waiting; a process beside it stalled
    too), so it read no ATTITUDE and sent no setpoint while the SITL sent on time,
    and PX4's COM_OF_LOSS_T or our ATTITUDE timeout acted.  The SITL sends the flight
    nothing more with MAVProxy attached (mission, fence and home requests go
    unanswered or to MAVProxy alone, FTP gets PX4's NAK) and it lost no datagram more.
    """
    with sitl_process(tmp_path / "sitl.log", "--personality", "px4",
                      *_param_args("px4")) as (_, url):  # fmt: skip
        mp = MavProxy(url, tmp_path, nice=10)
        try:
            mp.expect(r"Detected vehicle 1:1")
            mp.expect(r"Received \d+ parameters")
            flight = _quadpilot("fly", *_fly_args("px4", url), "--trajectory", "hold:z=-1",
                                "--duration", "8", "--json")  # fmt: skip
            mp.expect_all([r"\bARMED", r"Mode OFFBOARD", r"DISARMED"])
        finally:
            mp.close()
    assert flight.returncode == 0, flight.stderr
    m = json.loads(flight.stdout)
    assert [tr["new"] for tr in m["transitions"]] == ["tracking", "landing", "done"]
    assert m["steady_max_error_m"] <= STEADY_RMS_MAX_M
    assert not any("Traceback" in line for line in mp.seen)
    assert not any("FTP: request timed out" in line for line in mp.seen)  # PX4's NAK came
