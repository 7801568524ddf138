"""The excitation flight's signal (quadpilot.reference.excite) and where the autopilot adds
it: bounded, faded, seeded, orthogonal across axes, on the attitude interface only."""

import math

import numpy as np
import pytest

from quadpilot.autopilot import Autopilot
from quadpilot.cli import main
from quadpilot.measurement import ATTITUDE, POSITION, VELOCITY, Measurement
from quadpilot.reference.base import TrajectoryError
from quadpilot.reference.excite import FADE_S
from quadpilot.reference.spec import parse_trajectory

DT_S = 0.01


def _series(trajectory, t_s):
    return {n: np.array([trajectory.offsets(t)[n] for t in t_s]) for n in trajectory.peaks}


def test_the_default_excites_every_attitude_input_within_its_peak_faded_in_and_out():
    excite = parse_trajectory("excite", start_ned_m=(1.0, 2.0, -3.0))
    assert set(excite.peaks) == {"roll", "pitch", "yaw_rate", "thrust"}
    assert excite.peaks["roll"] == pytest.approx(math.radians(3.0))
    np.testing.assert_array_equal(excite.position_ned_m(5.0), [1.0, 2.0, -3.0])  # a hold
    t = np.arange(0.0, excite.duration_s + 2.0, DT_S)
    series = _series(excite, t)
    fade = np.array([excite.fade(x) for x in t])
    for name, values in series.items():
        peak = excite.peaks[name]
        assert np.all(np.abs(values) <= peak * fade + 1e-15), name
        assert np.abs(values).max() > 0.9 * peak, name  # the peak is used
        assert values[0] == 0.0 and np.all(values[t >= excite.duration_s] == 0.0)
    assert fade[t < FADE_S].max() < 1.0 and np.all(np.diff(fade[t <= FADE_S]) >= 0.0)


def test_the_axes_are_orthogonal_and_the_seed_draws_the_phases():
    excite = parse_trajectory("excite:duration=30")
    t = np.arange(FADE_S, FADE_S + 20.0, DT_S)  # two periods of the 0.1 Hz grid, unfaded
    values = np.array(list(_series(excite, t).values()))
    correlation = np.corrcoef(values)
    assert np.abs(correlation[~np.eye(len(values), dtype=bool)]).max() < 0.05
    again = _series(parse_trajectory("excite:duration=30"), t)
    other = _series(parse_trajectory("excite:duration=30,seed=7"), t)
    np.testing.assert_array_equal(again["roll"], values[0])
    assert not np.allclose(other["roll"], values[0])


@pytest.mark.parametrize(("spec", "peaks"), [
    ("excite:axes=roll,pitch,amplitude=2", {"roll", "pitch"}),
    ("excite:axes=yaw+thrust", {"yaw_rate", "thrust"}),
    ("excite:amplitude=1,axes=roll,duration=10", {"roll"}),
])  # fmt: skip
def test_axes_are_a_list_in_the_spec(spec, peaks):
    assert set(parse_trajectory(spec).peaks) == peaks


@pytest.mark.parametrize(("spec", "message"), [
    ("excite:axes=roll,elbow", "unknown axis 'elbow'"),
    ("excite:axes=roll,roll", "name each axis once"),
    ("excite:amplitude=11", "amplitude=11.0 must be at most 10 deg"),
    ("excite:amplitude=-1", "amplitude=-1.0 must be > 0"),
    ("excite:yaw_amplitude=90", "at most 60 deg/s"),
    ("excite:thrust_amplitude=0.5", "at most 0.2"),
    ("excite:duration=3", "at least 4 s"),
    ("excite:duration=1e9", "at most 600 s"),
    ("excite:seed=1.5", "integer >= 0"),
    ("excite:amplitude=inf", "not finite"),
])  # fmt: skip
def test_bad_excitation_parameters_are_one_line_errors(spec, message):
    with pytest.raises(TrajectoryError, match=message) as info:
        parse_trajectory(spec)
    assert "\n" not in str(info.value)


def _measurements(t_s):
    return [Measurement(ATTITUDE, t_s, dict(phi=0.0, theta=0.0, psi=0.0, P=0.0, Q=0.0, R=0.0)),
            Measurement(POSITION, t_s, dict(X=0.0, Y=0.0, Z=-3.0)),
            Measurement(VELOCITY, t_s, dict(u=0.0, v=0.0, w=0.0))]  # fmt: skip


def test_the_autopilot_sends_the_servos_command_plus_the_excitation_clipped(committed_gains):
    gains = committed_gains("attitude-2int")
    ap = Autopilot(gains, "excite:amplitude=10,duration=6")
    servo_u = []
    command = ap.servo.command
    ap.servo.command = lambda *a: servo_u.append(command(*a)) or servo_u[-1]
    sent = [ap.step(k * DT_S, _measurements(k * DT_S)).u for k in range(700)]
    excite = ap.plan.trajectory
    lower, upper = gains.trim_u - gains.servo.input_limits, gains.trim_u + gains.servo.input_limits
    for k, (u, own) in enumerate(zip(sent, servo_u)):
        want = np.clip(own + excite.input_offsets(k * DT_S, gains), lower, upper)
        np.testing.assert_allclose(u, want, rtol=0, atol=1e-15)
    assert np.array_equal(sent[0], servo_u[0])  # faded in from nothing
    row = gains.input_row["roll"]
    assert max(abs(u[row] - own[row]) for u, own in zip(sent, servo_u)) > math.radians(8.0)
    ap.end("test")
    assert np.array_equal(ap.step(7.0, _measurements(7.0)).u, gains.trim_u)  # landing: none


@pytest.mark.parametrize(("design", "spec", "message"), [
    ("direct-2int", "excite", "attitude interface's setpoints; this design is direct"),
    ("attitude-2int-bryson", "excite", "roll peak must be at most 0.5 of the design's roll "
                                       "limit 5 deg"),
    ("attitude-2int-bryson", "excite:amplitude=2,yaw_amplitude=10",
     "yaw_rate peak must be at most 0.5"),
])  # fmt: skip
def test_a_design_it_cannot_excite_safely_is_refused(committed_gains, design, spec, message):
    with pytest.raises(TrajectoryError, match=message):
        Autopilot(committed_gains(design), spec)


def test_fly_refuses_the_direct_interface_in_one_line_before_the_vehicle(capsys):
    status = main(["fly", "--connect", "udpout:127.0.0.1:9", "--trajectory", "excite",
                   "--preflight-window", "0"])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert status == 2 and "\n" not in err
    assert err == ("quadpilot fly: error: excite: flies the attitude interface's setpoints; "
                   "this design is direct (use --interface attitude)")  # fmt: skip
