"""Antipodal candidates follow the object's geometry and the gripper, and the floating trial labels them."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from graspsim.config import AttemptConfig, ExecutionConfig
from graspsim.dataset.candidates import (
    NEGATIVE_KINDS,
    Candidate,
    candidate_rectangle,
    candidate_to_pose,
    hard_negatives,
    sample_candidates,
)
from graspsim.dataset.floating import FloatingGripperRig
from graspsim.grasp import GraspPrediction, to_world, wrap_angle
from graspsim.rectangles import angle_difference
from graspsim.scene.objects.sets import load_object_set
from graspsim.sensors.observation import Observation
from graspsim.world import gripper_facts

MAX_OPENING = gripper_facts().max_opening_m
FRICTION = 0.7  # the pads' (an object's larger draw only widens the cone)
SPECS = {spec.id: spec for spec in load_object_set("primitives")}


def _world_mesh(object_id: str, placement: tuple[float, float, float]) -> trimesh.Trimesh:
    """The object's solid as Scene.place puts it down: resting frame turned by yaw, moved to (x, y)."""
    mesh = SPECS[object_id].geometry.solid.copy()
    T = trimesh.transformations.rotation_matrix(placement[2], [0.0, 0.0, 1.0])
    T[:2, 3] = placement[:2]
    mesh.apply_transform(T)
    return mesh


def _sample(object_id: str, placement: tuple[float, float, float], seed: int = 0, **kw: float) -> list[Candidate]:
    mesh = _world_mesh(object_id, placement)
    kw.setdefault("max_opening_m", MAX_OPENING)
    kw.setdefault("friction", FRICTION)
    return sample_candidates(mesh, np.random.default_rng(seed), 20, **kw)


def _nearest_face(mesh: trimesh.Trimesh, point: np.ndarray) -> tuple[float, np.ndarray]:
    """Distance from a point to the mesh's surface and the outward normal of the nearest face, by brute force
    (independent of the sampler's ray casting)."""
    closest = trimesh.triangles.closest_point(mesh.triangles, np.tile(point, (len(mesh.faces), 1)))
    distances = np.linalg.norm(closest - point, axis=1)
    best = int(np.argmin(distances))
    return float(distances[best]), np.asarray(mesh.face_normals[best])


def _yaws_deg(candidates: list[Candidate], about: float = 0.0) -> set[int]:
    return {round(math.degrees(wrap_angle(c.yaw - about))) % 180 for c in candidates}


def test_a_box_is_grasped_across_its_axes_where_the_side_fits() -> None:
    block = _sample("box_block_60x35x40", (0.0, 0.0, 0.3))  # 60 x 35 mm, turned 0.3 rad
    assert _yaws_deg(block, 0.3) == {0, 90}
    assert {round(c.width_m * 1000) for c in block} == {35, 60}
    long_box = _sample("box_long_120x40x50", (0.05, 0.0, 0.0))  # 120 mm along x never fits the 85 mm jaw
    assert long_box and _yaws_deg(long_box) == {90}
    assert all(abs(c.width_m - 0.040) < 1e-3 for c in long_box)
    assert all(abs(c.position[0] - 0.05) < 0.06 and abs(c.position[1]) < 1e-3 for c in long_box)


def test_candidates_are_antipodal_within_the_cone_and_horizontal() -> None:
    cone = math.atan(FRICTION)
    for object_id in ("cylinder_can_66x100", "sphere_ball_60", "box_cube_45"):
        mesh = _world_mesh(object_id, (0.02, -0.03, 1.0))
        for c in _sample(object_id, (0.02, -0.03, 1.0)):
            p, q = (np.asarray(x) for x in c.contacts)
            line = (q - p) / np.linalg.norm(q - p)
            assert abs(line[2]) <= math.sin(math.radians(10.0)) + 1e-9
            assert angle_difference(math.atan2(line[1], line[0]), c.yaw) < 1e-6
            assert 0.0 <= c.antipodal_angle_rad <= cone and 0.0 <= c.quality <= 1.0
            for point, inward in ((p, line), (q, -line)):  # each contact on a face whose normal is in the cone
                distance, normal = _nearest_face(mesh, point)
                assert distance < 1e-6 and math.acos(min(1.0, float(normal @ -inward))) <= cone + 1e-9
    # a tight cone (friction 0.05, 2.9 degrees) still takes a box's parallel faces, and only within it elsewhere
    tight = _sample("box_cube_45", (0.0, 0.0, 0.0), friction=0.05)
    assert tight and all(c.antipodal_angle_rad < 1e-6 for c in tight)
    assert all(c.antipodal_angle_rad <= math.atan(0.05) for c in _sample("sphere_ball_60", (0, 0, 0), friction=0.05))


