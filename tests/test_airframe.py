"""Airframe files: the shipped file loads, and every kind of bad value is a one-line
error naming the key and the value."""

import copy
import math
import tomllib

import pytest

from quadpilot.model.airframe import (
    RPM_TO_RAD_S,
    AirframeError,
    airframe_from_dict,
    default_airframe_path,
    load_airframe,
)

SHIPPED_MASS_KG = 0.5  # hummingbird.toml [body] mass_kg
SHIPPED_SPEED_MAX_RPM = 7640.0  # hummingbird.toml [rotor] speed_max_rpm
CONVERSION_RTOL = 1e-12


@pytest.fixture()
def data() -> dict:
    """The shipped airframe as a fresh, mutable table."""
    return copy.deepcopy(tomllib.loads(default_airframe_path().read_text()))


def error_of(data: dict) -> str:
    with pytest.raises(AirframeError) as info:
        airframe_from_dict(data)
    message = str(info.value)
    assert "\n" not in message, message
    return message


def test_shipped_airframe_loads_in_si_units():
    af = load_airframe()
    assert af.mass_kg == SHIPPED_MASS_KG
    assert math.isclose(
        af.rotor_speed_max_rad_s, SHIPPED_SPEED_MAX_RPM * 2 * math.pi / 60, rel_tol=CONVERSION_RTOL
    )
    assert math.isclose(RPM_TO_RAD_S, 2 * math.pi / 60, rel_tol=CONVERSION_RTOL)
    assert af.max_thrust_n > af.weight_n
    assert af.rate_bandwidth_rad_s > af.angle_bandwidth_rad_s


def test_content_hash_ignores_description_but_not_physics(data):
    base = airframe_from_dict(data).content_hash()
    data["description"] = "reworded"
    assert airframe_from_dict(data).content_hash() == base
    data["body"]["mass_kg"] = 0.51
    assert airframe_from_dict(data).content_hash() != base


def test_missing_key(data):
    del data["body"]["mass_kg"]
    message = error_of(data)
    assert "body.mass_kg" in message and "missing" in message


def test_missing_section(data):
    del data["rotor"]
    message = error_of(data)
    assert "rotor = 'missing'" in message and "required section" in message


def test_section_not_a_table(data):
    data["body"] = 3
    assert "body = 3: must be a table" in error_of(data)


def test_unknown_key_in_section(data):
    data["body"]["mass_lb"] = 1.1
    assert "body.mass_lb = 1.1: unknown key" in error_of(data)


def test_unknown_section(data):
    data["wings"] = {"span_m": 1.0}
    message = error_of(data)
    assert "wings" in message and "span_m" in message and "unknown key" in message


def test_unknown_top_level_key(data):
    data["colour"] = "red"
    assert "colour = 'red': unknown key" in error_of(data)


@pytest.mark.parametrize("value", ["heavy", True, [0.5]])
def test_non_number(data, value):
    data["body"]["mass_kg"] = value
    message = error_of(data)
    assert f"body.mass_kg = {value!r}" in message and "must be a number" in message


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite(data, value):
    data["rotor"]["thrust_coeff_n_per_rad2_s2"] = value
    message = error_of(data)
    assert f"rotor.thrust_coeff_n_per_rad2_s2 = {value!r}" in message
    assert "must be finite" in message


def test_non_finite_from_toml_text(tmp_path):
    text = default_airframe_path().read_text().replace("mass_kg = 0.500", "mass_kg = nan")
    path = tmp_path / "nan.toml"
    path.write_text(text)
    with pytest.raises(AirframeError, match=r"body\.mass_kg = nan: must be finite"):
        load_airframe(path)


@pytest.mark.parametrize("value", [0.0, -0.5])
def test_non_positive_mass(data, value):
    data["body"]["mass_kg"] = value
    assert f"body.mass_kg = {value!r}: must be > 0" in error_of(data)


