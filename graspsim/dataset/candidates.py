"""Candidate grasps from an object's geometry: antipodal pairs for a top-down parallel jaw, and hard negatives.

A physics-labelled dataset needs grasps worth trying before it can label them.  Following Dex-Net's antipodal
sampler (Mahler et al., "Dex-Net 2.0: Deep Learning to Plan Robust Grasps with Synthetic Point Clouds and
Analytic Grasp Metrics", RSS 2017), a surface point is drawn with its outward normal, a ray is cast along the
inward normal to the surface on the far side, and the pair is kept when both normals lie inside the friction
cone of the line joining them (half-angle atan(friction)).  graspsim's grasps are planar and top-down, so the
line must also be near horizontal.  Each kept pair is then placed as graspsim would execute it: the TCP height
follows `graspsim.grasp.to_world`'s rule (the surface seen under the centre less the grasp depth, the palm above
the highest surface between the jaws, the fingertips above the desk), so a rectangle drawn from a candidate and
read back through to_world gives the very pose that was labelled.  A pair survives only if, at that height, the
pads cover its contacts, the closing pads touch the object first at those contacts (not at some wider part in
the pad band) and the open jaws come down beside the object without landing on it.

The labels themselves come from simulated trials, as Jacquard's did (Depierre, Dellandréa, Chen, "Jacquard: A
Large Scale Dataset for Robotic Grasp Detection", IROS 2018): graspsim.dataset.floating labels each pose.
Hard negatives (turned 90 degrees, shifted past the object's edge, opened narrower than the object) give the
dataset failures near the successes, so a network learns where a grasp stops working.

Not handled yet: a pinch across a thin wall (a mug's rim), which needs one jaw inside a cavity; the clearance
test here asks for no material beyond either jaw, so such pairs are dropped (the pair across the whole
object, from the ray's last exit, is kept).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import trimesh

from graspsim.config import ExecutionConfig
from graspsim.grasp import GraspPose, wrap_angle
from graspsim.rectangles import GraspRectangle
from graspsim.world import DESK_TOP_Z, gripper_facts

__all__ = [
    "NEGATIVE_KINDS",
    "Candidate",
    "candidate_rectangle",
    "candidate_to_pose",
    "hard_negatives",
    "sample_candidates",
]

NEGATIVE_KINDS = ("turned", "shifted", "narrow")
_RAY_EPS_M = 1e-5  # rays start this far inside the surface, so they do not hit their own face
_CLOUD_SPACING_M = 0.0015  # the clearance cloud's point spacing: finer than the 3 mm contact tolerance
_CLOUD_MAX = 40_000
_CLOUD_SEED = 0  # the clearance cloud is a property of the mesh, not of the caller's draw


@dataclass(frozen=True)
class Candidate:
    """A world grasp for a top-down parallel jaw, as a GraspPose needs it, with where it came from.

    position: the TCP at the grasp (m); yaw: the closing direction from world x, (-pi/2, pi/2]; width_m: the
    distance between the contacts; opening_m: the opening to execute (the executor pre-shapes to it plus its
    margin); surface_z: the surface seen straight above the centre; quality: 1 at exact antipodal contacts,
    falling to 0 at the friction cone's edge; antipodal_angle_rad: the larger normal-to-line angle of the two;
    kind: "antipodal" or a NEGATIVE_KINDS entry; negative: made to fail (a hard negative)."""

    position: tuple[float, float, float]
    yaw: float
    width_m: float
    opening_m: float
    surface_z: float
    quality: float
    antipodal_angle_rad: float
    contacts: tuple[tuple[float, float, float], tuple[float, float, float]]
    kind: str = "antipodal"
    negative: bool = False

    @property
    def direction(self) -> np.ndarray:
        """The closing direction in the world xy plane (unit)."""
        return np.array([math.cos(self.yaw), math.sin(self.yaw)])


@dataclass(frozen=True)
class _Jaw:
    """The gripper and execution facts that decide where a grasp can go, from gripper_facts and the config."""

    execution: ExecutionConfig
    table_z: float
    pad_band_m: float  # the pads cover the TCP height plus and minus this (two pads stacked, the TCP between)
    jaw_half_across_m: float  # half the pads' width across the closing direction
    fingertip_below_m: float
    contact_tol_m: float
    clearance_m: float  # opening beyond the object's extent in the jaws' strip (the oracle's margin)
    min_side_gap_m: float  # the least room each open jaw must have beside the object

    @classmethod
    def of(cls, execution: ExecutionConfig, table_z: float, clearance_m: float, min_side_gap_m: float) -> _Jaw:
        facts = gripper_facts()
        return cls(
            execution=execution,
            table_z=table_z,
            pad_band_m=2.0 * facts.pad_half_size[2],
            jaw_half_across_m=facts.pad_half_size[1],
            fingertip_below_m=facts.fingertip_below_tcp_m,
            contact_tol_m=0.003,
            clearance_m=clearance_m,
            min_side_gap_m=min_side_gap_m,
        )


def _surface_samples(mesh: trimesh.Trimesh, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted points on the surface with their faces' outward normals, drawn from `rng` alone (trimesh's
    own sampler seeds itself), so the same generator state gives the same points."""
    areas = np.asarray(mesh.area_faces, dtype=float)
    faces = rng.choice(len(areas), size=count, p=areas / areas.sum())
    r1, r2 = rng.random(count), rng.random(count)
    flip = r1 + r2 > 1.0
    r1[flip], r2[flip] = 1.0 - r1[flip], 1.0 - r2[flip]
    tri = np.asarray(mesh.triangles)[faces]
    points = tri[:, 0] + r1[:, None] * (tri[:, 1] - tri[:, 0]) + r2[:, None] * (tri[:, 2] - tri[:, 0])
    return points, np.asarray(mesh.face_normals)[faces]


