"""Walk every command's --help: each listed option exists and is run once.

The options are read from the help text (what a user sees), not from the
parser. Each is given a plausible value and a deliberately bad one. The
commands that finish in a second in process (simulate with a shipped gain
file, gains on one design, sitl on the fast clock) are run for real with the
plausible value, motions once with all of them; the others (they need a
vehicle or a log) are parsed, and their bad values run, since a bad value must
be refused before anything waits for a vehicle. A bad value ends in one line
and status 2, never a traceback. Bad output paths and logs for report and
identify need a real log: tests/test_demo.py and tests/test_identify.py run
them.
"""

import functools
import logging
import re
import subprocess
import sys
from pathlib import Path

import pytest

from quadpilot.cli import COMMANDS, build_parser, main
from quadpilot.model.airframe import default_airframe_path

AIRFRAME = str(default_airframe_path())
NOWHERE = "/nonexistent/quadpilot-test"
UNWRITABLE_DIR = "/proc/quadpilot-test"  # not even root may make a directory in /proc
# A key for tests only (64 hex digits, known to everyone): never give it to a vehicle.
SIGNING_KEY = str(Path(__file__).resolve().parent / "data" / "test-signing.key")
OPTION_LINE = re.compile(r"^  (?:-\w, )?(--[a-z][\w-]*)(?: (\S+))?")

