"""A design to fly: a gain file checked against its airframe, or one designed now.

``load_design`` is what every command that flies calls with its flags;
``design_specs`` lists the designs ``quadpilot gains`` regenerates.  The
design pipeline (python-control) is imported only when a design is made.
"""

from __future__ import annotations

from quadpilot.errors import UserError
from quadpilot.gainfile import Gains, load_gains
from quadpilot.model.airframe import Airframe, load_airframe


def load_design(
    airframe_path: str | None = None,
    gains_path: str | None = None,
    *,
    interface: str = "direct",
    n_integrators: int = 2,
) -> tuple[Airframe, Gains]:
    """(airframe, gains): the gain file (which must be of this interface and integrator
    count, made for this airframe), or the design for the airframe made now."""
    airframe = load_airframe(airframe_path)
    if gains_path is None:
        from quadpilot.design.pipeline import design_gains

        return airframe, design_gains(airframe, interface=interface, n_integrators=n_integrators)
    gains = load_gains(gains_path, airframe_hash=airframe.content_hash())
    if gains.interface != interface or gains.n_integrators != n_integrators:
        raise UserError(
            f"gain file {gains_path} is {gains.interface} with {gains.n_integrators} "
            f"integrators, but interface {interface} with {n_integrators} integrators was "
            "asked for"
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
