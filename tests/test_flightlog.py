"""The flight log's writer: every value reads back exactly (a lossless log)."""

import math

import numpy as np

from quadpilot.flightlog import FlightLogWriter, read_flight_log

META = {"input_names": ["thrust"], "trim_u": [0.5], "input_limits": [[0.0, 1.0]]}
NAMES = ["t_s", "state", "meas_X", "ref_X", "tick_us"]


def test_floats_numpy_floats_and_empty_values_read_back_exactly(tmp_path):
    path = str(tmp_path / "flight.csv")
    rows = [
        [0.1 + 0.2, "tracking", 1e-300, -0.0, 123.456789],
        [np.float64(2.0) / 3.0, "landing", None, math.pi * 1e12, 7],
    ]
    writer = FlightLogWriter(path, META, NAMES)
    for row in rows:
        writer.write(row)
    writer.close()
    log = read_flight_log(path)
    assert list(log.state) == ["tracking", "landing"]
    assert log.columns["t_s"].tolist() == [0.1 + 0.2, 2.0 / 3.0]  # bit for bit
    assert log.columns["meas_X"][0] == 1e-300 and math.isnan(log.columns["meas_X"][1])
    assert math.copysign(1.0, log.columns["ref_X"][0]) == -1.0
    assert log.columns["ref_X"][1] == math.pi * 1e12
    assert log.columns["tick_us"].tolist() == [123.456789, 7.0]
