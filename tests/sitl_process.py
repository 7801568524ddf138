"""The SITL as a process of its own (``python -m sitl``), as a user starts it: its UDP
port read from the ready file it writes once it listens."""

import contextlib
import json
import subprocess
import sys
import time

START_BOUND_S = 300.0  # a cold numba cache on a loaded machine compiles for a while


@contextlib.contextmanager
def sitl_process(log_path, *args: str):
    """``with sitl_process(tmp_path / "sitl.log", "--personality", "px4") as (proc, url)``:
    the SITL on udpin 127.0.0.1 (a free port), killed at the end; its output in the log."""
    ready = log_path.with_suffix(".json")
    cmd = [sys.executable, "-m", "sitl", "--connect", "udpin:127.0.0.1:0",
           "--ready-file", str(ready), *args]  # fmt: skip
    with open(log_path, "w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + START_BOUND_S
            while not ready.exists():
                assert proc.poll() is None, log_path.read_text()
                assert time.monotonic() < deadline, f"no SITL: {log_path.read_text()}"
                time.sleep(0.1)
            port = int(json.loads(ready.read_text())["address"][1])
            yield proc, f"udpout:127.0.0.1:{port}"
        finally:
            proc.kill()
            proc.wait()
