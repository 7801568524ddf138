"""A design to fly: a gain file checked against its airframe, or one designed now.

``load_design`` is what every command that flies calls with its flags;
``gains_file`` turns ``--gains`` into a path (a file, or the name of a design
shipped with the package in ``SHIPPED_GAINS_DIR``); ``design_specs`` lists the
designs ``quadpilot gains`` regenerates.  The design pipeline (python-control)
is imported only when a design is made.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from quadpilot.errors import UserError
from quadpilot.gainfile import Gains, load_gains
from quadpilot.model.airframe import Airframe, load_airframe

# The checkout's gains/ (quadpilot/gains links to it), installed as package data.
SHIPPED_GAINS_DIR = Path(str(resources.files("quadpilot") / "gains"))
DEFAULT_INTERFACE, DEFAULT_INTEGRATORS = "direct", 2  # of a design made now


def shipped_designs() -> list[str]:
    """Names of the gain files shipped with the package."""
    return sorted(p.stem for p in SHIPPED_GAINS_DIR.glob("*.json"))


def gains_file(text: str | Path) -> Path:
    """The gain file ``--gains TEXT`` means: a path when TEXT ends in .json or has a
    directory in it, otherwise the shipped design of that name."""
    text = str(text)
    if text.endswith(".json") or "/" in text or "\\" in text:
        return Path(text)
    path = SHIPPED_GAINS_DIR / f"{text}.json"
    if not path.is_file():
        raise UserError(
            f"--gains {text}: no shipped design of that name (a file needs a path or "
            f".json; shipped: {', '.join(shipped_designs())})"
        )
    return path


def load_design(
    airframe_path: str | None = None,
    gains_path: str | Path | None = None,
    *,
    interface: str | None = None,
    n_integrators: int | None = None,
) -> tuple[Airframe, Gains]:
    """(airframe, gains): the gain file (made for this airframe; an ``interface`` or
    ``n_integrators`` given must be the file's), or the design for the airframe made
    now (by default direct, with 2 integrators)."""
    airframe = load_airframe(airframe_path)
    if gains_path is None:
        from quadpilot.design.pipeline import design_gains

        return airframe, design_gains(
            airframe,
            interface=interface or DEFAULT_INTERFACE,
            n_integrators=DEFAULT_INTEGRATORS if n_integrators is None else n_integrators,
        )
    gains = load_gains(gains_file(gains_path), airframe_hash=airframe.content_hash())
    if interface not in (None, gains.interface) or n_integrators not in (
        None,
        gains.n_integrators,
    ):
        raise UserError(
            f"gain file {gains_path} is {gains.interface} with {gains.n_integrators} "
            f"integrators, but interface {interface} with {n_integrators} integrators was "
            f"asked for (fly it with --interface {gains.interface} --integrators "
            f"{gains.n_integrators}, or without either)"
        )
    return airframe, gains


def design_specs(
    interface: str = "all", integrators: str = "all", heading: str = "all", model: str = "all"
) -> list[tuple[str, int, bool, str]]:
    """(interface, integrators, heading, model) of every design the choices ask for.

    Heading designs have two integrators; the paper's model is designed only
    for an interface whose default model is another, and without heading.
    """
    from quadpilot.design.names import DESIGN_MODEL

    interfaces = ("direct", "attitude") if interface == "all" else (interface,)
    ints = (0, 1, 2) if integrators == "all" else (int(integrators),)
    out = []
    for itf in interfaces:
        default = DESIGN_MODEL[itf]
        for n in ints:
            if model in ("default", "all"):
                if heading in ("no", "all"):
                    out.append((itf, n, False, default))
                if heading in ("yes", "all") and n == 2:
                    out.append((itf, n, True, default))
            if model in ("paper", "all") and default != "reduced" and heading != "yes":
                out.append((itf, n, False, "reduced"))
    return out
