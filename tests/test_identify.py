"""quadpilot identify: the FC loop fitted from SITL logs made with a known loop — a
noisy closed-loop spiral (quadpilot's CSV and .tlog) and an open-loop excitation
flight — recovered within 10 %, written as an FC-loop file that gains --fc-loop
designs for; and the logs it refuses."""

import argparse
import json
import math

import numpy as np
import pytest

from quadpilot.cli import build_parser, main
from quadpilot.commands import gains as gains_command
from quadpilot.commands import identify as identify_command
from quadpilot.design.identify import (
    Fit,
    IdentificationError,
    axis_data,
    fc_loop_from_fits,
    identify,
    kept_defaults,
)
from quadpilot.flight import fly
from quadpilot.flightlog import FlightLogWriter, columns_for
from quadpilot.gainfile import load_gains
from quadpilot.model.airframe import load_airframe
from quadpilot.model.fc_loop import emulated, fc_loop_toml, load_fc_loop
from quadpilot.model.frames import quaternion_from_euler
from sitl.config import SitlConfig
from sitl.testing import fly_lockstep, running_sitl
from sitl.wire import mavlink as M

RECOVER_RTOL = 0.10  # issue 15: the loop's parameters within 10 %
HOVER_RTOL = 0.02
SPIRAL_S = 40.0
EXCITE_S = 15.0
EXCITE_RAD = math.radians(2.0)
EXCITE_YAW_RAD_S = math.radians(20.0)
EXCITE_THRUST = 0.01
EXCITE_HZ = np.linspace(0.2, 6.0, 16)


@pytest.fixture(scope="module")
def airframe():
    return load_airframe()


@pytest.fixture(scope="module")
def truth(airframe):
    """A loop unlike the design's: other bandwidths and 20 ms of latency."""
    return emulated(airframe).scaled(angle=1.3, rate=0.8, yaw=0.6).with_delay(0.02)


@pytest.fixture(scope="module")
def truth_file(truth, tmp_path_factory):
    path = tmp_path_factory.mktemp("truth") / "truth.toml"
    path.write_text(fc_loop_toml(truth))
    return path


@pytest.fixture(scope="module")
def spiral_log(airframe, truth_file, tmp_path_factory):
    """The robust attitude design flies the spiral under the paper's sensor noise
    against a SITL whose FC loop is ``truth``; fly writes flight.csv and flight.tlog."""
    out = tmp_path_factory.mktemp("spiral")
    gains = load_gains("gains/attitude-2int.json", airframe_hash=airframe.content_hash())
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock="lockstep", start="hover",
                        start_ned_m=(0.0, 0.0, -3.0), fc_loop=str(truth_file), noise="paper",
                        seed=1)  # fmt: skip
    with running_sitl(config) as (server, _):
        host, port = server.address
        fly(f"udpout:{host}:{port}", gains, "spiral", duration_s=SPIRAL_S, log_dir=str(out))
    return out


def _multisine(t_s: float, amplitude: float, seed: int) -> float:
    phases = np.random.default_rng(seed).uniform(0.0, 2 * math.pi, EXCITE_HZ.size)
    return float(amplitude * np.mean(np.sin(2 * math.pi * EXCITE_HZ * t_s + phases)) * 2.0)


@pytest.fixture(scope="module")
def excitation_log(airframe, truth_file, tmp_path_factory):
    """Open-loop multisines on roll, pitch, yaw rate and thrust around hover, flown
    against the SITL in lockstep and written as quadpilot's flight log."""
    path = tmp_path_factory.mktemp("excite") / "flight.csv"
    hover = airframe.weight_n / airframe.max_thrust_n
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock="lockstep", start="hover",
                        start_ned_m=(0.0, 0.0, -20.0), fc_loop=str(truth_file))  # fmt: skip
    sent = {}

    def setpoint(t_s: float):
        u = (
            _multisine(t_s, EXCITE_RAD, 1),
            _multisine(t_s, EXCITE_RAD, 2),
            _multisine(t_s, EXCITE_YAW_RAD_S, 3),
            hover + _multisine(t_s, EXCITE_THRUST, 4),
        )
        sent[round(t_s, 6)] = u
        q = [float(c) for c in quaternion_from_euler(u[0], u[1], 0.0)]
        return M.MAVLink_set_attitude_target_message(0, 1, 1, 3, q, 0.0, 0.0, *u[2:])

    with running_sitl(config) as (_, client):
        client.wait("HEARTBEAT")
        client.send(setpoint(0.0))
        client.arm()
        client.set_mode(1)  # generic OFFBOARD
        seen = fly_lockstep(client, setpoint, EXCITE_S)
    names = columns_for((), ("roll", "pitch", "yaw_rate", "thrust"), ())
    meta = {"interface": "attitude", "input_names": ["roll", "pitch", "yaw_rate", "thrust"],
            "trim_u": [0.0, 0.0, 0.0, hover], "input_limits": [1.0, 1.0, 1.0, 1.0]}  # fmt: skip
    writer = FlightLogWriter(str(path), meta, names)
    writer.open()
    odom = None
    for msg in seen:
        if msg.get_type() == "ODOMETRY":
            odom = msg
        if msg.get_type() != "ATTITUDE" or odom is None:
            continue
        t_s = msg.time_boot_ms * 1e-3
        u = sent.get(round(t_s, 6))
        if u is None:
            continue
        meas = {"X": odom.x, "Y": odom.y, "Z": odom.z, "u": odom.vx, "v": odom.vy, "w": odom.vz,
                "phi": msg.roll, "theta": msg.pitch, "psi": msg.yaw, "P": msg.rollspeed,
                "Q": msg.pitchspeed, "R": msg.yawspeed}  # fmt: skip
        row = dict.fromkeys(names)
        row.update({"t_s": t_s, "ref_X": 0.0, "ref_Y": 0.0, "ref_Z": 0.0, "state": "tracking"})
        row.update({f"meas_{k}": float(v) for k, v in meas.items()})
        row.update({f"sp_{n}": float(v) for n, v in zip(meta["input_names"], u)})
        writer.write([row[n] for n in names])
    writer.close()
    return path


