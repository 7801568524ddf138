"""The flight plots (quadpilot/plots.py) read from their figure objects, not pixels:
titles name the design, interface and trajectory; the error is drawn on the
trajectory only, the take-off and landing shaded apart; tilt and inputs (with
units) beside it."""

import numpy as np
import pytest

from quadpilot.flightlog import MEASURED, FlightData
from quadpilot.plots import flight_figures, write_plots

N = 300  # ticks, 10 ms apart
TRAJECTORY_ERROR_M = 0.01
LANDING_ERROR_M = 1.0  # the descent below the last reference point


@pytest.fixture
def flight():
    t = np.arange(N) * 0.01
    phase = np.array(["takeoff"] * 50 + ["trajectory"] * 200 + ["landing"] * 50)
    state = np.array(["tracking"] * 280 + ["landing"] * 15 + ["done"] * 5)
    cols = {"t_s": t}
    for n in MEASURED:
        cols[f"meas_{n}"] = np.zeros(N)
    cols["meas_phi"] = np.full(N, np.radians(3.0))
    for axis in "XYZ":
        cols[f"ref_{axis}"] = np.zeros(N)
        cols[f"est_{axis}"] = np.zeros(N)
    cols["meas_X"] = np.where(phase == "landing", LANDING_ERROR_M, TRAJECTORY_ERROR_M)
    names = ["roll", "pitch", "yaw_rate", "thrust"]
    for n in names:
        cols[f"sp_{n}"] = np.zeros(N)
    meta = {"interface": "attitude", "input_names": names,
            "input_units": ["rad", "rad", "rad/s", "1"], "trim_u": [0, 0, 0, 0.34],
            "design": "attitude-2int", "trajectory": "spiral:radius=1"}  # fmt: skip
    return FlightData(meta, cols, state, phase)


def test_titles_name_design_interface_and_trajectory(flight):
    figures = flight_figures(flight)
    assert set(figures) == {"tracking_error.png", "track_3d.png"}
    for fig in figures.values():
        title = fig._suptitle.get_text()
        assert "attitude-2int" in title and "attitude interface" in title
        assert "spiral:radius=1" in title


def test_error_is_drawn_on_the_trajectory_only_and_the_rest_is_shaded_apart(flight):
    ax_error, ax_tilt, ax_input = flight_figures(flight)["tracking_error.png"].axes
    drawn_cm = np.asarray(ax_error.lines[0].get_ydata(), float)
    on = flight.measured
    assert on.sum() == 200  # the trajectory's ticks, all tracked
    assert np.allclose(drawn_cm[on], TRAJECTORY_ERROR_M * 100)
    assert np.isnan(drawn_cm[~on]).all()  # the landing's 1 m is not drawn
    legend = [text.get_text() for text in ax_error.get_legend().get_texts()]
    assert {"takeoff (not measured)", "landing (not measured)"} <= set(legend)
    assert "done (not measured)" in legend
    assert ax_tilt.get_ylabel() == "tilt (deg)"
    assert np.allclose(ax_tilt.lines[0].get_ydata(), 3.0)
    inputs = [text.get_text() for text in ax_input.get_legend().get_texts()]
    assert inputs == ["roll (rad)", "pitch (rad)", "yaw_rate (rad/s)", "thrust (1)"]
    assert np.allclose(ax_input.lines[3].get_ydata(), -0.34)  # thrust below its trim


def test_write_plots_writes_each_figure(flight, tmp_path):
    paths = write_plots(flight, str(tmp_path / "plots"))
    assert sorted(p.rsplit("/", 1)[1] for p in paths) == ["track_3d.png", "tracking_error.png"]
    for path in paths:
        with open(path, "rb") as f:
            assert f.read(4) == b"\x89PNG"
