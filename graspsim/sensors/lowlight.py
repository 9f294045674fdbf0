"""The low-light colour sensor model, applied to the rendered image treated as linear irradiance.

The renderer's 8-bit output is linearised (gamma 2.2), then exposed like a real sensor: auto-gain brings the
frame's mean towards a target, but only up to a maximum gain; photo-electrons are Poisson with a full well of
`full_well_e` electrons at unit gain; read noise is Gaussian in electrons; both are amplified by the gain;
the result is clipped, gamma-encoded and quantised to 8 bits.  A dim frame therefore comes out dark (the
gain saturates) and noisy (few electrons, amplified), as real low-light frames do; a bright frame is nearly
untouched.  The figures follow the physical form in TECH-NOTES ("Unprocessing images", Brooks et al. 2019).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

GAMMA = 2.2
_LINEARISE = (np.arange(256) / 255.0) ** GAMMA
_ENCODE_STEPS = 1 << 16
POISSON_BELOW_E = 50.0


@functools.lru_cache(maxsize=4)
def _encode_table(bits: int) -> np.ndarray:
    levels = 2**bits - 1
    return np.round((np.arange(_ENCODE_STEPS) / (_ENCODE_STEPS - 1)) ** (1.0 / GAMMA) * levels).astype(np.uint8)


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
        linear = _LINEARISE[rgb]  # a table lookup: (v / 255) ** 2.2 for the 256 input levels
        gain = self.gain_for(linear)
        expected = (linear * self.full_well_e).astype(np.float32)
        # shot noise: Poisson where few electrons arrive (the dark pixels, where its shape matters); above
        # POISSON_BELOW_E its normal approximation, which is indistinguishable there and much faster
        noise = rng.standard_normal(size=expected.shape, dtype=np.float32)
        electrons = expected + np.sqrt(expected) * noise
        few = expected < POISSON_BELOW_E
        if few.any():
            electrons[few] = rng.poisson(expected[few])
        electrons += rng.standard_normal(size=electrons.shape, dtype=np.float32) * np.float32(self.read_noise_e)
        exposed = np.clip(electrons * np.float32(gain / self.full_well_e), 0.0, 1.0)
        # gamma-encode and quantise through a fine table: exact to well below one output level
        index = (exposed * (_ENCODE_STEPS - 1) + 0.5).astype(np.int32)
        return _encode_table(self.bits)[index], gain