def _args(log, out, **kw):
    return argparse.Namespace(log=str(log), airframe=None, out=out, name="identified",
                              json=kw.get("json", False))  # fmt: skip


def _close(got: float, want: float) -> bool:
    return abs(got - want) <= RECOVER_RTOL * abs(want)


@pytest.mark.parametrize("log_name", ["flight.csv", "flight.tlog"])
def test_noisy_spiral_recovers_roll_pitch_latency_and_hover(spiral_log, truth, airframe, tmp_path,
                                                           log_name):  # fmt: skip
    out = tmp_path / "fc.toml"
    assert identify_command.run(_args(spiral_log / log_name, out)) == 0
    fc = load_fc_loop(out)
    for k in (0, 1):
        assert _close(fc.angle_p_1_s[k], truth.angle_p_1_s[k])
        assert _close(fc.rate[k].p, truth.rate[k].p)
    assert _close(fc.delay_s, truth.delay_s)
    # The spiral barely commands yaw: not identified, the default kept and said so.
    assert fc.rate[2] == emulated(airframe).rate[2]
    assert "kept the airframe's emulated default for: yaw" in out.read_text()


def test_hover_thrust_from_the_momentum_balance(spiral_log, airframe, tmp_path, capsys):
    assert identify_command.run(_args(spiral_log / "flight.csv", tmp_path / "f.toml",
                                      json=True)) == 0  # fmt: skip
    doc = json.loads(capsys.readouterr().out)
    hover = airframe.weight_n / airframe.max_thrust_n
    assert doc["fits"]["thrust"]["hover_thrust"]["value"] == pytest.approx(hover, rel=HOVER_RTOL)
    assert doc["fits"]["roll"]["vaf"] > 0.9 and doc["kept_defaults"] == ["yaw"]
    for axis in ("roll", "pitch"):
        fit = doc["fits"][axis]
        assert 0 < fit["rate_p_1_s"]["std"] < 0.05 * fit["rate_p_1_s"]["value"]


def test_excitation_flight_recovers_every_axis(excitation_log, truth, tmp_path):
    out = tmp_path / "fc.toml"
    assert identify_command.run(_args(excitation_log, out)) == 0
    fc = load_fc_loop(out)
    for k in (0, 1):
        assert _close(fc.angle_p_1_s[k], truth.angle_p_1_s[k])
        assert _close(fc.rate[k].p, truth.rate[k].p)
    assert _close(fc.rate[2].p, truth.rate[2].p)
    assert fc.rate[2].ff <= RECOVER_RTOL * truth.rate[2].p  # the emulated loop has none
    assert _close(fc.delay_s, truth.delay_s)
    assert "kept" not in out.read_text()


def test_gains_designs_for_the_identified_loop(spiral_log, tmp_path, airframe):
    fc_file = tmp_path / "fc.toml"
    identify_command.run(_args(spiral_log / "flight.csv", fc_file))
    args = build_parser().parse_args(["gains", "--interface", "all", "--integrators", "2",
                                      "--heading", "no", "--model", "all", "--out",
                                      str(tmp_path / "g"), "--no-report", "--fc-loop",
                                      str(fc_file)])  # fmt: skip
    assert gains_command.run(args) == 0
    written = sorted(p.name for p in (tmp_path / "g").iterdir())
    assert written == ["attitude-2int-bryson.json", "attitude-2int.json"]  # attitude only
    g = load_gains(tmp_path / "g" / "attitude-2int.json", airframe_hash=airframe.content_hash())
    default = load_gains("gains/attitude-2int.json", airframe_hash=airframe.content_hash())
    assert g.provenance.fc_loop["name"] == "identified"
    assert g.provenance.margins["closed_loop_stable"]
    assert not np.allclose(g.model.A, default.model.A)  # linearized through the new loop


