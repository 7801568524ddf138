"""Campaign files, case lists, the factor mapping, a case row and the results table,
without Dask."""

import dataclasses
import math
import shutil
from pathlib import Path

import pytest

from quadpilot.campaign.cases import generate_cases, simulate_argv
from quadpilot.campaign.designs import resolve_designs
from quadpilot.campaign.results import ResultStore, table_schema
from quadpilot.campaign.runner import flight_arguments, run_case
from quadpilot.campaign.spec import FACTORS, NO_FC_LOOP, SpecError, load_spec
from quadpilot.campaign.summary import passes, severity
from quadpilot.cli import build_parser
from quadpilot.closedloop import NoiseSettings
from quadpilot.model.airframe import load_airframe
from quadpilot.model.fc_loop import px4
from quadpilot.reference.plan import Takeoff

GAINS = Path(__file__).resolve().parents[1] / "gains"
SPEC = f"""
[campaign]
settle_s = 1.0
draws = 3
seed = 5

[designs.ours]
gains = "{GAINS / "direct-2int.json"}"
[designs.paper]
gains = "{GAINS / "direct-2int-paper.json"}"

[factors]
mass_scale = [0.9, 1.1]
noise = ["none", "paper"]
inertia_scale = {{ uniform = [0.8, 1.2] }}
seed = {{ integers = [0, 9] }}
gust_scale = 2.0
duration_s = 2.0

[thresholds]
steady_rms_error_m = 0.02
"""


