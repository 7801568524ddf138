"""Stability margins at the plant input: closed forms, python-control as the oracle,
the μ bound, and the committed designs' margins against what was measured."""

import math

import control
import numpy as np
import pytest

from quadpilot.commands.gains import _check
from quadpilot.design.floors import margin_failures
from quadpilot.design.margins import (
    FrequencyResponse,
    _closed_loop,
    _stable,
    channel_loop,
    channel_margins,
    channel_responses,
    delayed_zoh,
    design_margins,
    frequencies,
    mu_upper_bound,
    multivariable_disk_margin,
    uniform_delay_margin,
)
from quadpilot.design.pipeline import design_gains
from quadpilot.gainfile import save_gains
from quadpilot.model.airframe import load_airframe

DT_S = 0.01
MARGIN_RTOL = 1e-6  # refined crossings against closed forms
ORACLE_RTOL = 1e-3  # against python-control (its own grid or polynomial roots)
DELAY_CONTINUOUS_RTOL = 0.05  # sampled loop vs the continuous limit π/(2K) − T/2
MU_RTOL = 1e-6


@pytest.fixture(scope="module")
def airframe():
    return load_airframe()


def siso(sys):
    resp = FrequencyResponse(sys)
    w = frequencies(sys.dt)
    return channel_margins("u", lambda x: resp(x)[:, 0, 0], w, resp(w)[:, 0, 0])


def test_delayed_integrator_loop_matches_its_closed_forms():
    """L(z) = K T z⁻¹ / (z − 1): |L| = K T / (2 sin(ωT/2)), ∠L = −π/2 − 3ωT/2, so the
    gain crossover is at sin(ωT/2) = K T / 2, PM = π/2 − 3 ω_c T / 2, and the phase
    crosses −π at ω = π / (3T) where |L| = K T: GM = 1 / (K T)."""
    K = 5.0
    L = control.ss(np.array([[1.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]),
                   np.array([[K * DT_S, 0.0]]), np.zeros((1, 1)), DT_S)  # fmt: skip
    m = siso(L)
    wc = 2 / DT_S * math.asin(K * DT_S / 2)
    pm = math.pi / 2 - 1.5 * wc * DT_S
    assert m.crossover_rad_s == pytest.approx(wc, rel=MARGIN_RTOL)
    assert m.phase_margin_deg == pytest.approx(math.degrees(pm), rel=MARGIN_RTOL)
    assert m.delay_margin_s == pytest.approx(pm / wc, rel=MARGIN_RTOL)
    assert m.gain_margin == pytest.approx(1 / (K * DT_S), rel=MARGIN_RTOL)
    assert m.gain_reduction == 0.0  # no crossing below: any smaller gain is stable


def test_scalar_loop_agrees_with_python_control():
    """A sampled K / (s (s + 1)) loop: gain and phase margins as control.stability_margins,
    the balanced disk margin as control.disk_margins."""
    L = control.c2d(control.ss(control.tf([4.0], [1.0, 1.0, 0.0])), DT_S)
    m = siso(L)
    gm, pm, _, _, wgc, _ = control.stability_margins(L)
    assert m.gain_margin == pytest.approx(gm, rel=ORACLE_RTOL)
    assert m.phase_margin_deg == pytest.approx(pm, rel=ORACLE_RTOL)
    assert m.crossover_rad_s == pytest.approx(wgc, rel=ORACLE_RTOL)
    alpha, dgm, dpm = control.disk_margins(L, frequencies(DT_S), skew=0.0)
    assert m.disk_margin == pytest.approx(alpha, rel=ORACLE_RTOL)
    assert 20 * math.log10(m.disk_gain_range[1]) == pytest.approx(dgm, rel=ORACLE_RTOL)
    assert m.disk_phase_margin_deg == pytest.approx(dpm, rel=ORACLE_RTOL)


def test_uniform_delay_margin_of_an_integrator_loop():
    """u = −K y on ẏ = u: continuous delay margin π/(2K); the hold adds T/2 of lag.  The
    search brackets the first unstable delay."""
    K = 20.0
    A, B, C = np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1))
    ctrl = control.ss([], [], [], [[-K]], DT_S)
    dm = uniform_delay_margin(A, B, C, ctrl, 0.0)
    assert dm == pytest.approx(math.pi / (2 * K) - DT_S / 2, rel=DELAY_CONTINUOUS_RTOL)
    assert _stable(_closed_loop(delayed_zoh(A, B, C, DT_S, 0.98 * dm), ctrl))
    assert not _stable(_closed_loop(delayed_zoh(A, B, C, DT_S, 1.02 * dm), ctrl))


