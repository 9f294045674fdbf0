"""The Cornell rectangle metric: grasp rectangles, their rotated IoU, and whether a top-1 prediction matches.

A grasp is an oriented rectangle in the image (Jiang, Moseson, Saxena: "Efficient Grasping from RGBD Images:
Learning using a new Rectangle Representation", ICRA 2011): its centre, the direction the jaws close along,
the jaw opening along that direction and the jaw size across it.  A predicted grasp is correct when some
labelled positive rectangle lies within 30 degrees of it (modulo 180: a grasp turned by half a turn is the same
grasp) and their intersection over union exceeds 0.25, the criterion GG-CNN is scored by (Morrison, Corke,
Leitner: "Closing the Loop for Robotic Grasping: A Real-time, Generative Grasp Synthesis Approach", RSS 2018)
and by which Jacquard, whose labels come from simulated grasp trials as graspsim's do, is scored too (Depierre,
Dellandréa, Chen: "Jacquard: A Large Scale Dataset for Robotic Grasp Detection", IROS 2018).

Conventions are graspsim's GraspPrediction's: pixels, `angle` in (-pi/2, pi/2] from the image x axis towards
image y, `width` along the closing direction.  GG-CNN's reference code measures its angle the other way (towards
image -y), so its angles are the negatives of these.  The IoU here is the exact polygon overlap (OpenCV's
rotated-rectangle intersection), where GG-CNN's code counts rasterised pixels: the two differ by the pixels
the edges cut through.  The module is pure: no files, no rendering.  Counting the matches over a dataset's
scenes (accuracy, its interval, failures) is graspsim.dataset.evaluate's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from graspsim.grasp import GraspPrediction, wrap_angle

__all__ = [
    "ANGLE_TOLERANCE_DEG",
    "IOU_THRESHOLD",
    "GraspRectangle",
    "angle_difference",
    "matches",
    "rectangle_iou",
]

ANGLE_TOLERANCE_DEG = 30.0  # Jiang et al.'s angle criterion, as GG-CNN's evaluation keeps it
IOU_THRESHOLD = 0.25  # the IoU a prediction must exceed (strictly, as GG-CNN's evaluation compares)
_ANGLE_SLACK_RAD = 1e-9  # so a label at exactly the tolerance (degrees turned to radians) is not lost to rounding


def _finite(name: str, value: object) -> float:
    """The value as a float, or a ValueError naming it: a NaN corner would otherwise give a NaN IoU that
    compares false everywhere and silently counts as a miss."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} is {type(value).__name__} {value!r}, not a number")
    if not math.isfinite(float(value)):
        raise ValueError(f"{name} is {value}, not a finite number")
    return float(value)


