"""The autopilot step alone, no socket: start, every failsafe transition, the
requests that go with them, and the pure supervisor behind them."""

import math

import numpy as np
import pytest

from quadpilot.autopilot import (
    Autopilot,
    FlightState,
    Request,
    SupervisorLimits,
    VehicleReport,
    level_hold,
)
from quadpilot.autopilot.supervisor import Health, supervise
from quadpilot.estimate.kalman import DEFAULT_GATE_PROBABILITY
from quadpilot.measurement import ATTITUDE, POSITION, VELOCITY, Measurement
from quadpilot.reference.plan import Phase, Takeoff

S = FlightState
DT_S = 0.01
HOVER_Z_M = -3.0


@pytest.fixture
def gains(committed_gains):
    return committed_gains("direct-2int")


def _measurements(t_s, x_m=0.0, vision=True, velocity=True):
    out = [Measurement(ATTITUDE, t_s, dict(phi=0.0, theta=0.0, psi=0.0, P=0.0, Q=0.0, R=0.0))]
    if vision:
        out.append(Measurement(POSITION, t_s, dict(X=x_m, Y=0.0, Z=HOVER_Z_M)))
    if velocity:
        out.append(Measurement(VELOCITY, t_s, dict(u=0.0, v=0.0, w=0.0)))
    return out


def _fly(autopilot, ticks, t0_s=0.0, **kw):
    decisions = []
    for k in range(ticks):
        t = t0_s + k * DT_S
        decisions.append(autopilot.step(t, _measurements(t, **kw)))
    return decisions


def _tracking(gains, gate_probability=DEFAULT_GATE_PROBABILITY, **limits):
    ap = Autopilot(gains, "hold", limits=SupervisorLimits(**limits),
                   gate_probability=gate_probability)  # fmt: skip
    _fly(ap, 10)
    assert ap.state == S.TRACKING
    return ap


def _next_t_s(ap):
    """The step time of the tick after the autopilot's latest."""
    return ap.t0_s + ap.t_s + DT_S


def test_waits_for_vision_then_starts_tracking_at_the_first_measurements(gains):
    ap = Autopilot(gains, "hold")
    d = ap.step(5.0, _measurements(5.0, vision=False))
    assert d.state == S.STARTING and ap.t0_s is None
    np.testing.assert_array_equal(d.u, gains.trim_u)  # level at hover until vision comes
    d = ap.step(5.01, _measurements(5.01, x_m=0.3))
    assert d.state == S.TRACKING and d.t_s == 0.0 and d.u is not None
    assert d.transition.old == S.STARTING and d.request is None
    np.testing.assert_allclose(ap.start_ned_m, [0.3, 0.0, HOVER_Z_M])
    np.testing.assert_allclose(d.reference[:3], ap.start_ned_m)  # "hold" anchored at the start
    assert ap.step(5.02, _measurements(5.02, x_m=0.3)).t_s == pytest.approx(0.01)


def test_vision_silent_holds_level_then_lands_then_done_when_disarmed(gains):
    ap = _tracking(gains, vision_timeout_s=0.2, hold_s=0.5)
    t0 = _next_t_s(ap)
    decisions = _fly(ap, 100, t0_s=t0, vision=False)
    states = [d.state for d in decisions]
    hold_at = states.index(S.VISION_HOLD)
    land_at = states.index(S.LANDING)
    hold, land = decisions[hold_at], decisions[land_at]
    assert "no vision" in hold.transition.reason and hold.request is None
    assert hold.t_s - (t0 - DT_S) == pytest.approx(0.2 + DT_S, abs=1.01 * DT_S)
    assert land.t_s - hold.t_s == pytest.approx(0.5, abs=1.01 * DT_S)
    assert land.request == Request.LAND and "without vision" in land.transition.reason
    assert all(d.request is None for d in decisions[land_at + 1 :])  # asked once
    # the level hold answers every tick with a finite input
    assert all(d.u is not None and np.all(np.isfinite(d.u)) for d in decisions[hold_at:land_at])
    done = ap.step(2.0, [], VehicleReport(armed=False))
    assert done.state == S.DONE and done.transition.reason == "landed: vehicle disarmed"


