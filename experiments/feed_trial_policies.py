"""A mis-declaration the load check refuses, measured anyway for the feed trial (experiments/feed_trial.py).

`--policy-arg angle=y-down` on the authors' Cornell GR-ConvNet is refused at load by the probe bars (its angle
direction is reversed), so no run measures what the mis-declaration costs.  This wrapper gives the documented
route's grasps with their angles negated, which is exactly what the reversed declaration feeds the arm; a wrapper
is not a map network, so the probe bars do not judge it.  For this experiment only."""

from __future__ import annotations

import dataclasses
from typing import Any

from graspsim.policy import PolicyRef, load_policy


class NegatedAngle:
    """Another policy's grasps, each turned to -angle."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.inputs = inner.inputs
        self.needs = inner.needs
        self.name = f"{getattr(inner, 'name', 'policy')}-angle-negated"

    def predict(self, obs: Any) -> list[Any]:
        return [dataclasses.replace(grasp, angle=-grasp.angle) for grasp in self.inner.predict(obs)]


def reversed_angle(**policy_args: Any) -> NegatedAngle:
    """`grconvnet` with `policy_args` (the documented route's), its angles negated."""
    return NegatedAngle(load_policy(PolicyRef("grconvnet", tuple(policy_args.items()))))
