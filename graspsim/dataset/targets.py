"""GG-CNN-style training targets: the quality, cos 2θ, sin 2θ and width maps a map network learns to output.

The rule is the one the reference training code of GG-CNN (Morrison, Corke, Leitner: "Closing the Loop for
Robotic Grasping: A Real-time, Generative Grasp Synthesis Approach", RSS 2018) draws its targets by, and that
GR-ConvNet's (Kumra, Joshi, Sahin: "Antipodal Robotic Grasping using Generative Residual Convolutional Neural
Network", IROS 2020) keeps unchanged:

- each positive rectangle fills only its centre third along the closing direction (the opening shrunk to a
  third, the jaw size kept), so Q peaks where the jaws' centre may go and not near the fingertips;
- a pixel is filled when its centre lies inside that rectangle or on its edge (pixel centres at integer
  coordinates, the convention of map_adapter.Crop);
- inside: quality 1, the angle's cos 2θ and sin 2θ, the whole opening (not the third) in units of
  `width_scale_px`, clipped to [0, 1];
- outside: quality 0, angle 0 (so cos 2θ = 1, sin 2θ = 0), width 0;
- rectangles are drawn in the order given and a later one overwrites an earlier one on every map: no
  averaging, so an overlap never carries an angle no label has.

The angle is graspsim's (towards image +y; GG-CNN's code measures it towards -y, see graspsim.rectangles), so
0.5 * atan2(sin2, cos2), map_adapter's decoding, gives back the rectangle's angle.  Rectangle centres stay
fractional, where the reference truncates them to whole pixels.  The module is pure: numpy and OpenCV only,
no torch, no files.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from graspsim.grasp import WIDTH_UNIT_PX
from graspsim.rectangles import GraspRectangle

if TYPE_CHECKING:  # map_adapter imports torch; only its Crop's fields are read here
    from graspsim.map_adapter import Crop

__all__ = [
    "FILL_FRACTION",
    "GraspMaps",
    "crop_and_resize",
    "grasp_maps",
    "rectangle_in_crop",
]

FILL_FRACTION = 1.0 / 3.0  # the reference's compact rectangle: a third of the opening, the whole jaw size
_EDGE_SLACK_PX = 1e-6  # a pixel centre on an edge counts as inside (as the reference's polygon fill), despite rounding


@dataclass(frozen=True)
class GraspMaps:
    """The four target maps, float32 (H, W) each, in the order a map network returns them."""

    quality: np.ndarray
    cos2: np.ndarray
    sin2: np.ndarray
    width: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.quality.shape

    def stack(self) -> np.ndarray:
        """(4, H, W) float32, the network's output order, for a loss over all four at once."""
        return np.stack([self.quality, self.cos2, self.sin2, self.width])


def _check_shape(shape: tuple[int, int]) -> tuple[int, int]:
    """Two positive integers, or a ValueError: a zero-sized map would train on nothing without a word."""
    if len(shape) != 2 or not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) for n in shape):
        raise ValueError(f"shape is {shape!r}: expected (height, width) as two integers")
    if min(shape) <= 0:
        raise ValueError(f"shape is {tuple(shape)}: both sides must be positive")
    return int(shape[0]), int(shape[1])


def _fill_region(
    rect: GraspRectangle, shape: tuple[int, int], fill_fraction: float
) -> tuple[tuple[slice, slice], np.ndarray] | None:
    """The pixels whose centres lie in the rectangle's filled part: a window of the image and a boolean mask
    over it, or None where none falls in the image (a rectangle partly or wholly outside is clipped)."""
    half_along = 0.5 * rect.width * fill_fraction
    half_across = 0.5 * rect.height
    c, s = math.cos(rect.angle), math.sin(rect.angle)
    reach_u = abs(c) * half_along + abs(s) * half_across
    reach_v = abs(s) * half_along + abs(c) * half_across
    h, w = shape
    u_lo = max(0, math.ceil(rect.u - reach_u - _EDGE_SLACK_PX))
    u_hi = min(w - 1, math.floor(rect.u + reach_u + _EDGE_SLACK_PX))
    v_lo = max(0, math.ceil(rect.v - reach_v - _EDGE_SLACK_PX))
    v_hi = min(h - 1, math.floor(rect.v + reach_v + _EDGE_SLACK_PX))
    if u_lo > u_hi or v_lo > v_hi:
        return None
    du = np.arange(u_lo, u_hi + 1, dtype=np.float64)[None, :] - rect.u
    dv = np.arange(v_lo, v_hi + 1, dtype=np.float64)[:, None] - rect.v
    along = du * c + dv * s  # the pixel's offset in the rectangle's own frame
    across = dv * c - du * s
    inside = (np.abs(along) <= half_along + _EDGE_SLACK_PX) & (np.abs(across) <= half_across + _EDGE_SLACK_PX)
    return (slice(v_lo, v_hi + 1), slice(u_lo, u_hi + 1)), inside


