"""Every robot x every object of every shipped set, and every family x a few parameter draws, compiles and
steps with no MuJoCo warning, and rests on the table where it was put."""

import mujoco
import numpy as np
import pytest

from graspsim.config import AttemptConfig, SceneConfig
from graspsim.robots import ROBOTS
from graspsim.scene.objects import FAMILIES, available_sets, load_object_set
from graspsim.scene.scene import Scene

# every robot, every shipped object and every family compiled and stepped: the slowest tests of the suite,
# outside `pytest -m "not slow"`'s quick loop (`make test` runs them)
pytestmark = pytest.mark.slow


def _step_each_object(scene: Scene, rng: np.random.Generator) -> None:
    for obj in scene.objects:
        scene.place(obj.id, 0.0, 0.05, 0.3)
        h = scene.handles
        # quasi-random servo targets around home, as menagerie's model test does
        for _ in range(10):
            scene.data.ctrl[h.arm_actuators] = scene.home_qpos + rng.uniform(-0.05, 0.05, len(h.arm_actuators))
            scene.data.ctrl[h.jaw_actuator] = rng.uniform(0.0, 0.04)
            mujoco.mj_step(scene.model, scene.data, nstep=50)
        assert scene.unstable_reason() is None, (obj.id, scene.unstable_reason())
        assert all(w.number == 0 for w in scene.data.warning), obj.id
        k = scene.target_index
        lowest = scene.world_vertices(k)[:, 2].min()
        # resting on the table, not sunk into it (CoACD's hulls follow the surface to a few millimetres)
        assert -0.007 < lowest < 0.005, (obj.id, lowest)
        assert np.linalg.norm(scene.com(k)[:2] - [0.0, 0.05]) < 0.06, (obj.id, scene.com(k))


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_every_robot_steps_cleanly_with_primitives(robot):
    _step_each_object(
        Scene(AttemptConfig(scene=SceneConfig(robot=robot, objects="primitives"))), np.random.default_rng(0)
    )


@pytest.mark.parametrize("object_set", [s for s in available_sets() if s != "primitives"])
def test_every_shipped_object_steps_cleanly(object_set):
    _step_each_object(Scene(AttemptConfig(scene=SceneConfig(objects=object_set))), np.random.default_rng(1))


DRAWS = 1


def test_every_family_with_random_parameters(tmp_path):
    """A parameter draw of every family, in one generated set file (one, not three: each mesh family's draw is a
    fresh CoACD decomposition, and three of each were 40 s of the suite; the shipped sets cover the rest)."""
    rng = np.random.default_rng(2026)
    lines = ['name = "draws"']
    for name, family in sorted(FAMILIES.items()):
        for i in range(DRAWS):
            params = ", ".join(f"{k} = {v!r}" for k, v in family.draw(rng).items())
            lines += ["[[objects]]", f'id = "{name}_{i}"', f'family = "{name}"', f"params = {{ {params} }}"]
    path = tmp_path / "draws.toml"
    path.write_text("\n".join(lines) + "\n")
    assert len(load_object_set(str(path))) == DRAWS * len(FAMILIES)
    _step_each_object(Scene(AttemptConfig(scene=SceneConfig(objects=str(path)))), np.random.default_rng(3))
