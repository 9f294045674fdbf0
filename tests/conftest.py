"""Shared fixtures: rigs are built once per test session (compiling the scene is the slow part).

A Rig has no policy; a test that needs one loads it with graspsim.policy.load_policy and runs an attempt
with graspsim.protocol.run_attempt.
"""

from __future__ import annotations

import pytest

import graspsim  # noqa: F401  (sets MUJOCO_GL=egl before mujoco loads)
from graspsim.config import AttemptConfig, SceneConfig
from graspsim.protocol import Rig


@pytest.fixture(scope="session")
def ec66_rig() -> Rig:
    return Rig(AttemptConfig(scene=SceneConfig(robot="ec66")))


@pytest.fixture(scope="session")
def kinova_rig() -> Rig:
    return Rig(AttemptConfig(scene=SceneConfig(robot="kinova")))


@pytest.fixture
def one_torch_thread():
    """torch on one thread and seed 0 for the test, the thread count restored after: network tests that time
    nothing but must not fight the other jobs of a 2-core machine, and must draw the same weights each run."""
    import torch  # here, not at the top: most tests never import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(threads)