def test_negative_nonnegative_value(data):
    data["rotor"]["inertia_kg_m2"] = -1e-5
    assert "rotor.inertia_kg_m2 = -1e-05: must be >= 0" in error_of(data)


def test_negative_drag_vector(data):
    data["body"]["drag_coeff_n_s2_per_m2"] = [0.01, -0.01, 0.01]
    message = error_of(data)
    assert "body.drag_coeff_n_s2_per_m2 = [0.01, -0.01, 0.01]" in message and ">= 0" in message


def test_vector_wrong_length(data):
    data["body"]["drag_coeff_n_s2_per_m2"] = [0.01, 0.01]
    assert "must be a list of 3 numbers" in error_of(data)


def test_inertia_wrong_shape(data):
    data["body"]["inertia_kg_m2"] = [[1e-3, 0.0], [0.0, 1e-3]]
    message = error_of(data)
    assert "body.inertia_kg_m2 = [[0.001, 0.0], [0.0, 0.001]]" in message
    assert "3x3" in message


def test_inertia_not_symmetric(data):
    data["body"]["inertia_kg_m2"][0][1] = 1e-4
    message = error_of(data)
    assert "body.inertia_kg_m2" in message and "0.0001" in message and "symmetric" in message


def test_inertia_not_positive_definite(data):
    data["body"]["inertia_kg_m2"] = [[3e-3, 0, 0], [0, 3e-3, 0], [0, 0, -1e-3]]
    message = error_of(data)
    assert "body.inertia_kg_m2" in message and "-0.001" in message
    assert "positive definite" in message


def test_inertia_violates_triangle_inequality(data):
    data["body"]["inertia_kg_m2"] = [[1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 3e-3]]
    message = error_of(data)
    assert "body.inertia_kg_m2" in message and "0.003" in message and "triangle" in message


def test_bad_frame(data):
    data["geometry"]["frame"] = "h"
    assert "geometry.frame = 'h': must be '+' or 'x'" in error_of(data)


@pytest.mark.parametrize("value", [3, 4])
def test_blades_not_two(data, value):
    data["rotor"]["blades"] = value
    message = error_of(data)
    assert f"rotor.blades = {value}" in message and "two-bladed" in message


def test_blades_not_integer(data):
    data["rotor"]["blades"] = 2.0
    assert "rotor.blades = 2.0: must be an integer" in error_of(data)


def test_empty_name(data):
    data["name"] = "  "
    assert "name = '  ': must not be empty" in error_of(data)


def test_tilt_out_of_range(data):
    data["attitude_loop"]["max_tilt_deg"] = 90.0
    assert "attitude_loop.max_tilt_deg = 90.0" in error_of(data)


def test_max_thrust_below_weight(data):
    data["rotor"]["speed_max_rpm"] = 3000.0
    message = error_of(data)
    assert "rotor.speed_max_rpm = 3000.0" in message and "cannot lift" in message


def test_speed_max_not_above_min(data):
    data["rotor"]["speed_min_rpm"] = 8000.0
    message = error_of(data)
    assert "rotor.speed_max_rpm = 7640.0" in message and "speed_min_rpm" in message


@pytest.mark.parametrize("value", [6.5, 3.0])
def test_rate_bandwidth_not_above_angle_bandwidth(data, value):
    data["attitude_loop"]["rate_bandwidth_rad_s"] = value
    message = error_of(data)
    assert f"attitude_loop.rate_bandwidth_rad_s = {value!r}" in message
    assert "must exceed angle_bandwidth_rad_s" in message


def test_bad_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\n[body\nmass_kg = 1\n')
    with pytest.raises(AirframeError) as info:
        load_airframe(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message and "not valid TOML" in message


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(AirframeError) as info:
        load_airframe(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message and "cannot read" in message


def test_scaled_rejects_bad_factor():
    with pytest.raises(AirframeError, match="mass=0"):
        load_airframe().scaled(mass=0.0)
