"""The fault tier: real-time flights of `quadpilot fly` against the SITL, both as
processes, through the seeded UDP fault proxy (sitl/faultproxy.py), one case
per fault.  Each case ends in its stated outcome: tracked to the end (exit 0)
with the flight's own error bound and the SITL's truth near the spiral, or a
named transition (its reason text) with exit 1 — and in every case the
vehicle ends disarmed on the ground, landed by us or by its own failsafe, as a
ground station on the SITL sees it (or, SITL killed, `fly` says it is lost).

Select with ``-m faults``.  Faults apply to both directions of the link;
vision faults rewrite the vision system's messages on their way to `fly`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import numpy as np
import pytest
from conftest import GAINS_DIR

from quadpilot.link.truth import TRUTH_ORDER, is_truth
from sitl.client import SitlClient
from sitl.faultproxy import TO_COMPANION, TO_VEHICLE, FaultProxy, Faults
from sitl.wire import codec
from sitl.wire import mavlink as M

pytestmark = pytest.mark.faults

START_Z_M = -2.0
FLIGHT_S = 8.0
SETTLE_S = 3.0  # the steady window: flight time 3..8 s
TRAJECTORY = "spiral"  # radius 1 m, centre 1 m south of the start, 20 s a turn
CIRCLE_CENTRE = np.array([-1.0, 0.0])
CIRCLE_RADIUS_M = 1.0
FAULT_AT_S = 2.0  # flight time at which the case's fault begins (a cut 1 s later)
SITL_PARAMS = {"LAND_SPEED_M_S": 2.0, "FS_LAND_DELAY_S": 1.0}
FLY_BOUND_S = 120.0  # wall bound of one `fly` process
SAFE_BOUND_S = 30.0  # wall bound for the vehicle to be down after `fly` ended
ON_GROUND_M = 0.05
MAX_TILT_DEG = 45.0  # the truth's tilt, any case: never a tumble
LOG_LINES_MAX = 100  # stderr lines of one flight: warnings are rate-limited


# -- the SITL, its ground station, the flight ----------------------------------


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


# The SITL imported and its kernels compiled (seconds on a loaded machine) while `fly`
# starts, then held until a line on its stdin: a vehicle hovering disarmed falls from
# its first moment, and `fly` waits 10 s for its heartbeat.
_HELD_SITL = ("import sys; from quadpilot.cli import main; import quadpilot.commands.sitl; "
              "from sitl.config import SitlConfig; from sitl.server import SitlServer; "
              "from quadpilot.model import frames; frames.warm_up(); "
              "SitlServer(SitlConfig(connection='udpin:127.0.0.1:0')).vehicle.plant.warm_up(); "
              "sys.stdin.readline(); sys.exit(main(['sitl', *sys.argv[1:]]))")  # fmt: skip


def _held_sitl(tmp_path, port, params):
    """The SITL on the wall clock, hovering at START_Z_M once released (``_release``)."""
    ready = tmp_path / "sitl.json"
    args = [f"--param={k}={v:g}" for k, v in {**SITL_PARAMS, **params}.items()]
    cmd = [sys.executable, "-c", _HELD_SITL, "--connect", f"udpin:127.0.0.1:{port}",
           "--clock", "realtime", "--start", "hover", "--start-ned", f"0,0,{START_Z_M:g}",
           "--ready-file", str(ready), *args]  # fmt: skip
    log = open(tmp_path / "sitl.log", "w")  # noqa: SIM115 — closed by the caller
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT,
                            text=True)  # fmt: skip
    return proc, log, ready


def _release(sitl) -> None:
    sitl.stdin.write("go\n")
    sitl.stdin.close()


def _wait_for(predicate, what: str, bound_s: float = 60.0, alive=()):
    deadline = time.monotonic() + bound_s
    while time.monotonic() < deadline:
        if predicate():
            return
        for proc in alive:
            if proc.poll() is not None:
                out, err = proc.communicate()
                raise AssertionError(
                    f"{proc.args[2]} ended while waiting for {what}: {err[-2000:]}"
                )
        time.sleep(0.02)
    raise AssertionError(f"no {what} within {bound_s:g} s")


class GroundStation:
    """A second client of the SITL (not through the proxy): the vehicle's armed state,
    its STATUSTEXTs and the truth, as the vehicle itself reports them."""

    WANTED = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_STATUSTEXT,
                        M.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY})  # fmt: skip

    def __init__(self, address):
        self.client = SitlClient(address)
        self.armed: bool | None = None
        self.texts: list[str] = []
        self.truth: list[tuple[float, ...]] = []  # (t_s, X, Y, Z, phi, theta)
        self.last_heard_s = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self.client.open()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5.0)
        self.client.close()

    def _run(self):
        beat_s = 0.0
        while not self._stop.is_set():
            if time.monotonic() - beat_s > 1.0:  # stay a client (10 s silent: dropped)
                self.client.send(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
                beat_s = time.monotonic()
            try:
                msgs = self.client.receive(0.1, self.WANTED)
            except OSError:
                return
            for msg in msgs:
                self.last_heard_s = time.monotonic()
                if msg.get_srcComponent() != 1:
                    continue
                kind = msg.get_type()
                if kind == "HEARTBEAT":
                    self.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                elif kind == "STATUSTEXT":
                    self.texts.append(msg.text)
                elif is_truth(msg):
                    d = dict(zip(TRUTH_ORDER, msg.data))
                    self.truth.append((msg.time_usec * 1e-6, d["X"], d["Y"], d["Z"],
                                       d["phi"], d["theta"]))  # fmt: skip

    def down(self) -> bool:
        """Disarmed on the ground."""
        return self.armed is False and bool(self.truth) and self.truth[-1][3] >= -ON_GROUND_M

    def wait_down(self, bound_s: float) -> bool:
        deadline = time.monotonic() + bound_s
        while time.monotonic() < deadline and not self.down():
            time.sleep(0.1)
        return self.down()


def _flight_time_s(csv_path) -> float | None:
    """The flight time of the last complete row of a growing flight.csv."""
    try:
        lines = csv_path.read_bytes()[-4096:].split(b"\n")[:-1]
    except FileNotFoundError:
        return None
    for line in reversed(lines):
        try:
            return float(line.split(b",", 1)[0])
        except ValueError:
            continue
    return None


@dataclasses.dataclass
class Flown:
    returncode: int | None  # None: killed by the case
    doc: dict | None  # fly --json
    stderr: str
    station: GroundStation
    proxy: FaultProxy

    @property
    def reasons(self) -> list[str]:
        return [f"{tr['old']}->{tr['new']}: {tr['reason']}" for tr in self.doc["transitions"]]

    def truth_array(self) -> np.ndarray:
        return np.array(self.station.truth)


def fly_case(case: Case, tmp_path) -> Flown:
    """`fly` first, then the SITL: a vehicle hovering disarmed falls until it is armed,
    so it starts only once `fly` waits for it, and `fly`'s latest packet is replayed to
    it at once (its own next heartbeat may be a second away)."""
    port = _free_udp_port()
    fault_on = threading.Event()
    from_fly: list[bytes] = []
    rewrite = {TO_VEHICLE: lambda data: from_fly.append(data) or data}
    if case.vision is not None:
        rewrite[TO_COMPANION] = _vision_rewriter(case.vision, fault_on)
    fly = sitl = sitl_log = None
    try:
        sitl, sitl_log, ready = _held_sitl(tmp_path, port, case.sitl_params)
        with FaultProxy(("127.0.0.1", port), seed=7, rewrite=rewrite) as proxy:
            fly = subprocess.Popen(
                [sys.executable, "-m", "quadpilot", "fly", "--connect", proxy.url,
                 "--gains", str(GAINS_DIR / "attitude-2int.json"), "--interface",
                 "attitude", "--trajectory", TRAJECTORY, "--duration", f"{FLIGHT_S:g}",
                 "--settle", f"{SETTLE_S:g}", "--preflight-window", "0", "--start", "hover",
                 "--log", str(tmp_path), "--json"],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            )  # fmt: skip
            _wait_for(lambda: from_fly, "packet from fly", alive=[fly])
            _release(sitl)
            _wait_for(lambda: ready.exists() and ready.stat().st_size, "SITL", alive=[sitl])
            with GroundStation(("127.0.0.1", port)) as station:
                proxy.inject(TO_VEHICLE, from_fly[-1])
                _wait_for(lambda: (_flight_time_s(tmp_path / "flight.csv") or 0) >= FAULT_AT_S,
                          f"flight time {FAULT_AT_S} s", FLY_BOUND_S, alive=[fly])  # fmt: skip
                now_s = proxy.elapsed_s()  # the case's cuts count from here
                faults = dataclasses.replace(
                    case.faults,
                    cuts=tuple(
                        (now_s + start_s, length_s) for start_s, length_s in case.faults.cuts
                    ),
                )
                proxy.faults = {TO_VEHICLE: faults, TO_COMPANION: faults}
                fault_on.set()
                if case.at_fault == "kill_sitl":
                    sitl.send_signal(signal.SIGKILL)
                elif case.at_fault == "kill_fly":
                    fly.send_signal(signal.SIGKILL)
                elif case.at_fault == "spoof_time":
                    # an ATTITUDE from the vehicle's own ids, 4·10⁶ s ahead
                    spoof = M.MAVLink_attitude_message(4_000_000_000, 0, 0, 0, 0, 0, 0)
                    proxy.inject(TO_COMPANION, spoof.pack(codec(1, 1)))
                out, err = fly.communicate(timeout=FLY_BOUND_S)
                if case.at_fault != "kill_sitl":
                    station.wait_down(SAFE_BOUND_S)
        killed = case.at_fault == "kill_fly"
        assert killed or out.strip(), f"fly printed nothing: {err}"
        doc = None if killed else json.loads(out.strip().splitlines()[-1])
        return Flown(None if killed else fly.returncode, doc, err, station, proxy)
    finally:
        for proc in (fly, sitl):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(10)
        if sitl_log is not None:
            sitl_log.close()


def _vision_rewriter(change, fault_on: threading.Event):
    """Datagram -> datagram: VISION_POSITION_ESTIMATE (and the vision's ODOMETRY)
    changed by ``change(msg, state)`` once ``fault_on``, re-packed with the sender's
    ids and sequence number."""
    parser = codec(255, 0)
    state: dict = {}
    vision_ids = {M.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE, M.MAVLINK_MSG_ID_ODOMETRY}

    def rewrite(data: bytes) -> bytes:
        if not fault_on.is_set() or len(data) < 10 or data[7] | data[8] << 8 not in vision_ids:
            return data
        msgs = parser.parse_buffer(data) or []
        if len(msgs) != 1:
            return data
        msg = msgs[0]
        change(msg, state)
        out = codec(msg.get_srcSystem(), msg.get_srcComponent())
        out.seq = msg.get_seq()
        return msg.pack(out)

    return rewrite


def _frozen(msg, state):
    """The camera stuck: the first faulted values forever, fresh timestamps."""
    fields = ("x", "y", "z") if msg.get_type() == "VISION_POSITION_ESTIMATE" else ("vx", "vy", "vz")
    held = state.setdefault(msg.get_type(), {f: getattr(msg, f) for f in fields})
    for f, v in held.items():
        setattr(msg, f, v)


def _jump_2m(msg, state):
    if msg.get_type() == "VISION_POSITION_ESTIMATE":
        msg.x += 2.0


def _nan(msg, state):
    if msg.get_type() == "VISION_POSITION_ESTIMATE":
        msg.x = math.nan


TRACKED = "tracked"
# The ways a flight may end early, by the reason of its first transition out of tracking.
NO_VISION, NO_ATTITUDE, LOST_CONTROL = "no vision for", "no ATTITUDE for", "loss of control"
LINK_FAILSAFES = (NO_VISION, NO_ATTITUDE, LOST_CONTROL)


@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    faults: Faults = Faults()
    # TRACKED (exit 0, within error_m) and/or the reasons an early end may give (exit 1)
    outcomes: tuple[str, ...] = (TRACKED,)
    error_m: float = 0.05  # steady max error of the flight, and the truth's off the circle
    sitl_params: dict = dataclasses.field(default_factory=dict)
    vision: Callable | None = None  # a rewrite of the vision's messages from FAULT_AT_S
    at_fault: str | None = None  # "kill_sitl", "kill_fly", "spoof_time"


# Outcomes as observed on the loaded 2-core machine; where the load decides between
# tracking and a failsafe (heavy loss, long delays), either is stated and either must
# end safely with its exit status.
CASES = [
    Case("clean"),
    Case("drop 5 %", Faults(drop=0.05), error_m=0.1),  # 0.022 m seen
    Case("drop 15 %", Faults(drop=0.15), (TRACKED, *LINK_FAILSAFES), error_m=0.2),
    Case("drop 30 %", Faults(drop=0.30), LINK_FAILSAFES),
    Case("delay 10 ms", Faults(delay_s=0.010), error_m=0.1),  # 0.037 m seen
    Case("delay 50 ms", Faults(delay_s=0.050), (TRACKED, *LINK_FAILSAFES), error_m=0.2),
    Case("jitter 0-50 ms", Faults(jitter_s=0.050), (TRACKED, *LINK_FAILSAFES), error_m=0.2),
    Case("duplicates 20 %", Faults(duplicate=0.20), (TRACKED, *LINK_FAILSAFES), error_m=0.1),
    # 0.13 m seen; after the cut the estimate may be beyond the gate: no vision, landed
    Case("cut 0.3 s", Faults(cuts=((1.0, 0.3),)), (TRACKED, *LINK_FAILSAFES), error_m=0.25),
    Case("cut 1 s", Faults(cuts=((1.0, 1.0),)), (NO_ATTITUDE,)),
    Case("cut 5 s", Faults(cuts=((1.0, 5.0),)), (NO_ATTITUDE,)),
    # gated once the vehicle has moved off the frozen point, or followed it until the
    # servo saturates: either way landed
    Case("vision frozen", vision=_frozen, outcomes=(NO_VISION, LOST_CONTROL)),
    Case("vision jumps 2 m", vision=_jump_2m, outcomes=(NO_VISION,)),
    Case("vision NaN", vision=_nan, outcomes=(NO_VISION,)),
    Case(
        "vision 100 ms late",
        sitl_params={"VIS_LATENCY_MS": 100.0},
        outcomes=(TRACKED, *LINK_FAILSAFES),
        error_m=0.2,
    ),  # fmt: skip
    Case("SITL killed", at_fault="kill_sitl", outcomes=(NO_ATTITUDE,)),
    Case("fly killed", at_fault="kill_fly", outcomes=()),
    Case("spoofed forward timestamp", at_fault="spoof_time", error_m=0.1),
]


def _left_tracking(flown: Flown) -> dict | None:
    return next((tr for tr in flown.doc["transitions"] if tr["old"] == "tracking"), None)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_fault(case, tmp_path):
    flown = fly_case(case, tmp_path)
    station = flown.station
    truth = flown.truth_array()
    assert "Traceback" not in flown.stderr, flown.stderr
    assert len(flown.stderr.splitlines()) <= LOG_LINES_MAX, flown.stderr
    tilt_deg = np.degrees(np.arccos(np.cos(truth[:, 4]) * np.cos(truth[:, 5])))
    assert tilt_deg.max() < MAX_TILT_DEG
    if case.at_fault == "kill_fly":  # the vehicle's own setpoint-loss failsafe lands it
        assert station.down(), station.texts
        assert any("setpoint timeout" in t for t in station.texts), station.texts
        return
    if case.at_fault == "kill_sitl":  # nothing left to land: fly must say it lost it
        assert flown.returncode == 1
        assert [tr["new"] for tr in flown.doc["transitions"]][-2:] == ["attitude_lost", "done"]
        assert "vehicle lost" in flown.doc["transitions"][-1]["reason"]
        assert NO_ATTITUDE in _left_tracking(flown)["reason"]
        return
    assert station.down(), (station.armed, truth[-1], station.texts)
    left = _left_tracking(flown)
    counted = {k: v for k, v in flown.doc["counters"].items() if v}
    print(
        f"OUTCOME {case.name}: exit {flown.returncode}, {left['reason']}, steady max "
        f"{flown.doc['steady_max_error_m']}, counted {counted}"
    )  # for the fault table
    if left["reason"] == "flight finished: landing":  # tracked to its end
        assert TRACKED in case.outcomes, flown.reasons
        assert flown.returncode == 0, flown.stderr
        assert not any("setpoint timeout" in t for t in station.texts), station.texts
        assert flown.doc["steady_max_error_m"] <= case.error_m
        airborne = truth[:, 3] < START_Z_M / 2  # before the landing's descent
        off_circle_m = np.abs(np.hypot(*(truth[airborne, 1:3] - CIRCLE_CENTRE).T)
                              - CIRCLE_RADIUS_M)  # fmt: skip
        assert off_circle_m.max() <= case.error_m
    else:
        assert any(reason in left["reason"] for reason in case.outcomes if reason != TRACKED), (
            flown.reasons)  # fmt: skip
        assert flown.returncode == 1, flown.reasons
        # done, or still waiting for a lost stream when the flight time ran out
        assert flown.doc["transitions"][-1]["new"] in ("done", "attitude_lost")
    counters = flown.doc["counters"]
    if case.at_fault == "spoof_time":
        assert counters["rejected_time_jump"] == 1
    if case.vision is _nan:
        assert counters["rejected_non_finite"] > 10
    if case.vision is _jump_2m or (case.vision is _frozen and NO_VISION in left["reason"]):
        assert counters["filter_rejected"] > 10  # gated, not fused