def test_the_friction_cone_decides_which_tapered_faces_pair() -> None:
    """A block 60 mm long whose sides taper 6 degrees each (12 between them): its ends pair at any friction,
    its sides only where the cone is wider than 12 degrees."""
    corners = [(x, y, z) for x, h in ((-0.03, 0.02), (0.03, 0.0137)) for y in (-h, h) for z in (0.0, 0.04)]
    wedge = trimesh.convex.convex_hull(np.array(corners))

    def sides(friction: float) -> list[Candidate]:
        found = sample_candidates(wedge, np.random.default_rng(1), 20, friction=friction, max_opening_m=MAX_OPENING)
        assert found and all(c.antipodal_angle_rad <= math.atan(friction) for c in found)
        return [c for c in found if abs(c.yaw) > math.radians(45)]

    assert sides(math.tan(math.radians(8.0))) == []
    wide = sides(math.tan(math.radians(20.0)))
    assert wide and all(c.antipodal_angle_rad == pytest.approx(math.radians(12.0), abs=0.01) for c in wide)


def test_sampling_is_deterministic_in_the_generator_state() -> None:
    a = _sample("cylinder_rod_30x80", (0.0, 0.0, 0.0), seed=5)
    assert a == _sample("cylinder_rod_30x80", (0.0, 0.0, 0.0), seed=5)
    assert a != _sample("cylinder_rod_30x80", (0.0, 0.0, 0.0), seed=6)


def test_no_candidate_is_wider_than_the_gripper() -> None:
    for object_id in SPECS:
        for c in _sample(object_id, (0.0, 0.0, 0.5)):
            assert c.width_m < MAX_OPENING and c.width_m <= c.opening_m <= MAX_OPENING
    assert _sample("box_cube_45", (0.0, 0.0, 0.0), max_opening_m=0.045) == []  # no room beside a 45 mm side
    narrow = _sample("box_block_60x35x40", (0.0, 0.0, 0.0), max_opening_m=0.05)
    assert narrow and all(round(c.width_m * 1000) == 35 and c.opening_m <= 0.05 for c in narrow)


def test_a_spheres_candidates_pass_through_its_centre_at_a_reachable_height() -> None:
    cfg, facts = ExecutionConfig(), gripper_facts()
    centre = np.array([0.04, 0.01, 0.03])  # sphere_ball_60 resting on the desk
    candidates = _sample("sphere_ball_60", (0.04, 0.01, 0.0))
    assert len(candidates) >= 5 and len(_yaws_deg(candidates)) >= 5  # any direction
    for c in candidates:
        assert np.linalg.norm(np.asarray(c.position[:2]) - centre[:2]) < 0.002
        mid = 0.5 * (np.asarray(c.contacts[0]) + np.asarray(c.contacts[1]))
        assert np.linalg.norm(mid[:2] - centre[:2]) < 0.002
        # a chord off the equator is kept only while the closing pads would meet it, not the equator first
        # (3 mm of contact tolerance a side), and its ends lie on the sphere
        assert 0.06 - 0.006 <= c.width_m <= 0.06
        assert all(abs(np.linalg.norm(np.subtract(p, centre)) - 0.03) < 5e-4 for p in c.contacts)
        # to_world's height: 2 cm under the top (the palm clears the top, the fingertips the desk)
        expected = max(0.06 - cfg.grasp_depth_m, cfg.fingertip_clearance_m)
        assert c.position[2] == pytest.approx(expected, abs=3e-4)  # the icosphere's facets sit under its radius
        assert all(abs(p[2] - c.position[2]) <= 2 * facts.pad_half_size[2] for p in c.contacts)


def test_near_identical_grasps_are_merged() -> None:
    candidates = _sample("box_long_120x40x50", (0.0, 0.0, 0.0))
    for i, a in enumerate(candidates):
        for b in candidates[i + 1 :]:
            assert np.linalg.norm(np.subtract(a.position, b.position)) >= 0.005 or abs(a.width_m - b.width_m) >= 0.005
    assert [c.quality for c in candidates] == sorted((c.quality for c in candidates), reverse=True)


