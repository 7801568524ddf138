"""The README's Python example runs as written, from the repository root."""

import re
import subprocess
import sys

from conftest import REPO

EXAMPLE_HEADING = "## Use it from Python"


def _example() -> str:
    text = (REPO / "README.md").read_text()
    section = text.split(EXAMPLE_HEADING, 1)[1]
    block = re.match(r"\s*\n((?:    .*\n|\n)+)", section).group(1)
    return "\n".join(line[4:] for line in block.splitlines())


def test_the_readme_example_runs_and_prints_a_millimetre_figure():
    code = _example()
    assert "import quadpilot as qp" in code and len(code.strip().splitlines()) == 5
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    rms_mm = float(re.fullmatch(r"(\d+\.\d) mm rms after the transient\n", done.stdout).group(1))
    assert 0.0 < rms_mm < 10.0  # the paper's claim: under 1 cm after the transient
