"""`quadpilot demo` end to end (SITL subprocess in lockstep on 127.0.0.1) and
`quadpilot report` on the log it leaves."""

import json
import subprocess
import sys

import pytest
from conftest import GAINS_DIR

from quadpilot.cli import main

DEMO_TIMEOUT_S = 120.0
DURATION_S = 8.0  # long enough to pass the transient
TRANSIENT_MAX_S = 4.0
STEADY_MAX_ERROR_M = 0.01
PNG_MAGIC = b"\x89PNG"
METRIC_KEYS = {"transient_s", "steady_max_error_m", "steady_rms_error_m", "max_tilt_deg",
               "max_speed_m_s", "max_rate_deg_s", "max_input", "saturated_fraction",
               "steady_max_tilt_deg", "steady_max_speed_m_s", "steady_window_s",
               "steady_samples", "max_yaw_error_deg", "input_saturated_fraction",
               "rotor_clipped_fraction"}  # fmt: skip


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    cmd = [sys.executable, "-m", "quadpilot", "demo", "--out", str(out),
           "--duration", str(DURATION_S), "--gains", str(GAINS_DIR / "direct-2int.json"),
           "--json"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=DEMO_TIMEOUT_S)
    return proc, out


def test_demo_exits_zero_and_writes_plots_and_metrics(demo):
    proc, out = demo
    assert proc.returncode == 0, proc.stderr
    printed = json.loads(proc.stdout)  # --json: exactly one object on stdout
    transitions = printed.pop("transitions")  # the flight's, with their reasons
    assert printed.pop("counters")["sent"] > 0
    assert [tr["new"] for tr in transitions] == ["tracking", "landing", "done"]
    assert all(tr["reason"] for tr in transitions)
    assert set(printed) == METRIC_KEYS
    summary = json.loads((out / "metrics.json").read_text())
    assert summary["metrics"] == printed
    assert summary["final_state"] == "done"
    assert printed["transient_s"] <= TRANSIENT_MAX_S
    assert printed["steady_max_error_m"] < STEADY_MAX_ERROR_M
    for name in ("tracking_error.png", "track_3d.png"):
        assert (out / name).read_bytes()[:4] == PNG_MAGIC
    assert (out / "flight.tlog").stat().st_size > 0


def test_report_reproduces_the_demo_metrics_from_its_log(demo, capsys):
    proc, out = demo
    assert proc.returncode == 0, proc.stderr
    report_dir = out / "report"
    assert main(["report", str(out / "flight.csv"), "--out", str(report_dir), "--json"]) == 0
    flown = json.loads(proc.stdout)
    del flown["transitions"], flown["counters"]  # the flight's own; a log has its metrics
    assert json.loads(capsys.readouterr().out) == flown
    assert (report_dir / "tracking_error.png").read_bytes()[:4] == PNG_MAGIC


def test_report_names_a_bad_log(tmp_path, capsys):
    bad = tmp_path / "flight.csv"
    bad.write_text("not a log\n")
    assert main(["report", str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("out", ["{file}", "/proc/quadpilot-test"])
def test_report_out_that_cannot_be_made_is_one_line(demo, tmp_path, out, capsys):
    """--out is a file in the way, or a directory that cannot be made: status 2, one line."""
    _, demo_out = demo
    in_the_way = tmp_path / "a-file"
    in_the_way.write_text("x")
    out = out.format(file=in_the_way)
    assert main(["report", str(demo_out / "flight.csv"), "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("quadpilot report: error: --out") and "\n" not in err
