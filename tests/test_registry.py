"""Every robot x every object of every shipped set compiles and steps 1 s with no MuJoCo warning."""

import mujoco
import numpy as np
import pytest

from graspsim.config import AttemptConfig, SceneConfig
from graspsim.robots import ROBOTS
from graspsim.scene.objects import available_sets, load_object_set
from graspsim.scene.scene import Scene


@pytest.mark.parametrize("robot", sorted(ROBOTS))
@pytest.mark.parametrize("object_set", available_sets())
def test_every_robot_and_object_steps_cleanly(robot, object_set):
    scene = Scene(AttemptConfig(scene=SceneConfig(robot=robot, objects=object_set)))
    rng = np.random.default_rng(0)
    for obj in load_object_set(object_set):
        scene.place(obj.id, 0.0, 0.05, 0.3)
        h = scene.handles
        # quasi-random servo targets around home, as menagerie's model test does
        for _ in range(10):
            scene.data.ctrl[h.arm_actuators] = scene.home_qpos + rng.uniform(-0.05, 0.05, len(h.arm_actuators))
            scene.data.ctrl[h.jaw_actuator] = rng.uniform(0.0, 0.04)
            mujoco.mj_step(scene.model, scene.data, nstep=50)
        assert scene.unstable_reason() is None, (robot, obj.id, scene.unstable_reason())
        assert all(w.number == 0 for w in scene.data.warning), (robot, obj.id)
        # the object rests on the table where it was put
        com = scene.target_com()
        assert abs(com[2] - obj.rest_height) < 0.003, (obj.id, com)
        assert np.linalg.norm(com[:2] - [0.0, 0.05]) < 0.005, (obj.id, com)
