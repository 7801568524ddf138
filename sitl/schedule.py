"""When each stream is due, in physics steps; delayed vision; a stack's ATTITUDE grid.

Every stream of the personality has its own due step.  By default a stream
at rate f is due every 1/f of simulated time, exact to one physics step
(a late emission does not shift the next).  A stack with an
``AttitudeTiming`` (PX4) sends its attitude streams in real time as its
MAVLink thread does: the emission is at the first loop check past the
interval with a sample newer than the last one sent, stamped with that
sample's grid time (see sitl.personality.AttitudeTiming).  In lockstep and
fast clocks the attitude streams keep exact periods: the lockstep tick has
to be regular for exact numbers, so the grid applies in real time only.

Vision samples may be held back by VIS_LATENCY_MS: ``delay`` queues a built
message for a later step, ``pop_delayed`` returns what falls due.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

_GRID_TOL_S = 1e-9


class Scheduler:
    """Due steps of the personality's streams (mutable runtime state)."""

    def __init__(self, streams, params, dt_s: float, timing=None, seed: int = 0):
        self.streams = list(streams)  # sitl.streams.Stream, in emission order
        self.params = params
        self.dt_s = dt_s
        self.timing = timing  # AttitudeTiming or None
        self._rng = np.random.default_rng(seed)
        self._due_s = {s.name: 0.0 for s in self.streams}
        self._due_step = {s.name: 0 for s in self.streams}
        self._stamp_s: dict[str, float] = {}  # attitude streams on a grid: stamp of the next send
        self.last_stamp_s: dict[str, float] = {}  # stamp of the last sample sent, per stream
        self._delayed: list[tuple[int, int, object]] = []  # (due step, order, payload)
        self._delayed_count = 0

    def rate_hz(self, stream) -> float:
        return self.params[stream.rate_param]

    def next_step(self, step: int) -> int:
        due = min(self._due_step.values(), default=math.inf)
        if self._delayed:
            due = min(due, self._delayed[0][0])
        return max(due, step + 1)

    def restart(self, t_s: float) -> None:
        """Every stream due now (a boot)."""
        for s in self.streams:
            self._set_due(s.name, t_s if self.rate_hz(s) > 0 else math.inf)
        self._stamp_s.clear()
        self.last_stamp_s.clear()
        self._delayed.clear()

    def _set_due(self, name: str, due_s: float) -> None:
        self._due_s[name] = due_s
        self._due_step[name] = (
            math.inf if math.isinf(due_s) else math.ceil(due_s / self.dt_s - 1e-6)
        )

    def take_due(self, step: int, t_s: float, realtime: bool) -> list[tuple[object, float]]:
        """The streams due at this step, in emission order, each with its sample's stamp."""
        out = []
        for s in self.streams:
            if self._due_step[s.name] > step:
                continue
            stamp_s = self._stamp_s.pop(s.name, t_s)
            rate = self.rate_hz(s)
            if rate <= 0:
                self._set_due(s.name, math.inf)
            elif s.attitude and realtime and self.timing is not None:
                self._schedule_on_grid(s, t_s, stamp_s, 1.0 / rate)
            else:
                self._set_due(s.name, max(self._due_s[s.name] + 1.0 / rate, t_s))
            if s.attitude:
                self.last_stamp_s[s.name] = stamp_s
            out.append((s, stamp_s))
        return out

    def _schedule_on_grid(self, stream, sent_s: float, stamp_s: float, interval_s: float) -> None:
        """The next send time and stamp of an attitude stream, as PX4's MAVLink thread has it."""
        tm = self.timing
        t = sent_s
        while True:
            t += tm.loop_s + self._rng.uniform(0.0, tm.loop_jitter_s)
            if t - sent_s <= interval_s - tm.tolerance_s:
                continue
            sample = self._newest_sample(t)
            if sample > stamp_s + _GRID_TOL_S:
                self._stamp_s[stream.name] = sample
                self._set_due(stream.name, t)
                return

    def _newest_sample(self, t_s: float) -> float:
        """The newest grid sample published by ``t_s`` (each is up to publish_delay_s late)."""
        tm = self.timing
        g = math.floor(t_s / tm.grid_s + _GRID_TOL_S) * tm.grid_s
        if t_s - g < self._rng.uniform(0.0, tm.publish_delay_s):
            g -= tm.grid_s
        return g

    def fresh(self, stream, t_s: float) -> bool:
        """Is a sample newer than the last one sent waiting (PX4's REQUEST_MESSAGE rule)?"""
        if not stream.attitude:
            return True
        last = self.last_stamp_s.get(stream.name)
        if last is None:
            return True
        grid_s = self.timing.grid_s if self.timing is not None else self.dt_s
        newest = math.floor(t_s / grid_s + _GRID_TOL_S) * grid_s
        return newest > last + _GRID_TOL_S

    def reschedule(self, stream, t_s: float) -> None:
        """After a rate change: next emission one new period from now (or never)."""
        rate = self.rate_hz(stream)
        self._stamp_s.pop(stream.name, None)
        self._set_due(stream.name, t_s + 1.0 / rate if rate > 0 else math.inf)

    def due_now(self, stream, t_s: float) -> None:
        self._stamp_s.pop(stream.name, None)
        self._set_due(stream.name, t_s if self.rate_hz(stream) > 0 else math.inf)

    def delay(self, payload, due_step: int) -> None:
        self._delayed_count += 1
        heapq.heappush(self._delayed, (due_step, self._delayed_count, payload))

    def pop_delayed(self, step: int) -> list:
        out = []
        while self._delayed and self._delayed[0][0] <= step:
            out.append(heapq.heappop(self._delayed)[2])
        return out
