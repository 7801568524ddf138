"""The closed identification loop of issue 15, against the lockstep SITL: its flight
controller flies an ArduPilot-like loop unlike the one the default design assumes;
the default gains fly the spiral with some error E0; an excitation flight
(``--trajectory excite`` through quadpilot's own fly()) and ``quadpilot identify``
recover the loop within 10 %; gains regenerated for the identified loop fly the
spiral within 1.2x of gains designed for the true loop, and better than E0.

The true loop is the emulated structure (the one ``identify`` fits, so its
parameters are there to be recovered) at the ArduPilot-like bandwidths of the
issue, angle 4.5, rate 20, yaw rate 10 rad/s, with 20 ms of latency (the design
assumes 6.5, 30, 10 and none).  The spiral is flown under the paper's sensor
noise and gusts, one seed for every design: without noise the default design's
error (1.7 mm) is below even the true loop's design's (2.0 mm), the robust
default being the better spiral-tracker when nothing disturbs it.
"""

import dataclasses

import numpy as np
import pytest

from quadpilot.cli import main
from quadpilot.flight import fly
from quadpilot.flightlog import read_flight_log
from quadpilot.gainfile import load_gains
from quadpilot.model.fc_loop import emulated, fc_loop_toml, load_fc_loop
from quadpilot.reference.excite import ExciteTrajectory
from sitl.config import SitlConfig
from sitl.testing import running_sitl

RECOVER_RTOL = 0.10  # issue 15: the loop's parameters within 10 %
TRUE_LOOP_RATIO_MAX = 1.2  # issue 15: within 1.2x of gains designed for the true loop
ARDUPILOT_LIKE_RAD_S = (4.5, 20.0, 10.0)  # angle, rate, yaw-rate bandwidths (issue 15)
LATENCY_S = 0.02
SPIRAL_S = 30.0
SPIRAL_SEED = 1
EXCITE = "excite:duration=20"
EXCITE_S = 20.0
HOLD_ERROR_MAX_M = 0.1  # the excitation flight stays this close to its hover point


@pytest.fixture(scope="module")
def truth(airframe):
    bandwidths = dict(zip(("angle_bandwidth_rad_s", "rate_bandwidth_rad_s",
                           "yaw_rate_bandwidth_rad_s"), ARDUPILOT_LIKE_RAD_S))  # fmt: skip
    loop = emulated(dataclasses.replace(airframe, **bandwidths)).with_delay(LATENCY_S)
    return dataclasses.replace(loop, name="ardupilot-like")


@pytest.fixture(scope="module")
def truth_file(truth, tmp_path_factory):
    path = tmp_path_factory.mktemp("truth") / "truth.toml"
    path.write_text(fc_loop_toml(truth))
    return path


def _fly(gains, trajectory, duration_s, truth_file, *, noise="none", log_dir=None, z_m=-3.0):
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock="lockstep", start="hover",
                        start_ned_m=(0.0, 0.0, z_m), fc_loop=str(truth_file), noise=noise,
                        seed=SPIRAL_SEED)  # fmt: skip
    with running_sitl(config) as (server, _):
        host, port = server.address
        result = fly(f"udpout:{host}:{port}", gains, trajectory, duration_s=duration_s,
                     log_dir=None if log_dir is None else str(log_dir))  # fmt: skip
    assert result.tracked_to_end, result.end_reason
    return result


def _spiral_rms_m(gains, truth_file) -> float:
    result = _fly(gains, "spiral", SPIRAL_S, truth_file, noise="paper")
    return result.record.metrics().steady_rms_error_m


def _load(path, airframe):
    return load_gains(path, airframe_hash=airframe.content_hash())


@pytest.fixture(scope="module")
def default_gains(airframe):
    return _load("gains/attitude-2int.json", airframe)


@pytest.fixture(scope="module")
def e0_m(default_gains, truth_file):
    """E0: the committed default attitude design on the spiral, flown by the true loop."""
    return _spiral_rms_m(default_gains, truth_file)


@pytest.fixture(scope="module")
def excitation_log(default_gains, truth_file, tmp_path_factory):
    """The default design flies ``--trajectory excite`` high above the ground, under the
    paper's noise."""
    out = tmp_path_factory.mktemp("excite")
    _fly(default_gains, EXCITE, EXCITE_S, truth_file, noise="paper", log_dir=out, z_m=-20.0)
    return out / "flight.csv"


@pytest.fixture(scope="module")
def identified_file(excitation_log):
    path = excitation_log.with_name("fc-loop.toml")
    assert main(["identify", str(excitation_log), "--out", str(path)]) == 0
    return path


def _design(fc_file, out, airframe):
    """`quadpilot gains --fc-loop FILE --no-report`, the default attitude design only."""
    assert main(["gains", "--interface", "attitude", "--integrators", "2", "--heading", "no",
                 "--model", "default", "--fc-loop", str(fc_file), "--no-report", "--out",
                 str(out)]) == 0  # fmt: skip
    return _load(out / "attitude-2int.json", airframe)


def test_the_excitation_flight_holds_its_point_and_logs_the_setpoints_as_sent(
    excitation_log, default_gains
):
    data = read_flight_log(str(excitation_log))
    c, on = data.columns, data.state == "tracking"
    excite = ExciteTrajectory()
    limits = default_gains.servo.input_limits
    hover = default_gains.trim_u[default_gains.input_row["thrust"]]
    full = on & (c["t_s"] > 2.0) & (c["t_s"] < EXCITE_S - 2.0)  # between the fades
    peaks = excite.peaks
    for name in ("roll", "pitch", "yaw_rate", "thrust"):
        sent = c[f"sp_{name}"][on] - default_gains.trim_u[default_gains.input_row[name]]
        assert np.abs(sent).max() <= limits[default_gains.input_row[name]] + 1e-12
        peak = peaks[name] * (hover if name == "thrust" else 1.0)
        # the excitation, not the servo's small corrections, is what moves the setpoints
        assert np.std(c[f"sp_{name}"][full]) > 0.2 * peak, name
    for axis in "XYZ":
        error = c[f"meas_{axis}"][on] - c[f"ref_{axis}"][on]
        assert np.abs(error).max() < HOLD_ERROR_MAX_M, axis


def test_identify_recovers_the_ardupilot_like_loop_within_10_percent(identified_file, truth):
    fc = load_fc_loop(identified_file)
    for k in (0, 1):
        assert fc.angle_p_1_s[k] == pytest.approx(truth.angle_p_1_s[k], rel=RECOVER_RTOL)
        assert fc.rate[k].p == pytest.approx(truth.rate[k].p, rel=RECOVER_RTOL)
    assert fc.rate[2].p == pytest.approx(truth.rate[2].p, rel=RECOVER_RTOL)
    assert fc.rate[2].ff <= RECOVER_RTOL * truth.rate[2].p  # the true loop has none
    assert fc.delay_s == pytest.approx(truth.delay_s, rel=RECOVER_RTOL)
    assert "kept" not in identified_file.read_text()  # every axis fitted


def test_gains_for_the_identified_loop_track_like_the_true_loops_and_beat_the_default(
    identified_file, truth_file, e0_m, airframe, tmp_path
):
    identified = _design(identified_file, tmp_path / "identified", airframe)
    true_loop = _design(truth_file, tmp_path / "true", airframe)
    e_identified_m = _spiral_rms_m(identified, truth_file)
    e_true_m = _spiral_rms_m(true_loop, truth_file)
    assert e_identified_m <= TRUE_LOOP_RATIO_MAX * e_true_m, (e_identified_m, e_true_m)
    assert e_identified_m < e0_m, (e_identified_m, e0_m)