def test_the_vision_hold_keeps_the_hover_thrust_the_integrators_learned(committed_gains):
    gains = committed_gains("attitude-2int")
    thrust = gains.input_row["thrust"]
    ap = Autopilot(gains, "hold")
    # vision shows the vehicle 2 mm below the hold for 0.2 s, as a vehicle heavier than
    # the model sags, then back on it: the Z integrators keep what they learned
    for k in range(100):
        ap.step(k * DT_S, _sunk(k * DT_S, 0.002 if 0 < k <= 20 else 0.0))
    learned = ap.servo.lift_integral_du()[thrust]  # at the last vision fused
    assert learned > 0.0 and ap.state == S.TRACKING
    t0 = 100 * DT_S
    after = [ap.step(t0 + k * DT_S, _sunk(t0 + k * DT_S, 0.0, vision=False)) for k in range(80)]
    holds = [d for d in after if d.state == S.VISION_HOLD]
    assert len(holds) > 10
    for hold in holds:
        assert hold.u[thrust] == pytest.approx(gains.trim_u[thrust] + learned)  # not trim alone
        np.testing.assert_allclose(
            np.delete(hold.u, thrust), np.delete(gains.trim_u, thrust), atol=1e-9
        )  # level: no tilt, no turn


def _sunk(t_s, depth_m, vision=True):
    out = _measurements(t_s, vision=vision)
    return [Measurement(POSITION, t_s, dict(X=0.0, Y=0.0, Z=HOVER_Z_M + depth_m))
            if m.kind == POSITION else m for m in out]  # fmt: skip


@pytest.mark.parametrize("design", ["attitude-2int", "direct-2int"])
def test_the_vision_hold_brakes_the_vertical_velocity_the_vehicle_reports(committed_gains, design):
    gains = committed_gains(design)
    lift = level_hold.LevelHold(gains).lift_row
    ap = _tracking(gains, vision_timeout_s=0.2, hold_s=5.0)
    t = _next_t_s(ap)
    for k in range(30):  # vision silent: the hold
        ap.step(t + k * DT_S, _measurements(t + k * DT_S, vision=False, velocity=False))
    assert ap.state == S.VISION_HOLD
    t += 30 * DT_S

    def hold_u(k, **report):
        return ap.step(t + k * DT_S, _measurements(t + k * DT_S, vision=False, velocity=False),
                       VehicleReport(**report)).u  # fmt: skip

    unheard = hold_u(0)
    sinking = hold_u(1, down_velocity_m_s=0.1)
    climbing = hold_u(2, down_velocity_m_s=-0.1)
    stale = hold_u(3, down_velocity_m_s=0.1,
                   down_velocity_age_s=level_hold.VEHICLE_VELOCITY_MAX_AGE_S + 0.01)  # fmt: skip
    # 0.1 m/s down more lift: the acceleration that stops it within the time constant
    per_m_s = 1.0 / (level_hold.VELOCITY_TIME_CONSTANT_S * level_hold.lift_accel_m_s2(gains))
    assert sinking[lift] - unheard[lift] == pytest.approx(0.1 * per_m_s, rel=1e-6)
    assert climbing[lift] - unheard[lift] == pytest.approx(-0.1 * per_m_s, rel=1e-6)
    np.testing.assert_allclose(stale, unheard, atol=1e-9)  # too old: the learned thrust alone
    np.testing.assert_allclose(np.delete(sinking, lift), np.delete(unheard, lift), atol=1e-9)


def test_the_lift_per_input_is_the_hover_physics(committed_gains):
    g = 9.81
    attitude = committed_gains("attitude-2int")
    thrust_trim = attitude.trim_u[attitude.input_row["thrust"]]
    # thrust proportional to the normalized setpoint: hover thrust gives g
    assert level_hold.lift_accel_m_s2(attitude) == pytest.approx(g / thrust_trim, rel=1e-3)
    direct = committed_gains("direct-2int")
    eta = float(np.mean(direct.trim_x[3:7]))
    # thrust ∝ η²: one rad/s more on every rotor gives 2 g / η
    assert level_hold.lift_accel_m_s2(direct) == pytest.approx(2 * g / eta, rel=1e-3)


def test_estimate_outside_the_box_lands(gains):
    box_m = 0.2
    # vision jumped 0.5 m away, and no innovation gate refuses it (the box is the
    # failsafe behind the gate: an estimate that drifts off for any reason)
    ap = _tracking(gains, gate_probability=None, box_half_m=box_m)
    decisions = _fly(ap, 200, t0_s=_next_t_s(ap), x_m=0.5)
    at = next(i for i, d in enumerate(decisions) if d.state == S.LANDING)
    land = decisions[at]
    assert at > 0
    assert land.request == Request.LAND and f"±{box_m:g} m box" in land.transition.reason
    assert abs(land.estimate[0] - ap.start_ned_m[0]) > box_m  # it had left the box ...
    assert abs(decisions[at - 1].estimate[0] - ap.start_ned_m[0]) <= box_m  # ... only just
    np.testing.assert_array_equal(land.u, gains.trim_u)  # keep-alive while the vehicle lands


