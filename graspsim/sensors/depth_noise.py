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
        z = depth.astype(np.float64)
        valid = z > 0
        noisy = z + rng.normal(0.0, 1.0, size=z.shape) * self.sigma(z)
        # discontinuities: any 4-neighbour far away in depth
        pad = np.pad(z, 1, mode="edge")
        jump = np.zeros_like(z, dtype=bool)
        for dv, du in ((0, 1), (2, 1), (1, 0), (1, 2)):
            neighbour = pad[dv : dv + z.shape[0], du : du + z.shape[1]]
            jump |= np.abs(neighbour - z) > self.edge_jump_m
        drop = jump & (rng.random(z.shape) < self.edge_dropout)
        # grazing angles: normal from the back-projected point cloud's gradients
        h, w = z.shape
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        pts = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=-1)
        du_vec = np.gradient(pts, axis=1)
        dv_vec = np.gradient(pts, axis=0)
        normal = np.cross(du_vec, dv_vec)
        norm = np.linalg.norm(normal, axis=-1)
        ray = pts / np.maximum(np.linalg.norm(pts, axis=-1, keepdims=True), 1e-9)
        cos_incidence = np.abs(np.sum(normal * ray, axis=-1)) / np.maximum(norm, 1e-12)
        grazing = (norm > 0) & (cos_incidence < np.cos(np.radians(self.grazing_deg))) & ~jump
        out = self.quantise(noisy)
        out[~valid | drop | grazing] = 0.0
        return out.astype(np.float32)
