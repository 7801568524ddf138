"""The paper's design pipeline: structure, Riccati solutions, servo type, gain files."""

import json
import math

import numpy as np
import pytest
from control import lqr
from scipy.linalg import solve_continuous_are

from quadpilot.design.kalman import van_loan
from quadpilot.design.linearize import jacobians, linearize
from quadpilot.design.lqservo import ServoWeights, augment, lq_servo, zoh
from quadpilot.design.pipeline import design_gains
from quadpilot.design.reduce import (
    ReductionError,
    controllability_rank,
    delete,
    full_model,
    observability_rank,
    pbh_modes,
    reduce_paper,
    residualize,
)
from quadpilot.gainfile import GainFileError, GainFileMismatch, load_gains, save_gains
from quadpilot.model import state as S
from quadpilot.model.plant import Plant
from quadpilot.model.trim import hover_trim

RICCATI_RTOL = 1e-9
JACOBIAN_AGREEMENT = 1e-5  # two step sizes, relative to the largest entry
FREQ_MATCH_RTOL = 0.02  # reduced vs full frequency response below 2 rad/s
RAMP_ERROR_M = 1e-6  # "zero" steady ramp error on the linear model


@pytest.fixture(scope="module")
def plant(airframe):
    return Plant.from_airframe(airframe)


@pytest.fixture(scope="module", params=["direct", "attitude"])
def models(request, plant):
    tr = hover_trim(plant, request.param)
    sys16 = linearize(plant, tr)
    return request.param, sys16, reduce_paper(sys16)


def test_jacobian_independent_of_step_size(plant):
    tr = hover_trim(plant)
    A1, B1 = jacobians(plant, "direct", tr.x, tr.u, step=1e-6)
    A2, B2 = jacobians(plant, "direct", tr.x, tr.u, step=1e-4)
    assert np.abs(A1 - A2).max() <= JACOBIAN_AGREEMENT * np.abs(A1).max()
    assert np.abs(B1 - B2).max() <= JACOBIAN_AGREEMENT * np.abs(B1).max()


def test_full_model_is_not_observable_reduced_is_both(models):
    _, sys16, red = models
    A, B, C = (np.asarray(m) for m in (sys16.A, sys16.B, sys16.C))
    assert observability_rank(A, C) < 16
    unobservable = [m for m in pbh_modes(A, B, C) if not m.observable]
    assert unobservable and all(abs(m.pole) < 1e-9 for m in unobservable)  # the ψ integrator
    # Unlike the paper's, our rotor speeds lag the input, so they are driven by it:
    # the 16-state model is controllable (by PBH) — see the closing note.
    assert controllability_rank(A, B) == 16
    Ar, Br, Cr = (np.asarray(m) for m in (red.sys.A, red.sys.B, red.sys.C))
    assert red.state_names == ("X", "Y", "Z", "u", "v", "w", "P", "Q", "R", "phi", "theta")
    assert controllability_rank(Ar, Br) == 11
    assert observability_rank(Ar, Cr) == 11


def test_direct_open_loop_has_unstable_poles_and_reduction_keeps_them(plant):
    sys16 = linearize(plant, hover_trim(plant, "direct"))
    red = reduce_paper(sys16)
    full = np.linalg.eigvals(np.asarray(sys16.A))
    kept = np.linalg.eigvals(np.asarray(red.sys.A))
    unstable = full[full.real > 1e-6]
    assert len(unstable) >= 2  # the hover oscillation (rotor drag above the CG)
    for pole in unstable:
        assert np.min(np.abs(kept - pole)) < 1e-6


def test_removing_an_unstable_mode_is_refused(plant):
    sys16 = linearize(plant, hover_trim(plant, "direct"))
    model = residualize(full_model(sys16), (S.ETA1, S.ETA2, S.ETA3, S.ETA4))
    with pytest.raises(ReductionError, match="cannot"):
        delete(model, (S.U, S.THETA, S.Q))  # carries the unstable pair and drives X
    with pytest.raises(ReductionError, match="not all stable"):
        residualize(model, (S.U, S.Q, S.THETA))


