"""Design reports: sections, ranks, poles, step metrics, PNGs, CLI wiring."""

import argparse
import dataclasses
import math
import re

import numpy as np
import pytest

from quadpilot.cli import build_parser
from quadpilot.commands import gains as gains_command
from quadpilot.design.analysis import analyse
from quadpilot.design.pipeline import design_gains, design_name
from quadpilot.design.report import write_report, write_reports
from quadpilot.designs import design_specs

POLE_RTOL = 1e-3  # poles are printed to 4 significant digits
FINAL_VALUE_TOL = 0.02  # a settled step ends within the ±2 % band
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAX_PNG_PIXELS = 1200  # "small": dpi 80 figures stay below this width and height
DESIGN = "direct-2int"


@pytest.fixture(scope="module")
def gains(airframe):
    return design_gains(airframe, interface="direct", n_integrators=2)


@pytest.fixture(scope="module")
def written(gains, airframe, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    paths = write_report(gains, airframe, out)
    return out, paths, (out / f"{DESIGN}.md").read_text()


def _section(md: str, title: str) -> str:
    start = md.index(f"## {title}")
    nxt = md.find("\n## ", start + 1)
    return md[start : nxt if nxt >= 0 else len(md)]


def _step_rows(md: str) -> list[list[str]]:
    rows = []
    for line in _section(md, "Linear closed-loop steps").splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if re.fullmatch(r"(X|Y|Z|psi) \+.*", cells[0]):
            rows.append(cells)
    return rows


def test_report_has_sections_and_provenance(written, gains):
    out, paths, md = written
    for title in ("Weights", "Poles", "Controllability and observability", "Linear closed-loop"):
        assert f"\n## {title}" in md
    assert f"{gains.provenance.airframe_name} (sha256 {gains.airframe_hash[:12]})" in md
    for lib, version in gains.provenance.versions.items():
        assert f"{lib} {version}" in md
    assert "- loop rate: 100 Hz" in md
    assert [p.name for p in paths] == [f"{DESIGN}.md", f"{DESIGN}-poles.png", f"{DESIGN}-steps.png"]


def test_weight_table_in_human_units(written, gains):
    md = _section(written[2], "Weights")
    assert "| P Q | 10 °/s |" in md  # direct-2int: relaxed from the paper's 2 °/s
    assert "| eta1..4 | 1000 RPM |" in md  # its design model keeps the rotor speeds
    assert "(weighted as ±50 RPM)" in md
    assert "| u v w | 0.5 m/s | 4 |" in md
    assert md.count("±1000 RPM") == 4
    q = np.diag(gains.servo.Q)
    assert f"| e_II[Z] | {q[-1]:.4g} |" in md


def test_rank_lines_full_deficient_reduced_complete(written):
    md = _section(written[2], "Controllability and observability")
    # direct-2int keeps the rotor speeds: 15 states
    assert "reduced model: controllable rank 15/15, observable rank 15/15" in md
    full = re.search(r"full model: controllable rank (\d+)/16, observable rank (\d+)/16", md)
    assert full is not None
    # Without psi measured the 16-state model loses observability of psi's zero pole
    # (controllability is kept, see tests/test_design.py); the PBH table shows which mode.
    assert int(full[2]) < 16
    full_table, reduced_table = md.split("### PBH per mode, reduced model")
    assert "| 0 | yes | **no** |" in full_table
    assert "**no**" not in reduced_table


def test_unstable_open_loop_poles_listed(written, gains):
    line = next(ln for ln in written[2].splitlines() if ln.startswith("Unstable open-loop poles"))
    listed = [
        (float(re_), float(im))
        for re_, im in re.findall(r"(-?[\d.]+(?:e[-+]\d+)?) ± ([\d.]+(?:e[-+]\d+)?)j", line)
    ]
    truth = [z for z in gains.provenance.poles["open_loop_full"] if z.real > 0 and z.imag > 0]
    assert len(truth) > 0 and len(listed) == len(truth)
    for z in truth:
        assert any(
            math.isclose(re_, z.real, rel_tol=POLE_RTOL)
            and math.isclose(im, z.imag, rel_tol=POLE_RTOL)
            for re_, im in listed
        )


def test_step_table_times_finite_and_ordered(written):
    rows = _step_rows(written[2])
    # X, Y, Z for the runtime path and for the eq. 2 path (2 integrators).
    assert sorted((r[0].split()[0], r[1]) for r in rows) == sorted(
        (ax, path) for ax in "XYZ" for path in ("runtime", "eq. 2")
    )
    for row in rows:
        rise, settle = float(row[2]), float(row[3])
        assert 0.0 < rise < settle < math.inf


def test_step_responses_reach_the_reference(gains, airframe):
    a = analyse(gains, airframe)
    for s in a.steps:
        j = gains.tracked_names.index(s.name)
        assert abs(s.tracked[-1, j] / s.size - 1.0) < FINAL_VALUE_TOL
        assert s.t_s[-1] > s.settling_time_s


def test_heading_design_steps_psi(airframe, tmp_path):
    g = design_gains(airframe, interface="attitude", n_integrators=2, heading=True)
    write_report(g, airframe, tmp_path)
    md = (tmp_path / "attitude-2int-heading.md").read_text()
    assert any(r[0] == "psi +10°" for r in _step_rows(md))
    assert "reduced model: controllable rank 12/12, observable rank 12/12" in md
    assert "peak roll (°)" in md and "peak yaw_rate (°/s)" in md


def test_pngs_are_valid_and_small(written):
    import matplotlib.image as mpimg

    for path in written[1][1:]:
        assert path.read_bytes()[:8] == PNG_SIGNATURE
        img = mpimg.imread(path)
        assert img.ndim == 3 and 0 < max(img.shape[:2]) <= MAX_PNG_PIXELS
        assert img.std() > 0  # not a blank canvas


def test_report_is_deterministic(written, gains, airframe, tmp_path):
    out, paths, md = written
    again = write_report(gains, airframe, tmp_path)
    for first, second in zip(paths, again):
        assert first.read_bytes() == second.read_bytes()


def test_mismatched_airframe_refused(gains, airframe, tmp_path):
    other = dataclasses.replace(
        gains, provenance=dataclasses.replace(gains.provenance, airframe_hash="0" * 64)
    )
    with pytest.raises(ValueError, match="made for airframe"):
        write_report(other, airframe, tmp_path)
    assert list(tmp_path.iterdir()) == []


def _args(out, **kw):
    """The gains command's arguments as its parser makes them (one design, fast)."""
    args = build_parser().parse_args(["gains", "--interface", "direct", "--integrators", "0",
                                      "--heading", "no", "--model", "default",
                                      "--out", str(out)])  # fmt: skip
    return argparse.Namespace(**{**vars(args), **kw})


def test_cli_writes_report_unless_disabled_or_checking(tmp_path):
    with_report, without = tmp_path / "a", tmp_path / "b"
    assert gains_command.run(_args(with_report)) == 0
    assert (with_report / "direct-0int.md").is_file()
    assert (with_report / "direct-0int-steps.png").is_file()
    assert gains_command.run(_args(without, no_report=True)) == 0
    assert sorted(p.name for p in without.iterdir()) == ["direct-0int.json"]
    (with_report / "direct-0int.md").unlink()
    assert gains_command.run(_args(with_report, check=True)) == 0
    assert not (with_report / "direct-0int.md").exists()


def test_cli_leaves_an_unchanged_design_alone_and_redoes_a_missing_report(tmp_path, capsys):
    assert gains_command.run(_args(tmp_path)) == 0
    first = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    capsys.readouterr()
    assert gains_command.run(_args(tmp_path)) == 0
    assert f"unchanged {tmp_path / 'direct-0int.json'}" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == first
    (tmp_path / "direct-0int-poles.png").unlink()
    assert gains_command.run(_args(tmp_path)) == 0
    assert (tmp_path / "direct-0int-poles.png").is_file()
    assert "wrote" in capsys.readouterr().out


def test_reports_drawn_in_workers_equal_the_serial_ones(airframe, tmp_path):
    designs = [design_gains(airframe, interface="direct", n_integrators=n) for n in (0, 1)]
    serial, parallel = tmp_path / "s", tmp_path / "p"
    serial.mkdir(), parallel.mkdir()
    one = write_reports(designs, airframe, serial, jobs=1)
    two = write_reports(designs, airframe, parallel, jobs=2)
    assert [p.name for p in one] == [p.name for p in two]
    for a, b in zip(one, two):
        assert a.read_bytes() == b.read_bytes()


def test_report_shows_margins_floors_and_the_fc_family(airframe, tmp_path):
    g = design_gains(airframe, interface="attitude", n_integrators=2)
    write_report(g, airframe, tmp_path)
    md = _section(
        (tmp_path / "attitude-2int.md").read_text(), "Stability margins at the plant input"
    )
    roll = next(c for c in g.provenance.margins["channels"] if c["name"] == "roll")
    assert f"| roll | {roll['gain_margin']:.3g}× |" in md
    assert "Floors (quadpilot.design.floors" in md and ": met." in md
    assert "21 of 21 loops stable." in md
    bryson = design_gains(airframe, interface="attitude", n_integrators=2, tuning="bryson")
    write_report(bryson, airframe, tmp_path)
    md = (tmp_path / "attitude-2int-bryson.md").read_text()
    assert "Not held to the floors" in md and "unstable with" in md and "ardupilot" in md


def test_model_option_adds_the_papers_direct_designs_named_paper():
    def names(model):
        return [design_name(*d) for d in design_specs(model=model)]

    paper = names("paper")
    assert paper == ["direct-0int-paper", "direct-1int-paper", "direct-2int-paper"]
    assert not set(paper) & set(names("default"))
    assert sorted(names("all")) == sorted(paper + names("default"))
    # a suffix names the model that is not the interface's default
    assert design_name("attitude", 2, False, "rotors") == "attitude-2int-rotors"
    assert design_name("attitude", 2, False, "reduced") == "attitude-2int"