@dataclass(frozen=True)
class GraspRectangle:
    """An oriented grasp rectangle in image pixels.

    u, v: centre; angle: radians, the closing direction from the image x axis towards image y, wrapped to
    (-pi/2, pi/2] on construction, so a grasp given as its half-turn gets the same angle; width: the jaw
    opening, along `angle`; height: the jaw size, across it.  Both sizes must be positive: a rectangle without
    area has no IoU.
    """

    u: float
    v: float
    angle: float
    width: float
    height: float

    def __post_init__(self) -> None:
        for name in ("u", "v", "angle", "width", "height"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        for name in ("width", "height"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} is {getattr(self, name)} px: a grasp rectangle needs a positive {name}")
        object.__setattr__(self, "angle", wrap_angle(self.angle))

    @property
    def area(self) -> float:
        return self.width * self.height

    def corners(self) -> np.ndarray:
        """The four corners, (4, 2) float (x, y), in Cornell's order: p0 -> p1 spans the opening along the
        closing direction, p1 -> p2 is one jaw, so from_corners() reads them back."""
        along = np.array([math.cos(self.angle), math.sin(self.angle)]) * (0.5 * self.width)
        across = np.array([-math.sin(self.angle), math.cos(self.angle)]) * (0.5 * self.height)
        centre = np.array([self.u, self.v])
        return np.stack(
            [centre - along - across, centre + along - across, centre + along + across, centre - along + across]
        )

    @classmethod
    def from_corners(cls, points: Sequence[Sequence[float]] | np.ndarray) -> GraspRectangle:
        """A rectangle from four (x, y) corners as a Cornell label file lists them.

        The reference loaders (GG-CNN's, GR-ConvNet's) read the first edge p0 -> p1 as the closing direction
        and the jaw opening, and the second edge p1 -> p2 as the jaw size.  Cornell's own readme says the first
        two points give "the orientation of the gripper plate", which reads the other way; authors of other
        loaders who drew the files found, as these do, that p0 -> p1 spans the gap between the plates.  The
        centre is the corners' mean.  Hand-drawn labels are only nearly rectangular; the two edges are taken
        as they are, as the reference code does.
        """
        array = np.asarray(points, dtype=float)
        if array.shape != (4, 2):
            raise ValueError(f"expected 4 corners of (x, y), got an array of shape {array.shape}")
        if not np.isfinite(array).all():
            raise ValueError(f"corners {array.tolist()} hold a non-finite value (Cornell files have NaN rows)")
        opening, jaw = array[1] - array[0], array[2] - array[1]
        u, v = array.mean(axis=0)
        angle = math.atan2(opening[1], opening[0])
        return cls(float(u), float(v), angle, float(np.hypot(*opening)), float(np.hypot(*jaw)))

    @classmethod
    def from_prediction(cls, pred: GraspPrediction, default_height: float | None = None) -> GraspRectangle:
        """The rectangle a GraspPrediction stands for.

        A prediction without a jaw size takes `default_height`; left None, half its width, the rule of
        GG-CNN's evaluation (its networks predict no jaw size), so map networks are scored as published.
        """
        height = pred.height if pred.height is not None else default_height
        if height is None:
            height = 0.5 * _finite("width", pred.width)
        return cls(pred.u, pred.v, pred.angle, pred.width, height)


def _cv_box(rect: GraspRectangle) -> tuple[tuple[float, float], tuple[float, float], float]:
    """OpenCV's RotatedRect: its angle turns the width edge from x towards y in degrees, as graspsim's does."""
    return (rect.u, rect.v), (rect.width, rect.height), math.degrees(rect.angle)


def angle_difference(a: float, b: float) -> float:
    """The angle between two closing directions in radians, in [0, pi/2]: modulo pi, since a parallel-jaw
    grasp turned by half a turn is the same grasp (89 and -89 degrees are 2 degrees apart)."""
    return abs(wrap_angle(_finite("a", a) - _finite("b", b)))


def rectangle_iou(a: GraspRectangle, b: GraspRectangle) -> float:
    """Intersection over union of two rotated rectangles, exact for convex rectangles up to OpenCV's float32
    arithmetic: 1.0 for identical ones, 0.0 for disjoint or edge-touching ones, the area ratio for nested."""
    if not (a.area > 0 and b.area > 0):  # only reachable when width * height underflows
        small = a if not a.area > 0 else b
        raise ValueError(f"rectangle {small} has area {small.area}: its IoU is undefined")
    kind, points = cv2.rotatedRectangleIntersection(_cv_box(a), _cv_box(b))
    if kind == cv2.INTERSECT_NONE or points is None:
        return 0.0
    if kind == cv2.INTERSECT_FULL:  # one holds the other: the smaller area is the overlap, exactly
        inter = min(a.area, b.area)
    else:  # the vertices may come unordered: their hull is the convex overlap polygon
        inter = min(float(cv2.contourArea(cv2.convexHull(points.astype(np.float32)))), a.area, b.area)
    return inter / (a.area + b.area - inter)


def matches(
    pred: GraspRectangle,
    labels: Sequence[GraspRectangle],
    angle_tolerance_deg: float = ANGLE_TOLERANCE_DEG,
    iou_threshold: float = IOU_THRESHOLD,
) -> bool:
    """Whether a top-1 prediction is correct by the Cornell criterion: some positive label within the angle
    tolerance (inclusive, modulo 180 degrees) whose IoU with it exceeds the threshold (strictly)."""
    if not isinstance(pred, GraspRectangle):
        hint = ": convert it with GraspRectangle.from_prediction" if isinstance(pred, GraspPrediction) else ""
        raise TypeError(f"pred is a {type(pred).__name__}, not a GraspRectangle{hint}")
    if not 0 < angle_tolerance_deg <= 90:
        raise ValueError(f"angle_tolerance_deg is {angle_tolerance_deg}: it must be in (0, 90]")
    if not 0 <= iou_threshold < 1:
        raise ValueError(f"iou_threshold is {iou_threshold}: it must be in [0, 1)")
    if not labels:
        raise ValueError("no labelled rectangle to match: an image without a positive label cannot be scored")
    tolerance = math.radians(angle_tolerance_deg) + _ANGLE_SLACK_RAD
    return any(
        angle_difference(pred.angle, label.angle) <= tolerance and rectangle_iou(pred, label) > iou_threshold
        for label in labels
    )
