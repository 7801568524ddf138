"""Bounded memory on a long flight: `quadpilot fly` at 250 Hz against a lockstep SITL,
both as processes of their own, its resident set sampled from /proc at one and at
ten minutes of flight time."""

import json
import subprocess
import sys
import time

import pytest

LOOP_HZ = 250.0
EARLY_S, LATE_S = 60.0, 600.0
GROWTH_MAX_MB = 10.0
WALL_BOUND_S = 900.0


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        kb = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
    return kb / 1024.0


def _flight_time_s(csv_path) -> float | None:
    """The flight time of the last complete row of a growing flight.csv."""
    try:
        with open(csv_path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 8192))
            lines = f.read().split(b"\n")[:-1]  # the last piece may be half a row
    except FileNotFoundError:
        return None
    for line in reversed(lines):
        head = line.split(b",", 1)[0]
        try:
            return float(head)
        except ValueError:
            continue
    return None


def _sitl(log_path):
    ready = log_path.with_suffix(".json")
    cmd = [sys.executable, "-m", "sitl", "--connect", "udpin:127.0.0.1:0", "--clock", "lockstep",
           "--start", "hover", "--start-ned", "0,0,-3", "--rate", f"ATTITUDE={LOOP_HZ:g}",
           "--rate", f"VISION_POSITION_ESTIMATE={LOOP_HZ:g}", "--rate", f"ODOMETRY={LOOP_HZ:g}",
           "--ready-file", str(ready)]  # fmt: skip
    log = open(log_path, "w")  # noqa: SIM115 — closed by the caller's finally
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 300.0
    while time.monotonic() < deadline:
        if ready.exists():
            return proc, log, int(json.loads(ready.read_text())["address"][1])
        assert proc.poll() is None, log_path.read_text()
        time.sleep(0.1)
    raise AssertionError(f"the SITL did not start: {log_path.read_text()}")


@pytest.fixture(scope="module")
def gains_250hz(tmp_path_factory):
    out = tmp_path_factory.mktemp("gains250")
    done = subprocess.run(
        [sys.executable, "-m", "quadpilot", "gains", "--interface", "direct", "--integrators",
         "2", "--heading", "no", "--model", "default", "--loop-rate", f"{LOOP_HZ:g}",
         "--no-report", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return out / "direct-2int.json"


def test_resident_memory_stays_flat_over_ten_minutes_at_250_hz(gains_250hz, tmp_path):
    sitl, sitl_log, port = _sitl(tmp_path / "sitl.log")
    fly = None
    try:
        fly = subprocess.Popen(
            [sys.executable, "-m", "quadpilot", "fly", "--connect", f"udpout:127.0.0.1:{port}",
             "--gains", str(gains_250hz), "--trajectory", "hold", "--duration", f"{LATE_S + 5:g}",
             "--preflight-window", "0", "--start", "hover", "--log", str(tmp_path), "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        samples = {}
        deadline = time.monotonic() + WALL_BOUND_S
        while len(samples) < 2 and time.monotonic() < deadline and fly.poll() is None:
            t = _flight_time_s(tmp_path / "flight.csv")
            for mark in (EARLY_S, LATE_S):
                if t is not None and t >= mark and mark not in samples:
                    samples[mark] = _rss_mb(fly.pid)
            time.sleep(0.05)
        assert len(samples) == 2, f"flight stopped early: {fly.communicate(timeout=60)}"
        _, err = fly.communicate(timeout=300)
        assert fly.returncode == 0, err
    finally:
        for proc in (fly, sitl):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(10)
        sitl_log.close()
    growth_mb = samples[LATE_S] - samples[EARLY_S]
    assert growth_mb <= GROWTH_MAX_MB, samples
