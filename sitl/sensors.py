"""Measurement errors and wind gusts, from one seed.

Noise (the sensor side): zero-mean Gaussian, drawn afresh for every message,
with the standard deviations of the NOISE_* parameters.  Preset "paper" is
Bauer et al.'s measurement errors: X Y Z 1 cm, u v w 0.1 m/s, P Q R 0.05 °/s.

Gusts (the paper's state noise, entering u v w P Q R): continuous white noise
of intensity σ (m/s or rad/s per √s, the WIND_* parameters) discretized as a
body acceleration held over each gust step Δt with standard deviation
σ / √Δt, so every step adds a velocity (rate) increment of std σ √Δt and the
increments over one second have std σ, whatever Δt is.  The SITL redraws the
gust at every lockstep tick.  Preset "paper": u v 0.1 m/s, w 0.02 m/s,
P Q 5 °/s, R 2 °/s.

Noise, gusts and vision drops use separate generators spawned from the seed,
so turning one on does not change the others' draws.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.params import ParamStore

NOISE_PRESETS: dict[str, dict[str, float]] = {
    "none": {"NOISE_POS_M": 0.0, "NOISE_VEL_M_S": 0.0, "NOISE_RATE_DPS": 0.0, "NOISE_ANG_DEG": 0.0},
    "paper": {
        "NOISE_POS_M": 0.01,
        "NOISE_VEL_M_S": 0.1,
        "NOISE_RATE_DPS": 0.05,
        "NOISE_ANG_DEG": 0.0,
    },
}
WIND_PRESETS: dict[str, dict[str, float]] = {
    "none": {"WIND_UV_M_S": 0.0, "WIND_W_M_S": 0.0, "WIND_PQ_DPS": 0.0, "WIND_R_DPS": 0.0},
    "paper": {"WIND_UV_M_S": 0.1, "WIND_W_M_S": 0.02, "WIND_PQ_DPS": 5.0, "WIND_R_DPS": 2.0},
}


class Sensors:
    """Draws measurement noise, vision drops and gusts from seeded generators."""

    def __init__(self, params: ParamStore, seed: int):
        noise, drop, wind = np.random.SeedSequence(seed).spawn(3)
        self.params = params
        self._noise = np.random.default_rng(noise)
        self._drop = np.random.default_rng(drop)
        self._wind = np.random.default_rng(wind)

    def _noisy(self, true: np.ndarray, std: float) -> list[float]:
        """``true`` plus fresh noise of ``std`` (nothing drawn at 0), as floats for packing."""
        if std > 0:
            return (true + self._noise.normal(0.0, std, true.size)).tolist()
        return true.tolist()

    def position_m(self, true: np.ndarray) -> list[float]:
        return self._noisy(true, self.params["NOISE_POS_M"])

    def velocity_m_s(self, true: np.ndarray) -> list[float]:
        return self._noisy(true, self.params["NOISE_VEL_M_S"])

    def rate_rad_s(self, true: np.ndarray) -> list[float]:
        return self._noisy(true, math.radians(self.params["NOISE_RATE_DPS"]))

    def angle_rad(self, true: np.ndarray) -> list[float]:
        return self._noisy(true, math.radians(self.params["NOISE_ANG_DEG"]))

    def vision_dropped(self) -> bool:
        pct = self.params["VIS_DROP_PCT"]
        return pct > 0 and self._drop.random() * 100.0 < pct

    def gust_accel(self, step_s: float) -> np.ndarray | None:
        """Body accelerations on u v w P Q R for one gust step (None when calm)."""
        p = self.params
        pq = math.radians(p["WIND_PQ_DPS"])
        std = np.array(
            [
                p["WIND_UV_M_S"],
                p["WIND_UV_M_S"],
                p["WIND_W_M_S"],
                pq,
                pq,
                math.radians(p["WIND_R_DPS"]),
            ]
        )
        if not std.any():
            return None
        return self._wind.normal(0.0, 1.0, 6) * std / math.sqrt(step_s)
