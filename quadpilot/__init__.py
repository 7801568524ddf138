"""quadpilot: a MAVLink companion-computer autopilot for quadrotors.

LQ servo with double integrator and a Kalman filter, after Bauer, Ritzinger,
Soumelidis and Bokor, "LQ Servo control design with Kalman filter for a
quadrotor UAV".  Frames: earth = local NED, body = FRD; SI units and radians
inside.

The public API, for a notebook or a script::

    import quadpilot as qp
    airframe = qp.load_airframe()                       # the shipped Hummingbird
    gains = qp.design_gains(airframe, interface="direct", n_integrators=2)
    record = qp.simulate_closed_loop(gains, qp.parse_trajectory("spiral"),
                                     duration_s=20.0, airframe=airframe)
    print(record.metrics().steady_rms_error_m)

``Autopilot`` is the one control step every loop drives; ``fly`` flies it on
a MAVLink vehicle.  Names are imported on first use, so ``import quadpilot``
loads nothing heavy and changes nothing in the process.
"""

import importlib

__version__ = "0.1.0"

_API = {
    "load_airframe": "quadpilot.model.airframe",
    "design_gains": "quadpilot.design.pipeline",
    "load_gains": "quadpilot.gainfile",
    "save_gains": "quadpilot.gainfile",
    "parse_trajectory": "quadpilot.reference.spec",
    "simulate_closed_loop": "quadpilot.closedloop",
    "NoiseSettings": "quadpilot.closedloop",
    "Autopilot": "quadpilot.autopilot",
    "SupervisorLimits": "quadpilot.autopilot",
    "fly": "quadpilot.flight",
    "UserError": "quadpilot.errors",
}
__all__ = sorted(_API)


def __getattr__(name: str):
    if name not in _API:
        raise AttributeError(f"module 'quadpilot' has no attribute {name!r}")
    return getattr(importlib.import_module(_API[name]), name)


def __dir__():
    return sorted([*globals(), *_API])
