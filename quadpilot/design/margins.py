"""Stability margins at the plant input: the design's controller against its full plant.

The loop is broken where the vehicle takes our input u (the pilot commands,
or the setpoint the flight controller receives).  *Controller*: the runtime's
steady-state Kalman filter and servo law as one discrete system from the
measured outputs y to u (``controller``), with the reference at zero and no
saturation.  *Plant*: the airframe linearized at the design's trim with every
state in — rotor speeds and, on the attitude interface, the flight
controller's loop (``quadpilot.model.fc_loop``) — zero-order held at the loop
rate, the loop's latency as an exact input delay (``plant``).

Per input channel, the loop broken there with the others closed,
L_i(z): gain margins (the factor by which that channel's gain may grow, and
shrink where the loop is conditionally stable), phase margin and delay margin
(phase margin / crossover frequency, the smallest over every crossover), and
the both-way disk margin α_i = 1 / max_ω |S_i − ½| (skew 0, Seiler et al.
2020: the channel tolerates any simultaneous gain in
[(1 − α/2) / (1 + α/2), (1 + α/2) / (1 − α/2)] and phase within
±2 atan(α/2)).  For all channels at once the multivariable disk margin uses
the upper bound of μ(S − ½ I) over diagonal complex uncertainty, min_D σ̄(D M D⁻¹)
(``mu_upper_bound``).  ``python-control``'s ``stability_margins`` and
``disk_margins`` compute the per-channel numbers.
"""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import scipy.optimize
from scipy.linalg import expm

from quadpilot.design.linearize import linearize
from quadpilot.gainfile import Gains
from quadpilot.model import state as S
from quadpilot.model.airframe import Airframe
from quadpilot.model.fc_loop import FcLoop
from quadpilot.model.plant import Plant
from quadpilot.model.trim import trim

FREQUENCY_POINTS = 800
UNCONTROLLED_POLE_TOL = 1e-8
LOWEST_FREQUENCY_RAD_S = 1e-3


@dataclasses.dataclass(frozen=True)
class ChannelMargins:
    """One input channel's loop, the others closed (inf: no such crossing)."""

    name: str
    gain_margin: float  # × the loop gain may grow before instability
    gain_reduction: float  # × it may shrink to (0: any reduction is fine)
    phase_margin_deg: float
    crossover_rad_s: float  # of the phase margin (nan: no gain crossover)
    delay_margin_s: float
    disk_margin: float  # α, skew 0
    disk_gain_range: tuple[float, float]
    disk_phase_margin_deg: float


@dataclasses.dataclass(frozen=True)
class Margins:
    """Margins of a design at the plant input (see the module docstring)."""

    channels: tuple[ChannelMargins, ...]
    disk_margin: float  # all channels at once
    disk_gain_range: tuple[float, float]
    disk_phase_margin_deg: float
    uniform_delay_margin_s: float  # extra delay, the same on every input, sampled exactly
    closed_loop_stable: bool
    fc_loop: str
    fc_delay_s: float

    def worst(self) -> dict[str, float]:
        """The smallest of each margin over the channels."""
        c = self.channels
        return {
            "gain_margin": min(m.gain_margin for m in c),
            "gain_reduction": max(m.gain_reduction for m in c),
            "phase_margin_deg": min(m.phase_margin_deg for m in c),
            "delay_margin_s": min(m.delay_margin_s for m in c),
            "uniform_delay_margin_s": self.uniform_delay_margin_s,
            "disk_margin": self.disk_margin,
        }

    def to_dict(self) -> dict:
        def num(v: float):
            return None if not math.isfinite(v) else float(v)

        return {
            "fc_loop": self.fc_loop,
            "fc_delay_s": self.fc_delay_s,
            "closed_loop_stable": self.closed_loop_stable,
            "channels": [
                {
                    "name": m.name,
                    "gain_margin": num(m.gain_margin),
                    "gain_reduction": num(m.gain_reduction),
                    "phase_margin_deg": num(m.phase_margin_deg),
                    "crossover_rad_s": num(m.crossover_rad_s),
                    "delay_margin_s": num(m.delay_margin_s),
                    "disk_margin": num(m.disk_margin),
                    "disk_gain_range": [num(v) for v in m.disk_gain_range],
                    "disk_phase_margin_deg": num(m.disk_phase_margin_deg),
                }
                for m in self.channels
            ],
            "disk_margin": num(self.disk_margin),
            "disk_gain_range": [num(v) for v in self.disk_gain_range],
            "disk_phase_margin_deg": num(self.disk_phase_margin_deg),
            "uniform_delay_margin_s": num(self.uniform_delay_margin_s),
        }


