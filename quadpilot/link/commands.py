"""The MAVLink command protocol, without I/O: resends, ACK matching, progress, duplicates.

As mavlink-devguide ``services/command.md`` specifies: a COMMAND_LONG whose
COMMAND_ACK does not arrive in time is sent again with ``confirmation``
incremented, a bounded number of times, each wait longer than the last
(``RetryPolicy``).  An ACK answers it only if it names the command *and* us:
COMMAND_ACK.target_system / target_component are the sender of the command
(0 where a stack leaves them unset, as MAVLink 1 ACKs do), so an ACK a
vehicle sends to a ground station on the same link is not ours
(``ack_is_for``).  MAV_RESULT_IN_PROGRESS means "still running": no more
resends, and the wait for the final ACK runs ``in_progress_wait_s`` from the
latest progress ACK, past the caller's timeout if need be (the vehicle is
evidently alive and working).

Duplicates.  PX4 v1.16 answers DO_SET_MODE twice: mavlink_receiver ACKs
ACCEPTED on receipt, then the commander ACKs its real result (PX4 PR #27343,
"Don't ack DO_SET_MODE commands", fixed after v1.16.2).  For a command the
vehicle is known to answer twice (``AckHistory.double_acked``: seeded for
PX4, learned from a second ACK to a command sent once) the transaction
waits ``DOUBLE_ACK_WINDOW_S`` after the first ACK and takes the later one as
the answer.  Any other ACK that arrives with no transaction open for its
command is stale: it is counted and never taken as the answer to a later
command (the connection reads what already waits before it sends one).
"""

from __future__ import annotations

import dataclasses

from quadpilot.link.wire import mavlink as M

# The commander's ACK follows mavlink_receiver's within one commander cycle
# (tens of ms); 0.2 s covers it on a loaded machine.
DOUBLE_ACK_WINDOW_S = 0.2
# A second ACK this soon after the first, to a command sent once, is the vehicle's habit.
DOUBLE_ACK_LEARN_S = 1.0
DOUBLE_ACKED_BY_AUTOPILOT = {M.MAV_AUTOPILOT_PX4: frozenset({M.MAV_CMD_DO_SET_MODE})}


@dataclasses.dataclass(frozen=True)
class RetryPolicy:
    """How long to wait for an ACK before resending, and how often.

    Waits are ``first_wait_s``, then ×``backoff`` per resend (0.5, 1, 2 s),
    at most ``attempts`` transmissions, all inside the caller's total
    timeout.  After IN_PROGRESS the wait is ``in_progress_wait_s`` from the
    latest progress ACK.
    """

    first_wait_s: float = 0.5
    backoff: float = 2.0
    attempts: int = 4
    in_progress_wait_s: float = 5.0

    def __post_init__(self):
        if not (self.first_wait_s > 0 and self.backoff >= 1 and self.attempts >= 1
                and self.in_progress_wait_s > 0):  # fmt: skip
            raise ValueError(f"retry policy {self}: need waits > 0, backoff >= 1, attempts >= 1")


def command_name(command: int) -> str:
    entry = M.enums["MAV_CMD"].get(command)
    return entry.name if entry else f"command {command}"


def result_name(result: int) -> str:
    entry = M.enums["MAV_RESULT"].get(result)
    return entry.name if entry else f"result {result}"


def ack_is_for(ack, own_id: tuple[int, int]) -> bool:
    """True if COMMAND_ACK ``ack`` is addressed to us (0 = unset/broadcast matches)."""
    return ack.target_system in (0, own_id[0]) and ack.target_component in (0, own_id[1])


class CommandTransaction:
    """One command from first send to its answer (runtime state, driven by the link).

    The link calls ``message`` to send, ``wait_s`` for how long to read,
    ``on_ack`` for each ACK of this command addressed to us and
    ``on_timeout`` when the wait ran out; ``answer`` is the final ACK, set
    once ``done``.
    """

    def __init__(self, command: int, params, target: tuple[int, int], now_s: float,
                 deadline_s: float, policy: RetryPolicy, double_acked: bool = False):  # fmt: skip
        self.command = command
        self.params = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.target = target
        self.policy = policy
        self.deadline_s = deadline_s
        self.double_acked = double_acked
        self.sends = 0
        self.in_progress = False
        self.expired = False  # gave up: no final ACK after every resend
        self.answer = None
        self._wait = policy.first_wait_s
        self._next_s = now_s
        self._settled = False

    @property
    def name(self) -> str:
        return command_name(self.command)

    @property
    def done(self) -> bool:
        return self.answer is not None and (self._settled or not self.double_acked)

    def message(self, now_s: float):
        """The COMMAND_LONG to send now; ``confirmation`` counts the resends."""
        msg = M.MAVLink_command_long_message(
            *self.target, self.command, min(self.sends, 255), *self.params
        )
        self.sends += 1
        self._next_s = now_s + self._wait
        self._wait *= self.policy.backoff
        return msg

    def wait_s(self, now_s: float) -> float:
        """How long to read before the next decision (resend, give up, settle)."""
        return max(0.0, min(self._next_s, self.deadline_s) - now_s)

    def on_ack(self, ack, now_s: float) -> bool:
        """Take an ACK of this command addressed to us; False if it is a stale extra."""
        if self.answer is None:
            if ack.result == M.MAV_RESULT_IN_PROGRESS:
                self.in_progress = True
                self._next_s = now_s + self.policy.in_progress_wait_s
                self.deadline_s = max(self.deadline_s, self._next_s)
                return True
            self.answer = ack
            self._next_s = now_s + DOUBLE_ACK_WINDOW_S  # only read if double_acked
            return True
        if self.double_acked and not self._settled and ack.result != M.MAV_RESULT_IN_PROGRESS:
            self.answer = ack  # the second ACK of a double-acked command is the real answer
            self._settled = True
            return True
        return False

    def on_timeout(self, now_s: float) -> str:
        """After ``wait_s`` passed: "resend", "settled" (answer stands) or "expired"."""
        if self.answer is not None:
            self._settled = True
            return "settled"
        if now_s >= self.deadline_s or self.in_progress or self.sends >= self.policy.attempts:
            self.expired = True
            return "expired"
        return "resend"


@dataclasses.dataclass
class AckHistory:
    """What the vehicle answered, to recognise stale and duplicate ACKs (runtime state)."""

    double_acked: set[int] = dataclasses.field(default_factory=set)
    # command -> (time answered, transmissions, the ACK taken)
    answered: dict[int, tuple[float, int, object]] = dataclasses.field(default_factory=dict)
    latest: dict[int, object] = dataclasses.field(default_factory=dict)  # command -> last ACK

    def record(self, tx: CommandTransaction, now_s: float) -> None:
        self.answered[tx.command] = (now_s, tx.sends, tx.answer)
        self.latest[tx.command] = tx.answer

    def on_stale(self, ack, now_s: float) -> str | None:
        """An ACK no transaction waits for: a line to log if it says something new."""
        self.latest[ack.command] = ack
        previous = self.answered.get(ack.command)
        if previous is None:
            return None
        answered_s, sends, taken = previous
        if sends == 1 and now_s - answered_s <= DOUBLE_ACK_LEARN_S:
            learned = ack.command not in self.double_acked
            self.double_acked.add(ack.command)
            if learned or ack.result != taken.result:
                return (f"{command_name(ack.command)}: a second COMMAND_ACK "
                        f"{result_name(ack.result)} after {result_name(taken.result)}; "
                        "the later one is taken from now on")  # fmt: skip
        return None
