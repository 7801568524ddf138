"""Design names, models and tunings: what ``quadpilot gains`` writes, without the math.

Kept apart from the pipeline so that listing or naming designs does not
import python-control.  Designs are named ``<interface>-<n>int[-heading]``
plus a suffix for a model other than the interface's default and one for a
tuning other than the default.
"""

from __future__ import annotations

DEFAULT_LOOP_RATE_HZ = 100.0
# Faster than a flight controller takes setpoints over MAVLink; the delayed design
# model grows by one input per period of the FC's latency, so 1e9 Hz cannot be made.
MAX_LOOP_RATE_HZ = 1000.0

# Design models: "reduced" is the paper's 11 states (12 with ψ), the rotor speeds
# residualized; "rotors" keeps the four rotor speeds and their 5 ms lag (15 / 16
# states).  Each interface has a default; the direct interface's paper model stays
# designed as ``direct-<n>int-paper``, the reproduction of the paper itself.
MODELS = ("reduced", "rotors")
DESIGN_MODEL = {"direct": "rotors", "attitude": "reduced"}
# Tunings: "default", and for the attitude interface also "bryson" — the paper's
# weights and limits the attitude designs had before they were made robust, kept as
# ``attitude-2int-bryson`` for comparison.
TUNINGS = ("default", "bryson")
TUNING_SUFFIX = {"default": "", "bryson": "-bryson"}
# Name suffix of a design on a model that is not its interface's default.
MODEL_SUFFIX = {"reduced": "-paper", "rotors": "-rotors"}


def design_name(
    interface: str,
    n_integrators: int,
    heading: bool,
    model: str | None = None,
    tuning: str = "default",
) -> str:
    name = f"{interface}-{n_integrators}int" + ("-heading" if heading else "")
    model = model or DESIGN_MODEL[interface]
    name += "" if model == DESIGN_MODEL[interface] else MODEL_SUFFIX[model]
    return name + TUNING_SUFFIX[tuning]


# Designs ``quadpilot gains`` also writes, beside the defaults, for comparison:
# (interface, integrators, heading, model, tuning).
COMPARISON_DESIGNS = (("attitude", 2, False, "reduced", "bryson"),)