def test_mu_bound_closed_forms():
    rng = np.random.default_rng(0)
    d = rng.normal(size=4) + 1j * rng.normal(size=4)
    assert mu_upper_bound(np.diag(d)) == pytest.approx(np.abs(d).max(), rel=MU_RTOL)
    a, b = rng.normal(size=4) + 1j * rng.normal(size=4), rng.normal(size=4)
    # rank one: μ(a bᵀ) = Σ |a_i b_i| for complex diagonal uncertainty, and D attains it
    assert mu_upper_bound(np.outer(a, b)) == pytest.approx(np.sum(np.abs(a * b)), rel=1e-4)
    M = rng.normal(size=(4, 4)) + 1j * rng.normal(size=(4, 4))
    mu = mu_upper_bound(M)
    assert np.abs(np.linalg.eigvals(M)).max() <= mu + 1e-9 <= np.linalg.norm(M, 2) + 1e-9


def test_decoupled_channels_have_the_worst_channels_disk_margin():
    loops = [control.c2d(control.ss(control.tf([k], [1.0, 1.0, 0.0])), DT_S) for k in (1, 4)]
    L = control.append(*loops)
    w = frequencies(DT_S)
    alpha = multivariable_disk_margin(FrequencyResponse(L)(w))
    assert alpha == pytest.approx(min(siso(x).disk_margin for x in loops), rel=1e-4)


def test_channel_response_is_the_loop_with_the_others_closed(airframe):
    """The batched L_i(ω) equals python-control's feedback of the other channels."""
    from quadpilot.design.margins import controller, loop_at_input, plant

    g = design_gains(airframe, interface="attitude", margins=False)
    L = loop_at_input(controller(g), plant(g, airframe))
    w = np.logspace(-1, 2, 7)
    for i in range(4):
        want = FrequencyResponse(channel_loop(L, i))(w)[:, 0, 0]
        np.testing.assert_allclose(channel_responses(FrequencyResponse(L)(w), i), want,
                                   rtol=1e-8)  # fmt: skip


def test_the_former_attitude_design_has_the_margins_measured_in_issue_15(airframe):
    """Issue 15 measured attitude-2int before it was made robust: roll/pitch phase
    margin 12°, gain margin 1.41×, yaw 11.6° at 128 rad/s, both-way gains [0.82, 1.2],
    stable up to ≈ 5 ms of input delay; unstable with ArduPilot-like loops."""
    from quadpilot.model.fc_loop import ardupilot

    m = design_margins(design_gains(airframe, interface="attitude", tuning="bryson",
                                    margins=False), airframe)  # fmt: skip
    ch = {c.name: c for c in m.channels}
    assert ch["roll"].phase_margin_deg == pytest.approx(12.0, abs=0.5)
    assert ch["roll"].gain_margin == pytest.approx(1.41, abs=0.01)
    assert ch["yaw_rate"].phase_margin_deg == pytest.approx(11.6, abs=0.1)
    assert ch["yaw_rate"].crossover_rad_s == pytest.approx(128.0, rel=0.01)
    low, high = m.disk_gain_range
    assert low == pytest.approx(0.82, abs=0.01) and high == pytest.approx(1.21, abs=0.01)
    assert 0.005 <= m.uniform_delay_margin_s < 0.010
    bryson = design_gains(airframe, interface="attitude", tuning="bryson", margins=False)
    assert not design_margins(bryson, airframe, ardupilot()).closed_loop_stable


def test_default_direct_design_keeps_the_readmes_margins(airframe):
    """README: the rotors design's margins at the plant input are ≥ 7.8× gain, 41° phase."""
    m = design_gains(airframe).provenance.margins
    assert m["closed_loop_stable"]
    assert min(c["gain_margin"] for c in m["channels"] if c["gain_margin"]) >= 7.8
    assert min(c["phase_margin_deg"] for c in m["channels"] if c["phase_margin_deg"]) >= 40.5


def test_check_fails_a_design_below_the_floors(airframe, tmp_path, capsys):
    fragile = design_gains(airframe, interface="attitude", tuning="bryson")
    failures = margin_failures(fragile.provenance.margins)
    assert any("phase margin" in f for f in failures)
    assert any("gain margin" in f for f in failures)
    assert any("delay margin" in f for f in failures)
    path = tmp_path / "attitude-2int.json"  # as if it were the default design
    save_gains(fragile, path)
    assert _check(path, fragile, airframe) == 1
    out = capsys.readouterr().out
    assert out.startswith(f"BELOW   {path}") and "unstable with the ardupilot FC loop" in out
    robust = design_gains(airframe, interface="attitude")
    assert margin_failures(robust.provenance.margins) == []
    save_gains(robust, path)
    assert _check(path, robust, airframe) == 0
