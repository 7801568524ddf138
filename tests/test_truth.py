"""Ground truth for metrics: the SITL's TRUTH message (the model's state, before every
ATTITUDE, on a message the autopilot never decodes) and flight logs that measure from
it when they have it, saying which source they used."""

import math
import types

import numpy as np
import pytest

from quadpilot.flightlog import (
    MEASURED,
    TRUTH,
    VISION,
    FlightLogWriter,
    columns_for,
    read_flight_log,
)
from quadpilot.link.measurements import MeasurementDecoder
from quadpilot.link.truth import TRUTH_NAME, TRUTH_ORDER
from quadpilot.model import state as S
from quadpilot.model.frames import quaternion_from_euler
from sitl.config import SitlConfig
from sitl.testing import fly_lockstep, running_sitl
from sitl.truth import truth_message
from sitl.wire import codec
from sitl.wire import mavlink as M

FLOAT32_REL = 1e-6
FLIGHT_S = 1.0


def test_truth_carries_the_state_in_the_log_order_and_is_no_sensor():
    assert TRUTH_ORDER == MEASURED
    vehicle = types.SimpleNamespace(x=np.random.default_rng(2).normal(0.0, 1.0, S.N_STATES))
    msg = truth_message(12.345, vehicle)
    decoded = codec(1, 1).decode(bytearray(msg.pack(codec(1, 1))))
    assert decoded.get_type() == "DEBUG_FLOAT_ARRAY"
    assert decoded.name == TRUTH_NAME and decoded.time_usec == 12_345_000
    expected = [vehicle.x[S.STATE_NAMES.index(n)] for n in TRUTH_ORDER]
    np.testing.assert_allclose(decoded.data[: len(expected)], expected, rtol=FLOAT32_REL)
    assert not MeasurementDecoder().handles("DEBUG_FLOAT_ARRAY")  # never a sensor


def test_the_sitl_sends_the_truth_of_each_tick_just_before_its_attitude():
    config = SitlConfig(connection="udpin:127.0.0.1:0", clock="lockstep", start="hover",
                        start_ned_m=(0.0, 0.0, -1.0), noise="paper")  # fmt: skip
    q = list(quaternion_from_euler(0.02, -0.01, 0.0))

    def wobble(t_s):
        return M.MAVLink_set_attitude_target_message(0, 1, 1, 3, q, 0, 0, 0.0, 0.3432)

    with running_sitl(config) as (_, client):
        client.wait("HEARTBEAT")
        client.arm()
        client.set_mode(1)
        seen = fly_lockstep(client, wobble, FLIGHT_S)
    ticks = [i for i, m in enumerate(seen) if m.get_type() == "ATTITUDE"]
    assert len(ticks) > 50
    for i in ticks[5:]:
        truth = next(m for m in reversed(seen[:i]) if m.get_type() == "DEBUG_FLOAT_ARRAY")
        att = seen[i]
        assert truth.time_usec == att.time_boot_ms * 1000
        # noisy ATTITUDE rates against the noise-free truth: close, not equal
        rate = TRUTH_ORDER.index("P")
        assert truth.data[rate] != att.rollspeed
        assert abs(truth.data[rate] - att.rollspeed) < math.radians(0.5)


def _log(tmp_path, truth: bool):
    """A flight log of 600 ticks whose vision is 4 mm off the truth, with or without the
    truth columns."""
    names = columns_for(("X", "Y", "Z"), ("a", "b", "c", "d"), ("X", "Y", "Z"))
    if truth:
        names = names[:-2] + [f"truth_{n}" for n in MEASURED] + names[-2:]
    meta = {"interface": "direct", "input_names": ["a", "b", "c", "d"], "trim_u": [0.0] * 4,
            "input_limits": [1.0] * 4}  # fmt: skip
    path = tmp_path / f"flight-{truth}.csv"
    writer = FlightLogWriter(str(path), meta, names)
    for k in range(600):
        row = dict.fromkeys(names, 0.0)
        row.update(t_s=k * 0.01, state="tracking", meas_X=0.004, tick_us=1.0)
        if truth == "empty":  # a log with the columns from a vehicle that sends no truth
            row.update({f"truth_{n}": None for n in MEASURED})
        elif truth:
            row.update({f"truth_{n}": 0.0 for n in MEASURED}, truth_X=0.001)
        writer.write([row[n] for n in names])
    writer.close()
    return read_flight_log(str(path))


@pytest.mark.parametrize(
    "truth, source, error_m",
    [(True, TRUTH, 0.001), (False, VISION, 0.004), ("empty", VISION, 0.004)],
)
def test_a_log_measures_from_the_truth_when_it_has_it(tmp_path, truth, source, error_m):
    data = _log(tmp_path, truth)
    assert data.metrics_source == source
    m = data.metrics()
    assert m.steady_max_error_m == pytest.approx(error_m, abs=1e-12)
    assert m.steady_samples == 100  # 5 s to 5.99 s of a 6 s log
