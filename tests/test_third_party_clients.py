"""Ground stations people use, against the personalities: MAVProxy, driven on its stdin.

MAVProxy reads each personality's HEARTBEAT and shows the stack's mode names,
fetches every parameter, sets one, changes modes and is answered or refused as
the real stack would answer it.  Each step waits for MAVProxy's own output line.
"""

import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
pytestmark = pytest.mark.skipif(
    not Path(MAVPROXY).exists(), reason="MAVProxy is not installed (pip install '.[test]')"
)
WAIT_S = 60.0  # generous: MAVProxy loads ~30 modules on a loaded 2-core machine


class MavProxy:
    """mavproxy.py as a child: send a command line, wait for a line matching a pattern."""

    def __init__(self, url: str, tmp_path: Path):
        self.proc = subprocess.Popen(
            [sys.executable, MAVPROXY, f"--master={url}", "--source-system=255", "--no-state",
             f"--state-basedir={tmp_path}", "--logfile", str(tmp_path / "mav.tlog")],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            cwd=tmp_path,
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
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(WAIT_S)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(WAIT_S)


def _mavproxy(server, tmp_path):
    host, port = server.address
    return MavProxy(f"udpout:{host}:{port}", tmp_path)


def test_mavproxy_on_ardupilot(realtime_sitl, tmp_path):
    with realtime_sitl("ardupilot") as (server, _client, _url):
        n_params = len(server.personality.params)
        mp = _mavproxy(server, tmp_path)
        try:
            mp.expect(r"Detected vehicle 1:1")
            mp.expect(r"Mode STABILIZE")
            got = int(mp.expect(r"Received (\d+) parameters").group(1))
            assert got == n_params
            mp.send("param set FS_EKF_THRESH 0.9")
            mp.param_becomes("FS_EKF_THRESH", 0.9)
            mp.send("mode GUIDED")
            mp.expect(r"Mode GUIDED")
            # no position estimate (no vision source, no origin): ArduPilot's refusal
            mp.send("arm throttle")
            mp.expect(r"Need Position Estimate")
            mp.expect(r"COMPONENT_ARM_DISARM: FAILED")
            mp.send("status SYS_STATUS")
            mp.expect(r"SYS_STATUS \{onboard_control_sensors_present : \d+")
            mp.send("mode LAND")
            mp.expect(r"Mode LAND")
        finally:
            mp.close()
        assert not any("Traceback" in line for line in mp.seen)


def test_mavproxy_on_px4(realtime_sitl, tmp_path):
    from conftest import PX4_READY

    with realtime_sitl("px4", **PX4_READY) as (server, _client, _url):
        n_params = len(server.personality.params)
        mp = _mavproxy(server, tmp_path)
        try:
            mp.expect(r"Detected vehicle 1:1")
            mp.expect(r"Mode LOITER")  # PX4 boots in Hold, AUTO.LOITER
            got = int(mp.expect(r"Received (\d+) parameters").group(1))
            assert got == n_params
            mp.send("param set COM_OF_LOSS_T 2")
            mp.param_becomes("COM_OF_LOSS_T", 2.0)
            mp.send("status SYS_STATUS")
            mp.expect(r"SYS_STATUS \{onboard_control_sensors_present : \d+")
            # Hold needs a global position, which vision alone does not give: PX4's refusal
            mp.send("arm throttle")
            mp.expect(r"Arming denied: Resolve system health failures first")
            mp.expect(r"COMPONENT_ARM_DISARM: TEMPORARILY_REJECTED")
        finally:
            mp.close()
        assert not any("Traceback" in line for line in mp.seen)