def zoh_with_delay(
    A: np.ndarray, B: np.ndarray, dt_s: float, delay_s: float, Phi: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact sampling of ẋ = A x + B u(t − τ) with u held over each period:
    x⁺ = Φ x + Γ₀ u_{k−d} + Γ₁ u_{k−d−1} for τ = d T + f, 0 ≤ f < T.
    Returns (Φ, Γ₀, Γ₁) with the whole-sample part d left to the caller; Φ = e^{AT}
    may be passed in when it is known."""
    n, m = B.shape
    frac = delay_s - math.floor(delay_s / dt_s + 1e-12) * dt_s

    def integral(t: float) -> tuple[np.ndarray, np.ndarray]:
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = A, B
        E = expm(M * t)
        return E[:n, :n], E[:n, n:]

    if Phi is None:
        Phi = expm(A * dt_s)
    Phi_a, Gamma_a = integral(dt_s - frac)  # the part of the period on the new input
    _, Gamma_f = integral(frac)
    return Phi, Gamma_a, Phi_a @ Gamma_f


def continuous_plant(
    gains: Gains, airframe: Airframe, fc_loop: FcLoop | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(A, B, C, FC latency) of the full plant from u to the gain file's outputs y."""
    p = Plant.from_airframe(airframe, fc_loop if gains.interface == "attitude" else None)
    outputs = tuple(S.STATE_NAMES.index(n) for n in gains.output_names)
    sys = linearize(p, trim(p, gains.interface), output_states=outputs)
    delay = p.fc_loop.delay_s if gains.interface == "attitude" else 0.0
    return np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C), delay


def plant(gains: Gains, airframe: Airframe, fc_loop: FcLoop | None = None) -> control.StateSpace:
    """The full discrete plant from u (deviation) to the gain file's outputs y."""
    A, B, C, delay = continuous_plant(gains, airframe, fc_loop)
    return delayed_zoh(A, B, C, gains.dt_s, delay)


def delayed_zoh(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    dt_s: float,
    delay_s: float,
    Phi: np.ndarray | None = None,
) -> control.StateSpace:
    """ẋ = A x + B u(t − τ), y = C x sampled with u held: a discrete system whose extra
    states h_j = u_{k−j} carry the inputs still in flight."""
    Phi, G0, G1 = zoh_with_delay(A, B, dt_s, delay_s, Phi)
    whole = int(math.floor(delay_s / dt_s + 1e-12))
    n, m = B.shape
    slots = whole + (1 if np.any(G1) else 0)
    N = n + m * slots

    def h(j: int) -> slice:  # u_{k-j}, j = 1..slots
        return slice(n + m * (j - 1), n + m * j)

    Ad, Bd = np.zeros((N, N)), np.zeros((N, m))
    Ad[:n, :n] = Phi
    if whole == 0:
        Bd[:n] = G0
    else:
        Ad[:n, h(whole)] = G0
    if slots > whole:
        Ad[:n, h(whole + 1)] = G1
    if slots:
        Bd[h(1)] = np.eye(m)
    for j in range(2, slots + 1):
        Ad[h(j), h(j - 1)] = np.eye(m)
    Cd = np.hstack([C, np.zeros((C.shape[0], N - n))])
    return control.ss(Ad, Bd, Cd, np.zeros((C.shape[0], m)), dt_s)


