"""The paper's Fig. 3-4 on the nonlinear model, and beyond it.

Every flight: default descending spiral, hover start, integrators at zero,
filter started with the paper's initial error, 1 ms physics, 100 Hz loop.
"""

import json
import math

import numpy as np
import pytest

from quadpilot.autopilot.supervisor import UNWATCHED_TRACK
from quadpilot.closedloop import NoiseSettings, simulate_closed_loop
from quadpilot.design.pipeline import design_gains
from quadpilot.model import state as S
from quadpilot.reference.spec import parse_trajectory

DURATION_S = 30.0
TRANSIENT_MAX_S = 4.0  # the paper's "≈ 4 s"
STEADY_MAX_ERROR_M = 0.01  # the paper's "< 1 cm"
LATE_WINDOW_S = 10.0  # "steady" for designs that never get below 1 cm
# 0/1 integrators vs the double integrator; the robust attitude tuning (issue 15) holds
# the positions hard, so one integrator alone already comes within ≈ 8×.
WORSE_FACTOR = {"direct": 10.0, "direct-paper": 10.0, "attitude": 5.0}
TILT_LIMIT_DEG = 5.0
SPEED_LIMIT_M_S = 0.5
ESTIMATE_SETTLE_S = 1.0
# The 2 cm goal: steady rms <= 0.02 m under the paper's noise (60 s, settle 5 s); the
# direct design keeping the rotor states (pipeline.TUNED) measures 1.46-1.64 cm over
# seeds 0-4.  NOISY_STABLE_RMS_M only checks stability.
NOISY_STABLE_RMS_M = 0.05
NOISE_GOAL_RMS_M = 0.02
MODEL_ERROR_MAX_M = 0.02


@pytest.fixture(scope="module")
def spiral():
    return parse_trajectory("spiral")


# design -> (interface, design model): ours on each interface, and the paper's own
# 11-state direct design (``direct-<n>int-paper``).
DESIGNS = {"direct": ("direct", None), "direct-paper": ("direct", "reduced"),
           "attitude": ("attitude", None)}  # fmt: skip


@pytest.fixture(scope="module")
def flights(airframe, spiral):
    out = {}
    for name, (itf, model) in DESIGNS.items():
        for n in (0, 1, 2):
            g = design_gains(airframe, interface=itf, n_integrators=n, model=model)
            out[name, n] = simulate_closed_loop(
                g, spiral, duration_s=DURATION_S, airframe=airframe, limits=UNWATCHED_TRACK
            )
    return out


def late_max_error(rec):
    return rec.position_error_m[rec.t_s >= LATE_WINDOW_S].max()


@pytest.mark.parametrize("interface", list(DESIGNS))
def test_double_integrator_meets_the_paper(flights, interface):
    m = flights[interface, 2].metrics()
    assert m.transient_s is not None and m.transient_s <= TRANSIENT_MAX_S
    assert m.steady_max_error_m < STEADY_MAX_ERROR_M
    assert m.steady_max_tilt_deg <= TILT_LIMIT_DEG
    assert m.steady_max_speed_m_s <= SPEED_LIMIT_M_S


@pytest.mark.parametrize("interface", list(DESIGNS))
@pytest.mark.parametrize("n", [0, 1])
def test_fewer_integrators_fail_visibly(flights, interface, n):
    two = late_max_error(flights[interface, 2])
    assert late_max_error(flights[interface, n]) >= WORSE_FACTOR[interface] * two
    assert flights[interface, n].metrics().transient_s is None


def test_estimate_converges_below_measurement_error_within_a_second(flights, airframe):
    rec = flights["direct", 2]
    k = int(ESTIMATE_SETTLE_S / 0.01)
    names = design_gains(airframe).state_names  # the direct design keeps rotor speeds
    pos = [names.index(n) for n in ("X", "Y", "Z")]
    vel = [names.index(n) for n in ("u", "v", "w")]
    pos_err = np.abs(rec.x_est[k:, pos] - rec.x[k:, S.POS]).max()
    vel_err = np.abs(rec.x_est[k:, vel] - rec.x[k:, S.VEL]).max()
    assert pos_err < 0.01 and vel_err < 0.1
    # ... and it did start off: after one update half the paper's 1 cm remains
    assert np.abs(rec.x_est[0, pos] - rec.x[0, S.POS]).min() > 0.002


def test_noisy_flight_rms_and_seeds(airframe, spiral):
    g = design_gains(airframe)
    runs = [
        simulate_closed_loop(
            g, spiral, duration_s=15.0, airframe=airframe, noise=NoiseSettings.paper(g, seed)
        )  # fmt: skip
        for seed in (3, 3, 4)
    ]
    np.testing.assert_array_equal(runs[0].x, runs[1].x)
    assert not np.array_equal(runs[0].x, runs[2].x)
    rms = runs[0].metrics(settle_s=5.0).steady_rms_error_m
    assert rms == pytest.approx(math.sqrt(np.mean(runs[0].position_error_m[500:] ** 2)))
    assert rms < NOISY_STABLE_RMS_M


@pytest.mark.parametrize("seed", range(5))
def test_direct_design_meets_the_issue_4_noise_floor(airframe, spiral, seed):
    g = design_gains(airframe)
    rec = simulate_closed_loop(
        g, spiral, duration_s=60.0, airframe=airframe, noise=NoiseSettings.paper(g, seed)
    )
    assert rec.metrics(settle_s=5.0).steady_rms_error_m <= NOISE_GOAL_RMS_M


@pytest.mark.parametrize("mass, inertia", [(0.8, 0.8), (0.8, 1.2), (1.2, 0.8), (1.2, 1.2)])
def test_model_error_of_twenty_percent(airframe, spiral, mass, inertia):
    g = design_gains(airframe)
    rec = simulate_closed_loop(
        g, spiral, duration_s=20.0, airframe=airframe.scaled(mass=mass, inertia=inertia)
    )
    m = rec.metrics()
    assert m.steady_max_error_m is not None and m.steady_max_error_m <= MODEL_ERROR_MAX_M


def test_simulate_json_prints_one_object_with_the_metric_keys(capsys):
    from quadpilot.cli import main

    assert main(["simulate", "--duration", "6", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("transient_s", "steady_max_error_m", "steady_rms_error_m", "max_tilt_deg",
                "max_speed_m_s", "max_rate_deg_s", "max_input", "saturated_fraction"):  # fmt: skip
        assert key in doc


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--trajectory", "spiral:radius=-1"], "radius"),
        (["--trajectory", "loop"], "loop"),
        (["--airframe", "/nonexistent.toml"], "cannot read"),
    ],
)
def test_simulate_bad_input_is_one_line(capsys, argv, message):
    from quadpilot.cli import main

    assert main(["simulate", "--duration", "1", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
