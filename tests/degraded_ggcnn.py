"""The shipped GG-CNN spoiled on purpose, so the physical gate has something it must catch.

`make_policy()` moves every grasp centre 3 cm along the image x axis (`shift_m`, turned into pixels with the
camera's focal length and the depth under the grasp); `noise_deg=30` turns every grasp by +30 or -30 degrees
as well or instead (the sign drawn from the attempt's `obs.meta["rng_seed"]`, so the spoiling is as
deterministic as the attempt).  Why the shift by default: the GG-CNN's household30 grasps barely mind 30 degrees
(34 of 40 -> 33 of 40 on the gate's attempts; the oracle's own curve, `graspsim sensitivity`, drops from 97 % to
88 % at 30 degrees), while 3 cm off centre leaves the oracle 40 %.  `shift_m=0, noise_deg=0` is the unchanged
network.

    graspsim check --protocol graspsim/assets/protocols/ci-gate.toml --policy tests/degraded_ggcnn.py:make_policy \
        --baseline tests/baselines/ci-gate-ggcnn.json
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from graspsim import GraspPrediction, Observation
from graspsim.policy import PolicyRef, load_policy
from graspsim.toolkit import wrap_angle


class DegradedPolicy:
    """Another policy's grasps, turned by a fixed angle of random sign and shifted by a fixed offset."""

    def __init__(self, inner: Any, noise_deg: float, shift_m: float) -> None:
        self.inner = inner
        self.noise_rad = math.radians(noise_deg)
        self.shift_m = shift_m
        self.name = f"degraded({getattr(inner, 'name', 'policy')}, {noise_deg:g} deg, {shift_m:g} m)"
        self.inputs = getattr(inner, "inputs", "rgbd")
        self.needs = getattr(inner, "needs", frozenset())

    def predict(self, obs: Observation) -> list[GraspPrediction]:
        found = self.inner.predict(obs)
        grasps = [found] if isinstance(found, GraspPrediction) else list(found)
        sign = 1.0 if np.random.default_rng(int(obs.meta["rng_seed"])).random() < 0.5 else -1.0
        return [
            dataclasses.replace(g, angle=wrap_angle(g.angle + sign * self.noise_rad), u=g.u + self._shift_px(obs, g))
            for g in grasps
        ]

    def _shift_px(self, obs: Observation, grasp: GraspPrediction) -> float:
        """shift_m in pixels at the depth under the grasp (the desk's, where the sensor read nothing there)."""
        height, width = obs.depth.shape
        row, col = min(max(int(grasp.v), 0), height - 1), min(max(int(grasp.u), 0), width - 1)
        depth = float(obs.depth[row, col]) or float(np.median(obs.depth[obs.depth > 0]))
        return self.shift_m * float(obs.K[0, 0]) / depth


def make_policy(noise_deg: float = 0.0, shift_m: float = 0.03, inner: str = "ggcnn") -> DegradedPolicy:
    return DegradedPolicy(load_policy(PolicyRef(inner)), float(noise_deg), float(shift_m))
