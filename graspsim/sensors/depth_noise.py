"""Depth noise per sensor: axial noise growing with distance, missing readings, quantisation.

- `tof` (Femto W, Kinect v2): sigma_z = 0.0012 + 0.0019 (z - 0.4)^2 m, the axial model of Nguyen et al. 2012
  (measured on a Kinect; used here as the ToF sensors' figure [unconfirmed for ToF]); 1 mm quantisation.
- `stereo` (D435i): RMS = z^2 * subpixel / (f_px * baseline) with subpixel 0.08 (Intel's tuning paper:
  about 1 / 4 / 15 mm at 0.5 / 1 / 2 m); quantised in disparity steps of 1/8 px.
- Both lose readings (0) at depth discontinuities (a neighbour more than `edge_jump_m` away: flying pixels
  removed) and at grazing angles (surface more than `grazing_deg` from facing the camera).

Depth comes from an active sensor (its own IR illumination), so light levels do not change it: in the dark
the colour image degrades and the depth does not, as in RLGD's frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DepthNoiseModel:
    kind: str  # "tof" | "stereo"
    focal_px: float
    baseline_m: float = 0.05
    edge_jump_m: float = 0.03
    grazing_deg: float = 78.0
    edge_dropout: float = 0.6  # probability that a discontinuity pixel has no reading
    subpixel: float = 0.08

    def sigma(self, z: np.ndarray) -> np.ndarray:
        if self.kind == "tof":
            return 0.0012 + 0.0019 * (z - 0.4) ** 2
        if self.kind == "stereo":
            return z**2 * self.subpixel / (self.focal_px * self.baseline_m)
        raise ValueError(f"unknown depth model {self.kind!r}")

    def quantise(self, z: np.ndarray) -> np.ndarray:
        if self.kind == "tof":
            return np.round(z * 1000.0) / 1000.0
        step = self.focal_px * self.baseline_m  # disparity (px) = f * b / z
        disparity = np.round(step / np.maximum(z, 1e-6) * 8.0) / 8.0
        return np.where(disparity > 0, step / np.maximum(disparity, 1e-9), 0.0)

    def apply(self, depth: np.ndarray, K: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        z = depth.astype(np.float32)
        valid = z > 0
        noisy = z + rng.standard_normal(size=z.shape, dtype=np.float32) * self.sigma(z).astype(np.float32)
        # discontinuities: any 4-neighbour far away in depth
        jump = np.zeros(z.shape, dtype=bool)
        horizontal = np.abs(np.diff(z, axis=1)) > self.edge_jump_m
        vertical = np.abs(np.diff(z, axis=0)) > self.edge_jump_m
        jump[:, 1:] |= horizontal
        jump[:, :-1] |= horizontal
        jump[1:, :] |= vertical
        jump[:-1, :] |= vertical
        drop = jump & (rng.random(z.shape, dtype=np.float32) < self.edge_dropout)
        grazing = self._grazing(z, K) & ~jump
        out = self.quantise(noisy)
        out[~valid | drop | grazing] = 0.0
        return out.astype(np.float32)

    def _grazing(self, z: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Pixels whose surface is turned more than grazing_deg away from the viewing ray.

        The surface normal is the cross product of the back-projected point cloud's image-space gradients."""
        h, w = z.shape
        xn = ((np.arange(w, dtype=np.float32) - K[0, 2]) / K[0, 0])[None, :]  # x / z per column
        yn = ((np.arange(h, dtype=np.float32) - K[1, 2]) / K[1, 1])[:, None]  # y / z per row
        x, y = xn * z, yn * z
        xu, yu, zu = np.gradient(x, axis=1), np.gradient(y, axis=1), np.gradient(z, axis=1)
        xv, yv, zv = np.gradient(x, axis=0), np.gradient(y, axis=0), np.gradient(z, axis=0)
        nx, ny, nz = yu * zv - zu * yv, zu * xv - xu * zv, xu * yv - yu * xv
        # the ray through a pixel is (xn, yn, 1): cos of incidence = |n . ray| / (|n| |ray|)
        dot = np.abs(nx * xn + ny * yn + nz)
        norms = np.sqrt((nx * nx + ny * ny + nz * nz) * (xn * xn + yn * yn + 1.0))
        cos_limit = np.float32(np.cos(np.radians(self.grazing_deg)))
        return (norms > 0) & (dot < cos_limit * norms)