def controller(gains: Gains) -> control.StateSpace:
    """The runtime's stationary filter and servo from y (deviation) to u (deviation).

    Per tick: x̂ = x̂⁻ + K (y − C x̂⁻ − D u_{k−1}); u = −K_x x̂ − K_I e_I − K_II e_II;
    e_I⁺ = e_I − dt I_r x̂; e_II⁺ = e_II + dt e_I; x̂⁻⁺ = Φ x̂ + Γ u (the reference at 0).
    States [x̂⁻, e_I, e_II, u_{k−1}].
    """
    mdl, sv = gains.model, gains.servo
    K = gains.kalman.K
    n, m = mdl.B.shape
    p = mdl.C.shape[0]
    r = len(gains.tracked_names) if gains.n_integrators >= 1 else 0
    r2 = len(gains.tracked_names) if gains.n_integrators == 2 else 0
    N = n + r + r2 + m
    ix, ii, iii, iu = slice(0, n), slice(n, n + r), slice(n + r, n + r + r2), slice(N - m, N)
    Ir = np.zeros((len(gains.tracked_names), n))
    Ir[np.arange(len(gains.tracked_names)), list(gains.tracked_rows)] = 1.0
    # x̂ = Mx ξ + K y
    Mx = np.zeros((n, N))
    Mx[:, ix] = np.eye(n) - K @ mdl.C
    Mx[:, iu] = -K @ mdl.D
    # u = Cu ξ + Du y
    Cu = -sv.Kx @ Mx
    if r:
        Cu[:, ii] -= sv.KI
    if r2:
        Cu[:, iii] -= sv.KII
    Du = -sv.Kx @ K
    Ac = np.zeros((N, N))
    Bc = np.zeros((N, p))
    Ac[ix] = mdl.Phi @ Mx + mdl.Gamma @ Cu
    Bc[ix] = mdl.Phi @ K + mdl.Gamma @ Du
    dt = gains.dt_s
    if r:
        Ac[ii] = -dt * Ir @ Mx
        Ac[ii, ii] += np.eye(r)
        Bc[ii] = -dt * Ir @ K
    if r2:
        Ac[iii, iii] = np.eye(r2)
        Ac[iii, ii] += dt * np.eye(r2)
    Ac[iu] = Cu
    Bc[iu] = Du
    return control.ss(Ac, Bc, Cu, Du, dt)


def loop_at_input(ctrl: control.StateSpace, plant_d: control.StateSpace) -> control.StateSpace:
    """L(z) = −C(z) P(z): from an input injected at the plant to the controller's
    answer, with the sign of negative feedback (u = −L u closes the loop)."""
    return -control.series(plant_d, ctrl)


def channel_loop(L: control.StateSpace, i: int) -> control.StateSpace:
    """L_i: channel i's loop with every other channel closed (u_j = −(L u)_j)."""
    others = np.eye(L.ninputs)
    others[i, i] = 0.0
    # L (I + E L)⁻¹ with E the other channels: the loop seen from channel i.
    closed = control.feedback(L, control.ss([], [], [], others, L.dt), sign=-1)
    return control.ss(closed.A, closed.B[:, [i]], closed.C[[i], :], closed.D[[i]][:, [i]], L.dt)


class FrequencyResponse:
    """A discrete state space's response at any frequencies: batched LU solves of
    (zI − A) X = B, a chunk of frequencies per call."""

    CHUNK = 128

    def __init__(self, sys: control.StateSpace):
        self._A = np.asarray(sys.A, float)
        self._B = np.asarray(sys.B, float).astype(complex)
        self._C = np.asarray(sys.C, float)
        self._D = np.asarray(sys.D, float)
        self.dt = sys.dt

    def __call__(self, w: np.ndarray) -> np.ndarray:
        """(len(w), outputs, inputs) complex."""
        z = np.exp(1j * np.asarray(w, float) * self.dt)
        n = self._A.shape[0]
        out = np.empty((z.size,) + self._D.shape, complex)
        for k in range(0, z.size, self.CHUNK):
            zk = z[k : k + self.CHUNK]
            M = zk[:, None, None] * np.eye(n) - self._A
            X = np.linalg.solve(M, np.broadcast_to(self._B, (zk.size,) + self._B.shape))
            out[k : k + zk.size] = self._C @ X + self._D
        return out


def channel_responses(Lw: np.ndarray, i: int) -> np.ndarray:
    """L_i(ω) from L(ω) (len(w), m, m): channel i's loop with the others closed."""
    m = Lw.shape[1]
    E = np.eye(m)
    E[i, i] = 0.0
    # L (I + E L)⁻¹ = ((I + E L)⁻ᵀ Lᵀ)ᵀ
    closed = np.linalg.solve(np.swapaxes(np.eye(m) + E @ Lw, 1, 2), np.swapaxes(Lw, 1, 2))
    return np.swapaxes(closed, 1, 2)[:, i, i]


def frequencies(dt_s: float) -> np.ndarray:
    return np.logspace(math.log10(LOWEST_FREQUENCY_RAD_S), math.log10(0.999 * math.pi / dt_s),
                       FREQUENCY_POINTS)  # fmt: skip


def disk_range(alpha: float) -> tuple[tuple[float, float], float]:
    """Gain range and phase margin (deg) of a balanced (skew 0) disk margin α."""
    if alpha >= 2.0:
        return (0.0, math.inf), 90.0
    low, high = (1 - alpha / 2) / (1 + alpha / 2), (1 + alpha / 2) / (1 - alpha / 2)
    return (low, high), math.degrees(2 * math.atan(alpha / 2))


