"""Shared fixtures: scenes and runners are built once per test session (compiling is the slow part)."""

from __future__ import annotations

import pytest

import graspsim  # noqa: F401  (sets MUJOCO_GL=egl before mujoco loads)
from graspsim.config import AttemptConfig, SceneConfig
from graspsim.policy import PolicyRef
from graspsim.protocol.runner import AttemptRunner


@pytest.fixture(scope="session")
def ec66_runner() -> AttemptRunner:
    return AttemptRunner(AttemptConfig(scene=SceneConfig(robot="ec66")), PolicyRef("oracle"))


@pytest.fixture(scope="session")
def kinova_runner() -> AttemptRunner:
    return AttemptRunner(AttemptConfig(scene=SceneConfig(robot="kinova")), PolicyRef("oracle"))
