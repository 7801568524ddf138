"""Counting and reporting input the vehicle refused.

Every refused packet or value is counted by kind and described in one log
line (the first few of each kind at WARNING, the rest at DEBUG so a flood
cannot drown the log).  The counts go out in SYS_STATUS (errors_comm = total,
errors_count1..4 = malformed, bad CRC, unknown message, out of range or not
finite; drop_rate_comm = refused share of received packets in 0.01 %), and a
STATUSTEXT summary at most once per simulated second.

Refusals of well-formed packets are counted and logged the same way, by
reason (``REFUSALS``: unsigned or wrongly signed while signing is on, from a
system not in control — sitl/signing.py, sitl/authority.py), but are not
communication errors: they stay out of SYS_STATUS and the summary.
"""

from __future__ import annotations

import logging

log = logging.getLogger("sitl")

KINDS = ("malformed", "crc", "unknown", "range")
REFUSALS = ("unsigned", "bad_signature", "not_in_control")
LOG_FIRST_PER_KIND = 5
SUMMARY_PERIOD_S = 1.0
_UINT16_MAX = 65535


class BadInputCounter:
    def __init__(self):
        self.counts = dict.fromkeys(KINDS + REFUSALS, 0)
        self.received = 0  # every packet decoded or not
        self.last_reason = ""
        self._reported_total = 0
        self._last_summary_s = -SUMMARY_PERIOD_S

    @property
    def total(self) -> int:
        """Bad packets (the KINDS; refusals are counted apart)."""
        return sum(self.counts[k] for k in KINDS)

    @property
    def refusals(self) -> dict[str, int]:
        return {k: self.counts[k] for k in REFUSALS}

    def record(self, kind: str, reason: str) -> None:
        self.counts[kind] += 1
        level = logging.WARNING if self.counts[kind] <= LOG_FIRST_PER_KIND else logging.DEBUG
        if kind in REFUSALS:
            log.log(level, "refused (%s): %s", kind.replace("_", " "), reason)
            return
        self.last_reason = reason
        log.log(level, "dropped %s input: %s", kind, reason)

    def summary_due(self, t_s: float) -> str | None:
        """A STATUSTEXT line if there is news and the last summary is a period old."""
        if self.total == self._reported_total or t_s - self._last_summary_s < SUMMARY_PERIOD_S:
            return None
        self._reported_total = self.total
        self._last_summary_s = t_s
        return f"dropped {self.total} bad pkts; last: {self.last_reason}"

    def sys_status_fields(self) -> dict[str, int]:
        c = {k: min(v, _UINT16_MAX) for k, v in self.counts.items()}
        rate = 0 if self.received == 0 else round(10000 * self.total / self.received)
        return {
            "drop_rate_comm": min(rate, 10000),
            "errors_comm": min(self.total, _UINT16_MAX),
            "errors_count1": c["malformed"],
            "errors_count2": c["crc"],
            "errors_count3": c["unknown"],
            "errors_count4": c["range"],
        }
