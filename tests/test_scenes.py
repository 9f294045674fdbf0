"""Object sets, the CoACD cache, and the clutter layout."""

import json

import mujoco
import numpy as np
import pytest

from graspsim.cli import main
from graspsim.config import AttemptConfig, SceneConfig
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol import Rig, attempt_rng, run_attempt
from graspsim.scene.layout import sample_clutter
from graspsim.scene.objects import FAMILIES, load_object_set
from graspsim.scene.objects.decompose import DecompositionStats, convex_decomposition
from graspsim.scene.scene import Scene
from graspsim.scoring import CATEGORIES


def test_sets_list_their_objects(capsys):
    assert main(["objects", "--set", "household30", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 30 and len({r["id"] for r in rows}) == 30
    assert all(set(r) >= {"id", "family", "size", "graspable"} for r in rows)
    assert sum(r["graspable"] for r in rows) >= 27  # a few are hard on purpose
    assert main(["objects", "--set", "rlgd70", "--json"]) == 0
    rlgd = json.loads(capsys.readouterr().out)
    assert len(rlgd) >= 70
    assert {"daily", "fruit", "tool", "other"} <= {FAMILIES[r["family"]].category for r in rlgd}


def test_decomposition_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPSIM_CACHE", str(tmp_path))
    mesh = FAMILIES["tape_roll"].build({"outer_radius": 0.04, "inner_radius": 0.025, "width": 0.02}).decompose
    runs, hits = DecompositionStats.runs, DecompositionStats.hits
    first = convex_decomposition(mesh)
    assert DecompositionStats.runs == runs + 1 and len(first) > 1  # a ring needs several convex parts
    second = convex_decomposition(mesh)
    assert DecompositionStats.hits == hits + 1
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(first, second, strict=True))


def test_clutter_objects_never_start_inside_one_another():
    scene = Scene(AttemptConfig(scene=SceneConfig(objects="household30", layout="clutter")))
    for seed in range(6):
        rng = np.random.default_rng(seed)
        chosen = rng.choice(len(scene.objects), size=10, replace=False)
        poses = sample_clutter(rng, [scene.objects[k] for k in chosen])
        scene.place_many([(scene.objects[k].id, *p) for k, p in zip(chosen, poses, strict=True)])
        mujoco.mj_forward(scene.model, scene.data)
        d = scene.data
        bodies = set(scene._obj_body[chosen].tolist())
        for i in range(d.ncon):
            b1, b2 = (int(scene.model.geom_bodyid[g]) for g in d.contact.geom[i])
            if b1 in bodies and b2 in bodies and b1 != b2:
                assert d.contact.dist[i] > -0.001, (seed, scene.model.body(b1).name, scene.model.body(b2).name)


@pytest.mark.slow  # clutter scenes compiled and laid out
def test_clutter_attempt_and_target_rule():
    config = AttemptConfig(scene=SceneConfig(objects="household30", layout="clutter", target_rule="class:box"))
    record = run_attempt(Rig(config), load_policy(PolicyRef("oracle")), 0, 0)
    assert len(record["scenario"]["objects"]) >= 5
    # any physical outcome; the oracle never makes a bad prediction or raises
    assert record["outcome"]["category"] in set(CATEGORIES) - {"invalid_prediction", "policy_error", "error"}
    assert record["scenario"]["target_family"] == "box" or record["outcome"]["category"] == "sim_unstable"


def test_per_attempt_randomisation_is_seeded():
    scene = Scene(AttemptConfig(scene=SceneConfig(objects="household30")))
    scene.reset(attempt_rng(3, 5), 5)
    first = scene.model.geom_rgba.copy(), scene.model.mat_rgba.copy()
    scene.reset(attempt_rng(3, 5), 5)
    assert np.array_equal(first[0], scene.model.geom_rgba) and np.array_equal(first[1], scene.model.mat_rgba)
    scene.reset(attempt_rng(4, 5), 5)
    assert not np.array_equal(first[1], scene.model.mat_rgba)


@pytest.mark.slow  # every mesh of three shipped sets: on a fresh cache, CoACD decomposes them (about 25 s)
def test_every_family_is_in_a_shipped_set():
    used = {o.family for name in ("household30", "rlgd70", "blobs") for o in load_object_set(name)}
    assert set(FAMILIES) - used <= {"capsule"}


def test_a_scene_refuses_a_class_its_set_does_not_hold():
    """A family the set lacks is a SpecError when the scene is built (before compiling), not a failed attempt."""
    config = AttemptConfig(scene=SceneConfig(layout="clutter", clutter_max=8, target_rule="class:cone"))
    with pytest.raises(SpecError) as info:
        Scene(config)
    assert info.value.field == "target_rule" and "cone" in str(info.value) and "box" in info.value.reason


# ---- real masses, shells with contents ---------------------------------------------------------------------

# the figures: a phone is about 180 g, a full water bottle about 500 g, an eraser about 20 g, a dry
# kitchen sponge about 15 g (household30 used to make them 48, 141, 7 and 89 g)
REAL_MASS_G = {"phone": 180, "water_bottle": 500, "eraser": 20, "sponge": 15, "soda_can": 368, "tennis_ball": 58}


def test_household_objects_weigh_what_real_ones_do():
    objects = {o.id: o for o in load_object_set("household30")}
    assert all(o.mass_kg is not None for o in objects.values()), "every household object has a real mass"
    for object_id, grams in REAL_MASS_G.items():
        assert abs(objects[object_id].mass * 1000 - grams) < 0.15 * grams, (object_id, objects[object_id].mass)


def test_a_tennis_ball_is_a_shell_and_a_full_can_keeps_its_mass_low():
    objects = {o.id: o for o in load_object_set("household30")}
    ball = objects["tennis_ball"]
    radius = ball.extents[0] / 2
    moments = np.linalg.eigvalsh(ball.mass_properties().tensor) / (ball.mass * radius**2)
    # a uniform ball is 0.4 m r^2, a thin shell 0.667: the 6 mm rubber-and-felt wall lies between, far from 0.4
    assert np.all((moments > 0.5) & (moments < 0.667)), moments
    can = objects["soda_can"]
    props = can.mass_properties()
    assert 0.95 * can.mass < props.mass < 1.05 * can.mass
    # filled to 85 % of its height, the drink holds the centre of mass below the can's half height (61 mm)
    assert props.com[2] < 0.055, props.com
    assert 0.9 * can.mass < can.fill_mass() < can.mass


@pytest.mark.slow  # household30 compiled and laid out
def test_masses_drawn_per_attempt_stay_in_the_real_range():
    scene = Scene(AttemptConfig(scene=SceneConfig(objects="household30")))
    k = [o.id for o in scene.objects].index("eraser")
    drawn = []
    for index in range(60):
        scene.reset(attempt_rng(0, index), index)
        if scene.target_index == k:
            drawn.append(scene.model.body_mass[scene._obj_body[k]])
    lo, hi = scene.objects[k].mass_kg
    assert drawn and all(lo - 1e-9 <= m <= hi + 1e-9 for m in drawn), (drawn, lo, hi)


@pytest.mark.parametrize(
    ("entry", "field", "words"),
    [
        ("mass_kg = [0.3, 0.1]", "mass_kg", "low is above high"),
        ("mass_kg = 50.0", "mass_kg", "must lie in"),
        ("contents = { wall_m = 0.02 }", "contents.wall_m", "too thick"),
        ("mass_kg = 0.05\ncontents = { wall_m = 0.001, fill_density = 1000.0, fill_fraction = 0.9 }", "contents",
         "contents alone weigh more"),
        ("contents = { wall_m = 0.001, fill_fraction = 1.5 }", "contents.fill_fraction", "less than or equal"),
    ],
)
def test_object_masses_and_contents_are_validated(tmp_path, entry, field, words):
    path = tmp_path / "bad.toml"
    path.write_text(
        f'name = "bad"\n[[objects]]\nid = "can"\nfamily = "cylinder"\n'
        f"params = {{ radius = 0.03, height = 0.1 }}\n{entry}\n"
    )
    with pytest.raises(SpecError) as info:
        load_object_set(str(path))
    assert info.value.field.endswith(field) and words in str(info.value), str(info.value)


def test_a_pen_rolls_as_a_thin_rod_does():
    """No artificial inertia floor: the compiled pen's moment about its own axis is a rod's m r^2 / 2 (a floor
    of a fifth of the largest moment made it 20 times that, and pens resisted rolling)."""
    scene = Scene(AttemptConfig(scene=SceneConfig(objects="household30")))
    k = [o.id for o in scene.objects].index("ballpoint_pen")
    pen = scene.objects[k]
    radius = pen.params["radius"]
    body = scene._obj_body[k]
    axial = scene.model.body_inertia[body].min()
    rod = 0.5 * scene.model.body_mass[body] * radius**2
    assert 0.7 * rod < axial < 1.5 * rod, (axial, rod)
