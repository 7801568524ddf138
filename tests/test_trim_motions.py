"""Trims and the paper's five basic motions flown open loop from them, and the
`quadpilot motions` command."""

import json
import math

import numpy as np
import pytest

from quadpilot.cli import main
from quadpilot.commands import motions as motions_command
from quadpilot.model import motions
from quadpilot.model import state as S
from quadpilot.model.airframe import RPM_TO_RAD_S, load_airframe
from quadpilot.model.plant import INTERFACES, Plant
from quadpilot.model.trim import TRIM_TOLERANCE, TrimError, hover_trim, trim

HOVER_S = 30.0
HOVER_POSITION_ATOL_M = 1e-3
HOVER_ATTITUDE_ATOL_DEG = 0.01
MOTION_S = 12.0
STEADY_WINDOW_S = 2.0  # compare the rate over the last two such windows
STEADY_RATE_RTOL = 0.02
CLOSED_FORM_RATE_RTOL = 0.005  # simulated steady rate vs the force/torque balance
STRAIGHT_S = 22.0
STRAIGHT_TRANSIENT_S = 2.0
STRAIGHT_SPEED_RTOL = 0.05
STRAIGHT_TRACK_ATOL_M = 0.05
TRIM_SPEED_M_S = 0.4
PITCH_NEAR_DEG = (-1.2, -0.8)  # the paper: "a pitch angle around 1° (and smaller)"
PITCH_SMALL_ANGLE_RTOL = 0.02  # vs atan(rotor + body drag / weight)
HOVER_ETA_RTOL = 1e-12
IMPOSSIBLE_SPEED_M_S = 50.0
ROTOR_LIMIT_SPEED_M_S = 20.0
CLI_DURATION_S = "2"

