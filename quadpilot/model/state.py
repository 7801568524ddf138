"""The paper's 16-state layout: named indices, names and units.

Order (Bauer et al., Section 3): X Y Z (earth NED, m), eta1..eta4 (rotor
speeds, rad/s), u v w (body FRD velocity, m/s), P Q R (body FRD rates, rad/s),
phi theta psi (Z-Y-X Euler angles, rad).
"""

import numpy as np

X, Y, Z = 0, 1, 2
ETA1, ETA2, ETA3, ETA4 = 3, 4, 5, 6
U, V, W = 7, 8, 9
P, Q, R = 10, 11, 12
PHI, THETA, PSI = 13, 14, 15

N_STATES = 16
N_ROTORS = 4

POS = slice(X, Z + 1)
ETA = slice(ETA1, ETA4 + 1)
VEL = slice(U, W + 1)
RATE = slice(P, R + 1)
EULER = slice(PHI, PSI + 1)

STATE_NAMES = (
    "X", "Y", "Z", "eta1", "eta2", "eta3", "eta4",
    "u", "v", "w", "P", "Q", "R", "phi", "theta", "psi",
)  # fmt: skip
STATE_UNITS = ("m",) * 3 + ("rad/s",) * 4 + ("m/s",) * 3 + ("rad/s",) * 3 + ("rad",) * 3

# The paper's measured outputs y = [X Y Z, u v w, P Q R].
OUTPUT_STATES = (X, Y, Z, U, V, W, P, Q, R)

# Where the paper's state noise enters (G in eq. 4): u v w P Q R.
DISTURBANCE_STATES = (U, V, W, P, Q, R)


def zeros() -> np.ndarray:
    """A zero state vector of the right size and dtype."""
    return np.zeros(N_STATES)