def _ray_hits(
    mesh: trimesh.Trimesh, origins: np.ndarray, dirs: np.ndarray, chunk: int = 128
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every forward hit of every ray (ray index, face index, distance), by Moller-Trumbore over all faces:
    trimesh's intersector needs rtree, which graspsim does not depend on, and objects have few faces."""
    tri = np.asarray(mesh.triangles, dtype=float)
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    rays, faces, dists = [], [], []
    for start in range(0, len(origins), chunk):
        o, d = origins[start : start + chunk, None, :], dirs[start : start + chunk, None, :]
        pvec = np.cross(d, e2)
        det = np.einsum("rfk,fk->rf", pvec, e1)
        inv = 1.0 / np.where(np.abs(det) < 1e-12, np.nan, det)
        tvec = o - v0
        u = np.einsum("rfk,rfk->rf", tvec, pvec) * inv
        qvec = np.cross(tvec, e1)
        v = np.einsum("rfk,rk->rf", qvec, d[:, 0]) * inv
        t = np.einsum("rfk,fk->rf", qvec, e2) * inv
        with np.errstate(invalid="ignore"):
            hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        r, f = np.nonzero(hit)
        rays.append(r + start)
        faces.append(f)
        dists.append(t[r, f])
    return np.concatenate(rays), np.concatenate(faces), np.concatenate(dists)


def _exits(mesh: trimesh.Trimesh, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each ray's first exit from the solid and its last, as (distance, face) pairs (NaN / -1: none).

    A compound object is a union of overlapping closed pieces, so the first face hit may be another piece's
    inside.  Every ray ends outside, so its exits minus its entries is how many pieces hold its origin; walking
    the hits in order, the solid is left where that count reaches zero.  The last exit is the object's far
    side: across a hollow object (a mug, a bowl, a tape roll) the first exit is the inner wall, the last the
    outer wall opposite, and only the second pair is a grasp of the whole object."""
    ray_index, tri_index, t = _ray_hits(mesh, origins, dirs)
    out = np.full((2, len(origins)), np.nan), np.full((2, len(origins)), -1)
    leaving = np.einsum("ij,ij->i", np.asarray(mesh.face_normals)[tri_index], dirs[ray_index]) > 0
    order = np.lexsort((t, ray_index))
    starts = np.searchsorted(ray_index[order], np.arange(len(origins) + 1))
    for ray in range(len(origins)):
        hits = order[starts[ray] : starts[ray + 1]]
        depth = int(leaving[hits].sum() - (~leaving[hits]).sum())
        for h in hits:
            depth += -1 if leaving[h] else 1
            if depth <= 0:
                out[0][0, ray], out[1][0, ray] = t[h], tri_index[h]
                break
        if leaving[hits].any():
            last = hits[leaving[hits]][-1]
            out[0][1, ray], out[1][1, ray] = t[last], tri_index[last]
    return out


def _antipodal_pairs(
    mesh: trimesh.Trimesh, points: np.ndarray, normals: np.ndarray, friction: float, horizontal_tol_rad: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kept pairs as (first contacts, second contacts, larger normal-to-line angle).

    Each point is cast along its inward normal, as Dex-Net does, and also along that normal's horizontal part:
    a top-down jaw closes horizontally, and on a slanted side (a lying banana, a bottle's shoulder) the inward
    normal points steeply down while the horizontal line through the point may still be antipodal.  Each ray
    gives its first and its last exit (`_exits`); for a convex object they coincide and dedupe merges them.
    Only points whose normal could lie in the cone of a near-horizontal line are cast at all."""
    cone = math.atan(friction)
    cast = np.abs(normals[:, 2]) <= math.sin(min(cone + horizontal_tol_rad, math.pi / 2))
    p, n = points[cast], normals[cast]
    flat = -n * [1.0, 1.0, 0.0]
    across = np.linalg.norm(flat, axis=1) > 1e-6
    dirs = np.concatenate([-n, flat[across] / np.linalg.norm(flat[across], axis=1, keepdims=True)])
    p, n = np.concatenate([p, p[across]]), np.concatenate([n, n[across]])
    if len(p) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    origins = p - _RAY_EPS_M * n
    t, faces = _exits(mesh, origins, dirs)
    p, n, origins, dirs = (np.concatenate([x, x]) for x in (p, n, origins, dirs))
    t, faces = t.reshape(-1), faces.reshape(-1)
    hit = faces >= 0
    q = origins[hit] + t[hit, None] * dirs[hit]
    p, n, faces = p[hit], n[hit], faces[hit]
    width = np.linalg.norm(q - p, axis=1)
    ok = width > 1e-4
    d = (q - p)[ok] / width[ok, None]
    p, q, n, faces = p[ok], q[ok], n[ok], faces[ok]
    angle_p = np.arccos(np.clip(np.einsum("ij,ij->i", n, -d), -1.0, 1.0))
    angle_q = np.arccos(np.clip(np.einsum("ij,ij->i", np.asarray(mesh.face_normals)[faces], d), -1.0, 1.0))
    worst = np.maximum(angle_p, angle_q)
    keep = (worst <= cone) & (np.abs(d[:, 2]) <= math.sin(horizontal_tol_rad))
    return p[keep], q[keep], worst[keep]


def _clearance_cloud(mesh: trimesh.Trimesh) -> np.ndarray:
    """The mesh's vertices and a dense, fixed surface sample: the stand-in for the solid in the jaw tests (a
    column above a point of the solid always crosses its surface, so surface points suffice)."""
    count = int(min(_CLOUD_MAX, max(2000, float(mesh.area) / _CLOUD_SPACING_M**2)))
    points, _ = _surface_samples(mesh, np.random.default_rng(_CLOUD_SEED), count)
    return np.vstack([np.asarray(mesh.vertices, dtype=float), points])


def _seen_surface_z(mesh: trimesh.Trimesh, xy: np.ndarray, table_z: float) -> float:
    """The first surface a ray straight down meets above (x, y): what the camera sees under the grasp centre."""
    top = float(mesh.bounds[1][2]) + 0.1
    _, _, t = _ray_hits(mesh, np.array([[xy[0], xy[1], top]]), np.array([[0.0, 0.0, -1.0]]))
    return top - float(t.min()) if len(t) else table_z


def _place(
    cloud: np.ndarray, surface_z: float, centre: np.ndarray, d: np.ndarray, width: float, jaw: _Jaw
) -> tuple[float, float] | None:
    """The TCP height (to_world's rule) and the opening for a pair, or None when the jaws cannot take it there.

    cloud, centre are world; d the horizontal closing direction (unit, 2D)."""
    cfg, rel = jaw.execution, cloud[:, :2] - centre[:2]
    along = rel @ d
    across = np.abs(rel @ np.array([-d[1], d[0]]))
    in_strip = across <= jaw.jaw_half_across_m
    s_along, s_z = along[in_strip], cloud[in_strip, 2]
    opening = 0.0
    for _ in range(3):  # the height depends on the opening (the surface between the jaws) and back: settle it
        between = np.abs(s_along) <= 0.5 * max(opening, width)
        top = float(s_z[between].max()) if between.any() else jaw.table_z
        tcp_z = max(
            surface_z - cfg.grasp_depth_m,
            top - cfg.palm_above_tcp_m + cfg.palm_clearance_m,
            jaw.table_z + cfg.fingertip_clearance_m,
        )
        above_tips = s_z >= tcp_z - jaw.fingertip_below_m
        extent = 2.0 * float(np.abs(s_along[above_tips]).max()) if above_tips.any() else width
        need = max(extent, width)
        if need > cfg.max_opening_m - 2.0 * jaw.min_side_gap_m:
            return None
        opening = min(need + jaw.clearance_m, cfg.max_opening_m)
    in_band = np.abs(s_z - tcp_z) <= jaw.pad_band_m
    if not in_band.any():
        return None
    first = max(float(s_along[in_band].max()), float(-s_along[in_band].min()))
    if first > 0.5 * width + jaw.contact_tol_m:  # the pads would meet a wider part of the object first
        return None
    return tcp_z, opening


def _duplicate(c: Candidate, kept: Sequence[Candidate], distance_m: float, angle_rad: float) -> bool:
    """Whether a kept grasp lies within distance_m of c (centre and width) and within angle_rad of its yaw."""
    p = np.asarray(c.position)
    return any(
        np.linalg.norm(p - np.asarray(k.position)) < distance_m
        and abs(c.width_m - k.width_m) < distance_m
        and abs(wrap_angle(c.yaw - k.yaw)) < angle_rad
        for k in kept
    )


def _pair_order(first: np.ndarray, second: np.ndarray, worst: np.ndarray) -> list[int]:
    """Pairs best first (stable: ties keep their draw order), one per 2 mm / 3 degree bin of centre, width and
    direction: a box's face gives thousands of pairs that differ by less than any grasp does, and placing each
    would cost more than sampling did."""
    centre, line = 0.5 * (first + second), second - first
    yaw = np.degrees(np.arctan2(line[:, 1], line[:, 0])) % 180.0
    bins = np.column_stack(
        [np.round(centre / 0.002), np.round(np.linalg.norm(line, axis=1) / 0.002), np.round(yaw / 3.0) % 60]
    ).astype(np.int64)
    seen: set[tuple[int, ...]] = set()
    order = []
    for i in np.argsort(worst, kind="stable"):
        key = tuple(bins[i])
        if key not in seen:
            seen.add(key)
            order.append(int(i))
    return order


def _candidate(
    mesh: trimesh.Trimesh, cloud: np.ndarray, pair: tuple[np.ndarray, np.ndarray], angle: float, cone: float, jaw: _Jaw
) -> Candidate | None:
    """A pair placed as graspsim executes it, or None where the gripper cannot take it (see _place)."""
    p, q = pair
    width, flat = float(np.linalg.norm(q - p)), (q - p)[:2]
    if width > jaw.execution.max_opening_m or np.linalg.norm(flat) < 1e-9:
        return None
    d, centre = flat / np.linalg.norm(flat), 0.5 * (p + q)
    surface_z = _seen_surface_z(mesh, centre, jaw.table_z)
    placed = _place(cloud, surface_z, centre, d, width, jaw)
    if placed is None or max(abs(p[2] - placed[0]), abs(q[2] - placed[0])) > jaw.pad_band_m:
        return None
    return Candidate(
        position=(float(centre[0]), float(centre[1]), float(placed[0])),
        yaw=wrap_angle(math.atan2(d[1], d[0])),
        width_m=width,
        opening_m=float(placed[1]),
        surface_z=surface_z,
        quality=float(1.0 - angle / cone),
        antipodal_angle_rad=float(angle),
        contacts=(tuple(float(v) for v in p), tuple(float(v) for v in q)),
    )


def sample_candidates(
    object_mesh_world: trimesh.Trimesh,
    rng: np.random.Generator,
    n: int,
    *,
    friction: float,
    max_opening_m: float,
    samples: int | None = None,
    horizontal_tol_rad: float = math.radians(10.0),
    execution: ExecutionConfig | None = None,
    table_z: float = DESK_TOP_Z,
    clearance_m: float = 0.02,
    min_side_gap_m: float = 0.003,
    dedupe_m: float = 0.005,
    dedupe_rad: float = math.radians(10.0),
) -> list[Candidate]:
    """The n best distinct antipodal top-down grasps of one object (fewer where fewer exist), best quality
    first, deterministic in `rng`'s state.

    object_mesh_world: the object's watertight (or union of watertight) mesh, posed in the world; samples:
    surface points drawn (default 20 n); friction: the contact's coefficient (the larger of the pad's and the
    object's); max_opening_m: the gripper's (ExecutionConfig.max_opening_m); clearance_m: opening beyond the
    object's extent between the jaws (the oracle policy's margin); dedupe_m, dedupe_rad: two grasps closer
    than this in centre, width and direction are one."""
    cfg = replace(execution or ExecutionConfig(), max_opening_m=max_opening_m)
    jaw = _Jaw.of(cfg, table_z, clearance_m, min_side_gap_m)
    points, normals = _surface_samples(object_mesh_world, rng, samples if samples is not None else 20 * n)
    first, second, worst = _antipodal_pairs(object_mesh_world, points, normals, friction, horizontal_tol_rad)
    cloud = _clearance_cloud(object_mesh_world) if len(first) else np.zeros((0, 3))
    kept: list[Candidate] = []
    for i in _pair_order(first, second, worst):
        if len(kept) == n:
            break
        c = _candidate(object_mesh_world, cloud, (first[i], second[i]), float(worst[i]), math.atan(friction), jaw)
        if c is not None and not _duplicate(c, kept, dedupe_m, dedupe_rad):
            kept.append(c)
    return kept


def _negative(c: Candidate, kind: str, rng: np.random.Generator, cfg: ExecutionConfig) -> Candidate | None:
    """One spoiled copy of a candidate; None where the kind cannot spoil it (too narrow to narrow further)."""
    if kind == "turned":
        return replace(c, yaw=wrap_angle(c.yaw + math.pi / 2), kind=kind, negative=True)
    if kind == "shifted":  # the centre 1-2 cm past the contact, so the near jaw comes down on the object's top
        side = 1.0 if rng.random() < 0.5 else -1.0
        step = side * (0.5 * c.width_m + rng.uniform(0.01, 0.02)) * c.direction
        x, y, z = c.position
        return replace(c, position=(x + float(step[0]), y + float(step[1]), z), kind=kind, negative=True)
    # narrow: pre-shaped 5-15 mm narrower than the contacts, so the fingertips land on the object
    opening = c.width_m - cfg.opening_margin_m - rng.uniform(0.005, 0.015)
    if opening < cfg.min_opening_m:
        return None
    return replace(c, opening_m=float(opening), kind=kind, negative=True)


def hard_negatives(
    candidates: Sequence[Candidate], rng: np.random.Generator, k: int, *, execution: ExecutionConfig | None = None
) -> list[Candidate]:
    """k grasps that should mostly fail, each a candidate spoiled one way: turned 90 degrees, shifted past the
    object's edge along the closing line, or opened narrower than the object (the kinds in turn, the
    candidate drawn from `rng`).  Each keeps its source's height and surface: it is labelled as given."""
    cfg = execution or ExecutionConfig()
    if not candidates or k <= 0:
        return []
    out: list[Candidate] = []
    for i in range(k * 4):  # a narrow kind may not apply to a thin candidate: a few extra draws
        source = candidates[int(rng.integers(len(candidates)))]
        spoiled = _negative(source, NEGATIVE_KINDS[len(out) % len(NEGATIVE_KINDS)], rng, cfg)
        if spoiled is not None:
            out.append(spoiled)
        if len(out) == k or (i >= k and not out):
            break
    return out


def candidate_to_pose(c: Candidate, execution: ExecutionConfig | None = None) -> GraspPose:
    """The GraspPose the executor (or the floating trial) runs for a candidate, with the config's approach."""
    cfg = execution or ExecutionConfig()
    opening = min(c.opening_m, cfg.max_opening_m)
    return GraspPose(
        position=c.position,
        yaw=c.yaw,
        opening_m=opening,
        approach_height_m=cfg.approach_height_m,
        surface_z=c.surface_z,
        requested_opening_m=c.opening_m,
    )


def candidate_rectangle(
    c: Candidate, K: np.ndarray, T_world_cam: np.ndarray, jaw_m: float | None = None
) -> GraspRectangle:
    """The candidate as an image rectangle, measured at the surface seen above its centre: the depth at which
    to_world reads a prediction back, so the rectangle's width returns the candidate's opening.

    K: 3x3 intrinsics; T_world_cam: the camera's pose (OpenCV axes); jaw_m: the jaw size (default the pads'
    width, gripper_facts)."""
    jaw = 2.0 * gripper_facts().pad_half_size[1] if jaw_m is None else jaw_m
    d = np.array([*c.direction, 0.0])
    across = np.array([-d[1], d[0], 0.0])
    centre = np.array([c.position[0], c.position[1], c.surface_z])
    world = np.stack(
        [centre, centre + 0.5 * c.opening_m * d, centre - 0.5 * c.opening_m * d, centre + 0.5 * jaw * across]
    )
    T_cam_world = np.linalg.inv(np.asarray(T_world_cam, dtype=float))
    cam = world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    uvw = cam @ np.asarray(K, dtype=float).T
    uv = uvw[:, :2] / uvw[:, 2:3]
    span = uv[1] - uv[2]
    width = float(np.hypot(*span))
    height = 2.0 * float(np.hypot(*(uv[3] - uv[0])))
    return GraspRectangle(float(uv[0, 0]), float(uv[0, 1]), math.atan2(span[1], span[0]), width, height)