# The required arguments each command needs before any option.
REQUIRED = {
    "fly": ["--connect", "udpout:127.0.0.1:9"],
    "preflight": ["--connect", "udpout:127.0.0.1:9"],
    "report": ["{tmp}/flight.csv"],
    "identify": ["{tmp}/flight.csv"],
    "campaign": ["{tmp}/campaign.toml"],
}
# Commands run for real with each plausible value, after these arguments.
RUN = {
    # the attitude design: every simulate option applies to it (--fc-loop among them)
    "simulate": [
        "--gains",
        "attitude-2int",
        "--interface",
        "attitude",
        "--duration",
        "0.3",
        "--json",
        "--trajectory",
        "hold",
    ],  # fmt: skip
    "gains": [
        "--interface",
        "attitude",
        "--integrators",
        "0",
        "--heading",
        "no",
        "--model",
        "default",
        "--no-report",
        "--out",
        "{tmp}/gains",
    ],  # fmt: skip
    "sitl": [
        "--clock",
        "fast",
        "--duration",
        "0.2",
        "--connect",
        "udpin:127.0.0.1:0",
        "--lockstep-wait-s",
        "0.01",
    ],  # fmt: skip
}
# A plausible value per option ((command, option) first, then option).
PLAUSIBLE = {
    "--airframe": AIRFRAME, "--trajectory": "hold:z=-1", "--integrators": "2",
    "--interface": "direct", "--gains": "direct-2int", "--duration": "0.3", "--settle": "0",
    "--tilt-limit": "20", "--max-speed": "0.4", "--takeoff-alt": "0.5", "--noise": "paper",
    "--seed": "7", "--start": "hover", "--start-yaw": "30", "--vision-latency-ms": "20",
    "--mass-scale": "1.1", "--inertia-scale": "0.9", "--gust-scale": "0.5",
    "--connect": "udpin:127.0.0.1:0", "--vehicle": "px4", "--vehicle-id": "1,1",
    "--vision-id": "1,197", "--vision-timeout": "0.5", "--log": "{tmp}/log",
    "--preflight-window": "0", "--window": "0", "--out": "{tmp}/out", "--fc-loop": "px4",
    "--loop-rate": "50", "--heading": "no", "--model": "default", "--speed": "0.2",
    "--dt": "0.005", "--ready-file": "{tmp}/ready.json", "--clock": "realtime",
    "--physics-dt-ms": "2", "--start-ned": "0,0,-1", "--start-yaw-deg": "45", "--wind": "paper",
    "--rate": "ATTITUDE=50", "--vision-drop-pct": "10", "--setpoint-timeout-s": "1",
    "--land-delay-s": "2", "--lockstep-wait-s": "0.01", "--param": "SP_TIMEOUT_S=1",
    "--personality": "px4", "--sysid": "2", "--log-level": "warning", "--name": "mine",
    "--scheduler": "tcp://127.0.0.1:8786", "--workers": "1", "--format": "csv",
    "--batch-size": "2", "--filter": "steady", "--liftoff-delay": "1", "--allow-sysid": "42",
    "--signing-key": SIGNING_KEY,
    ("gains", "--interface"): "attitude", ("gains", "--integrators"): "0",
    ("sitl", "--duration"): "0.2", ("sitl", "--connect"): "udpin:127.0.0.1:0",
    ("sitl", "--rate"): "VISION_POSITION_ESTIMATE=50", ("sitl", "--start-ned"): "1,2,0",
    ("sitl", "--start"): "ground",
    ("sitl", "--clock"): "fast", ("sitl", "--personality"): "ardupilot",
    ("sitl", "--setpoint-timeout-s"): "1", ("sitl", "--param"): "VIS_LATENCY_MS=10",
    ("sitl", "--land-delay-s"): "2", ("simulate", "--start"): "ground",
    ("preflight", "--gains"): "attitude-2int", ("simulate", "--gains"): "attitude-2int",
    ("simulate", "--interface"): "attitude",
}  # fmt: skip
# A bad value per option, refused in one line with status 2.
BAD = {
    "--airframe": NOWHERE, "--trajectory": "zigzag", "--gains": "no-such-design",
    "--duration": "-1", "--settle": "nan", "--tilt-limit": "90", "--max-speed": "0",
    "--takeoff-alt": "1e9", "--seed": "-1", "--start-yaw": "inf", "--vision-latency-ms": "1e9",
    "--mass-scale": "0", "--inertia-scale": "-2", "--gust-scale": "-1", "--connect": "bogus:1",
    "--vehicle-id": "0,1", "--vision-id": "1", "--vision-timeout": "0", "--log": UNWRITABLE_DIR,
    "--preflight-window": "-1", "--window": "nan", "--out": UNWRITABLE_DIR,
    "--fc-loop": "no-such-loop", "--loop-rate": "1e9", "--speed": "-1", "--dt": "1",
    "--ready-file": f"{UNWRITABLE_DIR}/ready.json", "--physics-dt-ms": "nan",
    "--start-ned": "1,2", "--start-yaw-deg": "nan", "--rate": "ATTITUDE=fast",
    "--vision-drop-pct": "200", "--setpoint-timeout-s": "nan", "--land-delay-s": "-1",
    "--lockstep-wait-s": "nan", "--param": "NO_SUCH_PARAM=1", "--sysid": "256",
    "--workers": "0", "--batch-size": "-3", "--integrators": "3", "--liftoff-delay": "-1",
    "--allow-sysid": "0", "--signing-key": NOWHERE,
    ("demo", "--duration"): "0",
}  # fmt: skip
# Options whose bad value cannot be refused before a real log or spec is read.
NEEDS_INPUT = {("report", "--out"), ("identify", "--out"),
               ("identify", "--airframe"), ("identify", "--name"), ("campaign", "--scheduler"),
               ("campaign", "--out")}  # fmt: skip
# Options of a RUN command that are only parsed here, and why.
PARSE_ONLY = {("sitl", "--lockstep"): "holds its clock until a client answers (test_sitl_lockstep)"}


def listed_options(text: str) -> dict[str, str | None]:
    """option → its metavar (None for a flag), as the help's options section shows them."""
    section = text.split("options:", 1)[1]
    found = {}
    for line in section.splitlines():
        m = OPTION_LINE.match(line)
        if m and m.group(1) != "--help":
            found[m.group(1)] = m.group(2)
    return found


def _help_text(command: str, capsys) -> str:
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    return capsys.readouterr().out


def _cases():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for command in sorted(COMMANDS):
        for action in sub.choices[command]._actions:
            for option in action.option_strings:
                if option.startswith("--") and option != "--help":
                    yield command, option


CASES = sorted(set(_cases()))


def _value(table, command, option):
    return table.get((command, option), table.get(option))


def _fill(argv, tmp_path):
    return [a.format(tmp=tmp_path) for a in argv]