def test_logs_that_cannot_identify_are_refused(airframe):
    t = np.arange(2000) * 0.01
    zeros = np.zeros_like(t)
    sp = {"roll": zeros, "pitch": zeros, "yaw_rate": zeros, "thrust": zeros + 0.34}
    meas = {"phi": zeros, "theta": zeros, "R": zeros, "u": zeros, "v": zeros, "vz_up": zeros}
    with pytest.raises(IdentificationError, match="roll: the setpoint barely moves"):
        identify(axis_data(t, sp, meas), airframe)
    short = {k: v[:100] for k, v in sp.items()}
    with pytest.raises(IdentificationError, match="only 100 ticks"):
        identify(axis_data(t[:100], short, {k: v[:100] for k, v in meas.items()}), airframe)


def test_a_direct_interface_log_is_refused(tmp_path):
    path = tmp_path / "flight.csv"
    names = columns_for((), ("pitch", "roll", "yaw", "collective"), ())
    writer = FlightLogWriter(str(path), {"interface": "direct", "input_names": [],
                                         "trim_u": [], "input_limits": []}, names)  # fmt: skip
    writer.open()
    writer.close()
    with pytest.raises(IdentificationError, match="direct interface flight"):
        identify_command.run(_args(path, tmp_path / "fc.toml"))


def test_fc_loop_from_poor_fits_keeps_the_defaults(airframe):
    """An axis below the VAF floor is not written from its fit."""
    t = np.arange(3000) * 0.01
    rng = np.random.default_rng(0)
    u = rng.normal(0.0, 0.05, t.size)
    sp = {"roll": u, "pitch": u, "yaw_rate": u, "thrust": 0.34 + 0.01 * u}
    noise = rng.normal(0.0, 0.05, t.size)  # the "vehicle" ignores its setpoints
    meas = {"phi": noise, "theta": noise, "R": noise, "u": 0 * noise, "v": 0 * noise,
            "vz_up": np.cumsum(noise) * 0.01}  # fmt: skip
    fits = identify(axis_data(t, sp, meas), airframe)
    assert set(kept_defaults(fits)) >= {"roll", "pitch", "yaw"}
    fc = fc_loop_from_fits(fits, airframe, "poor")
    assert fc.angle_p_1_s == emulated(airframe).angle_p_1_s


def _fit(axis, **values):
    n = len(values)
    return Fit(axis, tuple(values), tuple(values.values()), (0.0,) * n, vaf=0.99, samples=3000)


@pytest.mark.parametrize(("tc_s", "thrust_delay_s", "filter_tc_s"),
                         [(0.011, 0.004, 0.0), (0.02, 0.01, 0.01)])  # fmt: skip
def test_the_loops_delay_is_not_counted_twice_on_thrust(airframe, tc_s, thrust_delay_s,
                                                        filter_tc_s):  # fmt: skip
    """The written loop delays thrust by the roll/pitch latency (20 ms): its thrust filter
    takes only what the thrust's fitted lag has beyond that."""
    attitude = {"angle_p_1_s": 6.5, "rate_p_1_s": 30.0, "delay_s": 0.02}
    fits = {"roll": _fit("roll", **attitude), "pitch": _fit("pitch", **attitude),
            "yaw": _fit("yaw", rate_p_1_s=10.0, ff_1_s=0.0, delay_s=0.02),
            "thrust": _fit("thrust", time_constant_s=tc_s, delay_s=thrust_delay_s)}  # fmt: skip
    fc = fc_loop_from_fits(fits, airframe, "lags")
    assert fc.delay_s == pytest.approx(0.02)
    if filter_tc_s == 0.0:
        assert fc.thrust_filter_hz == 0.0
    else:
        assert 1.0 / (2 * math.pi * fc.thrust_filter_hz) == pytest.approx(filter_tc_s)


@pytest.mark.parametrize("out", ["{dir}", "/proc/quadpilot-test/fc.toml"])
def test_an_out_that_cannot_be_written_is_one_line(spiral_log, tmp_path, out, capsys):
    """A directory in the way, or a directory that cannot be made: status 2, one line."""
    out = out.format(dir=tmp_path)
    assert main(["identify", str(spiral_log / "flight.csv"), "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("quadpilot identify: error: --out") and "\n" not in err