def test_a_nan_estimate_lands_and_no_nan_goes_out(gains):
    ap = _tracking(gains)
    ap.estimator.kf.x[0] = math.nan  # a numerical failure inside the filter
    t = _next_t_s(ap)
    d = ap.step(t, _measurements(t))
    assert d.state == S.LANDING and d.request == Request.LAND
    assert "nan m from the start" in d.transition.reason
    assert np.all(np.isfinite(d.u))


def test_stale_attitude_stops_setpoints_then_done_when_the_vehicle_disarms(gains):
    ap = _tracking(gains, attitude_timeout_s=0.5)
    t = ap.t0_s + ap.t_s  # no new tick: the last ATTITUDE's time, the stream's wall age
    fresh = ap.step(t, [], VehicleReport(attitude_age_s=0.4))
    assert fresh.state == S.TRACKING
    lost = ap.step(t, [], VehicleReport(attitude_age_s=0.6))
    assert lost.state == S.ATTITUDE_LOST and lost.request == Request.STOP and lost.u is None
    assert "no ATTITUDE for 0.60 s" in lost.transition.reason
    again = ap.step(t, [], VehicleReport(attitude_age_s=2.0))
    assert again.transition is None and again.u is None
    done = ap.step(t, [], VehicleReport(armed=False, attitude_age_s=3.0))
    assert done.state == S.DONE and "its own failsafe" in done.transition.reason


def test_disarmed_by_someone_else_while_tracking_ends_the_flight(gains):
    ap = _tracking(gains)
    t = _next_t_s(ap)
    d = ap.step(t, _measurements(t), VehicleReport(armed=False))
    assert d.state == S.DONE and d.u is None and "disarmed while tracking" in d.transition.reason
    assert ap.end("flight finished") is None  # nothing left to land


def test_a_lost_link_back_within_the_bound_resumes_from_a_restarted_estimate(gains):
    ap = _tracking(gains)
    t = ap.t0_s + ap.t_s
    assert ap.step(t, [], VehicleReport(attitude_age_s=0.6)).state == S.ATTITUDE_LOST
    back = ap.step(t + 1.0, _measurements(t + 1.0, x_m=0.4))  # it drifted 0.4 m meanwhile
    assert back.state == S.TRACKING and "ATTITUDE back after 1.00 s" in back.transition.reason
    assert back.estimate[0] == pytest.approx(0.4, abs=0.01)  # from the measurement, not a jump
    assert back.u is not None and np.all(np.isfinite(back.u))
    t = ap.t0_s + ap.t_s
    ap.step(t, [], VehicleReport(attitude_age_s=0.6))
    late = ap.step(t + 3.0, _measurements(t + 3.0))
    assert late.state == S.LANDING and late.request == Request.LAND


def test_a_resume_with_a_fusion_delay_keeps_fusing_late_vision(gains):
    ap = Autopilot(gains, "hold", fusion_delay_s=0.05)
    _fly(ap, 10)
    t = ap.t0_s + ap.t_s
    assert ap.step(t, [], VehicleReport(attitude_age_s=0.6)).state == S.ATTITUDE_LOST
    resumed = _fly(ap, 20, t0_s=t + 0.5, x_m=0.1)  # the reset tick predicts like any other
    assert [d.state for d in resumed] == [S.TRACKING] * 20
    assert resumed[-1].estimate[0] == pytest.approx(0.1, abs=0.02)


def test_a_lost_link_resumes_only_on_a_heartbeat_sent_since_the_loss(gains):
    """The mode of a heartbeat older than the loss says nothing about the vehicle's
    failsafe: wait (sending nothing) for a newer one, then track again or stop."""
    for mode_now, state_after in ((True, S.TRACKING), (False, S.DONE)):
        ap = _tracking(gains)
        t = ap.t0_s + ap.t_s
        ap.step(t, [], VehicleReport(attitude_age_s=0.6, heartbeat_age_s=0.7))
        stale = ap.step(t + 1.0, _measurements(t + 1.0), VehicleReport(heartbeat_age_s=1.2))
        assert stale.state == S.ATTITUDE_LOST and stale.transition is None and stale.u is None
        fresh = VehicleReport(heartbeat_age_s=0.1, in_setpoint_mode=mode_now)
        back = ap.step(t + 1.01, _measurements(t + 1.01), fresh)
        assert back.state == state_after
    assert "failsafe left the setpoint mode" in back.transition.reason


