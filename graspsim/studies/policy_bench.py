"""How long each registered policy takes to predict: median CPU milliseconds per predict() at batch 1, on one
thread, on one rendered observation of the default scene (`graspsim policies --bench`); for a map network, also
with its network exported to ONNX and run by ONNX Runtime on one thread (graspsim.onnx_network), the adapter's
work around it the same.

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


def onnx_twin(policy: Any) -> tuple[Any, str]:
    """(the policy with its network exported to ONNX and run by ONNX Runtime, the same feed and adapter, "") or
    (None, why not): not a torch map network, ONNX Runtime not installed, or a network with no single graph."""
    import torch

    from graspsim.map_adapter import MapNetworkPolicy
    from graspsim.onnx_network import OnnxMapNetwork, onnxruntime_module, to_onnx
    from graspsim.policy import CHANNELS

    if not isinstance(policy, MapNetworkPolicy) or not isinstance(policy.module, torch.nn.Module):
        return None, "not a torch map network"
    try:
        onnxruntime_module("timing ONNX Runtime")
    except PolicyError as exc:
        return None, str(exc)
    x = torch.zeros(1, CHANNELS[policy.feed.input], policy.feed.size, policy.feed.size)
    try:
        with torch.no_grad():
            outputs = len(policy.module(x))
        network = OnnxMapNetwork(to_onnx(policy.module, x, outputs=outputs), f"{policy.name}.onnx")
    except Exception as exc:  # LAH-Net's forward branches on its input: no graph to time
        first = (str(exc).strip().splitlines() or [""])[0][:160]
        return None, f"not exported: {type(exc).__name__}: {first}"
    twin = MapNetworkPolicy(network, name=policy.name, top_k=policy.top_k, feed=policy.feed)
    return twin, ""


def median_ms(policy: Any, obs: Observation, repeats: int) -> float:
    """Median milliseconds per predict(obs), after one warm-up call."""
    import statistics
    import time

    policy.predict(obs)  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        policy.predict(obs)
        times.append(1000.0 * (time.perf_counter() - t0))
    return round(statistics.median(times), 2)


def bench_policies(rows: list[dict[str, Any]], repeats: int) -> None:
    """Each row (`graspsim policies`' listing: name, checkpoint) given its cpu_ms: the median CPU milliseconds
    per predict() at batch 1 on one rendered observation, after one warm-up call; and onnx_ms, the same with its
    network run by ONNX Runtime (None, with onnx_note saying why, where it cannot be)."""
    import torch

    torch.set_num_threads(1)
    obs = bench_observation()
    registry = registered_policies()
    for row in rows:
        policy = policy_to_time(registry[row["name"]], trained=row["checkpoint"] is not None)
        row["cpu_ms"] = median_ms(policy, obs, repeats)
        twin, row["onnx_note"] = onnx_twin(policy)
        row["onnx_ms"] = median_ms(twin, obs, repeats) if twin is not None else None
