"""The low-light colour sensor model, applied to the rendered image treated as linear irradiance.

The renderer's 8-bit output is linearised (gamma 2.2), then exposed like a real sensor: auto-gain brings the
frame's mean towards a target, but only up to a maximum gain; photo-electrons are Poisson with a full well of
`full_well_e` electrons at unit gain; read noise is Gaussian in electrons; both are amplified by the gain;
the result is clipped, gamma-encoded and quantised to 8 bits.  A dim frame therefore comes out dark (the
gain saturates) and noisy (few electrons, amplified), as real low-light frames do; a bright frame is nearly
untouched.  The figures follow the physical form in TECH-NOTES ("Unprocessing images", Brooks et al. 2019).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GAMMA = 2.2


@dataclass(frozen=True)
class ColourSensorModel:
    full_well_e: float = 4000.0  # electrons for a full-scale pixel at unit gain
    read_noise_e: float = 3.0  # Gaussian read noise, electrons rms
    max_gain: float = 16.0  # auto-gain stops here (ISO ceiling)
    target_mean: float = 0.18  # auto-gain aims the linear frame mean at mid-grey
    bits: int = 8

    def gain_for(self, linear: np.ndarray) -> float:
        mean = float(linear.mean())
        return float(np.clip(self.target_mean / max(mean, 1e-9), 1.0, self.max_gain))

    def apply(self, rgb: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        """A noisy 8-bit frame and the gain used."""
        linear = (rgb.astype(np.float64) / 255.0) ** GAMMA
        gain = self.gain_for(linear)
        electrons = rng.poisson(linear * self.full_well_e).astype(np.float64)
        electrons += rng.normal(0.0, self.read_noise_e, size=electrons.shape)
        exposed = np.clip(electrons * gain / self.full_well_e, 0.0, 1.0)
        levels = 2**self.bits - 1
        encoded = np.round(exposed ** (1.0 / GAMMA) * levels)
        return encoded.astype(np.uint8), gain
