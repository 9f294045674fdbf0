"""How long each registered policy takes to predict: median CPU milliseconds per predict() at batch 1, on one
thread, on one rendered observation of the default scene (`graspsim policies --bench`).

Networks without a checkpoint are timed on their architecture with its initial weights: the time does not
depend on the weights.  (graspsim.studies.bench times whole attempts; this times the policies alone.)
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from graspsim.config import AttemptConfig
from graspsim.errors import PolicyError
from graspsim.policy import PolicyRef, load_policy
from graspsim.registry import PolicyEntry, registered_policies
from graspsim.sensors.observation import Observation


def bench_observation() -> Observation:
    """One rendered observation of the default scene that carries what every policy may need."""
    from graspsim.protocol.rig import NEEDS, Rig

    return Rig(AttemptConfig()).observe(0, 0, needs=NEEDS)  # every extra: one observation serves every policy


def policy_to_time(entry: PolicyEntry, trained: bool) -> Any:
    """The policy to time: the real one where it can load, else the network's pipeline on initial weights (a
    checkpoint that lacks a part, as DrGNet's lacks its segmenter, is timed so too)."""
    if trained or not entry.needs_checkpoint:
        try:
            return load_policy(PolicyRef(entry.name))
        except PolicyError:
            if entry.untrained_factory is None:
                raise
    policy = entry.untrained(seed=0)
    if getattr(policy, "segmenter", None) is None:
        return policy
    # an untrained segmenter finds no object of the class, so the pipeline after it cannot run on its mask:
    # time the segmenter's pass plus the rest of the pipeline on the renderer's mask
    rest = entry.untrained(seed=0, oracle_mask=True)

    def predict(o: Any, seg: Any = policy, rest: Any = rest) -> Any:
        seg.class_mask(o, o.meta["target_class"])
        return rest.predict(o)

    return SimpleNamespace(predict=predict)


def bench_policies(rows: list[dict[str, Any]], repeats: int) -> None:
    """Each row (`graspsim policies`' listing: name, checkpoint) given its cpu_ms: the median CPU milliseconds
    per predict() at batch 1 on one rendered observation, after one warm-up call."""
    import statistics
    import time

    import torch

    torch.set_num_threads(1)
    obs = bench_observation()
    registry = registered_policies()
    for row in rows:
        policy = policy_to_time(registry[row["name"]], trained=row["checkpoint"] is not None)
        policy.predict(obs)  # warm-up
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            policy.predict(obs)
            times.append(1000.0 * (time.perf_counter() - t0))
        row["cpu_ms"] = round(statistics.median(times), 2)
