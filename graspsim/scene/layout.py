"""Layouts: where an attempt's objects go, drawn from the attempt's random generator.

`single`: one object uniformly inside the workspace (in view and in reach) with a random yaw.
`clutter`: N objects dropped onto a smaller central region and settled by physics.  Drop positions are
drawn so no two objects start inside one another: each object gets a spot whose bounding circle is clear
of the others' at the table; when the region is full, it is dropped from above the highest object instead.
With `together` (SceneConfig.class_touching: the target class's objects), those objects are first stood side
by side as one group, footprint against footprint with a gap of 0-TOUCH_GAP_MAX_M, so they settle touching,
as the bottles of the DrGNet paper's experiment 2 stand; the others then take spots 5 mm clear of every
placed footprint (outlines, not circles, so they fit beside the group instead of landing on it).
The target is then picked by a rule (graspsim/scene/target_rule.py): nearest the image centre, topmost, or of a
named family.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from graspsim.scene.target_rule import TargetRule, as_target_rule
from graspsim.world import CLUTTER_AREA_XY, OBJECT_AREA_XY

if TYPE_CHECKING:
    from graspsim.scene.objects import ObjectSpec

_TRIES = 40
DROP_Z_M = 0.002  # a dropped object's lowest point above the desk
TOUCH_GAP_MAX_M = 0.0005  # touching_group: the widest start gap between footprints; settling keeps it (at 2 mm
# half the bottle piles of the DrGNet protocol settled over 1 mm apart)
TOUCH_BEND_RAD = np.pi / 3  # touching_group: how far the row may turn at each object
_BISECTIONS = 40  # touching_group: a slide of up to 0.3 m found to under a nanometre


def sample_single_pose(rng: np.random.Generator) -> tuple[float, float, float]:
    (x0, x1), (y0, y1) = OBJECT_AREA_XY
    x = rng.uniform(x0, x1)
    y = rng.uniform(y0, y1)
    yaw = rng.uniform(-np.pi, np.pi)
    return float(x), float(y), float(yaw)


@dataclass(frozen=True)
class _Placed:
    """An object already put on the clutter area: where, how big, and (class_touching piles) its outline."""

    x: float
    y: float
    z: float
    radius: float
    height: float
    outline: np.ndarray | None = None  # footprint in the world, for clearance by outline


def sample_clutter(
    rng: np.random.Generator, objects: list[ObjectSpec], together: Sequence[int] = ()
) -> list[tuple[float, float, float, float]]:
    """(x, y, z of the lowest point, yaw) per object, none overlapping another at the start.

    together: indices into `objects` to stand side by side, touching (touching_group); the others then keep
    5 mm clear of every placed footprint (a bounding circle would leave no room beside the group for a banana,
    whose circle is 19 cm across, and drop it on the bottles).  With fewer than two, the draws are exactly
    those of a pile without the option (bounding circles), so existing seeds keep their piles."""
    placed: list[_Placed] = []
    out: list[tuple[float, float, float, float] | None] = [None] * len(objects)
    by_outline = len(together) >= 2
    if by_outline:
        group = touching_group(rng, [objects[j] for j in together])
        for j, (x, y, yaw) in zip(together, group, strict=True):
            outline = _rotated(objects[j].footprint_xy(), yaw) + (x, y)
            placed.append(_Placed(x, y, DROP_Z_M, _bounding_radius(objects[j]), objects[j].height, outline))
            out[j] = (x, y, DROP_Z_M, yaw)
    for j, obj in enumerate(objects):
        if out[j] is not None:
            continue
        radius = _bounding_radius(obj)
        yaw = float(rng.uniform(-np.pi, np.pi))
        footprint = _rotated(obj.footprint_xy(), yaw) if by_outline else None
        x, y, z = _drop_spot(rng, radius, placed, footprint)
        outline = None if footprint is None else footprint + (x, y)
        placed.append(_Placed(x, y, z, radius, obj.height, outline))
        out[j] = (x, y, z, yaw)
    return [pose for pose in out if pose is not None]


def _bounding_radius(obj: ObjectSpec) -> float:
    return float(np.linalg.norm(obj.footprint_xy(), axis=1).max())


def _drop_spot(
    rng: np.random.Generator, radius: float, placed: list[_Placed], footprint: np.ndarray | None = None
) -> tuple[float, float, float]:
    """A spot on the clutter area 5 mm clear of every placed object (by bounding circles, or by outlines where
    `footprint` is given); after _TRIES misses, a spot above everything placed so far."""
    (x0, x1), (y0, y1) = CLUTTER_AREA_XY
    for _ in range(_TRIES):
        x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
        if footprint is None:
            clear = all(np.hypot(x - p.x, y - p.y) > radius + p.radius + 0.005 for p in placed)
        else:
            clear = all(p.outline is not None and polygon_gap(p.outline, footprint + (x, y)) > 0.005 for p in placed)
        if clear:
            return x, y, DROP_Z_M
    x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
    top = max(p.z + p.height for p in placed)
    return x, y, top + 0.01


def touching_group(rng: np.random.Generator, objects: Sequence[ObjectSpec]) -> list[tuple[float, float, float]]:
    """(x, y, yaw) per object: stood one after another along a drawn direction that bends up to TOUCH_BEND_RAD
    per object (a row, an arc or a huddle), each slid in until its footprint is a drawn 0-TOUCH_GAP_MAX_M
    from the group's (the footprints are convex, ObjectSpec.footprint_xy, so none starts inside another and
    physics is not asked to push objects apart); the group is then put at a drawn spot of the clutter area."""
    direction = float(rng.uniform(-np.pi, np.pi))
    yaws = [float(rng.uniform(-np.pi, np.pi)) for _ in objects]
    gaps = rng.uniform(0.0, TOUCH_GAP_MAX_M, size=len(objects) - 1)
    bends = rng.uniform(-TOUCH_BEND_RAD, TOUCH_BEND_RAD, size=len(objects) - 1)
    outlines = [_rotated(o.footprint_xy(), yaw) for o, yaw in zip(objects, yaws, strict=True)]
    centres = [np.zeros(2)]
    for j in range(1, len(objects)):
        direction += float(bends[j - 1])
        step = np.array([np.cos(direction), np.sin(direction)])
        group = [outline + centre for outline, centre in zip(outlines, centres, strict=False)]
        centres.append(_slide_clear(group, outlines[j], centres[-1], step, float(gaps[j - 1])))
    spread = np.array(centres)
    mid = 0.5 * (spread.min(axis=0) + spread.max(axis=0))
    half = 0.5 * (spread.max(axis=0) - spread.min(axis=0))
    anchor = []
    for (lo, hi), h in zip(CLUTTER_AREA_XY, half, strict=True):  # every centre inside the clutter area
        low, high = lo + h, hi - h
        anchor.append(float(rng.uniform(low, high)) if low < high else 0.5 * (lo + hi))
    shift = np.array(anchor) - mid
    return [(float(c[0] + shift[0]), float(c[1] + shift[1]), yaw) for c, yaw in zip(centres, yaws, strict=True)]


def _slide_clear(
    group: Sequence[np.ndarray], outline: np.ndarray, start: np.ndarray, step: np.ndarray, gap: float
) -> np.ndarray:
    """The centre, from `start` along unit `step`, where `outline` first stands `gap` clear of every polygon of
    the group: it leaves each polygon it is nearer than `gap` to in turn.  The gap to a convex polygon is a
    convex function of the slide, so once left a polygon is never re-entered and the last one left touches."""
    t = 0.0
    while True:
        near = [poly for poly in group if polygon_gap(poly, outline + start + t * step) < gap]
        if not near:
            return start + t * step
        poly = near[0]
        reach = np.linalg.norm(np.ptp(poly, axis=0)) + np.linalg.norm(np.ptp(outline, axis=0))  # >= both widths
        far = t + float(reach) + gap + 0.01
        for _ in range(_BISECTIONS):  # polygon_gap(t) < gap <= polygon_gap(far)
            mid = 0.5 * (t + far)
            if polygon_gap(poly, outline + start + mid * step) < gap:
                t = mid
            else:
                far = mid
        t = far


def _rotated(points: np.ndarray, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return points @ np.array([[c, s], [-s, c]])


def polygon_gap(a: np.ndarray, b: np.ndarray) -> float:
    """The distance between two convex polygons (N x 2, in order), and -1 where they overlap."""
    for poly in (a, b):  # separating axis: some edge normal of either polygon with the projections apart
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        pa, pb = a @ normals.T, b @ normals.T
        if np.any((pa.max(axis=0) < pb.min(axis=0)) | (pb.max(axis=0) < pa.min(axis=0))):
            return min(_points_to_edges(a, b), _points_to_edges(b, a))
    return -1.0


def _points_to_edges(points: np.ndarray, poly: np.ndarray) -> float:
    """The least distance from any of `points` to any edge of `poly`."""
    start = poly
    edge = np.roll(poly, -1, axis=0) - poly
    rel = points[:, None, :] - start[None, :, :]
    along = np.clip((rel * edge).sum(axis=2) / np.maximum((edge * edge).sum(axis=1), 1e-18), 0.0, 1.0)
    nearest = start[None, :, :] + along[..., None] * edge[None, :, :]
    return float(np.linalg.norm(points[:, None, :] - nearest, axis=2).min())


def with_two_of_class(rng: np.random.Generator, chosen: np.ndarray, of_class: Sequence[int]) -> np.ndarray:
    """`chosen` (a pile's object indices) holding at least two of the class where the pile and the class are
    big enough: a drawn member of the class not in the pile takes the last place not of the class."""
    chosen = chosen.copy()
    members = set(of_class)
    missing = [k for k in of_class if k not in chosen]
    if len(chosen) < 2 or sum(int(k) in members for k in chosen) >= 2 or not missing:
        return chosen
    others = [j for j, k in enumerate(chosen) if int(k) not in members]
    chosen[others[-1]] = missing[int(rng.integers(len(missing)))]
    return chosen


class SettledScene(Protocol):
    """What choose_target reads of a settled scene (graspsim.scene.scene.Scene), named here so that the layout,
    which the scene builds with, needs nothing of the scene module."""

    @property
    def objects(self) -> Sequence[ObjectSpec]: ...

    def on_table(self, k: int) -> bool: ...

    def world_vertices(self, k: int) -> np.ndarray: ...

    def com(self, k: int) -> np.ndarray: ...


def choose_target(scene: SettledScene, rule: TargetRule | str, candidates: list[int]) -> int:
    """The object an attempt is about, among those that stayed on the table after settling."""
    rule = as_target_rule(rule)
    on_table = [k for k in candidates if scene.on_table(k)] or candidates
    if rule.kind == "topmost":
        return max(on_table, key=lambda k: float(scene.world_vertices(k)[:, 2].max()))
    if rule.kind == "class":
        on_table = [k for k in on_table if scene.objects[k].family == rule.family]
        if not on_table:  # the layout puts one in every pile: only a pile that threw it off the table gets here
            raise ValueError(f"no object of family {rule.family!r} on the table")
    return min(on_table, key=lambda k: float(np.linalg.norm(scene.com(k)[:2])))
