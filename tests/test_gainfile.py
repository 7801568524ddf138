"""Gain files that would fly wrong are refused on load, each with one line: a flipped
gain sign, swapped names, an edited loop rate, bytes that are not text."""

import dataclasses
import json

import pytest
from conftest import GAINS_DIR

from quadpilot.gainfile import GainFileError, differences, load_gains

DESIGN = "direct-2int"


def _negate(doc, key):
    doc["matrices"][key] = [[-v for v in row] for row in doc["matrices"][key]]


def _swap_outputs(doc):
    outputs = doc["outputs"]
    outputs[0], outputs[1] = outputs[1], outputs[0]  # X and Y: same unit, rows of C unchanged


def _swap_states(doc):
    states = doc["states"]
    states[0]["name"], states[1]["name"] = states[1]["name"], states[0]["name"]


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: _negate(d, "Kx"), "servo loop is unstable"),
        (lambda d: _negate(d, "KI"), "servo loop is unstable"),
        (lambda d: _negate(d, "KII"), "servo loop is unstable"),
        (lambda d: _negate(d, "kf_K"), "Kalman filter is unstable"),
        (_swap_outputs, "output 'Y': its row of C measures 'X'"),
        (_swap_states, "state 'Y' at index 0 is not the model's"),
        (lambda d: d.update(loop_rate_hz=1000.0), "loop_rate_hz does not match the matrices"),
        (lambda d: d.update(tracked=["X", "Y", "altitude"]), "tracked"),
        (lambda d: d["inputs"].reverse(), "not the direct interface's"),
    ],
)
def test_a_gain_file_that_would_fly_wrong_is_refused(tmp_path, edit, message):
    doc = json.loads((GAINS_DIR / f"{DESIGN}.json").read_text())
    edit(doc)
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(GainFileError, match=message) as info:
        load_gains(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_bytes_that_are_not_utf8_are_one_line(tmp_path):
    path = tmp_path / "binary.json"
    path.write_bytes(b'{"format_version": 1, "name": "\xff\xfe"}')
    with pytest.raises(GainFileError, match="not UTF-8") as info:
        load_gains(path)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("path", sorted(GAINS_DIR.glob("*.json")), ids=lambda p: p.stem)
def test_every_committed_gain_file_passes_the_checks(path):
    load_gains(path)


def test_check_compares_names_not_only_matrices(committed_gains):
    g = committed_gains(DESIGN)
    renamed = dataclasses.replace(g, output_names=tuple(reversed(g.output_names)))
    assert differences(g, renamed, rtol=0, atol=0) == ["output_names"]
    nudged = dataclasses.replace(g, servo=dataclasses.replace(g.servo, Kx=g.servo.Kx * 1.01))
    assert differences(g, nudged, rtol=1e-6, atol=1e-9) == ["Kx"]
    assert differences(g, g, rtol=0, atol=0) == []
