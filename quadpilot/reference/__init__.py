"""Reference trajectories: hold, ramp, spiral, excite, CSV file; one contract (base.py)."""

from quadpilot.reference.base import Trajectory, TrajectoryError, sample_positions_ned_m
from quadpilot.reference.csv_file import FileTrajectory, load_file_trajectory
from quadpilot.reference.excite import ExciteTrajectory
from quadpilot.reference.hold import HoldTrajectory
from quadpilot.reference.ramp import RampTrajectory
from quadpilot.reference.spec import TRAJECTORY_HELP, parse_trajectory
from quadpilot.reference.spiral import SpiralTrajectory

__all__ = [
    "TRAJECTORY_HELP",
    "ExciteTrajectory",
    "FileTrajectory",
    "HoldTrajectory",
    "RampTrajectory",
    "SpiralTrajectory",
    "Trajectory",
    "TrajectoryError",
    "load_file_trajectory",
    "parse_trajectory",
    "sample_positions_ned_m",
]