def _crossings(values: np.ndarray, w: np.ndarray, at) -> list[float]:
    """Frequencies where ``at(ω)`` (real) changes sign, refined from the grid values."""
    lw = np.log(w)
    out = []
    for k in np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0):
        out.append(math.exp(scipy.optimize.brentq(lambda x: at(math.exp(x)), lw[k], lw[k + 1],
                                                  xtol=1e-12)))  # fmt: skip
    return out


def channel_margins(name: str, Li, w: np.ndarray, resp: np.ndarray) -> ChannelMargins:
    """Margins of one channel's loop, ``Li(ω) -> complex`` with ``resp`` its values on
    the grid w (the closed loop assumed stable)."""
    gains = [
        (wc, Li(np.array([wc]))[0])
        for wc in _crossings(np.abs(resp) - 1.0, w, lambda x: abs(Li(np.array([x]))[0]) - 1.0)
    ]
    phases = [Li(np.array([wp]))[0] for wp in
              _crossings(resp.imag, w, lambda x: Li(np.array([x]))[0].imag)]  # fmt: skip
    factors = [1.0 / abs(L) for L in phases if L.real < 0]
    if gains:
        # −L = e^{j PM} at a crossover; a delay τ turns it by −ωτ: unstable at
        # ωτ = PM mod 2π.
        pms = [math.degrees(np.angle(-L)) for _, L in gains]
        k = int(np.argmin(pms))
        phase, crossover = pms[k], gains[k][0]
        delay = min(math.radians(p % 360.0) / wc for p, (wc, _) in zip(pms, gains))
    else:
        phase, crossover, delay = math.inf, math.nan, math.inf
    alpha = 1.0 / float(np.max(np.abs(1.0 / (1.0 + resp) - 0.5)))
    gain_range, disk_phase = disk_range(alpha)
    return ChannelMargins(
        name=name, gain_margin=min((f for f in factors if f > 1.0), default=math.inf),
        gain_reduction=max((f for f in factors if f < 1.0), default=0.0),
        phase_margin_deg=phase, crossover_rad_s=crossover, delay_margin_s=delay,
        disk_margin=alpha, disk_gain_range=gain_range, disk_phase_margin_deg=disk_phase,
    )  # fmt: skip


def _scaled_norm(M: np.ndarray, logd: np.ndarray) -> float:
    d = np.exp(np.concatenate([[0.0], logd]))
    return float(np.linalg.norm((d[:, None] * M) / d[None, :], 2))


def _balanced(Ms: np.ndarray, sweeps: int = 8) -> np.ndarray:
    """log D per matrix from Osborne balancing of |M| (row and column sums equalized)."""
    n = Ms.shape[-1]
    absm = np.abs(Ms) + 1e-300
    logd = np.zeros(Ms.shape[:-1])
    for _ in range(sweeps):
        d = np.exp(logd)
        scaled = d[..., :, None] * absm / d[..., None, :]
        off = scaled * (1 - np.eye(n))
        logd += 0.25 * (np.log(off.sum(axis=-2) + 1e-300) - np.log(off.sum(axis=-1) + 1e-300))
    return logd - logd[..., :1]


def mu_upper_bound(M: np.ndarray) -> float:
    """min over positive diagonal D of σ̄(D M D⁻¹): the upper bound of the structured
    singular value for complex scalar blocks (exact for up to three), from the
    Osborne-balanced start polished by Nelder–Mead."""
    m = M.shape[0]
    if m == 1:
        return float(abs(M[0, 0]))
    start = _balanced(M[None])[0, 1:]
    options = {"xatol": 1e-8, "fatol": 1e-12, "maxiter": 4000}
    res = scipy.optimize.minimize(
        lambda d: _scaled_norm(M, d), start, method="Nelder-Mead", options=options
    )
    return min(float(res.fun), _scaled_norm(M, start), _scaled_norm(M, np.zeros(m - 1)))


REFINED_FREQUENCIES = 6  # the worst balanced bounds, polished


def multivariable_disk_margin(Lw: np.ndarray) -> float:
    """α for independent balanced disk perturbations in every channel at once, from
    L(ω) on the grid."""
    m = Lw.shape[1]
    Ms = np.linalg.inv(np.eye(m) + Lw) - 0.5 * np.eye(m)
    logd = _balanced(Ms)
    d = np.exp(logd)
    rough = np.linalg.norm(d[:, :, None] * Ms / d[:, None, :], 2, axis=(1, 2))
    worst = max(mu_upper_bound(Ms[k]) for k in np.argsort(rough)[-REFINED_FREQUENCIES:])
    return 1.0 / worst if worst > 0 else math.inf


