"""Cases: designs × the grid's product × the random draws, each keyed by what it flies.

A case's key is a hash of everything its flight depends on (its factors, the
gain file's hash, the airframe's hash, the settle time, the kept metrics and
the quadpilot version), so ``--resume`` knows a finished case whatever order
or spec produced it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import shlex

import numpy as np

import quadpilot

from .designs import Design
from .spec import FACTORS, NO_FC_LOOP, CampaignSpec, RandomFactor

KEY_HEX_DIGITS = 16  # 64 bits: no collision in any campaign that fits a cluster


@dataclasses.dataclass(frozen=True)
class Case:
    design: str
    gains_sha256: str
    factors: dict[str, object]  # every factor of FACTORS, in its order
    key: str


def generate_cases(spec: CampaignSpec, designs: list[Design], airframe_sha256: str) -> list[Case]:
    """Every case of ``spec``, in a fixed order: design, then grid point, then draw;
    cases that differ only in what their flight does not have (a direct design's FC
    loop, on-time vision's compensation) once."""
    draws = _draws(spec)
    grid_names = list(spec.grid)
    cases: dict[str, Case] = {}
    for design in designs:
        for levels in itertools.product(*spec.grid.values()):
            for drawn in draws:
                values = {**spec.fixed, **dict(zip(grid_names, levels)), **drawn}
                if design.gains.interface == "direct":
                    values["fc_loop"] = NO_FC_LOOP
                if values["vision_latency_ms"] == 0:  # on time: nothing to compensate
                    values["latency_compensation"] = FACTORS["latency_compensation"].default
                factors = {name: values[name] for name in FACTORS}
                key = case_key(design, factors, spec, airframe_sha256)
                cases.setdefault(key, Case(design.name, design.gains_sha256, factors, key))
    return list(cases.values())


def _draws(spec: CampaignSpec) -> list[dict[str, object]]:
    """``spec.draws`` dicts of random values, drawn in a fixed order from ``spec.seed``."""
    rng = np.random.default_rng(spec.seed)
    names = sorted(spec.random)
    return [{n: _draw(rng, spec.random[n]) for n in names} for _ in range(spec.draws)]


def _draw(rng: np.random.Generator, dist: RandomFactor):
    if dist.kind == "uniform":
        return float(rng.uniform(*dist.values))
    if dist.kind == "integers":
        low, high = dist.values
        return int(rng.integers(low, high, endpoint=True))
    return dist.values[int(rng.integers(len(dist.values)))]


def case_key(design: Design, factors: dict, spec: CampaignSpec, airframe_sha256: str) -> str:
    doc = {
        "design": design.name,
        "gains_sha256": design.gains_sha256,
        "airframe_sha256": airframe_sha256,
        "factors": factors,
        "settle_s": spec.settle_s,
        "metrics": list(spec.metrics),
        "quadpilot": quadpilot.__version__,
    }
    blob = json.dumps(doc, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:KEY_HEX_DIGITS]


def simulate_argv(factors: dict, design: Design, spec: CampaignSpec) -> list[str]:
    """``quadpilot simulate`` arguments that fly this case alone and print its metrics."""
    argv = [
        "simulate",
        "--gains", shown_path(design.gains_path),
        "--interface", design.gains.interface,
        "--integrators", str(design.gains.n_integrators),
    ]  # fmt: skip
    if spec.airframe_path is not None:
        argv += ["--airframe", shown_path(spec.airframe_path)]
    for name, factor in FACTORS.items():  # campaign defaults are simulate's defaults
        argv += factor.simulate_args(factors[name])
    if spec.settle_s is not None:
        argv += ["--settle", repr(spec.settle_s)]
    return argv + ["--json"]


def simulate_command(factors: dict, design: Design, spec: CampaignSpec) -> str:
    return shlex.join(["quadpilot", *simulate_argv(factors, design, spec)])


def shown_path(path) -> str:
    """Relative to the working directory when below it, as a user would type it."""
    rel = os.path.relpath(path)
    return str(path) if rel.startswith("..") else rel