def test_reduced_frequency_response_matches_full(models):
    _, sys16, red = models
    for w in (0.05, 0.3, 1.0, 2.0):
        g16, g11 = sys16(1j * w), red.sys(1j * w)
        assert np.abs(g16 - g11).max() <= FREQ_MATCH_RTOL * np.abs(g16).max()


def test_momentum_residualization_keeps_the_yaw_pole(plant):
    """The attitude plant's slow yaw pole (-4.15 1/s) survives the rotor removal."""
    sys16 = linearize(plant, hover_trim(plant, "attitude"))
    full = np.linalg.eigvals(np.asarray(sys16.A))
    red = np.linalg.eigvals(np.asarray(reduce_paper(sys16).sys.A))
    yaw = full[np.argmin(np.abs(full + 4.15))]
    assert np.min(np.abs(red - yaw)) < 0.05 * abs(yaw)


def test_scalar_lqr_matches_closed_form():
    q, r = 3.0, 0.5  # ẋ = u: S = sqrt(q r), K = sqrt(q / r)
    K, Sric, _ = lqr(np.zeros((1, 1)), np.ones((1, 1)), [[q]], [[r]])
    assert Sric[0, 0] == pytest.approx(math.sqrt(q * r), rel=1e-12)
    assert K[0, 0] == pytest.approx(math.sqrt(q / r), rel=1e-12)


@pytest.mark.parametrize("n_int", [0, 1, 2])
def test_servo_riccati_residual(models, n_int):
    itf, _, red = models
    A, B = np.asarray(red.sys.A), np.asarray(red.sys.B)
    w = ServoWeights(input_limits=design_gains.__globals__["INPUT_LIMITS"][itf])
    d = lq_servo(A, B, red.state_indices, (S.X, S.Y, S.Z), n_int, w)
    Ir = np.zeros((3, 11))
    Ir[0, 0] = Ir[1, 1] = Ir[2, 2] = 1
    Ab, Bb = augment(A, B, Ir, n_int)
    Rinv = np.linalg.inv(d.R)
    res = Ab.T @ d.S + d.S @ Ab - d.S @ Bb @ Rinv @ Bb.T @ d.S + d.Q
    assert np.abs(res).max() <= RICCATI_RTOL * np.abs(d.S).max()
    assert np.all(d.poles.real < 0)


def test_kalman_riccati_residuals(airframe):
    g = design_gains(airframe)
    A, C = g.model.A, g.model.C
    GWG = g.kalman.G @ g.kalman.W @ g.kalman.G.T
    P = g.kalman.P_prior
    Phi, Rd, Qd = g.model.Phi, g.kalman.Rd, g.kalman.Qd
    dare = Phi @ P @ Phi.T - Phi @ P @ C.T @ np.linalg.inv(C @ P @ C.T + Rd) @ C @ P @ Phi.T + Qd
    assert np.abs(dare - P).max() <= RICCATI_RTOL * np.abs(P).max()
    Pc = solve_continuous_are(A.T, C.T, GWG, g.kalman.V)
    care = A @ Pc + Pc @ A.T - Pc @ C.T @ np.linalg.solve(g.kalman.V, C @ Pc) + GWG
    assert np.abs(care).max() <= 1e-7 * np.abs(Pc).max()
    assert np.all(np.abs(np.array(g.provenance.poles["observer_discrete"])) < 1)
    assert np.allclose(g.kalman.L_predictor, Phi @ g.kalman.K)


def test_van_loan_scalar_closed_form():
    a, q, dt = -2.0, 3.0, 0.1  # Qd = q (e^{2 a dt} - 1) / (2 a)
    Phi, Qd = van_loan(np.array([[a]]), np.array([[q]]), dt)
    assert Phi[0, 0] == pytest.approx(math.exp(a * dt), rel=1e-12)
    assert Qd[0, 0] == pytest.approx(q * (math.exp(2 * a * dt) - 1) / (2 * a), rel=1e-10)