def test_a_vehicle_past_the_tilt_limit_lands(gains):
    ap = _tracking(gains)
    t = _next_t_s(ap)
    tipped = [Measurement(ATTITUDE, t, dict(phi=math.radians(70), theta=0.0, psi=0.0, P=0.0,
                                            Q=0.0, R=0.0)), *_measurements(t)[1:]]  # fmt: skip
    d = ap.step(t, tipped)
    assert d.state == S.LANDING and "loss of control: tilt 70°" in d.transition.reason


def test_an_estimate_off_track_for_too_long_lands(gains):
    # vision says the vehicle sits 1.5 m from the reference and stays there whatever the
    # servo commands (no gate refuses it): inside the box, level, never 2 s saturated
    ap = _tracking(gains, gate_probability=None, max_track_error_m=1.0, max_off_track_s=0.5)
    decisions = _fly(ap, 300, t0_s=_next_t_s(ap), x_m=1.5)
    at = next(i for i, d in enumerate(decisions) if d.state == S.LANDING)
    land = decisions[at]
    off = next(i for i, d in enumerate(decisions)
               if np.linalg.norm(d.estimate[:3] - d.shaped[:3]) > 1.0)  # fmt: skip
    assert land.request == Request.LAND
    assert "loss of control: off track by more than 1 m" in land.transition.reason
    assert (at - off) * DT_S == pytest.approx(0.5, abs=2.01 * DT_S)


def test_end_lands_a_flying_or_starting_vehicle(gains):
    ap = _tracking(gains)
    tr = ap.end("flight finished")
    assert (tr.old, tr.new) == (S.TRACKING, S.LANDING)
    starting = Autopilot(gains, "hold")
    assert starting.end("interrupted").new == S.LANDING


def _health(**kw):
    base = dict(t_s=1.0, in_state_s=1.0, vision_age_s=0.0, offset_m=0.0, attitude_age_s=0.0,
                armed=True)  # fmt: skip
    return Health(**{**base, **kw})


@pytest.mark.parametrize(
    "state, health, expected",
    [
        (S.TRACKING, _health(), None),
        (S.TRACKING, _health(vision_age_s=0.51), S.VISION_HOLD),
        (S.TRACKING, _health(offset_m=20.01), S.LANDING),
        (S.TRACKING, _health(offset_m=math.nan), S.LANDING),
        (S.TRACKING, _health(attitude_age_s=0.51, offset_m=math.nan), S.ATTITUDE_LOST),
        (S.TRACKING, _health(armed=False), S.DONE),
        (S.VISION_HOLD, _health(in_state_s=0.99, vision_age_s=5.0), None),
        (S.VISION_HOLD, _health(in_state_s=1.0, vision_age_s=5.0), S.LANDING),
        (S.VISION_HOLD, _health(armed=False), S.DONE),
        (S.LANDING, _health(attitude_age_s=9.0), None),
        (S.LANDING, _health(armed=False), S.DONE),
        (S.ATTITUDE_LOST, _health(attitude_age_s=0.6), None),
        (S.ATTITUDE_LOST, _health(attitude_age_s=0.0, in_state_s=1.9), S.TRACKING),
        (S.ATTITUDE_LOST, _health(attitude_age_s=0.0, in_state_s=2.1), S.LANDING),
        (S.ATTITUDE_LOST, _health(in_setpoint_mode=False), S.DONE),
        (S.ATTITUDE_LOST, _health(attitude_age_s=9.0, heartbeat_age_s=5.1), S.DONE),
        (S.ATTITUDE_LOST, _health(armed=False), S.DONE),
        (S.TRACKING, _health(tilt_rad=math.radians(61)), S.LANDING),
        (S.TRACKING, _health(tilt_rad=math.nan), S.LANDING),
        (S.VISION_HOLD, _health(rate_rad_s=math.radians(601), in_state_s=0.0), S.LANDING),
        (S.TRACKING, _health(rate_rad_s=math.radians(599)), None),
        (S.TRACKING, _health(saturated_s=2.01), S.LANDING),
        (S.TRACKING, _health(saturated_s=1.99, tilt_rad=math.radians(59)), None),
        (S.TRACKING, _health(off_track_s=1.01), S.LANDING),
        (S.TRACKING, _health(off_track_s=0.99), None),
        (S.TRACKING, _health(in_setpoint_mode=False), S.DONE),
        (S.LANDING, _health(in_setpoint_mode=False), None),
        (S.LANDING, _health(heartbeat_age_s=5.1), S.DONE),
        (S.TRACKING, _health(heartbeat_age_s=5.1), S.DONE),
        (S.STARTING, _health(armed=False, attitude_age_s=9.0), None),
        (S.DONE, _health(armed=False), None),
    ],
)
def test_supervisor_transitions(state, health, expected):
    verdict = supervise(state, health, SupervisorLimits())
    assert (verdict[0] if verdict else None) == expected
    if verdict:
        assert verdict[1] and "\n" not in verdict[1]


