"""The target-class protocol (the segmentation grasping-CNN paper): told a class, grasp an object of that class.

Clutter scenes of the primitives set where two boxes settle touching each other (found once by scanning
seed 0; the test asserts the contact first) and DrGNet behind the renderer's segmentation (--oracle-mask):
its grasp must land on one box, and the attempt is scored on the box it went for.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from graspsim.config import AttemptConfig, SceneConfig
from graspsim.policy import PolicyRef, load_policy, policy_needs
from graspsim.protocol import Rig, run_attempt

SEED = 0
TOUCHING_BOX_INDICES = (1, 5, 27)  # attempts of seed 0 whose settled pile has two boxes in contact


@pytest.fixture(scope="module")
def box_rig() -> Rig:
    scene = SceneConfig(robot="ec66", objects="primitives", layout="clutter", target_rule="class:box")
    return Rig(AttemptConfig(scene=dataclasses.replace(scene, clutter_count=5, clutter_max=8)))


@pytest.fixture(scope="module")
def drgnet():
    """DrGNet (untrained) behind the renderer's segmentation: it declares the mask and the target class."""
    ref = PolicyRef(
        "graspsim_policies.networks.factories:untrained_policy", (("name", "drgnet"), ("oracle_mask", True))
    )
    policy = load_policy(ref)
    assert {"mask", "target_class"} <= policy_needs(policy)
    return policy


def touching_pairs(rig: Rig, family: str) -> set[tuple[int, int]]:
    """Objects of `family` in contact with one another, by geometry (gap under 1 mm): a settled pile is asleep,
    and MuJoCo lists no contacts between two sleeping objects."""
    scene, model, data = rig.scene, rig.scene.model, rig.scene.data
    ks = [k for k in scene.active if scene.objects[k].family == family]
    pairs = set()
    for i, a in enumerate(ks):
        for b in ks[i + 1 :]:
            gaps = [
                mujoco.mj_geomDistance(model, data, int(g), int(h), 0.01, None)
                for g in scene._obj_geoms[a]
                for h in scene._obj_geoms[b]
            ]
            if min(gaps) < 0.001:
                pairs.add((min(a, b), max(a, b)))
    return pairs


def test_the_observation_carries_the_class_the_mask_and_the_instance_classes(box_rig, drgnet):
    obs = box_rig.observe(SEED, 1, policy_needs(drgnet))
    assert obs.meta["target_class"] == "box"
    assert obs.mask is not None and obs.mask.shape == obs.depth.shape and obs.mask.dtype == np.int32
    classes = obs.meta["instance_classes"]
    in_view = {int(i) for i in np.unique(obs.mask) if i > 0}
    assert set(classes) == in_view
    for instance, family in classes.items():
        assert box_rig.scene.objects[instance - 1].family == family
        assert (instance - 1) in box_rig.scene.active
    # pixels of an instance are on that object: its depth is above the table's
    table_depth = np.median(obs.depth[(obs.mask == 0) & (obs.depth > 0)])
    box = next(i for i, f in classes.items() if f == "box")
    assert np.median(obs.depth[obs.mask == box]) < table_depth - 0.01


@pytest.mark.slow  # an attempt per case
@pytest.mark.parametrize("index", TOUCHING_BOX_INDICES)
def test_drgnet_with_the_oracle_mask_grasps_one_object_of_the_requested_class(box_rig, drgnet, index):
    scene = box_rig.scene
    box_rig.reset(SEED, index)
    assert touching_pairs(box_rig, "box"), "the scene should hold two boxes in contact"
    obs = box_rig.capture_attempt(policy_needs(drgnet))  # what the attempt's policy sees
    predictions = drgnet.predict(obs)
    u, v = predictions[0].u, predictions[0].v
    instance = int(obs.mask[int(round(v)), int(round(u))])
    assert instance > 0 and obs.meta["instance_classes"][instance] == "box"
    # the instance it isolated among the touching boxes is one object: the grasp centre is on that box
    # (a few pixels at the seam may go to the neighbour: the colour is median-filtered)
    prepared = drgnet.prepare(obs)
    chosen = obs.mask[prepared.selection.target_mask]
    assert np.mean(chosen == instance) >= 0.95, f"isolated pixels span instances {np.unique(chosen).tolist()}"

    # a whole attempt: scored on the box the grasp went for, whatever the physics makes of it
    record = run_attempt(box_rig, drgnet, SEED, index)
    assert record["outcome"]["category"] not in ("error", "policy_error", "invalid_prediction")
    assert record["scenario"]["target"] == scene.objects[instance - 1].id
    assert scene.target.family == "box"


def test_a_class_attempt_is_scored_on_the_object_under_the_grasp(box_rig):
    scene = box_rig.scene
    box_rig.reset(SEED, 1)
    boxes = [k for k in scene.active if scene.objects[k].family == "box" and scene.on_table(k)]
    assert len(boxes) >= 2
    for k in boxes:
        assert scene.retarget_to_class_under("box", scene.com(k)[:2])
        assert scene.target_index == k
    assert not scene.retarget_to_class_under("mug", np.zeros(2))  # no mug in the pile: target unchanged
    assert scene.target_index == boxes[-1]
