"""SceneConfig.class_touching: the target class's objects start side by side, touching (the DrGNet paper's
experiment 2, three bottles placed close together), and physics settles them; without it every pile is drawn
exactly as before.

The piles are the primitives set's (four boxes of rectangular footprints: the slide-in works on polygons, not
circles) and the drgnet-target-class protocol's (three bottles, two mugs, a banana).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from graspsim.config import AttemptConfig, SceneConfig
from graspsim.errors import SpecError
from graspsim.paths import PROTOCOLS_DIR
from graspsim.protocol import Rig
from graspsim.protocol.protocol_file import load_protocol
from graspsim.scene.layout import DROP_Z_M, TOUCH_GAP_MAX_M, polygon_gap, sample_clutter
from graspsim.scene.objects import load_object_set
from graspsim.scene.scene import Placement
from graspsim.world import DESK_TOP_Z

BOX_PILES = AttemptConfig(
    scene=SceneConfig(objects="primitives", layout="clutter", target_rule="class:box", clutter_count=4, clutter_max=6)
)
DRGNET = PROTOCOLS_DIR / "drgnet-target-class.toml"
PILES = [(seed, index) for seed in (0, 1) for index in range(8)]  # 16 piles
# measured with the layout as written: piles of PILES whose closest two of the class settle under 1 mm apart
# (bottles: 16 of 16 with class_touching, 0 of 16 without; boxes: 16 of 16 with it)
IN_CONTACT_AT_LEAST = 14
# the drgnet protocol's first three piles of seed 0 as drawn before class_touching existed (x, y, yaw per
# object, before settling): the option off must draw them bit for bit
PILES_BEFORE = {
    0: [
        ("bottle_03", 0.02559258618412316, 0.0413093809771197, 2.5934197786078093),
        ("bottle_02", 0.10441738170906437, 0.056853639741875794, 0.27410390540137985),
        ("mug_01", 0.08577702638101664, -0.08395459644501642, -3.1243861495570098),
    ],
    1: [
        ("banana_01", 0.06907492748931951, -0.08994451673571273, -1.6562432782764285),
        ("bottle_01", -0.09400670590098545, -0.06650915188029334, 1.4182598980342016),
        ("bottle_03", -0.056739818486462826, 0.0364018389584474, 1.6443239210442604),
    ],
}


def with_touching(config: AttemptConfig, on: bool) -> AttemptConfig:
    return dataclasses.replace(config, scene=dataclasses.replace(config.scene, class_touching=on))


@pytest.fixture(scope="module")
def drgnet_config() -> AttemptConfig:
    config = load_protocol(DRGNET).config()
    assert config.scene.class_touching, "the protocol file asks for touching bottles"
    return config


def class_members(rig: Rig, family: str) -> list[int]:
    return [k for k in rig.scene.active if rig.scene.objects[k].family == family]


def geom_gap(rig: Rig, a: int, b: int) -> float:
    """The least distance between two objects' collision geoms (negative: interpenetrating), by MuJoCo's own
    geometry: a settled pile is asleep, and MuJoCo lists no contacts between two sleeping objects."""
    scene = rig.scene
    return min(
        mujoco.mj_geomDistance(scene.model, scene.data, int(g), int(h), 0.2, None)
        for g in scene._obj_geoms[a]
        for h in scene._obj_geoms[b]
    )


def closest_pair_gap(rig: Rig, family: str) -> float:
    ks = class_members(rig, family)
    return min(geom_gap(rig, a, b) for i, a in enumerate(ks) for b in ks[i + 1 :])


def footprints(rig: Rig, placement: Placement) -> dict[str, np.ndarray]:
    """Each placed object's outline on the desk at its drawn pose (object id -> polygon)."""
    specs = {o.id: o for o in rig.scene.objects}
    out = {}
    for p in placement.objects:
        c, s = np.cos(p.yaw), np.sin(p.yaw)
        out[p.object_id] = specs[p.object_id].footprint_xy() @ np.array([[c, s], [-s, c]]) + (p.x, p.y)
    return out


def test_polygon_gap_of_squares():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert polygon_gap(square, square + (3.0, 0.0)) == pytest.approx(2.0)
    assert polygon_gap(square, square + (2.0, 2.0)) == pytest.approx(np.sqrt(2.0))  # corner to corner
    assert polygon_gap(square, square + (0.5, 0.5)) == -1.0


def test_class_touching_needs_a_class_target_rule():
    with pytest.raises(SpecError, match="class_touching"):
        SceneConfig(layout="clutter", class_touching=True)


