"""A MAVSDK-Python (native binding, mavsdk>=4) flight, run as a child process by
tests/test_mavsdk.py so that a call stuck inside the C library ends with the process.

``python tests/mavsdk_flight.py URL OUT.json HOVER_THRUST``: connect to the
vehicle at URL, subscribe to telemetry, read an integer and a float parameter,
start offboard with attitude setpoints, arm, climb to CLIMB_TO_M and hold it
with a PD loop on the local position, land with ``action.land()`` and wait for
the disarm.  Every telemetry sample and every
step (topic ``step``) is written to OUT.json, also when a step fails (``error``).
"""

import json
import os
import sys
import threading
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Attitude, Offboard
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import Telemetry

CONNECT_S = 60.0
STEP_S = 30.0  # bound of each wait for the vehicle
CLIMB_TO_M = 1.5  # above the ground
HOLD_S = 5.0
SETPOINT_HZ = 50.0
G_M_S2 = 9.81
KP_S2, KD_S = 1.0, 1.6  # height PD as an acceleration: natural period ~6 s, damping ~0.8


class Recorder:
    """Telemetry callbacks (from MAVSDK's threads) appended under a lock, with a monotonic time."""

    def __init__(self):
        self.lock = threading.Lock()
        self.t0 = time.monotonic()
        self.samples: dict[str, list] = {}

    def add(self, topic: str, value) -> None:
        with self.lock:
            self.samples.setdefault(topic, []).append((time.monotonic() - self.t0, value))

    def last(self, topic: str):
        with self.lock:
            got = self.samples.get(topic)
            return got[-1][1] if got else None


def wait_for(what: str, predicate, timeout_s: float = STEP_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what}: not within {timeout_s:.0f} s")
        time.sleep(0.05)


def subscribe(telemetry: Telemetry, rec: Recorder) -> None:
    telemetry.subscribe_position(
        lambda p, _: rec.add(
            "position",
            [p.latitude_deg, p.longitude_deg, p.absolute_altitude_m, p.relative_altitude_m],
        )
    )
    telemetry.subscribe_attitude_quaternion(
        lambda q, _: rec.add("attitude_quaternion", [q.w, q.x, q.y, q.z])
    )
    telemetry.subscribe_landed_state(lambda s, _: rec.add("landed_state", s.name))
    telemetry.subscribe_health(
        lambda h, _: rec.add(
            "health",
            {
                "local_position_ok": h.is_local_position_ok,
                "global_position_ok": h.is_global_position_ok,
                "home_position_ok": h.is_home_position_ok,
                "armable": h.is_armable,
            },
        )
    )
    telemetry.subscribe_battery(lambda b, _: rec.add("battery", [b.voltage_v, b.remaining_percent]))
    telemetry.subscribe_armed(lambda a, _: rec.add("armed", bool(a)))
    telemetry.subscribe_flight_mode(lambda m, _: rec.add("flight_mode", m.name))
    telemetry.subscribe_position_velocity_ned(lambda pv, _: rec.add("position_velocity_ned", [
        pv.position.down_m, pv.velocity.down_m_s]))  # fmt: skip


def fly(system, rec: Recorder, hover_thrust: float) -> None:
    telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
    subscribe(telemetry, rec)
    param = Param(system)
    rec.add("EKF2_EV_CTRL", param.get_param_int("EKF2_EV_CTRL"))  # INT32, byte-wise on the wire
    rec.add("MPC_THR_HOVER", param.get_param_float("MPC_THR_HOVER"))
    wait_for("local position", lambda: (rec.last("health") or {}).get("local_position_ok"))
    ground_down_m = rec.last("position_velocity_ned")[0]
    thrust = [0.0]
    stop = threading.Event()

    def stream():
        """The setpoint stream PX4's offboard mode needs (COM_OF_LOSS_T)."""
        while not stop.is_set():
            offboard.set_attitude(Attitude(0.0, 0.0, 0.0, thrust[0]))
            time.sleep(1.0 / SETPOINT_HZ)

    offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
    sender = threading.Thread(target=stream, daemon=True)
    sender.start()
    try:
        offboard.start()
        rec.add("step", "offboard")
        action.arm()
        rec.add("step", "armed")
        t_end = None
        while t_end is None or time.monotonic() < t_end:
            down_m, down_m_s = rec.last("position_velocity_ned")
            height_m = ground_down_m - down_m
            if t_end is None and height_m > CLIMB_TO_M - 0.2:
                t_end = time.monotonic() + HOLD_S
                rec.add("step", "climbed")
            accel = KP_S2 * (CLIMB_TO_M - height_m) + KD_S * down_m_s
            thrust[0] = min(max(hover_thrust * (1.0 + accel / G_M_S2), 0.1), 0.9)
            if t_end is None and time.monotonic() - rec.t0 > 120.0:
                raise TimeoutError("never climbed")
            time.sleep(1.0 / SETPOINT_HZ)
        rec.add("step", "held")
        action.land()
        rec.add("step", "landing")
    finally:
        stop.set()
        sender.join(5.0)
    wait_for("disarm after the landing", lambda: rec.last("armed") is False, 60.0)
    rec.add("step", "disarmed")


def main() -> int:
    url, out, hover_thrust = sys.argv[1], sys.argv[2], float(sys.argv[3])
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    rec, error = Recorder(), None
    try:
        result = mavsdk.add_any_connection(url)
        rec.add("step", f"connection {result.name}")
        system = mavsdk.first_autopilot(CONNECT_S)
        if system is None:
            raise TimeoutError(f"no autopilot at {url} within {CONNECT_S:.0f} s")
        rec.add("step", "connected")
        fly(system, rec, hover_thrust)
    except Exception as exc:  # reported to the test, which fails on it
        error = f"{type(exc).__name__}: {exc}"
    report_and_exit(rec, out, error)


def report_and_exit(rec: Recorder, out: str, error: str | None) -> None:
    """Write what was recorded and the error (None: none) to ``out`` for the test, and
    end the process with its status."""
    with rec.lock:
        samples = dict(rec.samples)
    with open(out, "w") as f:
        json.dump({"error": error, "samples": samples}, f, allow_nan=True)
    sys.stdout.flush()
    os._exit(0 if error is None else 1)  # the C library's threads end with the process


if __name__ == "__main__":
    main()