def write(tmp_path, text, name="spec.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture
def spec(tmp_path):
    return load_spec(write(tmp_path, SPEC))


@pytest.fixture(scope="module")
def airframe():
    return load_airframe()


@pytest.mark.parametrize(
    "edit, culprit",
    [
        (("[campaign]", "[campaign]\nsettle = 2"), "'settle'"),
        (("[factors]", "[factors]\nmas_scale = 1.2"), "mas_scale"),
        (("[thresholds]", "[thresholds]\nsteady_error = 1"), "steady_error"),
        (("[designs.ours]", "[designs.ours]\nintegrators = 2"), "not both"),
        (("[designs.paper]", "[designs.other]\nintegrator = 2\n[designs.paper]"), "'integrator'"),
        (("mass_scale = [0.9, 1.1]", "mass_scale = [0.9, -1.1]"), "mass_scale"),
        (("mass_scale = [0.9, 1.1]", "mass_scale = [0.9, 0.9]"), "mass_scale"),
        (("noise = [", "noise = ['loud', "), "'loud'"),
        (("duration_s = 2.0", "duration_s = 1.0"), "settle_s"),
        (("draws = 3\n", ""), "draws"),
        (("gust_scale = 2.0", "gust_scale = { normal = [1, 2] }"), "gust_scale"),
        (("gust_scale = 2.0", "trajectory = 'spiral:radius=-1'"), "radius"),
        (("[thresholds]", "[summary]\nmap = ['mass_scale', 'duration_s']\n[thresholds]"),
         "duration_s"),
        (("[campaign]", "[campaigns]\n[campaign]"), "campaigns"),
        (("gust_scale = 2.0", "fc_loop = ['px4', 'betaflight']"), "'betaflight'"),
        (("gust_scale = 2.0", "fc_loop = 'fc.toml'"), "not a campaign factor"),
        (("gust_scale = 2.0", "start = { choice = ['hover', 'air'] }"), "'air'"),
        (("gust_scale = 2.0", "latency_compensation = 'no'"), "latency_compensation"),
        (("gust_scale = 2.0", "vision_latency_ms = [0, -20]"), "vision_latency_ms"),
        (("gust_scale = 2.0", "start_heading_deg = nan"), "start_heading_deg"),
    ],
)  # fmt: skip
def test_bad_spec_is_one_line_naming_the_key(tmp_path, edit, culprit):
    old, new = edit
    assert old in SPEC
    with pytest.raises(SpecError) as info:
        load_spec(write(tmp_path, SPEC.replace(old, new, 1)))
    message = str(info.value)
    assert culprit in message and "\n" not in message and str(tmp_path) in message


def test_cases_are_designs_times_grid_times_draws_with_shared_draws(spec, airframe):
    designs = resolve_designs(spec, airframe, Path("unused"))
    cases = generate_cases(spec, designs, airframe.content_hash())
    assert len(cases) == 2 * 2 * 2 * 3
    assert len({c.key for c in cases}) == len(cases)
    for case in cases:
        assert list(case.factors) == list(FACTORS)
        assert 0.8 <= case.factors["inertia_scale"] <= 1.2 and 0 <= case.factors["seed"] <= 9
        assert case.factors["gust_scale"] == 2.0 and case.factors["trajectory"] == "spiral"
    drawn = {(c.design, c.factors["mass_scale"], c.factors["noise"]): [] for c in cases}
    for c in cases:
        drawn[c.design, c.factors["mass_scale"], c.factors["noise"]].append(
            (c.factors["inertia_scale"], c.factors["seed"])
        )
    assert len({tuple(v) for v in drawn.values()}) == 1  # every design and grid point: same draws
    again = generate_cases(spec, designs, airframe.content_hash())
    assert [c.key for c in again] == [c.key for c in cases]


def test_key_follows_the_gain_file_hash(tmp_path, airframe):
    copy = tmp_path / "ours.json"
    shutil.copy(GAINS / "direct-2int.json", copy)
    text = SPEC.replace(str(GAINS / "direct-2int.json"), str(copy))
    spec = load_spec(write(tmp_path, text))
    before = generate_cases(spec, resolve_designs(spec, airframe, tmp_path), "af")
    copy.write_text(copy.read_text() + "\n")  # same gains, another file
    after = generate_cases(spec, resolve_designs(spec, airframe, tmp_path), "af")
    ours = [i for i, c in enumerate(before) if c.design == "ours"]
    assert all(before[i].key != after[i].key for i in ours)
    assert all(before[i].key == after[i].key for i in range(len(before)) if i not in ours)


def test_design_options_are_designed_into_a_gain_file_once(tmp_path, airframe):
    text = SPEC.replace(f'gains = "{GAINS / "direct-2int-paper.json"}"', 'interface = "attitude"')
    spec = load_spec(write(tmp_path, text))
    first = resolve_designs(spec, airframe, tmp_path / "designs")[1]
    assert first.gains_path == tmp_path / "designs" / "paper.json"
    assert first.gains.interface == "attitude" and first.gains.n_integrators == 2
    mtime = first.gains_path.stat().st_mtime_ns
    second = resolve_designs(spec, airframe, tmp_path / "designs")[1]
    assert second.gains_sha256 == first.gains_sha256
    assert first.gains_path.stat().st_mtime_ns == mtime


def test_flight_arguments_scale_gusts_and_the_airframe(spec, airframe):
    design = resolve_designs(spec, airframe, Path("unused"))[0]
    factors = {**{n: f.default for n, f in FACTORS.items()}, "noise": "paper", "seed": 3,
               "gust_scale": 2.5, "mass_scale": 1.1, "inertia_scale": 0.9}  # fmt: skip
    args = flight_arguments(factors, design.gains, airframe)
    paper = NoiseSettings.paper(design.gains, 3)
    assert args["noise"].seed == 3 and args["noise"].measurement_std == paper.measurement_std
    assert args["noise"].process_std == {k: 2.5 * v for k, v in paper.process_std.items()}
    assert math.isclose(args["airframe"].mass_kg, 1.1 * airframe.mass_kg)
    assert math.isclose(args["airframe"].inertia_kg_m2[0][0], 0.9 * airframe.inertia_kg_m2[0][0])
    assert args["duration_s"] == 30.0
    assert flight_arguments({**factors, "noise": "none"}, design.gains, airframe)["noise"] is None


# A value other than each factor's default, and the simulate option value it parses to.
OTHER_VALUES = {
    "mass_scale": (1.25, 1.25), "inertia_scale": (0.75, 0.75), "noise": ("paper", "paper"),
    "seed": (7, 7), "gust_scale": (0.5, 0.5), "vision_latency_ms": (40.0, 40.0),
    "latency_compensation": (False, True), "fc_loop": ("px4", "px4"),
    "start_heading_deg": (135.0, math.radians(135.0)), "start": ("ground", "ground"),
    "takeoff_alt_m": (2.0, 2.0), "trajectory": ("hold", "hold"), "duration_s": (5.0, 5.0),
}  # fmt: skip
SIMULATE_DESTS = {"--no-latency-compensation": "no_latency_compensation",
                  "--start-yaw": "start_yaw", "--duration": "duration"}  # fmt: skip


@pytest.mark.parametrize("name", list(FACTORS))
def test_every_factor_becomes_the_simulate_option_that_sets_it(name):
    factor = FACTORS[name]
    value, parsed = OTHER_VALUES[name]
    assert factor.parse(value) == value != factor.default
    assert factor.simulate_args(factor.default) == []
    args = build_parser().parse_args(["simulate", *factor.simulate_args(value)])
    default = build_parser().parse_args(["simulate"])
    dest = SIMULATE_DESTS.get(factor.simulate_flag, factor.simulate_flag[2:].replace("-", "_"))
    assert getattr(args, dest) == parsed != getattr(default, dest)


def test_flight_arguments_of_heading_latency_fc_loop_and_ground_start(spec, airframe):
    text = SPEC.replace(f'gains = "{GAINS / "direct-2int-paper.json"}"', 'interface = "attitude"')
    design = resolve_designs(load_spec(write(spec.path.parent, text)), airframe, spec.path.parent)[
        1
    ]
    factors = {**{n: f.default for n, f in FACTORS.items()},
               **{n: v for n, (v, _) in OTHER_VALUES.items()}}  # fmt: skip
    args = flight_arguments(factors, design.gains, airframe)
    assert args["start_yaw_rad"] == math.radians(135.0) and args["start"] == "ground"
    assert args["vision_latency_s"] == 0.04 and args["latency_compensation"] is False
    assert args["fc_loop"] == px4() and args["takeoff"] == Takeoff(altitude_m=2.0)
    defaults = flight_arguments({n: f.default for n, f in FACTORS.items()}, design.gains, airframe)
    assert defaults["fc_loop"].name == "emulated" and defaults["start_yaw_rad"] == 0.0
    assert defaults["vision_latency_s"] == 0.0 and defaults["takeoff"] == Takeoff()
    assert flight_arguments({**factors, "fc_loop": NO_FC_LOOP}, design.gains, airframe)[
        "fc_loop"] is None  # fmt: skip


def test_a_direct_design_flies_each_fc_loop_level_once(tmp_path, airframe):
    text = SPEC.replace(f'gains = "{GAINS / "direct-2int-paper.json"}"', 'interface = "attitude"')
    text = text.replace("gust_scale = 2.0", "fc_loop = ['emulated', 'ardupilot', 'px4']")
    spec = load_spec(write(tmp_path, text))
    designs = resolve_designs(spec, airframe, tmp_path / "designs")
    cases = generate_cases(spec, designs, "af")
    ours = [c for c in cases if c.design == "ours"]
    attitude = [c for c in cases if c.design == "paper"]
    assert len(ours) == 2 * 2 * 3 and {c.factors["fc_loop"] for c in ours} == {NO_FC_LOOP}
    assert len(attitude) == 3 * 2 * 2 * 3 == len({c.key for c in attitude})
    assert {c.factors["fc_loop"] for c in attitude} == {"emulated", "ardupilot", "px4"}
    argv = simulate_argv(ours[0].factors, designs[0], spec)
    assert "--fc-loop" not in argv
    px4_case = next(c for c in attitude if c.factors["fc_loop"] == "px4")
    argv = simulate_argv(px4_case.factors, designs[1], spec)
    assert argv[argv.index("--fc-loop") + 1] == "px4"


def test_simulate_argv_parses_back_to_the_same_numbers(spec, airframe):
    design = resolve_designs(spec, airframe, Path("unused"))[0]
    case = generate_cases(spec, [design], "af")[5]
    argv = simulate_argv(case.factors, design, spec)
    values = dict(zip(argv[1::2], argv[2::2]))
    assert float(values["--inertia-scale"]) == case.factors["inertia_scale"]
    assert float(values["--mass-scale"]) == case.factors["mass_scale"]
    assert int(values["--seed"]) == case.factors["seed"]
    assert float(values["--settle"]) == spec.settle_s and argv[-1] == "--json"


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_store_round_trips_rows_and_survives_a_half_written_part(tmp_path, spec, fmt):
    schema = table_schema(spec.metrics)
    blank = dict.fromkeys(schema.names)
    rows = [
        {**blank, "key": f"k{i}", "design": "ours", "mass_scale": 1.0 + i / 3, "seed": i,
         "noise": "paper", "trajectory": "spiral:radius=1,period=20", "steady_rms_error_m": 0.1 / 3}
        for i in range(4)
    ]  # fmt: skip
    rows[3]["error"] = "metrics: p_ned_m is not finite at index (12, 0)"
    store = ResultStore(tmp_path, fmt, schema)
    store.write_part(rows[:2])
    store.write_part(rows[2:])
    (tmp_path / "parts" / f".part-000003.{fmt}.tmp").write_text("half a batch")
    reopened = ResultStore(tmp_path, fmt, schema)
    assert sorted(reopened.rows(), key=lambda r: r["key"]) == rows
    reopened.consolidate(["k3", "k1"])
    assert [r["key"] for r in ResultStore(tmp_path, fmt, schema).rows()] == ["k3", "k1", "k0", "k2"]
    assert not (tmp_path / "parts").exists()


def test_a_flight_gone_non_finite_is_a_failed_row_not_a_crash(spec, airframe, monkeypatch):
    import quadpilot.campaign.runner as runner

    design = resolve_designs(spec, airframe, Path("unused"))[0]
    case = generate_cases(spec, [design], "af")[0]
    real = runner.simulate_closed_loop

    def diverging(*args, **kwargs):
        record = real(*args, **{**kwargs, "duration_s": 0.5})
        x = record.x.copy()
        x[-1, 0] = math.nan
        return dataclasses.replace(record, x=x)

    monkeypatch.setattr(runner, "simulate_closed_loop", diverging)
    row = run_case(case, design.gains, airframe, spec.settle_s, spec.metrics)
    assert "not finite" in row["error"] and row["steady_rms_error_m"] is None
    assert row["key"] == case.key and row["mass_scale"] == case.factors["mass_scale"]
    assert not passes(row, spec.thresholds) and severity(row, spec.thresholds) == math.inf


def test_a_missing_or_foreign_gain_file_names_the_design(tmp_path, airframe):
    missing = load_spec(
        write(tmp_path, SPEC.replace(str(GAINS / "direct-2int-paper.json"), "no.json"))
    )
    with pytest.raises(SpecError, match=r"\[designs.paper\]: gain file .*no.json: cannot read"):
        resolve_designs(missing, airframe, tmp_path)
    spec = load_spec(write(tmp_path, SPEC))
    with pytest.raises(SpecError, match=r"\[designs.ours\]: .*airframe"):
        resolve_designs(spec, airframe.scaled(mass=1.5), tmp_path)


def test_simulate_names_a_fc_loop_a_direct_design_cannot_fly(capsys):
    from quadpilot.cli import main

    argv = ["simulate", "--gains", str(GAINS / "direct-2int.json"), "--fc-loop", "px4"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "--fc-loop" in err and "direct" in err and "\n" not in err


def test_on_time_vision_is_flown_once_whatever_the_compensation(tmp_path, airframe):
    text = SPEC.replace("gust_scale = 2.0", "vision_latency_ms = [0.0, 50.0]\n"
                        "latency_compensation = [true, false]")  # fmt: skip
    spec = load_spec(write(tmp_path, text))
    cases = generate_cases(spec, resolve_designs(spec, airframe, tmp_path), "af")
    combos = {(c.factors["vision_latency_ms"], c.factors["latency_compensation"]) for c in cases}
    assert combos == {(0.0, True), (50.0, True), (50.0, False)}
    assert len(cases) == 2 * 2 * 2 * 3 * 3