@pytest.mark.slow  # piles laid out and settled
def test_the_rest_of_the_pile_keeps_clear_of_every_footprint():
    """The layout alone, on the protocol's six objects: with the bottles together, every object on the desk is
    5 mm clear of the others' outlines, and fewer are dropped from above than with bounding circles."""
    by_id = {o.id: o for o in load_object_set("rlgd70")}
    objects = [by_id[i] for i in ("bottle_01", "mug_01", "bottle_02", "banana_01", "bottle_03", "mug_02")]
    bottles = [0, 2, 4]
    dropped = {True: 0, False: 0}
    for index in range(20):
        dropped[False] += sum(z > DROP_Z_M for _, _, z, _ in sample_clutter(np.random.default_rng(index), objects))
        poses = sample_clutter(np.random.default_rng(index), objects, bottles)
        dropped[True] += sum(z > DROP_Z_M for _, _, z, _ in poses)
        on_desk = {
            j: objects[j].footprint_xy() @ np.array([[np.cos(w), np.sin(w)], [-np.sin(w), np.cos(w)]]) + (x, y)
            for j, (x, y, z, w) in enumerate(poses)
            if z == DROP_Z_M
        }
        assert set(bottles) <= set(on_desk)
        for a in on_desk:
            for b in (b for b in on_desk if b > a):
                gap = polygon_gap(on_desk[a], on_desk[b])
                assert gap >= 0.0 if {a, b} <= set(bottles) else gap > 0.005, (index, a, b, gap)
    assert dropped[True] < dropped[False]


@pytest.mark.slow  # piles laid out with and without the option
def test_with_the_option_off_the_piles_are_drawn_as_before(drgnet_config):
    """The first objects of two piles against the values the layout gave before the option; then the same
    piles drawn again after a rig with the option on has run (nothing carries over)."""
    off = Rig(with_touching(drgnet_config, False))
    first = {i: off.reset(0, i) for i in PILES_BEFORE}
    Rig(with_touching(drgnet_config, True)).reset(0, 0)
    for i, expected in PILES_BEFORE.items():
        drawn = [(p.object_id, p.x, p.y, p.yaw) for p in first[i].objects[: len(expected)]]
        assert drawn == expected
        assert off.reset(0, i) == first[i]


def test_every_pile_holds_two_of_the_class_with_the_option():
    rigs = {on: Rig(with_touching(BOX_PILES, on)) for on in (False, True)}
    boxes = {on: [len(class_members(rig, "box")) for i in range(10) if rig.reset(0, i)] for on, rig in rigs.items()}
    assert min(boxes[True]) >= 2
    assert min(boxes[False]) == 1  # without it, the layout only makes sure of one


@pytest.mark.slow  # piles laid out and settled
@pytest.mark.parametrize("config_name", ["boxes", "drgnet"])
def test_the_class_starts_side_by_side_never_overlapping(config_name, drgnet_config):
    """At the drawn poses (before settling) each object of the class is within the gap of another and overlaps
    none, by their footprints and by MuJoCo's geometry of their collision geoms (the rest of the pile is
    dropped clear of them or from above, as before)."""
    config, family = (BOX_PILES, "box") if config_name == "boxes" else (drgnet_config, "bottle")
    rig = Rig(with_touching(config, True))
    for seed, index in PILES[:6]:
        placement = rig.reset(seed, index)
        members = [rig.scene.objects[k].id for k in class_members(rig, family)]
        outlines = footprints(rig, placement)
        for a in members:
            gaps = [polygon_gap(outlines[a], outlines[b]) for b in members if b != a]
            assert min(gaps) >= 0.0, (seed, index, a)  # none starts inside another
            assert min(gaps) <= TOUCH_GAP_MAX_M + 1e-9, (seed, index, a)
        start = [
            (p.object_id, p.x, p.y, DESK_TOP_Z + 0.002, p.yaw) for p in placement.objects if p.object_id in members
        ]
        rig.scene.place_many(start)  # the class alone at its drawn poses, unsettled
        assert 0.0 <= closest_pair_gap(rig, family) <= TOUCH_GAP_MAX_M + 1e-6


@pytest.mark.slow  # piles settled
@pytest.mark.parametrize("family", ["box", "bottle"])
def test_the_class_settles_in_contact(family, drgnet_config):
    """After settling, the closest two of the class are under 1 mm apart in most piles with the option, and
    (bottles) in nearly none without it, where each object is dropped 5 mm clear of the others."""
    config = BOX_PILES if family == "box" else drgnet_config
    counts = {}
    for on in (True, False) if family == "bottle" else (True,):
        rig = Rig(with_touching(config, on))
        counts[on] = sum(closest_pair_gap(rig, family) < 0.001 for seed, index in PILES if rig.reset(seed, index))
    assert counts[True] >= IN_CONTACT_AT_LEAST
    assert counts.get(False, 0) <= 3
