"""The campaign file: a TOML spec of designs, factors, metrics and thresholds.

    [campaign]                 # all optional
    name = "robustness"        # default: the file's stem
    airframe = "my.toml"       # default: the shipped Hummingbird
    settle_s = 10.0            # steady window start (simulate --settle); default: after
                               # the transient
    metrics = ["steady_rms_error_m", ...]   # columns to keep; default: every metric
    draws = 100                # random draws, needed when a factor is random
    seed = 0                   # seed of the draws

    [designs.ours]             # one table per design: a gain file ...
    gains = "../gains/direct-2int.json"
    [designs.attitude]         # ... or design options for design_gains
    interface = "attitude"     # integrators, heading, model, loop_rate_hz also allowed

    [factors]                  # each factor not named here keeps its default
    mass_scale = [0.8, 1.0, 1.2]            # a list: a grid axis
    seed = { integers = [0, 999] }          # a table: one random draw per draw index
    inertia_scale = { uniform = [0.8, 1.2] }
    trajectory = "spiral"                   # a value: fixed
    fc_loop = ["emulated", "ardupilot", "px4"]  # `quadpilot campaign --help` lists
    vision_latency_ms = { choice = [0.0, 50.0] }    # every factor and its default

    [thresholds]               # a case passes when every metric is at or below its limit
    steady_rms_error_m = 0.02

    [summary]                  # all optional
    worst = 5                  # how many worst cases to list per design
    map = ["mass_scale", "inertia_scale"]   # the two factors of the pass/fail map
    error_metric = "steady_rms_error_m"     # y axis of the error plots; default: the first
                                            # threshold's metric

Cases are designs × the grid's product × the draws; draw i has the same
random values for every design and grid point, so designs are compared on
the same flights.  A direct design flies no FC attitude loop: its cases
have ``fc_loop = "none"`` and are flown once whatever the fc_loop levels;
likewise on-time vision (no latency) has ``latency_compensation = true``.
Paths are relative to the spec file; a ``file:`` trajectory is read where
the flight runs, relative to its working directory.
Every mistake is a one-line ``SpecError`` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable
from pathlib import Path

from quadpilot.metrics import TrackingMetrics
from quadpilot.model.fc_loop import BUILTINS as FC_BUILTINS
from quadpilot.reference.base import TrajectoryError
from quadpilot.reference.spec import parse_trajectory


class SpecError(ValueError):
    """A campaign file that cannot be run as written; the message is one line."""


def _number(value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{value!r} is not a number")
    if not math.isfinite(value):
        raise ValueError(f"{value!r} is not finite")
    return float(value)


def _positive(value) -> float:
    value = _number(value)
    if value <= 0:
        raise ValueError(f"{value!r} must be > 0")
    return value


def _non_negative(value) -> float:
    value = _number(value)
    if value < 0:
        raise ValueError(f"{value!r} must be >= 0")
    return value


def _seed(value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{value!r} must be an integer >= 0")
    return value


def _noise(value) -> str:
    if value not in ("none", "paper"):
        raise ValueError(f"{value!r} must be 'none' or 'paper'")
    return value


def _trajectory(value) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{value!r} is not a trajectory spec string")
    try:
        parse_trajectory(value)
    except TrajectoryError as exc:
        raise ValueError(str(exc)) from None
    return value


def _switch(value) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{value!r} must be true or false")
    return value


def _start(value) -> str:
    from quadpilot.closedloop import STARTS  # the flight's own list; imported when used

    if value not in STARTS:
        raise ValueError(f"{value!r} must be one of {', '.join(map(repr, STARTS))}")
    return value


def _fc_loop(value) -> str:
    if value not in FC_BUILTINS:
        raise ValueError(
            f"{value!r} must be a built-in FC loop ({', '.join(FC_BUILTINS)}); "
            "an FC-loop file is not a campaign factor"
        )
    return value


@dataclasses.dataclass(frozen=True)
class Factor:
    """One campaign factor: its default, its check, the simulate option that sets it."""

    default: object
    parse: Callable[[object], object]  # the value, normalised; ValueError saying why not
    simulate_flag: str  # `quadpilot simulate` option reproducing it
    help: str

    def simulate_args(self, value) -> list[str]:
        """The option reproducing ``value``: none at the default (simulate's default too);
        a switch factor (true by default) is the bare flag when false; a float is its
        repr, the shortest text that parses back to the same double."""
        if value == self.default or value == NO_FC_LOOP:  # "none": simulate's default too
            return []
        if isinstance(self.default, bool):
            return [self.simulate_flag]
        return [self.simulate_flag, repr(value) if isinstance(value, float) else str(value)]


# The factor table: a new factor is one line here plus one in runner.flight_arguments.
FACTORS: dict[str, Factor] = {
    "mass_scale": Factor(1.0, _positive, "--mass-scale", "vehicle mass / design mass"),
    "inertia_scale": Factor(1.0, _positive, "--inertia-scale", "vehicle inertia / design inertia"),
    "noise": Factor("none", _noise, "--noise", "'none' or 'paper' (sensor noise and gusts)"),
    "seed": Factor(0, _seed, "--seed", "noise seed"),
    "gust_scale": Factor(1.0, _non_negative, "--gust-scale", "multiplies the paper's gust std"),
    "vision_latency_ms": Factor(0.0, _non_negative, "--vision-latency-ms",
                                "vision arrives this late, stamped with its capture time"),
    "latency_compensation": Factor(True, _switch, "--no-latency-compensation",
                                   "fuse late vision at its capture time (false: on arrival)"),
    "fc_loop": Factor("emulated", _fc_loop, "--fc-loop",
                      "the FC's attitude loop flying an attitude design: "
                      f"{', '.join(FC_BUILTINS)}"),
    "start_heading_deg": Factor(0.0, _number, "--start-yaw", "heading at the start, deg"),
    "start": Factor("hover", _start, "--start", "'hover' at the start point or 'ground'"),
    "takeoff_alt_m": Factor(1.0, _positive, "--takeoff-alt", "from the ground: climb this high"),
    "trajectory": Factor("spiral", _trajectory, "--trajectory",
                         "a --trajectory spec (a heading reference too: spiral:yaw=path)"),
    "duration_s": Factor(30.0, _positive, "--duration", "flight length, s"),
}  # fmt: skip
# The fc_loop of a direct design's cases: it flies the rotors, no FC attitude loop.
NO_FC_LOOP = "none"
RANDOM_KINDS = ("uniform", "integers", "choice")
METRICS = tuple(f.name for f in dataclasses.fields(TrackingMetrics))
# Metrics with one value per input channel (tables give them a column each).
PER_INPUT_METRICS = frozenset(
    f.name for f in dataclasses.fields(TrackingMetrics) if "tuple" in str(f.type)
)
SCALAR_METRICS = tuple(m for m in METRICS if m not in PER_INPUT_METRICS)
DESIGN_OPTIONS = ("interface", "integrators", "heading", "model", "loop_rate_hz")
DEFAULT_WORST = 5


@dataclasses.dataclass(frozen=True)
class RandomFactor:
    """``uniform = [low, high]``, ``integers = [low, high]`` (both inclusive) or ``choice``."""

    kind: str
    values: tuple  # (low, high) or the choices


@dataclasses.dataclass(frozen=True)
class DesignSpec:
    """A design as written: a gain file path, or options for ``design_gains``."""

    name: str
    gains_path: Path | None
    options: dict  # design_gains keywords (interface, n_integrators, ...); empty with a file


@dataclasses.dataclass(frozen=True)
class CampaignSpec:
    path: Path
    name: str
    airframe_path: Path | None
    settle_s: float | None
    metrics: tuple[str, ...]
    draws: int
    seed: int
    designs: tuple[DesignSpec, ...]
    fixed: dict[str, object]  # factor -> value, every factor not varied
    grid: dict[str, tuple]  # factor -> levels, in FACTORS order
    random: dict[str, RandomFactor]
    thresholds: dict[str, float]
    worst: int
    map_factors: tuple[str, str] | None
    error_metric: str

    @property
    def varied(self) -> tuple[str, ...]:
        """The factors that take more than one value, in FACTORS order."""
        return tuple(n for n in FACTORS if n in self.grid or n in self.random)


class _Reader:
    """Builds one-line errors that name the file and the key."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, where: str, why: str):
        raise SpecError(f"campaign spec {self.path}: {where}: {why}")

    def table(self, doc: dict, name: str, known: tuple[str, ...] | None) -> dict:
        value = doc.get(name, {})
        if not isinstance(value, dict):
            self.fail(f"[{name}]", "must be a table")
        if known is not None:
            self.keys(f"[{name}]", value, known)
        return value

    def keys(self, where: str, table: dict, known: tuple[str, ...]) -> None:
        for key in table:
            if key not in known:
                self.fail(where, f"unknown key {key!r} (expected one of {', '.join(known)})")

    def check(self, where: str, parse: Callable, value):
        try:
            return parse(value)
        except ValueError as exc:
            self.fail(where, str(exc))


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and check a campaign file; see the module docstring for its keys."""
    path = Path(path)
    r = _Reader(path)
    try:
        doc = tomllib.loads(path.read_text())
    except OSError as exc:
        raise SpecError(f"campaign spec {path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"campaign spec {path}: not valid TOML: {exc}") from None
    r.keys("top level", doc, ("campaign", "designs", "factors", "thresholds", "summary"))
    base = path.parent
    camp = r.table(doc, "campaign", ("name", "airframe", "settle_s", "metrics", "draws", "seed"))
    name = camp.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        r.fail("[campaign] name", f"{name!r} must be a non-empty string")
    airframe = camp.get("airframe")
    if airframe is not None and not isinstance(airframe, str):
        r.fail("[campaign] airframe", f"{airframe!r} must be a path string")
    settle_s = camp.get("settle_s")
    if settle_s is not None:
        settle_s = r.check("[campaign] settle_s", _non_negative, settle_s)
    metrics = _metrics(r, camp.get("metrics", list(METRICS)))
    fixed, grid, random = _factors(r, r.table(doc, "factors", None))
    draws = camp.get("draws")
    if random and draws is None:
        r.fail("[campaign] draws", f"needed for the random factors {', '.join(random)}")
    if draws is not None:
        if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
            r.fail("[campaign] draws", f"{draws!r} must be an integer >= 1")
        if not random:
            r.fail("[campaign] draws", "given, but no factor is random")
    seed = r.check("[campaign] seed", _seed, camp.get("seed", 0))
    _check_durations(r, settle_s, fixed, grid, random)
    thresholds = _thresholds(r, r.table(doc, "thresholds", None), metrics)
    summ = r.table(doc, "summary", ("worst", "map", "error_metric"))
    worst = summ.get("worst", DEFAULT_WORST)
    if isinstance(worst, bool) or not isinstance(worst, int) or worst < 0:
        r.fail("[summary] worst", f"{worst!r} must be an integer >= 0")
    error_metric = summ.get("error_metric", next(iter(thresholds)))
    if error_metric not in SCALAR_METRICS or error_metric not in metrics:
        r.fail("[summary] error_metric", f"{error_metric!r} is not one of the kept metrics")
    return CampaignSpec(
        path=path,
        name=name,
        airframe_path=None if airframe is None else base / airframe,
        settle_s=settle_s,
        metrics=metrics,
        draws=draws or 1,
        seed=seed,
        designs=_designs(r, doc.get("designs"), base),
        fixed=fixed,
        grid=grid,
        random=random,
        thresholds=thresholds,
        worst=worst,
        map_factors=_map(r, summ.get("map"), (*grid, *random)),
        error_metric=error_metric,
    )


def _metrics(r: _Reader, names) -> tuple[str, ...]:
    if not isinstance(names, list) or not names:
        r.fail("[campaign] metrics", "must be a non-empty list of metric names")
    for name in names:
        if name not in METRICS:
            r.fail("[campaign] metrics", f"unknown metric {name!r} (expected {', '.join(METRICS)})")
    if len(set(names)) != len(names):
        r.fail("[campaign] metrics", "a metric is listed twice")
    return tuple(names)


def _factors(r: _Reader, table: dict):
    fixed = {name: f.default for name, f in FACTORS.items()}
    grid: dict[str, tuple] = {}
    random: dict[str, RandomFactor] = {}
    for name, value in table.items():
        where = f"[factors] {name}"
        if name not in FACTORS:
            r.fail(where, f"unknown factor (expected one of {', '.join(FACTORS)})")
        parse = FACTORS[name].parse
        if isinstance(value, list):
            if not value:
                r.fail(where, "an empty list has no levels")
            levels = tuple(r.check(where, parse, v) for v in value)
            if len(set(levels)) != len(levels):
                r.fail(where, "a level is listed twice")
            grid[name] = levels
            del fixed[name]
        elif isinstance(value, dict):
            random[name] = _random(r, where, parse, value)
            del fixed[name]
        else:
            fixed[name] = r.check(where, parse, value)
    order = list(FACTORS)
    return fixed, dict(sorted(grid.items(), key=lambda kv: order.index(kv[0]))), random


def _random(r: _Reader, where: str, parse, table: dict) -> RandomFactor:
    if len(table) != 1 or next(iter(table)) not in RANDOM_KINDS:
        r.fail(where, f"a random factor is one of {{ {' | '.join(RANDOM_KINDS)} = [...] }}")
    kind, values = next(iter(table.items()))
    if not isinstance(values, list) or not values:
        r.fail(where, f"{kind} needs a non-empty list")
    values = tuple(r.check(where, parse, v) for v in values)
    if kind == "choice":
        return RandomFactor(kind, values)
    if len(values) != 2 or not values[0] < values[1]:
        r.fail(where, f"{kind} needs [low, high] with low < high")
    if kind == "integers" and not all(isinstance(v, int) for v in values):
        r.fail(where, "integers needs integer bounds")
    if kind == "uniform" and not all(isinstance(v, float) for v in values):
        r.fail(where, "uniform draws numbers; use choice for other values")
    return RandomFactor(kind, values)


def _check_durations(r: _Reader, settle_s, fixed, grid, random) -> None:
    """Every flight must outlast the settle time, or its steady window is empty."""
    if settle_s is None:
        return
    if "duration_s" in random:
        durations = random["duration_s"].values
    else:
        durations = grid.get("duration_s", (fixed.get("duration_s"),))
    shortest = min(durations)
    if shortest <= settle_s:
        r.fail("[factors] duration_s", f"{shortest!r} s is not longer than settle_s {settle_s!r}")


def _thresholds(r: _Reader, table: dict, metrics: tuple[str, ...]) -> dict[str, float]:
    if not table:
        r.fail("[thresholds]", "name at least one metric and its limit")
    out = {}
    for name, limit in table.items():
        where = f"[thresholds] {name}"
        if name not in SCALAR_METRICS:
            r.fail(where, f"unknown metric (expected one of {', '.join(SCALAR_METRICS)})")
        if name not in metrics:
            r.fail(where, "is not among [campaign] metrics")
        out[name] = r.check(where, _positive, limit)
    return out


def _designs(r: _Reader, table, base: Path) -> tuple[DesignSpec, ...]:
    if not isinstance(table, dict) or not table:
        r.fail("[designs]", 'name at least one design, e.g. [designs.ours] gains = "..."')
    out = []
    for name, entry in table.items():
        where = f"[designs.{name}]"
        if not isinstance(entry, dict):
            r.fail(where, "must be a table")
        r.keys(where, entry, ("gains", *DESIGN_OPTIONS))
        if "gains" in entry:
            if len(entry) > 1:
                r.fail(where, "give a gain file or design options, not both")
            if not isinstance(entry["gains"], str):
                r.fail(f"{where} gains", f"{entry['gains']!r} must be a path string")
            out.append(DesignSpec(name, base / entry["gains"], {}))
        else:
            out.append(DesignSpec(name, None, _design_options(r, where, entry)))
    return tuple(out)


def _design_options(r: _Reader, where: str, entry: dict) -> dict:
    """The options as design_gains keywords; values design_gains itself rejects fail later."""
    checks = {
        "interface": (lambda v: v in ("direct", "attitude"), "'direct' or 'attitude'"),
        "integrators": (lambda v: v in (0, 1, 2) and not isinstance(v, bool), "0, 1 or 2"),
        "heading": (lambda v: isinstance(v, bool), "true or false"),
        "model": (lambda v: v in ("reduced", "rotors"), "'reduced' or 'rotors'"),
        "loop_rate_hz": (lambda v: _is_positive(v), "a number > 0"),
    }
    options = {}
    for key, value in entry.items():
        ok, expected = checks[key]
        if not ok(value):
            r.fail(f"{where} {key}", f"{value!r} must be {expected}")
        options["n_integrators" if key == "integrators" else key] = value
    if "loop_rate_hz" in options:
        options["loop_rate_hz"] = float(options["loop_rate_hz"])
    return options


def _is_positive(value) -> bool:
    try:
        _positive(value)
    except ValueError:
        return False
    return True


def _map(r: _Reader, value, varied: tuple[str, ...]) -> tuple[str, str] | None:
    if value is None:
        return tuple(varied[:2]) if len(varied) >= 2 else None
    if not isinstance(value, list) or len(value) != 2 or value[0] == value[1]:
        r.fail("[summary] map", f"{value!r} must name two different factors")
    for name in value:
        if name not in varied:
            r.fail("[summary] map", f"{name!r} is not a varied factor ({', '.join(varied)})")
    return tuple(value)
