"""Start-up that cannot race the compiler: with an empty numba cache and a core kept
busy by another process, `quadpilot demo` and `quadpilot fly` against a real-time
`python -m sitl` both fly to their end.  Every process gets a cache directory of
its own, so each one compiles everything it uses; whatever it compiled after its
first packet would stall a tick or lose an acknowledgement."""

import json
import os
import subprocess
import sys
import time

import pytest
from conftest import GAINS_DIR, REPO

SITL_READY_BOUND_S = 600.0  # a whole cold compile on a loaded 2-core machine, with room
COMMAND_BOUND_S = 900.0
FLIGHT_S = 3.0


@pytest.fixture
def busy_core():
    """A process spinning on one core for the length of the test."""
    spin = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        yield spin
    finally:
        spin.kill()
        spin.wait(10)


def _cold_env(cache_dir) -> dict[str, str]:
    cache_dir.mkdir()
    return dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))


def _compiled_files(cache_dir) -> int:
    return sum(name.endswith(".nbc") for _, _, names in os.walk(cache_dir) for name in names)


def test_demo_flies_from_an_empty_numba_cache_on_a_loaded_core(busy_core, tmp_path):
    cache = tmp_path / "numba"
    env = _cold_env(cache)
    done = subprocess.run(
        [sys.executable, "-m", "quadpilot", "demo", "--out", str(tmp_path / "demo"),
         "--duration", f"{FLIGHT_S:g}", "--gains", str(GAINS_DIR / "direct-2int.json"),
         "--json"],
        capture_output=True, text=True, timeout=COMMAND_BOUND_S, env=env, cwd=REPO,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "demo" / "metrics.json").read_text())
    assert summary["final_state"] == "done"
    assert summary["setpoints_sent"] >= FLIGHT_S * 100  # the gain file's 100 Hz, to the end
    assert busy_core.poll() is None  # the core stayed loaded throughout
    assert _compiled_files(cache) > 0  # the cache started empty: everything was compiled


def test_fly_flies_from_an_empty_numba_cache_against_a_realtime_sitl(busy_core, tmp_path):
    sitl_cache, fly_cache = tmp_path / "numba-sitl", tmp_path / "numba-fly"
    ready = tmp_path / "sitl-ready.json"
    sitl_log = open(tmp_path / "sitl.log", "w")  # noqa: SIM115 — closed in the finally
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--connect", "udpin:127.0.0.1:0", "--clock", "realtime",
         "--ready-file", str(ready)],  # on the ground: fly takes off
        stdout=sitl_log, stderr=subprocess.STDOUT, env=_cold_env(sitl_cache), cwd=REPO,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + SITL_READY_BOUND_S
        while not ready.exists():
            assert sitl.poll() is None, (tmp_path / "sitl.log").read_text()
            assert time.monotonic() < deadline, (tmp_path / "sitl.log").read_text()
            time.sleep(0.1)
        port = json.loads(ready.read_text())["address"][1]
        # The attitude interface: its setpoints go through the quaternion kernel.
        done = subprocess.run(
            [sys.executable, "-m", "quadpilot", "fly", "--connect", f"udpout:127.0.0.1:{port}",
             "--interface", "attitude", "--gains", str(GAINS_DIR / "attitude-2int.json"),
             "--trajectory", "hold", "--duration", f"{FLIGHT_S:g}", "--json"],
            capture_output=True, text=True, timeout=COMMAND_BOUND_S, env=_cold_env(fly_cache),
            cwd=REPO,
        )  # fmt: skip
        assert sitl.poll() is None, (tmp_path / "sitl.log").read_text()
    finally:
        sitl.kill()
        sitl.wait(10)
        sitl_log.close()
    assert done.returncode == 0, done.stderr  # 0 only if the flight tracked to its end
    json.loads(done.stdout)  # --json: its metrics, one object
    assert busy_core.poll() is None
    assert _compiled_files(sitl_cache) > 0 and _compiled_files(fly_cache) > 0
