"""``--log-level debug`` (quadpilot sitl, python -m sitl) is ours, not numba's."""

import subprocess
import sys

# After configuring as `sitl --log-level debug` does: compile with numba, start
# matplotlib, log from our loggers and from other libraries' at DEBUG.
SCRIPT = """
import logging
from quadpilot.commands.common import configure_logging
configure_logging("debug")
from numba import njit
njit(lambda x: x + 1)(1)
import matplotlib.pyplot
for name in ("sitl", "sitl.server", "quadpilot.link", "asyncio", "distributed.worker",
             "matplotlib.font_manager", "numba.core.ssa"):
    logging.getLogger(name).debug("debug line")
"""


def test_debug_shows_our_lines_and_no_other_librarys():
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    names = [line.split(":", 1)[0] for line in done.stderr.splitlines()]
    assert names == ["sitl", "sitl.server", "quadpilot.link"], done.stderr[:2000]


def test_python_m_sitl_debug_prints_only_our_loggers():
    done = subprocess.run([sys.executable, "-m", "sitl", "--log-level", "debug", "--clock", "fast",
                           "--duration", "0.2", "--connect", "udpin:127.0.0.1:0"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert any(line.startswith("sitl: ") for line in lines)
    assert all(line.split(":", 1)[0].split(".")[0] in ("sitl", "quadpilot") for line in lines), (
        done.stderr[:2000]
    )
