"""Depth noise per sensor: axial noise growing with distance, missing readings, quantisation.

- `tof` (Femto W, Kinect v2): sigma_z = 0.0012 + 0.0019 (z - 0.4)^2 m, the axial model of Nguyen et al. 2012
  (measured on a Kinect; used here as the ToF sensors' figure [unconfirmed for ToF]); 1 mm quantisation.
- `stereo` (D435i): RMS = z^2 * subpixel / (f_px * baseline) with subpixel 0.08 (Intel's tuning paper:
  about 1 / 4 / 15 mm at 0.5 / 1 / 2 m); quantised in disparity steps of 1/8 px.
- `structured_light` (Kinect v1): Nguyen et al.'s sigma_z, measured on this very sensor ("Modeling Kinect
  Sensor Noise for Improved 3D Reconstruction and Tracking", 3DIMPVT 2012); quantised in disparity steps of
  1/8 px of the IR camera (f about 580 px, projector baseline 7.5 cm), so a step is z^2 / (8 f b): 1.4 mm at
  0.7 m, 7 cm at 5 m (Khoshelham & Elberink, "Accuracy and Resolution of Kinect Depth Data for Indoor Mapping
  Applications", Sensors 2012).  Its projector sits `baseline_m` to the camera's +x (image +u) side, so the
  pattern does not reach a band on the -u side of every raised object: those pixels get no reading (the
  shadow's side as Kinect v1 depth images show it, left of objects [unconfirmed for a driver that mirrors
  the image]; the registration's own holes are not modelled).
- All lose readings (0) at depth discontinuities (a 4-neighbour more than `edge_jump_m` away: flying pixels
  removed; each such pixel is lost with probability `edge_dropout`) and at grazing angles (surface more than
  `grazing_deg` from facing the camera; its normal from the back-projected points' central differences, as
  numpy.gradient takes them, one-sided at the image border).  A pixel without a reading stays 0.

Depth comes from an active sensor (its own IR illumination), so light levels do not change it: in the dark
the colour image degrades and the depth does not, as in RLGD's frames.

The axial noise is Gaussian, drawn by Box-Muller from float32 uniforms (exact to |n| < 5.7 sigma: below
1e-8 of the mass is cut); then a uniform per discontinuity pixel decides its dropout.
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass

import cv2
import numpy as np

from graspsim.errors import SpecError

_KINDS = ("tof", "stereo", "structured_light")
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))  # a pixel and its 4 neighbours


@dataclass(frozen=True)
class DepthNoiseModel:
    kind: str  # "tof" | "stereo" | "structured_light"
    focal_px: float  # where disparity is counted: the stereo pair's, the structured-light IR camera's
    baseline_m: float = 0.05
    edge_jump_m: float = 0.03
    grazing_deg: float = 78.0
    edge_dropout: float = 0.6  # probability that a discontinuity pixel has no reading
    subpixel: float = 0.08

    def __post_init__(self) -> None:
        checks = (
            ("kind", self.kind in _KINDS, f"must be one of {', '.join(_KINDS)}"),
            ("focal_px", self.focal_px > 0, "must be > 0"),
            ("baseline_m", self.baseline_m > 0, "must be > 0"),
            ("edge_jump_m", self.edge_jump_m > 0, "must be > 0"),
            ("grazing_deg", 0 < self.grazing_deg <= 90, "must be in (0, 90]"),
            ("edge_dropout", 0 <= self.edge_dropout <= 1, "must be a probability in [0, 1]"),
            ("subpixel", self.subpixel >= 0, "must be >= 0"),
        )
        for name, ok, reason in checks:
            if not ok:
                raise SpecError("DepthNoiseModel", name, getattr(self, name), reason)

    def sigma(self, z: np.ndarray) -> np.ndarray:
        """Axial noise (m, rms) at depth z."""
        if self.kind != "stereo":
            return 0.0012 + 0.0019 * (z - 0.4) ** 2
        return z**2 * self.subpixel / (self.focal_px * self.baseline_m)

    def quantise(self, z: np.ndarray) -> np.ndarray:
        """What the sensor reports for a true depth z: 1 mm steps (tof) or 1/8 px disparity steps (the
        disparity sensors)."""
        if self.kind == "tof":
            return np.round(z * 1000.0) / 1000.0
        step = self.focal_px * self.baseline_m  # disparity (px) = f * b / z
        disparity = np.round(step / np.maximum(z, 1e-6) * 8.0) / 8.0
        return np.where(disparity > 0, step / np.maximum(disparity, 1e-9), 0.0)

    def apply(self, depth: np.ndarray, K: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The sensor's float32 depth image for an ideal one (metres, 0 = no reading)."""
        z = np.ascontiguousarray(depth, dtype=np.float32)
        if z.ndim != 2 or min(z.shape) < 2:
            raise SpecError("DepthNoiseModel.apply", "depth", z.shape, "must be a 2-D image of at least 2 x 2")
        out = self._noisy_reading(z, rng)
        spread = _neighbour_spread(z)
        jump = np.flatnonzero(spread > np.float32(self.edge_jump_m))
        flat = out.reshape(-1)
        flat[self._grazing(z, spread, K)] = 0.0
        if self.kind == "structured_light":  # geometry alone: no draws, so the others' streams are unchanged
            out[_projector_shadow(z, float(K[0, 0]) * self.baseline_m)] = 0.0
        out[~(z > 0)] = 0.0  # no reading stays no reading
        flat[jump[rng.random(jump.size, dtype=np.float32) < self.edge_dropout]] = 0.0
        return out

    def _noisy_reading(self, z: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """quantise(z + sigma(z) * N(0, 1)) in float32, computed in place on the noise array (no temporaries)."""
        reading = _standard_normal(rng, z.size).reshape(z.shape)
        spread = _work("sigma", z.shape, np.float32)
        if self.kind != "stereo":
            np.subtract(z, np.float32(0.4), out=spread)
            cv2.multiply(spread, spread, dst=spread, scale=0.0019)
            spread += np.float32(0.0012)
        else:
            cv2.multiply(z, z, dst=spread, scale=self.subpixel / (self.focal_px * self.baseline_m))
        reading *= spread
        reading += z
        if self.kind == "tof":
            reading *= np.float32(1000.0)
            np.rint(reading, out=reading)
            reading /= np.float32(1000.0)
            return reading
        step = np.float32(self.focal_px * self.baseline_m)
        np.maximum(reading, np.float32(1e-6), out=reading)
        np.divide(step, reading, out=reading)  # disparity, px
        reading *= np.float32(8.0)
        np.rint(reading, out=reading)
        reading /= np.float32(8.0)
        positive = reading > 0
        np.divide(step, reading, out=reading, where=positive)
        reading[~positive] = 0.0
        return reading

    def _grazing(self, z: np.ndarray, spread: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Flat indices of the pixels, not at a discontinuity, whose surface is turned more than grazing_deg
        away from the viewing ray.

        The normal n is the cross product of the back-projected points' image-space differences.  With the
        ray r = (a, b, 1) (a = (u - cx) / fx, b = (v - cy) / fy) and the points z r, n is parallel to
        (-p, -q, 1 + a p + b q), where p = fx (z+ - z-) / (z+ + z-) over the two neighbours along u that
        numpy.gradient uses (central inside, the pixel itself at the border, where the sum is the neighbour's
        depth alone), q likewise along v, and n . r is that same positive factor times 1: so the incidence
        exceeds the limit exactly when p^2 + q^2 + (1 + a p + b q)^2 > 1 / (cos(limit)^2 |r|^2).  |p| and |q|
        are at most f s / (z - s) for the largest neighbour difference s, so only the pixels whose s exceeds a
        fixed fraction of z (edges and steep faces: about 1 % of a desk scene) can qualify; they alone are
        evaluated."""
        h, w = z.shape
        fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
        cos_limit = np.cos(np.radians(self.grazing_deg))
        fraction = _candidate_fraction(h, w, fx, fy, cx, cy, cos_limit)
        steep = np.flatnonzero(spread > np.float32(fraction) * z)
        steep = steep[spread.reshape(-1)[steep] <= np.float32(self.edge_jump_m)]  # discontinuities: dropout only
        row, col = np.divmod(steep, w)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            p = fx * _relative_slope(z, row, col, axis=1)
            q = fy * _relative_slope(z, row, col, axis=0)
            a, b = (col - cx) / fx, (row - cy) / fy
            turned = p * p + q * q + (1.0 + a * p + b * q) ** 2
            return steep[turned * (cos_limit**2 * (a * a + b * b + 1.0)) > 1.0]


def _projector_shadow(z: np.ndarray, focal_baseline: float) -> np.ndarray:
    """Bool (H, W): the pixels the projector's pattern does not reach, for a projector b to the camera's +x.

    The point seen at column u and depth z lies on the projector's ray through p = u - f b / z (f in the
    image's pixels); a row is one epipolar plane, and along a ray the nearer point is seen further along +u.
    So a pixel is shadowed when a pixel further along +u reaches a smaller p: a nearer surface (with the side
    faces a depth jump hides) crosses its ray.  A pixel's surface spans its footprint, so it reaches half a
    pixel towards -u (p - 1/2): behind a step from z1 up to z0 the band is then f b (1/z1 - 1/z0) pixels
    wide on average, as the continuous edge casts it.  Pixels without a reading cast no shadow."""
    with np.errstate(divide="ignore"):
        ray = np.arange(z.shape[1], dtype=np.float32) - np.float32(focal_baseline) / z
    ray[~(z > 0)] = np.inf
    reach = np.minimum.accumulate(ray[:, :0:-1], axis=1)[:, ::-1]  # column u: the least p over columns > u
    reach -= np.float32(0.5)
    shadow = np.zeros(z.shape, dtype=bool)
    np.greater(ray[:, :-1], reach, out=shadow[:, :-1])
    return shadow


def _neighbour_spread(z: np.ndarray) -> np.ndarray:
    """Per pixel, the largest |z_n - z| over its 4-neighbours (outside the image counts as no neighbour):
    max(max_n z_n - z, z - min_n z_n), from a dilation and an erosion (exactly the float32 differences).
    The result lives in this thread's work arrays: valid until the next call."""
    above = cv2.dilate(z, _CROSS, dst=_work("above", z.shape, np.float32))
    below = cv2.erode(z, _CROSS, dst=_work("below", z.shape, np.float32))
    cv2.subtract(above, z, dst=above)
    cv2.subtract(z, below, dst=below)
    return cv2.max(above, below, dst=above)


def _relative_slope(z: np.ndarray, row: np.ndarray, col: np.ndarray, axis: int) -> np.ndarray:
    """(z+ - z-) / (z+ + z-) at the given pixels along axis (1: u, 0: v), with numpy.gradient's neighbours:
    both inside; at the border the pixel itself and its neighbour, where the sum is the neighbour alone."""
    size = z.shape[axis]
    at = col if axis == 1 else row
    low, high = np.maximum(at - 1, 0), np.minimum(at + 1, size - 1)
    if axis == 1:
        z_low, z_high = z[row, low].astype(np.float64), z[row, high].astype(np.float64)
    else:
        z_low, z_high = z[low, col].astype(np.float64), z[high, col].astype(np.float64)
    total = np.where(at == 0, z_high, np.where(at == size - 1, z_low, z_low + z_high))
    return (z_high - z_low) / total


@functools.lru_cache(maxsize=16)
def _candidate_fraction(h: int, w: int, fx: float, fy: float, cx: float, cy: float, cos_limit: float) -> float:
    """A fraction k of z such that a pixel whose neighbour spread s is at most k z cannot be grazing.

    With g = s / (z - s) bounding |p| / fx and |q| / fy, p^2 + q^2 + (1 + a p + b q)^2 is at most
    (fx^2 + fy^2) g^2 + (1 + t g)^2 (t = max|a| fx + max|b| fy), and the limit is at least the one of the
    image's corner ray: g0 solves the equality, k = g0 / (1 + g0), less a margin for float32 rounding
    (-1, so every pixel is tested, where the corner ray's limit is below 1)."""
    a_max, b_max = max(cx, w - 1 - cx) / fx, max(cy, h - 1 - cy) / fy
    floor = 1.0 / (cos_limit**2 * (1.0 + a_max**2 + b_max**2)) * (1.0 - 1e-6)
    t = a_max * fx + b_max * fy
    quad, lin, const = fx**2 + fy**2 + t**2, 2.0 * t, 1.0 - floor
    if const >= 0:  # a limit so tight that even a surface facing the camera can exceed it off-axis: test all
        return -1.0
    g0 = (-lin + np.sqrt(lin**2 - 4.0 * quad * const)) / (2.0 * quad)
    return float(g0 / (1.0 + g0)) * (1.0 - 1e-3)


def _standard_normal(rng: np.random.Generator, n: int) -> np.ndarray:
    """n standard normal float32 values by Box-Muller (about 4x faster than rng.standard_normal's float32)."""
    half = (n + 1) // 2
    uniform = rng.random(dtype=np.float32, out=_work("uniform", (2 * half,), np.float32))
    radius, angle = uniform[:half], uniform[half:]
    np.subtract(np.float32(1.0), radius, out=radius)  # (0, 1]: its log is finite
    np.log(radius, out=radius)
    radius *= np.float32(-2.0)
    np.sqrt(radius, out=radius)
    angle *= np.float32(2.0 * np.pi)
    normal = np.empty(2 * half, np.float32)
    np.cos(angle, out=normal[:half])
    np.sin(angle, out=normal[half:])
    normal[:half] *= radius
    normal[half:] *= radius
    return normal[:n]


_WORK = threading.local()


def _work(name: str, shape: tuple[int, ...], dtype: type) -> np.ndarray:
    """A per-thread scratch array, reused across frames: a fresh multi-megabyte temporary can pay its page
    faults on every frame."""
    arrays = _WORK.__dict__.setdefault("arrays", {})
    array = arrays.get(name)
    if array is None or array.shape != shape or array.dtype != dtype:
        array = arrays[name] = np.empty(shape, dtype)
    return array