def _tracking_error(g, t_end=200.0, v=0.1, a=0.0):
    """Final X error of the discrete servo on the linear model, r = v t + a t²/2."""
    Phi, Gam = zoh(g.model.A, g.model.B, g.dt_s)
    x = np.zeros(len(g.state_names))  # X Y Z lead every design model
    ei, eii = np.zeros(3), np.zeros(3)
    for k in range(int(t_end / g.dt_s)):
        t = k * g.dt_s
        r = np.array([v * t + 0.5 * a * t * t, 0, 0])
        xt = x.copy()
        xt[:3] -= r
        u = -g.servo.Kx @ xt
        if g.n_integrators >= 1:
            u -= g.servo.KI @ ei
        if g.n_integrators == 2:
            u -= g.servo.KII @ eii
        eii = eii + g.dt_s * ei
        ei = ei + g.dt_s * (r - x[:3])
        x = Phi @ x + Gam @ u
    t = (k + 1) * g.dt_s
    return abs(x[0] - (v * t + 0.5 * a * t * t))


def test_integrators_set_the_reference_order_tracked(airframe):
    """Shifting x by r adds one order to each design (see control/servo.py):
    0 integrators lag a ramp, 1 tracks a ramp but lags a parabola, 2 track both."""
    g = {n: design_gains(airframe, n_integrators=n) for n in (0, 1, 2)}
    assert _tracking_error(g[0]) > 1000 * RAMP_ERROR_M
    assert _tracking_error(g[1]) < RAMP_ERROR_M
    assert _tracking_error(g[2]) < RAMP_ERROR_M
    assert _tracking_error(g[1], v=0.0, a=0.002) > 100 * RAMP_ERROR_M
    assert _tracking_error(g[2], v=0.0, a=0.002) < RAMP_ERROR_M


def test_regeneration_is_deterministic_and_round_trips(airframe, tmp_path):
    a, b = design_gains(airframe), design_gains(airframe)
    assert a.to_json() == b.to_json()
    save_gains(a, tmp_path / "g.json")
    c = load_gains(tmp_path / "g.json", airframe_hash=airframe.content_hash())
    read = c.matrices()
    for k, v in a.matrices().items():
        np.testing.assert_array_equal(read[k], v)


@pytest.mark.parametrize(
    "corrupt, message",
    [
        (lambda d: d.update(format_version=99), "format_version"),
        (lambda d: d["matrices"].update(Kx=[[1.0]]), "Kx has shape"),
        (lambda d: d["matrices"]["Phi"][0].__setitem__(0, float("nan")), "non-finite"),
        (lambda d: d["matrices"].pop("kf_K"), "kf_K is missing"),
        (lambda d: d.update(interface="thrust"), "interface"),
        (lambda d: d.pop("states"), "missing or malformed"),
    ],
)
def test_corrupted_gain_file_is_rejected(airframe, tmp_path, corrupt, message):
    doc = json.loads(design_gains(airframe).to_json())
    corrupt(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(GainFileError, match=message) as info:
        load_gains(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_gain_file_for_another_airframe_is_refused_unless_forced(airframe, tmp_path):
    path = tmp_path / "g.json"
    save_gains(design_gains(airframe), path)
    other = airframe.scaled(mass=1.1).content_hash()
    with pytest.raises(GainFileMismatch, match="design for it with `quadpilot gains"):
        load_gains(path, airframe_hash=other)
    forced = load_gains(path, airframe_hash=other, force=True)
    assert forced.provenance.airframe_name == airframe.name


def test_not_json_is_rejected(tmp_path):
    path = tmp_path / "g.json"
    path.write_text("{not json")
    with pytest.raises(GainFileError, match="not valid JSON"):
        load_gains(path)


def test_committed_gain_files_match_the_code():
    from quadpilot.cli import main

    assert main(["gains", "--check"]) == 0


def test_gains_check_names_a_changed_file(tmp_path, capsys):
    from quadpilot.cli import main

    assert main(["gains", "--interface", "direct", "--integrators", "2", "--heading", "no",
                 "--out", str(tmp_path)]) == 0  # fmt: skip
    path = tmp_path / "direct-2int.json"
    doc = json.loads(path.read_text())
    doc["matrices"]["Kx"][0][0] *= 1.01
    path.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["gains", "--check", "--interface", "direct", "--integrators", "2",
                 "--heading", "no", "--out", str(tmp_path)]) == 1  # fmt: skip
    out = capsys.readouterr().out
    assert "DIFFERS" in out and "Kx" in out
