"""Planar grasps: the image-space prediction a policy returns, and its world-space pose.

A GraspPrediction is a Cornell-style rectangle centre (u, v) with the closing direction `angle` and the
jaw opening `width` in pixels.  to_world() turns it into a GraspPose by back-projecting the centre through K
and T_world_cam at a robust depth, and the width and angle at that depth.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from graspsim.config import ExecutionConfig
from graspsim.errors import InvalidPredictionError
from graspsim.sensors.observation import Observation

MAX_WIDTH_PX = 1000.0  # a width beyond this is absurd for any image graspsim renders
JAW_WIDTH_M = 0.022  # the fingers' extent across the closing direction (graspsim/assets/grippers/parallel)
_DEPTH_WINDOW_PX = 3  # half size of the window whose median depth is taken under the centre


@dataclass(frozen=True)
class GraspPrediction:
    """A planar grasp in image space.

    u, v: grasp centre in pixels; angle: radians in (-pi/2, pi/2], the direction the jaws close along,
    from the image x axis towards image y; width: jaw opening in pixels; quality: the policy's score;
    height: optional jaw size in pixels; window: optional (u0, v0, u1, v1), the part of the observation the
    network saw (the map adapter's crop), so every view of the attempt can outline it.
    """

    u: float
    v: float
    angle: float
    width: float
    quality: float = 1.0
    height: float | None = None
    window: tuple[float, float, float, float] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The record's `prediction`: every field, `window` only where a network's crop gave one."""
        out = asdict(self)
        if self.window is None:
            del out["window"]
        else:
            out["window"] = [float(x) for x in self.window]
        return out


@dataclass(frozen=True)
class GraspPose:
    """A vertical grasp in the world: TCP position at the grasp, jaw direction yaw, opening.

    `opening_m` is the opening executed (the executor pre-shapes the jaws to it plus its margin);
    `requested_opening_m` the one the prediction asked for (None: the same), which to_world clips to the
    gripper's maximum, and `opening_clipped` says whether it had to."""

    position: tuple[float, float, float]
    yaw: float
    opening_m: float
    approach_height_m: float
    surface_z: float  # height of the surface seen under the grasp centre
    requested_opening_m: float | None = None

    @property
    def opening_clipped(self) -> bool:
        return self.requested_opening_m is not None and self.requested_opening_m > self.opening_m

    def to_dict(self) -> dict[str, Any]:
        requested = self.opening_m if self.requested_opening_m is None else self.requested_opening_m
        return {
            "position": [round(float(p), 6) for p in self.position],
            "yaw": round(float(self.yaw), 6),
            "requested_opening_m": round(float(requested), 6),
            "opening_m": round(float(self.opening_m), 6),
            "opening_clipped": self.opening_clipped,
            "approach_height_m": self.approach_height_m,
            "surface_z": round(float(self.surface_z), 6),
        }

    @classmethod
    def from_dict(cls, pose: dict[str, Any], approach_height_m: float | None = None) -> GraspPose:
        """The GraspPose a record's (or a label's) `pose` describes: to_dict's inverse, to its rounding (1 um,
        1 urad).  `approach_height_m` replaces the recorded one (a label re-executed with today's config)."""
        requested = pose.get("requested_opening_m")
        return cls(
            position=(float(pose["position"][0]), float(pose["position"][1]), float(pose["position"][2])),
            yaw=float(pose["yaw"]),
            opening_m=float(pose["opening_m"]),
            approach_height_m=float(pose["approach_height_m"] if approach_height_m is None else approach_height_m),
            surface_z=float(pose["surface_z"]),
            requested_opening_m=None if requested is None else float(requested),
        )


def wrap_angle(angle: float) -> float:
    """Map an angle to (-pi/2, pi/2]: a parallel grasp is the same grasp turned by pi."""
    wrapped = 0.5 * math.atan2(math.sin(2.0 * angle), math.cos(2.0 * angle))
    return math.pi / 2 if math.isclose(wrapped, -math.pi / 2) else wrapped


def describe_return(raw: object) -> str:
    """A policy's return value in a few words, for messages: `tuple (4 floats)`, `Tensor [1, 4]`, `None`."""
    if raw is None:
        return "None"
    kind = type(raw).__name__
    if isinstance(raw, (list, tuple)):
        kinds = sorted({type(item).__name__ for item in raw})
        if not raw:
            return f"an empty {kind}"
        what = kinds[0] if len(kinds) == 1 else " / ".join(kinds)
        return f"{kind} ({len(raw)} {what}{'s' if len(raw) > 1 and len(kinds) == 1 else ''})"
    shape = getattr(raw, "shape", None)
    if shape is not None:
        return f"{kind} {list(shape)}"
    return f"{kind} {raw!r}" if isinstance(raw, (int, float, str)) else kind


def coerce_prediction(raw: object) -> GraspPrediction:
    """The policy's return value, best first, as one GraspPrediction; anything else is invalid, with a
    message that says what came back and, for the usual slip (the four numbers themselves), how to wrap it."""
    if isinstance(raw, GraspPrediction):
        return raw
    if isinstance(raw, (list, tuple)) and raw and isinstance(raw[0], GraspPrediction):
        return raw[0]
    if isinstance(raw, (list, tuple)) and not raw:
        raise InvalidPredictionError(f"the policy returned no prediction ({describe_return(raw)})")
    numbers = isinstance(raw, (list, tuple)) and all(
        isinstance(x, (int, float, np.number)) and not isinstance(x, bool) for x in raw
    )
    hint = ": wrap them as GraspPrediction(u, v, angle, width)" if numbers and 4 <= len(raw) <= 6 else ""
    raise InvalidPredictionError(f"expected a GraspPrediction or a list of them, got {describe_return(raw)}{hint}")


def validate_prediction(pred: GraspPrediction, obs: Observation) -> None:
    values = {"u": pred.u, "v": pred.v, "angle": pred.angle, "width": pred.width, "quality": pred.quality}
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise InvalidPredictionError(f"{name} is {type(value).__name__}, not a number")
        if not math.isfinite(float(value)):
            raise InvalidPredictionError(f"{name} is {value}")
    if not (0 <= pred.u <= obs.width - 1 and 0 <= pred.v <= obs.height - 1):
        where = f"({pred.u:.1f}, {pred.v:.1f})"
        raise InvalidPredictionError(f"centre {where} is outside the {obs.width}x{obs.height} image")
    if not (0 < pred.width <= MAX_WIDTH_PX):
        raise InvalidPredictionError(f"width {pred.width} px is out of range (0, {MAX_WIDTH_PX:.0f}]")


def robust_depth(depth: np.ndarray, u: float, v: float, half: int = _DEPTH_WINDOW_PX) -> float:
    """Median of the valid readings in a small window under (u, v); NaN when there are none."""
    ui, vi = int(round(u)), int(round(v))
    window = depth[max(vi - half, 0) : vi + half + 1, max(ui - half, 0) : ui + half + 1]
    valid = window[window > 0]
    return float(np.median(valid)) if valid.size else float("nan")


def highest_surface_under(obs: Observation, pred: GraspPrediction, depth_at_centre: float) -> float:
    """World height of the highest surface inside the grasp rectangle (the jaws' swept area), robustly:
    the 2nd percentile of depth, so a few noisy pixels do not count."""
    h_px = JAW_WIDTH_M * obs.K[0, 0] / depth_at_centre
    c, s = math.cos(pred.angle), math.sin(pred.angle)
    half_w, half_h = 0.5 * pred.width, 0.5 * h_px
    corners = np.array(
        [
            [pred.u + a * c * half_w - b * s * half_h, pred.v + a * s * half_w + b * c * half_h]
            for a in (-1, 1)
            for b in (-1, 1)
        ]
    )
    u0, v0 = np.floor(corners.min(axis=0)).astype(int)
    u1, v1 = np.ceil(corners.max(axis=0)).astype(int)
    u0, v0 = max(u0, 0), max(v0, 0)
    u1, v1 = min(u1, obs.width - 1), min(v1, obs.height - 1)
    vv, uu = np.mgrid[v0 : v1 + 1, u0 : u1 + 1]
    along = (uu - pred.u) * c + (vv - pred.v) * s
    across = -(uu - pred.u) * s + (vv - pred.v) * c
    inside = (np.abs(along) <= half_w) & (np.abs(across) <= half_h)
    window = obs.depth[v0 : v1 + 1, u0 : u1 + 1][inside]
    valid = window[window > 0]
    if valid.size == 0:
        return -math.inf
    nearest = float(np.percentile(valid, 2))
    return float(obs.back_project(pred.u, pred.v, nearest)[2])


def to_world(pred: GraspPrediction, obs: Observation, config: ExecutionConfig, table_z: float) -> GraspPose:
    """Back-project a prediction into a vertical grasp pose (raises InvalidPredictionError)."""
    validate_prediction(pred, obs)
    d = robust_depth(obs.depth, pred.u, pred.v)
    if not math.isfinite(d):
        raise InvalidPredictionError(f"no depth reading under ({pred.u:.1f}, {pred.v:.1f})")
    centre = obs.back_project(pred.u, pred.v, d)
    half = 0.5 * pred.width
    du, dv = half * math.cos(pred.angle), half * math.sin(pred.angle)
    end_a = obs.back_project(pred.u + du, pred.v + dv, d)
    end_b = obs.back_project(pred.u - du, pred.v - dv, d)
    axis = end_a - end_b
    opening = float(np.linalg.norm(axis))
    yaw = wrap_angle(math.atan2(axis[1], axis[0]))
    surface_z = float(centre[2])
    # the palm sits palm_above_tcp_m over the TCP: the highest surface under the closing jaws (a mug's rim
    # around its low inside) caps how deep the TCP may go, or the palm lands on it
    top_z = highest_surface_under(obs, pred, d)
    tcp_z = max(
        surface_z - config.grasp_depth_m,
        top_z - config.palm_above_tcp_m + config.palm_clearance_m,
        table_z + config.fingertip_clearance_m,
    )
    return GraspPose(
        position=(float(centre[0]), float(centre[1]), tcp_z),
        yaw=yaw,
        opening_m=min(opening, config.max_opening_m),  # the gripper opens no wider: recorded, not silent
        approach_height_m=config.approach_height_m,
        surface_z=surface_z,
        requested_opening_m=opening,
    )


# ---- map post-processing (GG-CNN style) -------------------------------------------------------------------

WIDTH_UNIT_PX = 150.0  # map networks output width in units of 150 px of their input (DESIGN.md section 3)


@dataclass(frozen=True)
class MapGrasp:
    """A grasp read off a network's maps, in network-input pixels."""

    row: int
    col: int
    angle: float
    width_px: float
    quality: float


def filter_maps(
    q: np.ndarray, cos2: np.ndarray, sin2: np.ndarray, width: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smooth and decode raw maps: (quality, angle, width in network pixels).

    Gaussian sigma 2 on Q and on the angle, sigma 1 on the width (GG-CNN, GR-ConvNet).  The angle is smoothed
    in its doubled-angle form (cos 2θ, sin 2θ) and then decoded as ½·atan2(sin 2θ, cos 2θ), which smooths
    the angle without the wrap-around artefacts of filtering θ itself.
    """
    from scipy.ndimage import gaussian_filter

    q_f = gaussian_filter(np.asarray(q, dtype=np.float64), 2.0)
    cos_f = gaussian_filter(np.asarray(cos2, dtype=np.float64), 2.0)
    sin_f = gaussian_filter(np.asarray(sin2, dtype=np.float64), 2.0)
    angle = 0.5 * np.arctan2(sin_f, cos_f)
    width_f = gaussian_filter(np.asarray(width, dtype=np.float64) * WIDTH_UNIT_PX, 1.0)
    return q_f, angle, width_f


def find_peaks(q: np.ndarray, k: int = 1, min_distance: int = 20, threshold: float = 0.2) -> list[tuple[int, int]]:
    """Up to k local maxima of Q, best first, at least min_distance apart (the global maximum if none clears
    the threshold, so a policy always has an answer)."""
    from scipy.ndimage import maximum_filter

    local_max = (q == maximum_filter(q, size=2 * min_distance + 1, mode="nearest")) & (q >= threshold)
    rows, cols = np.nonzero(local_max)
    order = np.argsort(-q[rows, cols], kind="stable")
    peaks: list[tuple[int, int]] = []
    for i in order:
        r, c = int(rows[i]), int(cols[i])
        if all(max(abs(r - pr), abs(c - pc)) > min_distance for pr, pc in peaks):
            peaks.append((r, c))
        if len(peaks) == k:
            break
    if not peaks:
        r, c = np.unravel_index(int(np.argmax(q)), q.shape)
        peaks = [(int(r), int(c))]
    return peaks


def decode_maps(
    q: np.ndarray,
    cos2: np.ndarray,
    sin2: np.ndarray,
    width: np.ndarray,
    k: int = 1,
    min_distance: int = 20,
    threshold: float = 0.2,
) -> list[MapGrasp]:
    """Raw network maps (S x S each) to the k best grasps in network-input pixels."""
    q_f, angle, width_f = filter_maps(q, cos2, sin2, width)
    return [
        MapGrasp(r, c, float(angle[r, c]), float(max(width_f[r, c], 0.0)), float(q_f[r, c]))
        for r, c in find_peaks(q_f, k, min_distance, threshold)
    ]
