"""quadpilot: a MAVLink companion-computer autopilot for quadrotors.

LQ servo with double integrator and a Kalman filter, after Bauer, Ritzinger,
Soumelidis and Bokor, "LQ Servo control design with Kalman filter for a
quadrotor UAV".  Frames: earth = local NED, body = FRD; SI units and radians
inside.
"""

__version__ = "0.1.0"