@pytest.fixture
def logger_levels():
    """A command run in process sets logger levels; put them back for the next test."""
    loggers = [logging.getLogger(), *map(logging.getLogger, list(logging.root.manager.loggerDict))]
    saved = [(lg, lg.level) for lg in loggers]
    yield
    for lg, level in saved:
        lg.setLevel(level)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_lists_exactly_the_options_it_takes(command, capsys):
    listed = listed_options(_help_text(command, capsys))
    taken = {opt for cmd, opt in CASES if cmd == command}
    assert set(listed) == taken
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    for action in sub._actions:
        if action.choices and action.option_strings:
            shown = listed[action.option_strings[-1]]
            assert shown == "{" + ",".join(map(str, action.choices)) + "}"


def test_every_option_has_a_plausible_and_a_bad_value():
    flags = {(c, o) for c, o in CASES if _takes_no_value(c, o)}
    missing = [(c, o) for c, o in CASES if (c, o) not in flags and _value(PLAUSIBLE, c, o) is None]
    assert missing == []
    unbad = [(c, o) for c, o in CASES if (c, o) not in flags | NEEDS_INPUT
             and _value(BAD, c, o) is None and not _choices(c, o)]  # fmt: skip
    assert unbad == []


@functools.cache
def _subparser(command):
    parser = build_parser()
    return next(a for a in parser._actions if a.dest == "command").choices[command]


def _action(command, option):
    sub = _subparser(command)
    return next(a for a in sub._actions if option in a.option_strings)


def _takes_no_value(command, option) -> bool:
    return _action(command, option).nargs == 0


def _choices(command, option):
    return _action(command, option).choices


def _run(argv, capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.err


@pytest.mark.parametrize("command, option", CASES, ids=[f"{c} {o}" for c, o in CASES])
def test_each_option_once_with_a_plausible_value(command, option, tmp_path, capsys,
                                                 logger_levels):  # fmt: skip
    value = [] if _takes_no_value(command, option) else [_value(PLAUSIBLE, command, option)]
    argv = _fill([command, *REQUIRED.get(command, []), *RUN.get(command, []), option, *value],
                 tmp_path)  # fmt: skip
    if command not in RUN or (command, option) in PARSE_ONLY:
        build_parser().parse_args(argv)  # no SystemExit: the value is one the help allows
        return
    code, err = _run(argv, capsys)
    assert "Traceback" not in err
    # gains --check compares with an empty --out: it names the missing files, status 1
    assert code == (1 if (command, option) == ("gains", "--check") else 0), err


BAD_CASES = [(c, o) for c, o in CASES if not _takes_no_value(c, o)
             and (c, o) not in NEEDS_INPUT
             and (_value(BAD, c, o) is not None or _choices(c, o))]  # fmt: skip


@pytest.mark.parametrize("command, option", BAD_CASES, ids=[f"{c} {o}" for c, o in BAD_CASES])
def test_each_option_once_with_a_bad_value(command, option, tmp_path, capsys, logger_levels):
    bad = _value(BAD, command, option) or "bogus"
    base = _fill([*REQUIRED.get(command, []), *RUN.get(command, [])], tmp_path)
    argv = [command, *base, option, bad]
    code, err = _run(argv, capsys)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert "Traceback" not in err and len(lines) >= 1
    assert lines[-1].startswith(f"quadpilot {command}: ") and "error" in lines[-1]
    # a command's own start-up lines may come before, never a second error line
    assert sum("error" in line for line in lines) == 1


def test_motions_with_every_option_at_once(tmp_path, capsys):
    """motions draws five PNGs a run, so its options are run together, once."""
    argv = ["motions"]
    for command, option in CASES:
        if command == "motions":
            argv += [option, _value(PLAUSIBLE, command, option)]
    code, err = _run(_fill(argv, tmp_path), capsys)
    assert code == 0 and "Traceback" not in err, err
    assert len(list((tmp_path / "out").glob("*.png"))) == 5


def test_python_m_sitl_is_quadpilot_sitl():
    done = subprocess.run([sys.executable, "-m", "sitl", "--help"], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0
    assert listed_options(done.stdout) == listed_options(
        subprocess.run(
            [sys.executable, "-m", "quadpilot", "sitl", "--help"],
            capture_output=True,
            text=True,
            timeout=120,
        ).stdout  # fmt: skip
    )
    bad = subprocess.run([sys.executable, "-m", "sitl", "--seed", "-1"], capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