def test_hard_negatives_differ_as_specified() -> None:
    cfg = ExecutionConfig()
    candidates = _sample("box_long_120x40x50", (0.05, 0.0, 0.0))
    negatives = hard_negatives(candidates, np.random.default_rng(3), 9)
    assert negatives == hard_negatives(candidates, np.random.default_rng(3), 9)
    assert [n.kind for n in negatives] == list(NEGATIVE_KINDS) * 3 and all(n.negative for n in negatives)
    for n in negatives:
        source = next(c for c in candidates if c.contacts == n.contacts)
        shift = np.subtract(n.position, source.position)
        if n.kind == "turned":
            assert angle_difference(n.yaw, source.yaw) == pytest.approx(math.pi / 2)
            assert not shift.any() and n.opening_m == source.opening_m
        elif n.kind == "shifted":  # along the closing line, the centre past the contact
            assert abs(shift[:2] @ source.direction) > 0.5 * source.width_m + 0.009
            assert abs(shift[:2] @ [-source.direction[1], source.direction[0]]) < 1e-9 and shift[2] == 0
        else:  # the jaws pre-shape narrower than the contacts
            assert n.opening_m + cfg.opening_margin_m < source.width_m and not shift.any()


def _box_observation(box: tuple[float, float, float, float, float]) -> Observation:
    """A nadir camera 0.7 m over the origin looking at an axis-aligned box (x, y, half x, half y, top z)."""
    fx, H, (w, h) = 600.0, 0.7, (640, 480)
    K = np.array([[fx, 0, w / 2], [0, fx, h / 2], [0, 0, 1.0]])
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    T[2, 3] = H
    vv, uu = np.mgrid[0:h, 0:w]
    x, y = (uu - w / 2) / fx * (H - box[4]), -(vv - h / 2) / fx * (H - box[4])
    on_top = (np.abs(x - box[0]) <= box[2]) & (np.abs(y - box[1]) <= box[3])
    return Observation(None, np.where(on_top, H - box[4], H).astype(np.float32), K, T)


def test_pose_and_rectangle_read_back_through_to_world() -> None:
    cfg = ExecutionConfig()
    obs = _box_observation((0.05, 0.0, 0.06, 0.02, 0.05))  # box_long_120x40x50 at (0.05, 0, yaw 0)
    for c in _sample("box_long_120x40x50", (0.05, 0.0, 0.0))[:5]:
        pose = candidate_to_pose(c, cfg)
        assert (pose.position, pose.yaw, pose.opening_m, pose.approach_height_m) == (
            c.position,
            c.yaw,
            c.opening_m,
            cfg.approach_height_m,
        )
        rect = candidate_rectangle(c, obs.K, obs.T_world_cam)
        assert rect.height == pytest.approx(2 * gripper_facts().pad_half_size[1] * 600 / 0.65)
        back = to_world(GraspPrediction(rect.u, rect.v, rect.angle, rect.width), obs, cfg, 0.0)
        assert np.allclose(back.position, pose.position, atol=1e-3), (back, pose)
        assert angle_difference(back.yaw, pose.yaw) < 1e-6 and back.opening_m == pytest.approx(pose.opening_m)


LABELLED = ("box_long_120x40x50", "cylinder_rod_30x80", "sphere_ball_40")


@pytest.fixture(scope="module")
def floating() -> FloatingGripperRig:
    return FloatingGripperRig(AttemptConfig(), object_ids=list(LABELLED))


@pytest.mark.slow  # floating-gripper trials
def test_the_floating_trial_labels_candidates_success_and_turned_ones_failure(floating: FloatingGripperRig) -> None:
    """Measured: 9 of 9 sampled candidates lift (3 each on three primitives), 0 of 3 turned ones on the long
    box (120 mm along the turned closing line: the fingertips land on its top)."""
    labels, placements = [], {oid: (0.03, -0.02, 0.4 + i) for i, oid in enumerate(LABELLED)}
    for i, object_id in enumerate(LABELLED):
        candidates = _sample(object_id, placements[object_id], seed=i)[:3]
        labels += [floating.trial(object_id, placements[object_id], candidate_to_pose(c)).success for c in candidates]
    long_box = LABELLED[0]
    candidates = _sample(long_box, placements[long_box], seed=0)[:3]
    turned = [n for n in hard_negatives(candidates, np.random.default_rng(0), 9) if n.kind == "turned"]
    turned_labels = [floating.trial(long_box, placements[long_box], candidate_to_pose(n)).success for n in turned]
    assert len(labels) == 9 and sum(labels) >= 8, labels
    assert len(turned_labels) == 3 and sum(turned_labels) == 0, turned_labels