DELAY_SCAN_STEP_S = 0.005
DELAY_SCAN_MAX_S = 0.1
DELAY_TOL_S = 2e-4


def _stable(A: np.ndarray) -> bool:
    poles = np.linalg.eigvals(A)
    # z = 1 exactly: an integrator the design leaves alone (ψ when it is not a state).
    return bool(np.all((np.abs(poles) < 1.0) | (np.abs(poles - 1.0) < UNCONTROLLED_POLE_TOL)))


def _closed_loop(P: control.StateSpace, ctrl: control.StateSpace) -> np.ndarray:
    """The closed loop's state matrix, plant and controller (u = C ξ + D y, y = C_p x)."""
    Ap, Bp, Cp = P.A, P.B, P.C
    Ac, Bc, Cc, Dc = ctrl.A, ctrl.B, ctrl.C, ctrl.D
    return np.block([[Ap + Bp @ Dc @ Cp, Bp @ Cc], [Bc @ Cp, Ac]])


def uniform_delay_margin(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, ctrl: control.StateSpace, base_delay_s: float
) -> float:
    """The smallest extra delay, the same on every input, that destabilizes the sampled
    loop — with the delayed input sampled exactly (``delayed_zoh``), not as a phase
    lag, which overstates a fractional delay near the Nyquist frequency.  Scanned in
    DELAY_SCAN_STEP_S, then bisected; inf beyond DELAY_SCAN_MAX_S."""

    Phi = expm(A * ctrl.dt)

    def stable(extra: float) -> bool:
        P = delayed_zoh(A, B, C, ctrl.dt, base_delay_s + extra, Phi)
        return _stable(_closed_loop(P, ctrl))

    if not stable(0.0):
        return 0.0
    lo = 0.0
    while lo < DELAY_SCAN_MAX_S:
        hi = lo + DELAY_SCAN_STEP_S
        if not stable(hi):
            while hi - lo > DELAY_TOL_S:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if stable(mid) else (lo, mid)
            return lo
        lo = hi
    return math.inf


def design_margins(gains: Gains, airframe: Airframe, fc_loop: FcLoop | None = None) -> Margins:
    """Every margin of ``gains`` at the plant input (module docstring)."""
    A, B, C, fc_delay = continuous_plant(gains, airframe, fc_loop)
    plant_d = delayed_zoh(A, B, C, gains.dt_s, fc_delay)
    ctrl = controller(gains)
    L = loop_at_input(ctrl, plant_d)
    stable = _stable(_closed_loop(plant_d, ctrl))
    response = FrequencyResponse(L)
    w = frequencies(L.dt)
    Lw = response(w)
    channels = tuple(
        channel_margins(
            n, lambda x, i=i: channel_responses(response(x), i), w, channel_responses(Lw, i)
        )
        for i, n in enumerate(gains.input_names)
    )
    alpha = multivariable_disk_margin(Lw)
    gain_range, phase = disk_range(alpha)
    p = Plant.from_airframe(airframe, fc_loop)
    is_attitude = gains.interface == "attitude"
    delay_margin = uniform_delay_margin(A, B, C, ctrl, fc_delay) if stable else 0.0
    return Margins(
        channels=channels, disk_margin=alpha, disk_gain_range=gain_range,
        disk_phase_margin_deg=phase, uniform_delay_margin_s=delay_margin,
        closed_loop_stable=stable,
        fc_loop=p.fc_loop.name if is_attitude else "none (direct interface)",
        fc_delay_s=p.fc_loop.delay_s if is_attitude else 0.0,
    )  # fmt: skip


def closed_loop_radius(gains: Gains, airframe: Airframe, fc_loop: FcLoop | None = None) -> float:
    """Spectral radius of the sampled closed loop on ``fc_loop`` (an integrator the design
    leaves alone, z = 1 exactly, not counted): below 1 is stable."""
    plant_d = plant(gains, airframe, fc_loop)
    poles = np.linalg.eigvals(_closed_loop(plant_d, controller(gains)))
    counted = poles[np.abs(poles - 1.0) >= UNCONTROLLED_POLE_TOL]
    return float(np.max(np.abs(counted))) if counted.size else 0.0
