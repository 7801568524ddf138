"""Gain files ship with the package and ``--gains NAME`` finds them.

The installed wheel itself is checked by scripts/check_install.sh (pip takes
minutes); here: the lookup, and that package data covers every file in gains/.
"""

import fnmatch
import tomllib

import pytest
from conftest import GAINS_DIR, REPO

from quadpilot.cli import main
from quadpilot.designs import SHIPPED_GAINS_DIR, gains_file, load_design, shipped_designs
from quadpilot.errors import UserError


def test_shipped_directory_is_the_checkouts_gains():
    assert SHIPPED_GAINS_DIR.resolve() == GAINS_DIR.resolve()
    assert set(shipped_designs()) == {p.stem for p in GAINS_DIR.glob("*.json")}


def test_package_data_covers_every_gain_file_and_report():
    patterns = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"
    ]["quadpilot"]
    files = [f"gains/{p.name}" for p in GAINS_DIR.iterdir() if not p.name.startswith(".")]
    assert files
    missed = [f for f in files if not any(fnmatch.fnmatch(f, pat) for pat in patterns)]
    assert missed == []


def test_a_name_is_the_shipped_design():
    path = gains_file("attitude-2int")
    assert path == SHIPPED_GAINS_DIR / "attitude-2int.json"
    _, gains = load_design(None, "attitude-2int", interface="attitude", n_integrators=2)
    assert (gains.interface, gains.n_integrators) == ("attitude", 2)


@pytest.mark.parametrize("text", ["attitude-2int.json", "gains/attitude-2int", "./x"])
def test_a_path_stays_a_path(text):
    assert str(gains_file(text)) == str(type(SHIPPED_GAINS_DIR)(text))


def test_an_unknown_name_lists_the_shipped_ones():
    with pytest.raises(UserError, match="no shipped design.*attitude-2int.*direct-2int"):
        gains_file("attitude-9int")


def test_the_wrong_interface_says_which_flags_fly_it():
    with pytest.raises(UserError, match="--interface attitude --integrators 2"):
        load_design(None, "attitude-2int", interface="direct", n_integrators=2)


def test_gains_list_names_every_shipped_design(capsys):
    assert main(["gains", "--list"]) == 0
    out = capsys.readouterr().out
    assert str(SHIPPED_GAINS_DIR) in out
    assert all(f"  {name}\n" in out for name in shipped_designs())