def grasp_maps(
    positives: Sequence[GraspRectangle],
    shape: tuple[int, int],
    *,
    width_scale_px: float = WIDTH_UNIT_PX,
    fill_fraction: float = FILL_FRACTION,
) -> GraspMaps:
    """The target maps of an image's positive rectangles, in the pixels the rectangles are given in.

    Draw them in the network input's pixels (rectangle_in_crop) so that width / width_scale_px is in the
    units the map adapter decodes (150 px of the input); drawn in observation pixels, crop_and_resize the
    maps, and the width stays in observation pixels.  Negatives are not drawn: as in the reference, Q is 0
    wherever no positive is, so a negative teaches only by the absence of a positive.
    """
    h, w = _check_shape(shape)
    if not (math.isfinite(width_scale_px) and width_scale_px > 0):
        raise ValueError(f"width_scale_px is {width_scale_px}: it must be a positive number of pixels")
    if not 0 < fill_fraction <= 1:
        raise ValueError(f"fill_fraction is {fill_fraction}: the filled part is a fraction of the opening in (0, 1]")
    quality = np.zeros((h, w), np.float32)
    cos2 = np.ones((h, w), np.float32)  # the reference's angle map is 0 off grasps: cos 0 = 1
    sin2 = np.zeros((h, w), np.float32)
    width = np.zeros((h, w), np.float32)
    for index, rect in enumerate(positives):
        if not isinstance(rect, GraspRectangle):
            raise TypeError(f"positives[{index}] is a {type(rect).__name__}, not a GraspRectangle")
        region = _fill_region(rect, (h, w), fill_fraction)
        if region is None:
            continue
        window, inside = region
        quality[window][inside] = 1.0
        cos2[window][inside] = math.cos(2.0 * rect.angle)
        sin2[window][inside] = math.sin(2.0 * rect.angle)
        width[window][inside] = min(max(rect.width / width_scale_px, 0.0), 1.0)
    return GraspMaps(quality, cos2, sin2, width)


def rectangle_in_crop(rect: GraspRectangle, box: Crop) -> GraspRectangle:
    """A rectangle in observation pixels as it lies in the network input cut by `box`: the inverse of
    Crop.to_observation, sizes divided by Crop.scale, the angle unchanged (the crop is square and scales
    both axes alike).  Drawing the targets after this, as the reference does after its own crop and zoom,
    keeps their edges sharp, where resizing drawn maps rounds them to the resize's pixels."""
    s = box.scale
    col = (rect.u - box.u0 + 0.5) / s - 0.5
    row = (rect.v - box.v0 + 0.5) / s - 0.5
    return GraspRectangle(col, row, rect.angle, rect.width / s, rect.height / s)


def _resize_one(array: np.ndarray, box: Crop, size: int, interpolation: int) -> np.ndarray:
    """One array cut to the box and resized to its size (Crop.cut: the window map_adapter.prepare_input cuts)."""
    h, w = array.shape[:2]
    if box.u0 < 0 or box.v0 < 0 or box.u0 + box.side > w or box.v0 + box.side > h:
        raise ValueError(
            f"crop (u0={box.u0}, v0={box.v0}, side={box.side}) does not fit an image of {w} x {h} px: "
            "it was cut for another image"
        )
    return box.cut(array, interpolation)


def crop_and_resize(
    maps_or_image: GraspMaps | np.ndarray, box: Crop, size: int | None = None
) -> GraspMaps | np.ndarray:
    """Targets or an image cut and resized as the map adapter cuts the observation, so they line up pixel for
    pixel with the network input.

    The interpolation is the adapter's: INTER_AREA for an (H, W, 3) colour image, INTER_NEAREST for a
    2-D array (as for depth) and for every map (an area average would blend a label's quality with the
    background's and mix angles no label has).  Width maps keep the units they were drawn in; for the
    adapter's units draw in the crop instead (rectangle_in_crop).  `size` defaults to the box's own and
    must equal it: the box's scale is what maps a decoded grasp back to the observation.
    """
    size = box.size if size is None else size
    if size != box.size:
        raise ValueError(f"size is {size} but the crop was cut for {box.size}: decoding would use the crop's")
    if isinstance(maps_or_image, GraspMaps):
        return GraspMaps(
            *(
                _resize_one(m, box, size, cv2.INTER_NEAREST)
                for m in (maps_or_image.quality, maps_or_image.cos2, maps_or_image.sin2, maps_or_image.width)
            )
        )
    array = np.asarray(maps_or_image)
    if array.ndim == 3 and array.shape[2] == 3:
        return _resize_one(array, box, size, cv2.INTER_AREA)
    if array.ndim == 2:
        return _resize_one(array, box, size, cv2.INTER_NEAREST)
    raise ValueError(f"expected GraspMaps, an (H, W) array or an (H, W, 3) image, got an array of shape {array.shape}")
