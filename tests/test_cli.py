"""The command line: every subcommand explains itself, bad flags are one line."""

import subprocess
import sys

import pytest

from quadpilot.cli import COMMANDS, main


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert f"usage: quadpilot {command}" in out and len(out.splitlines()) > 3


@pytest.mark.parametrize(
    "argv, culprit",
    [
        (["simulate", "--settle", "-1"], "--settle"),
        (["simulate", "--integrators", "3"], "--integrators"),
        (["gains", "--loop-rate", "abc"], "--loop-rate"),
        (["simulate", "--no-such-flag"], "--no-such-flag"),
    ],
)
def test_bad_flag_is_one_line_with_status_2(argv, culprit, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert culprit in err and "\n" not in err


def test_console_entry_point_runs():
    done = subprocess.run(
        [sys.executable, "-m", "quadpilot", "--help"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0 and "simulate" in done.stdout


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "not-a-dir"
    path.write_text("x")
    return str(path)


@pytest.mark.parametrize(
    "argv, culprit",
    [
        (["demo", "--out", "{file}", "--duration", "1"], "--out"),
        (["fly", "--connect", "udpout:127.0.0.1:9", "--log", "{file}"], "--log"),
        (["report", "{file}.tlog"], "telemetry log"),
        (["report", "{binary}"], "not text"),
        (["report", "{file}"], "metadata"),
    ],
)
def test_bad_paths_are_one_line_with_status_2(argv, culprit, a_file, tmp_path, capsys):
    binary = tmp_path / "flight.csv"
    binary.write_bytes(b"\x00\x06\x3f\xfd\xfe\xff" * 10)
    argv = [a.format(file=a_file, binary=binary) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert culprit in err and "\n" not in err and "Traceback" not in err


@pytest.mark.parametrize(
    "argv, culprit",
    [
        (["fly", "--vehicle", "ardupilot", "--gains", "direct-2int", "--connect",
          "udpout:127.0.0.1:9"], "a direct design; ardupilot takes attitude"),
        (["fly", "--vehicle", "px4", "--interface", "direct", "--connect",
          "udpout:127.0.0.1:9"], "--interface direct: px4 does not accept it"),
        (["simulate", "--gains", "attitude-2int", "--integrators", "0", "--duration", "1"],
         "--interface attitude --integrators 2, or without either"),
    ],
)  # fmt: skip
def test_a_design_the_vehicle_or_the_file_cannot_fly_is_one_line(argv, culprit, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert culprit in err and "\n" not in err and "Traceback" not in err


def test_the_gain_file_gives_the_interface_and_the_integrators(capsys):
    """No --interface nor --integrators: the file's (the flags exist to check it)."""
    assert main(["simulate", "--gains", "attitude-0int", "--duration", "1", "--settle", "0"]) == 0
    assert capsys.readouterr().out.splitlines()[0].split()[1:] == ["attitude", "0-int"]
