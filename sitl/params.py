"""The vehicle's parameter table: typed, range-checked, in a fixed order.

The order is the personality's, so PARAM_VALUE indices are stable for ground
stations.  A rejected set leaves the table unchanged and says why in one line.
"""

from __future__ import annotations

import math

from sitl.personality import ParamSpec


class ParamError(ValueError):
    """A parameter name or value the vehicle refuses."""


class ParamStore:
    """Current values of a personality's parameters."""

    def __init__(self, specs: tuple[ParamSpec, ...], overrides: dict[str, float] | None = None):
        self._specs = {s.name: s for s in specs}
        self._order = [s.name for s in specs]
        self._values = {s.name: s.default for s in specs}
        for name, value in (overrides or {}).items():
            self.set(name, value)
        unset = [n for n, v in self._values.items() if not math.isfinite(v)]
        if unset:
            raise ParamError(f"parameters without a value: {', '.join(unset)}")

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __len__(self) -> int:
        return len(self._order)

    def names(self) -> list[str]:
        return list(self._order)

    def index(self, name: str) -> int:
        return self._order.index(name)

    def name_at(self, index: int) -> str:
        if not 0 <= index < len(self._order):
            raise ParamError(f"param index {index} out of range 0..{len(self._order) - 1}")
        return self._order[index]

    def spec(self, name: str) -> ParamSpec:
        if name not in self._specs:
            raise ParamError(f"unknown parameter {name!r}")
        return self._specs[name]

    def set(self, name: str, value: float) -> float:
        """Set and return the stored value; raise ParamError (table unchanged) if refused."""
        spec = self.spec(name)
        value = float(value)
        if not math.isfinite(value):
            raise ParamError(f"{name} = {value!r}: must be finite")
        if not spec.min <= value <= spec.max:
            raise ParamError(f"{name} = {value:g}: outside [{spec.min:g}, {spec.max:g}]")
        self._values[name] = value
        return value
