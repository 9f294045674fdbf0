"""graspsim: a headless MuJoCo closed-loop grasping benchmark.

A policy needs only `from graspsim import Observation, GraspPrediction, Policy`; graspsim.toolkit has the
helpers graspsim's own policies share, graspsim.map_adapter feeds and decodes map networks, and a package
registers its policies as graspsim.registry.PolicyEntry rows (`Paper`, `PolicyEntry` here) under the
`graspsim.policies` entry-point group.  `Rig` (a scene, camera and sensors with no policy), `run_attempt`,
`RunRequest` and `run_protocol` run attempts; they are imported on first use, so importing graspsim imports
neither torch nor MuJoCo.
"""

from __future__ import annotations

import importlib
import os
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering on CPU-only machines (Mesa llvmpipe)
if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from graspsim.grasp import GraspPose, GraspPrediction  # noqa: E402
from graspsim.policy import Policy  # noqa: E402
from graspsim.registry import Paper, PolicyEntry, TrainingRecipe  # noqa: E402
from graspsim.sensors.observation import Light, Observation  # noqa: E402

__version__ = "0.1.0"

# Running attempts needs MuJoCo (and a policy may need torch): these names are imported on first use, so
# `import graspsim` stays light.  public name -> the module that defines it.
_LAZY_EXPORTS = {
    "Rig": "graspsim.protocol.rig",
    "RunResult": "graspsim.api",
    "run": "graspsim.api",
    "RunRequest": "graspsim.protocol.request",
    "run_attempt": "graspsim.protocol.attempt",
    "run_protocol": "graspsim.protocol.runner",
}

__all__ = [
    "GraspPose",
    "GraspPrediction",
    "Light",
    "Observation",
    "Paper",
    "Policy",
    "PolicyEntry",
    "Rig",
    "RunRequest",
    "RunResult",
    "TrainingRecipe",
    "__version__",
    "run",
    "run_attempt",
    "run_protocol",
]


def __getattr__(name: str) -> Any:
    """The lazy exports (PEP 562): imported, and cached in this module, the first time they are asked for."""
    module = _LAZY_EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'graspsim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY_EXPORTS))