PLANT = Plant.from_airframe(load_airframe())
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def body_accelerations(interface: str, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    return PLANT.xdot(interface, x, u)[[S.U, S.V, S.W, S.P, S.Q, S.R]]


# ---------------------------------------------------------------- trims


@pytest.mark.parametrize("interface", INTERFACES)
def test_hover_trim_is_exact(interface):
    h = hover_trim(PLANT, interface)
    assert np.max(np.abs(body_accelerations(interface, h.x, h.u))) < TRIM_TOLERANCE
    assert np.max(np.abs(PLANT.xdot(interface, h.x, h.u))) < TRIM_TOLERANCE  # all 16 at rest
    af = PLANT.airframe
    eta_hover = math.sqrt(af.weight_n / (4 * af.thrust_coeff_n_per_rad2_s2))
    np.testing.assert_allclose(h.eta_rad_s, eta_hover, rtol=HOVER_ETA_RTOL)


def test_hover_trim_inputs():
    np.testing.assert_allclose(hover_trim(PLANT, "direct").u, 0.0, atol=1e-9)
    u = hover_trim(PLANT, "attitude").u
    af = PLANT.airframe
    np.testing.assert_allclose(u[:3], 0.0, atol=1e-12)
    assert math.isclose(u[3], af.weight_n / af.max_thrust_n, rel_tol=1e-12)


@pytest.mark.parametrize("interface", INTERFACES)
def test_straight_flight_trim_pitches_nose_down_about_one_degree(interface):
    t = trim(PLANT, interface, speed_m_s=TRIM_SPEED_M_S)
    assert np.max(np.abs(body_accelerations(interface, t.x, t.u))) < TRIM_TOLERANCE
    pitch_deg = math.degrees(t.x[S.THETA])
    assert PITCH_NEAR_DEG[0] < pitch_deg < PITCH_NEAR_DEG[1]
    assert abs(math.degrees(t.x[S.PHI])) < 1e-9
    # Small-angle balance: thrust tilts forward to carry rotor H-force and body drag.
    af, eta = PLANT.airframe, t.eta_rad_s
    drag_n = (
        af.rotor_drag_coeff_kg_per_rad * np.sum(eta) * TRIM_SPEED_M_S
        + af.body_drag_coeff_n_s2_per_m2[0] * TRIM_SPEED_M_S**2
    )
    expected_deg = -math.degrees(math.atan(drag_n / af.weight_n))
    assert math.isclose(pitch_deg, expected_deg, rel_tol=PITCH_SMALL_ANGLE_RTOL)
    vel_ned = motions.TimeSeries("straight", interface, np.zeros(1), t.x[None], t.u)
    np.testing.assert_allclose(vel_ned.velocity_ned_m_s()[0], [TRIM_SPEED_M_S, 0, 0], atol=1e-12)


def test_impossible_speed_is_a_clear_trim_error():
    with pytest.raises(TrimError, match=r"no trim at 50 m/s.*speed too high"):
        trim(PLANT, speed_m_s=IMPOSSIBLE_SPEED_M_S)


def test_speed_beyond_the_rotor_limits_is_a_trim_error():
    with pytest.raises(TrimError, match=r"no trim at 20 m/s: rotor speeds .* hit their limits"):
        trim(PLANT, speed_m_s=ROTOR_LIMIT_SPEED_M_S)


@pytest.mark.parametrize("speed", [-1.0, math.nan, math.inf])
def test_invalid_speed_is_a_trim_error(speed):
    with pytest.raises(TrimError, match="finite and >= 0"):
        trim(PLANT, speed_m_s=speed)


# ---------------------------------------------------------------- motions


@pytest.mark.parametrize("interface", INTERFACES)
def test_hover_from_trim_holds_position_and_attitude(interface):
    h = hover_trim(PLANT, interface)
    run = motions.simulate(PLANT, interface, h.x, h.u, HOVER_S)
    assert run.t_s[-1] == pytest.approx(HOVER_S)
    assert np.max(np.abs(run.x[:, S.POS] - h.x[S.POS])) < HOVER_POSITION_ATOL_M
    assert np.max(np.abs(np.degrees(run.x[:, S.EULER] - h.x[S.EULER]))) < HOVER_ATTITUDE_ATOL_DEG


def test_hover_motion_is_the_hover_trim():
    run = motions.hover(PLANT, HOVER_S)
    s = motions.summarize(run)
    assert s["horizontal_drift_m"] < HOVER_POSITION_ATOL_M
    assert abs(s["altitude_change_m"]) < HOVER_POSITION_ATOL_M
    assert s["max_tilt_deg"] < HOVER_ATTITUDE_ATOL_DEG


def window_rates(t_s: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """Mean rate over the second-to-last and the last ``STEADY_WINDOW_S``."""
    end = t_s[-1]

    def at(time_s: float) -> float:
        return float(np.interp(time_s, t_s, values))

    earlier = (at(end - STEADY_WINDOW_S) - at(end - 2 * STEADY_WINDOW_S)) / STEADY_WINDOW_S
    later = (at(end) - at(end - STEADY_WINDOW_S)) / STEADY_WINDOW_S
    return earlier, later


def steady_vertical_speed(eta_rad_s: float) -> float:
    """Steady w (m/s, down +) with all four rotors at eta: thrust with axial inflow
    plus body drag balances weight, m g - 4 (k_T eta² + k_z eta w) - c_z w |w| = 0.
    """
    af = PLANT.airframe
    kt, kz = af.thrust_coeff_n_per_rad2_s2, af.rotor_inflow_coeff_kg_per_rad
    c = af.body_drag_coeff_n_s2_per_m2[2]
    excess_n = af.weight_n - 4 * kt * eta_rad_s**2  # > 0 sinks
    # a w² + b w - excess = 0 with a = c_z sign(w), sign(w) = sign(excess): the root of that sign
    a, b = math.copysign(c, excess_n), 4 * kz * eta_rad_s
    return (-b + math.sqrt(b * b + 4 * a * excess_n)) / (2 * a)


@pytest.mark.parametrize(("motion", "direction"), [("ascend", -1.0), ("descend", 1.0)])
def test_ascend_and_descend_move_vertically_at_a_steady_rate(motion, direction):
    run = getattr(motions, motion)(PLANT, MOTION_S)
    z = run.state(S.Z)
    assert np.all(direction * np.diff(z) > 0)  # NED: ascending is Z decreasing
    earlier, later = window_rates(run.t_s, z)
    assert direction * later > 0
    assert math.isclose(earlier, later, rel_tol=STEADY_RATE_RTOL)
    collective_rad_s = -direction * motions.CLIMB_COMMAND_RPM * RPM_TO_RAD_S
    eta = PLANT.direct.eta_base_rad_s[0] + collective_rad_s
    assert math.isclose(later, steady_vertical_speed(eta), rel_tol=CLOSED_FORM_RATE_RTOL)
    s = motions.summarize(run)
    assert math.isclose(s["climb_rate_m_s"], -later, rel_tol=CLOSED_FORM_RATE_RTOL)
    assert s["horizontal_drift_m"] < HOVER_POSITION_ATOL_M
    assert s["max_tilt_deg"] < HOVER_ATTITUDE_ATOL_DEG


def test_yaw_turns_clockwise_at_a_steady_rate():
    run = motions.yaw(PLANT, MOTION_S)
    psi = run.state(S.PSI)
    assert np.all(np.diff(psi) > 0)  # positive yaw command: clockwise seen from above
    earlier, later = window_rates(run.t_s, psi)
    assert math.isclose(earlier, later, rel_tol=STEADY_RATE_RTOL)
    # Torque balance about z: rotor reaction torques against rotor H-force drag at yaw rate r.
    p = PLANT.physics
    eta = run.x[-1, S.ETA]
    reaction_nm = -p.k_torque * np.dot(p.rotor_spin, eta**2)
    damping_nm_s = p.k_drag * np.dot(eta, np.sum(p.rotor_pos_m[:, :2] ** 2, axis=1))
    assert math.isclose(later, reaction_nm / damping_nm_s, rel_tol=CLOSED_FORM_RATE_RTOL)
    s = motions.summarize(run)
    assert math.isclose(s["yaw_rate_deg_s"], math.degrees(later), rel_tol=CLOSED_FORM_RATE_RTOL)
    assert s["horizontal_drift_m"] < HOVER_POSITION_ATOL_M
    assert s["max_tilt_deg"] < HOVER_ATTITUDE_ATOL_DEG


def test_straight_flight_keeps_its_speed():
    run = motions.straight_flight(PLANT, STRAIGHT_S, speed_m_s=TRIM_SPEED_M_S)
    after = run.t_s >= STRAIGHT_TRANSIENT_S
    assert run.t_s[-1] - STRAIGHT_TRANSIENT_S >= 20.0
    vel = run.velocity_ned_m_s()[after]
    speed = np.hypot(vel[:, 0], vel[:, 1])
    np.testing.assert_allclose(speed, TRIM_SPEED_M_S, rtol=STRAIGHT_SPEED_RTOL)
    assert np.all(vel[:, 0] > 0)  # north, as trimmed
    s = motions.summarize(run)
    assert s["horizontal_drift_m"] < STRAIGHT_TRACK_ATOL_M
    assert abs(s["altitude_change_m"]) < STRAIGHT_TRACK_ATOL_M


def test_simulate_rejects_bad_durations():
    h = hover_trim(PLANT)
    for duration in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="duration"):
            motions.simulate(PLANT, "direct", h.x, h.u, duration)


# ---------------------------------------------------------------- command


def test_motions_command_writes_pngs_and_json(tmp_path, capsys):
    out = tmp_path / "motions"
    assert main(["motions", "--out", str(out), "--duration", CLI_DURATION_S]) == 0
    for name in motions.MOTION_NAMES:
        assert (out / f"{name}.png").read_bytes()[:8] == PNG_MAGIC
    report = json.loads((out / "motions.json").read_text())
    assert report["airframe"] == PLANT.airframe.name
    assert report["airframe_hash"] == PLANT.airframe.content_hash()
    summaries = report["motions"]
    assert tuple(summaries) == motions.MOTION_NAMES
    assert summaries["ascend"]["climb_rate_m_s"] > 0 > summaries["descend"]["climb_rate_m_s"]
    assert summaries["yaw"]["yaw_rate_deg_s"] > 0
    assert math.isclose(summaries["straight"]["speed_m_s"], TRIM_SPEED_M_S, rel_tol=0.05)
    assert summaries["hover"]["duration_s"] == pytest.approx(float(CLI_DURATION_S))
    printed = capsys.readouterr().out
    assert all(name in printed for name in motions.MOTION_NAMES)


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (["--duration", "abc"], "--duration 'abc'"),
        (["--duration", "-1"], "--duration '-1'"),
        (["--duration", "nan"], "--duration 'nan'"),
        (["--dt", "0"], "--dt '0'"),
        (["--dt", "0.5"], "--dt '0.5'"),
        (["--speed", "-0.1"], "--speed '-0.1'"),
        (["--speed", "50"], "no trim at 50 m/s"),
        (["--airframe", "/nonexistent/airframe.toml"], "/nonexistent/airframe.toml"),
    ],
)
def test_motions_command_bad_flags_are_one_line_errors(tmp_path, capsys, flags, named):
    out = tmp_path / "never"
    assert main(["motions", "--out", str(out), "--duration", "1", *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and named in err and err.startswith("quadpilot motions: error:")
    assert not out.exists()


def test_motions_command_defaults_are_the_models():
    assert motions_command.DEFAULT_DURATION_S == motions.DEFAULT_DURATION_S
    assert motions_command.DEFAULT_SPEED_M_S == motions.DEFAULT_SPEED_M_S
    from quadpilot.model.plant import DEFAULT_PHYSICS_DT_S

    assert motions_command.DEFAULT_DT_S == DEFAULT_PHYSICS_DT_S