# -- the reference: shaped, taken off, landed -------------------------------------------


def _follow(autopilot, ticks, start_ned_m, t0_s=0.0, land_at=None):
    """Step a vehicle that is exactly where the shaped reference was a tick ago."""
    position = np.array(start_ned_m, float)
    decisions = []
    for k in range(ticks):
        t = t0_s + k * DT_S
        if land_at is not None and k == land_at:
            assert autopilot.land("flight finished") is None  # our own descent
        out = [Measurement(ATTITUDE, t, dict(phi=0.0, theta=0.0, psi=0.0, P=0.0, Q=0.0, R=0.0)),
               Measurement(POSITION, t, dict(zip("XYZ", position.tolist()))),
               Measurement(VELOCITY, t, dict(u=0.0, v=0.0, w=0.0))]  # fmt: skip
        d = autopilot.step(t, out)
        decisions.append(d)
        if d.state != S.TRACKING:
            break
        position = d.shaped[:3].copy()
    return decisions


def test_a_step_target_is_shaped_before_the_servo_follows_it(gains):
    ap = Autopilot(gains, "hold:x=5")
    decisions = _follow(ap, 300, (0.0, 0.0, HOVER_Z_M))
    assert all(d.reference[0] == 5.0 for d in decisions)  # the target jumps at once ...
    shaped_x = np.array([d.shaped[0] for d in decisions])
    assert shaped_x[0] == 0.0 and np.all(np.diff(shaped_x) >= 0.0)  # ... the reference moves
    assert np.diff(shaped_x).max() / DT_S <= ap.reference_limits.horizontal_speed_m_s + 1e-9


def test_from_the_ground_it_climbs_flies_and_lands_at_the_bounded_rates(gains):
    takeoff = Takeoff(altitude_m=1.5)
    ap = Autopilot(gains, "hold", takeoff=takeoff)
    decisions = _follow(ap, 3000, (0.0, 0.0, 0.0), t0_s=2.0, land_at=1200)
    phases = [d.phase for d in decisions]
    assert phases[0] == Phase.TAKEOFF and Phase.TRAJECTORY in phases
    on = phases.index(Phase.TRAJECTORY)
    np.testing.assert_allclose(decisions[on].reference, [0.0, 0.0, -1.5])  # anchored up there
    z = np.array([d.shaped[2] for d in decisions])
    assert -np.diff(z).min() / DT_S <= takeoff.climb_rate_m_s + 1e-9
    assert np.diff(z).max() / DT_S <= takeoff.descent_rate_m_s + 1e-9
    touchdown = decisions[-1]
    assert touchdown.state == S.LANDING and touchdown.request == Request.LAND
    assert "touched down" in touchdown.transition.reason and ap.touched_down
    assert phases[-2] == Phase.LANDING


def test_land_from_a_start_in_the_air_is_the_vehicles_land_mode(gains):
    ap = _tracking(gains)
    tr = ap.land("flight finished")
    assert (tr.old, tr.new) == (S.TRACKING, S.LANDING) and not ap.touched_down


def test_measurements_are_fused_at_their_capture_time_within_the_fusion_delay(gains):
    late_ticks = 5
    ap = Autopilot(gains, "hold", fusion_delay_s=late_ticks * DT_S)
    for k in range(40):
        t = 3.0 + k * DT_S
        out = _measurements(t)[:1]  # ATTITUDE now, vision and velocity captured 5 ticks ago
        if k >= late_ticks:
            out += _measurements(t - late_ticks * DT_S)[1:]
        ap.step(t, out)
    assert ap.state == S.TRACKING and ap.estimator.late == 0
    ap.step(3.4, _measurements(3.4)[:1] + _measurements(3.0)[1:])  # later than the delay
    assert ap.estimator.late == 1  # position and velocity in one update, at the horizon
