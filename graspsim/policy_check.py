"""The policy check at load: call the policy once on a probe observation before any attempt runs.

A broken policy (a network with three outputs, a traced module fed the wrong channels, a predict that returns a
tuple or raises) would otherwise cost every attempt of a run as `policy_error` or `invalid_prediction` and be
found only in the journal.  check_policy raises one PolicyError sentence that names the contract (DESIGN.md
section 3) and what came back, in well under a second for a baseline: the probe observation is synthesised
from the protocol's camera (its resolution, K and mount) without compiling a scene, a flat desk at the camera
height with one box-shaped bump in the work area.  A map network's forward is also called on a tensor of its
input kind and size, so a wrong output count or shape is named as such, not as an unpacking error.

The probe checks what a policy returns (its types), not how good a grasp is: values are the attempts' business.
It runs under the attempts' own time limit (ExecutionConfig.policy_timeout_s, enforced as the attempts enforce
it: graspsim.time_limit.call_with_time_limit), so a policy that hangs is refused at load in that time,
not after a silent wait, and before any attempt runs.
"""

from __future__ import annotations

import math
import re
import sys
from typing import Any

import numpy as np

from graspsim.config import AttemptConfig
from graspsim.errors import PolicyError
from graspsim.feed_check import Verdict, camera_pose, judge
from graspsim.grasp import GraspPrediction, describe_return
from graspsim.policy import KIND_OF_CHANNELS, policy_inputs, policy_needs
from graspsim.scene.target_rule import target_class
from graspsim.sensors.camera import CameraSpec, get_camera
from graspsim.sensors.observation import Light, Observation, carries_rgb
from graspsim.world import DESK_TOP_Z, work_area_px

PREDICT_CONTRACT = "predict(obs) must return a GraspPrediction or a list of them, best first (DESIGN.md section 3)"
MAP_CONTRACT = "forward(x) must return (q, cos2θ, sin2θ, width), each [B, 1, S, S] (DESIGN.md section 3)"
KNOWN_NEEDS = frozenset({"rgb", "depth", "mask", "ground_truth", "target_class"})  # what an observation can carry
MAP_OUTPUT_NAMES = ("q", "cos2θ", "sin2θ", "width", "height")

PROBE_BOX_CENTRE_XY = (0.04, 0.03)  # inside the object area, off the image centre
PROBE_BOX_SIZE_M = (0.07, 0.04, 0.05)  # length, width, height: a graspable box
PROBE_BOX_YAW = 0.4  # radians: not axis-aligned, so an angle bug shows
PROBE_DESK_RGB = (212, 198, 150)  # a light wooden desk, as bright as the rendered one
PROBE_BOX_RGB = (196, 62, 48)
PROBE_OBJECT_ID = "probe_box"
def probe_box_footprint() -> np.ndarray:
    """The probe box's four corners in world xy (4 x 2), counter-clockwise."""
    (cx, cy), (length, width, _) = PROBE_BOX_CENTRE_XY, PROBE_BOX_SIZE_M
    c, s = math.cos(PROBE_BOX_YAW), math.sin(PROBE_BOX_YAW)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [length / 2, width / 2]
    return local @ np.array([[c, s], [-s, c]]) + [cx, cy]


def _box_top_pixels(T: np.ndarray, K: np.ndarray, height: int, width: int) -> np.ndarray:
    """Bool (H, W): the pixels whose ray meets the box's top face (its sides are all but invisible from
    straight above)."""
    top_z = DESK_TOP_Z + PROBE_BOX_SIZE_M[2]
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, dtype=float)], axis=-1)
    rays_world = rays @ T[:3, :3].T
    along = (top_z - T[2, 3]) / rays_world[..., 2]  # depth at which each ray reaches the top face's height
    hit = T[:2, 3] + rays_world[..., :2] * along[..., None]
    (cx, cy), (length, box_width, _) = PROBE_BOX_CENTRE_XY, PROBE_BOX_SIZE_M
    c, s = math.cos(PROBE_BOX_YAW), math.sin(PROBE_BOX_YAW)
    dx, dy = hit[..., 0] - cx, hit[..., 1] - cy
    return (np.abs(dx * c + dy * s) <= length / 2) & (np.abs(-dx * s + dy * c) <= box_width / 2)


def _probe_images(T: np.ndarray, spec: CameraSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb, depth, box pixels): the desk at the camera's height, the box on it, mild deterministic noise."""
    box = _box_top_pixels(T, spec.K, spec.height, spec.width)
    camera_height = float(T[2, 3]) - DESK_TOP_Z  # looking straight down: depth is height above the surface
    depth = np.full((spec.height, spec.width), camera_height, dtype=np.float32)
    depth[box] = camera_height - PROBE_BOX_SIZE_M[2]
    rng = np.random.default_rng(0)
    shade = 1.0 - 0.15 * np.linspace(0.0, 1.0, spec.height)[:, None, None]  # light falling off across the desk
    rgb = np.where(box[..., None], PROBE_BOX_RGB, PROBE_DESK_RGB) * shade + rng.normal(0.0, 2.0, (*box.shape, 3))
    return np.clip(rgb, 0, 255).astype(np.uint8), depth, box


def probe_observation(config: AttemptConfig, needs: frozenset[str] = frozenset()) -> Observation:
    """What a policy would see of a one-box desk through the protocol's camera, with the meta a real attempt
    carries (rng_seed, gain, workspace_px) and the extras `needs` asks for, consistent with the box.  Where
    needs names depth and not rgb (a depth-only policy), rgb is None and there is no gain, as in its attempts,
    so a policy that reads the RGB it declared it does not read fails here, not in every attempt."""
    spec = get_camera(config.sensor.camera)
    T = camera_pose(config, spec)
    rgb, depth, box = _probe_images(T, spec)
    light = Light(config.scene.light, config.scene.light_scale)
    meta: dict[str, Any] = {"rng_seed": 0, "gain": 1.0}
    if not carries_rgb(needs):
        rgb = None
        del meta["gain"]
    obs = Observation(rgb=rgb, depth=depth, K=spec.K, T_world_cam=T, light=light, meta=meta)
    obs.meta["workspace_px"] = work_area_px(obs)
    family = target_class(config.scene.target_rule) or "box"  # the box stands in for the class asked for
    if "target_class" in needs or target_class(config.scene.target_rule):
        obs.meta["target_class"] = family
    if "mask" in needs:
        obs = Observation(rgb, depth, spec.K, T, light, box.astype(np.int32), obs.meta)  # instance 1: the box
        obs.meta["instance_classes"] = {1: family}
    if "ground_truth" in needs:
        top_z = DESK_TOP_Z + PROBE_BOX_SIZE_M[2]
        obs.meta["ground_truth"] = {
            "object_id": PROBE_OBJECT_ID,
            "com": [*PROBE_BOX_CENTRE_XY, DESK_TOP_Z + PROBE_BOX_SIZE_M[2] / 2],
            "footprint_world": probe_box_footprint().tolist(),
            "top_z": top_z,
        }
    return obs


# ---- the checks ---------------------------------------------------------------------------------------------


def _check_needs(policy: object, spec: str) -> frozenset[str]:
    needs = getattr(policy, "needs", ()) or ()
    if isinstance(needs, str):
        raise PolicyError(f"--policy {spec!r}: needs must be a set of names such as {{'mask'}}, got str {needs!r}")
    unknown = sorted(set(needs) - KNOWN_NEEDS)
    if unknown:
        raise PolicyError(
            f"--policy {spec!r}: needs names {unknown[0]!r}, which no observation carries;"
            f" known: {', '.join(sorted(KNOWN_NEEDS))}"
        )
    try:
        inputs = policy_inputs(policy)
    except PolicyError as exc:
        raise PolicyError(f"--policy {spec!r}: {exc}") from None
    if inputs == "depth" and "rgb" in needs:
        raise PolicyError(f"--policy {spec!r}: needs names 'rgb' but inputs is 'depth', which renders no RGB")
    return policy_needs(policy)


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _check_prediction(pred: object, where: str, spec: str) -> None:
    if not isinstance(pred, GraspPrediction):
        numbers = isinstance(pred, (list, tuple)) and 4 <= len(pred) <= 6 and all(_is_number(x) for x in pred)
        hint = ": wrap them as GraspPrediction(u, v, angle, width)" if numbers else ""
        raise PolicyError(f"--policy {spec!r}: {PREDICT_CONTRACT}; {where} {describe_return(pred)}{hint}")
    for field in ("u", "v", "angle", "width", "quality"):
        value = getattr(pred, field)
        if not _is_number(value):
            raise PolicyError(
                f"--policy {spec!r}: GraspPrediction.{field} must be a number (float); {where} a GraspPrediction"
                f" whose {field} is {describe_return(value)}"
            )
    if pred.height is not None and not _is_number(pred.height):
        raise PolicyError(f"--policy {spec!r}: GraspPrediction.height must be a number or None; got {pred.height!r}")


def check_predictions(raw: object, spec: str) -> None:
    """predict()'s return value against the contract: a GraspPrediction, or a non-empty list of them."""
    if isinstance(raw, (list, tuple)) and raw and isinstance(raw[0], GraspPrediction):
        for i, pred in enumerate(raw):
            _check_prediction(pred, f"item {i} of the {type(raw).__name__} it returned is", spec)
    else:
        _check_prediction(raw, "it returned", spec)


def _expected_channels(exc: Exception, module: Any) -> int | None:
    """The input channels a network wanted, from the error it raised (a convolution's, a torch.export guard's)
    or, failing that, its first 4-D weight."""
    text = str(exc)
    found = re.search(r"to have (\d+) channels", text) or re.search(r"size\(\)\[1\] == (\d+)", text)
    if found:
        return int(found.group(1))
    for param in getattr(module, "parameters", list)():
        if param.dim() == 4:
            return int(param.shape[1])
    return None


def _last_line(exc: Exception) -> str:
    """An exception in one line: TorchScript errors carry the scripted code's traceback before the message."""
    lines = [line.strip() for line in str(exc).strip().splitlines() if line.strip()]
    return f"{type(exc).__name__}: {lines[-1] if lines else ''}".rstrip(": ")


def _forward_failed(policy: Any, x: Any, exc: Exception, spec: str) -> PolicyError:
    channels = int(x.shape[1])
    wanted = _expected_channels(exc, policy.module)
    if wanted is not None and wanted != channels:
        kind = KIND_OF_CHANNELS.get(wanted)
        if kind is None:
            return PolicyError(
                f"--policy {spec!r}: the network expects {wanted} input channels, and no graspsim_input feeds that"
                " many (depth 1, rgb 3, rgbd 4)"
            )
        return PolicyError(
            f"--policy {spec!r}: the network expects {wanted} input channels; set graspsim_input to {kind!r}:"
            f" it was fed {channels} (input {policy.input_kind!r}, {policy.input_source}); pass --policy-arg"
            f' input={kind}, or save {{"input": "{kind}"}} as graspsim.json inside the file or beside it'
            f" as {spec}.json"
        )
    return PolicyError(
        f"--policy {spec!r}: forward(x) raised on a probe input x [1, {channels}, {x.shape[2]}, {x.shape[3]}]"
        f" ({policy.input_kind}, {policy.input_size} px): {_last_line(exc)}"
    )


def _output_problem(outputs: object, size: int) -> str | None:
    """What is wrong with a map network's outputs, in words (None when they meet the contract)."""
    import torch

    if isinstance(outputs, torch.Tensor) or not isinstance(outputs, (list, tuple)):
        return f"it returned {describe_return(outputs)}"
    shapes = ", ".join(f"{type(o).__name__} {list(getattr(o, 'shape', []))}" for o in outputs)
    if len(outputs) not in (4, 5):
        return f"it returned {len(outputs)} outputs ({shapes})"
    for name, output in zip(MAP_OUTPUT_NAMES, outputs, strict=False):
        if not isinstance(output, torch.Tensor) or not output.is_floating_point():
            return f"output {name} is {describe_return(output)}"
        if tuple(output.shape) != (1, 1, size, size):
            return f"for x of side {size} it returned {shapes}: output {name} is not [1, 1, {size}, {size}]"
    return None


def _timed_out(spec: str, call: str, limit_s: float) -> PolicyError:
    return PolicyError(
        f"--policy {spec!r}: {call} ran past the {limit_s:g} s limit on the probe observation at load, so no attempt"
        " ran; raise the limit with --policy-timeout S (a protocol's [execution] policy_timeout_s) if it is slow,"
        " not hung"
    )


def check_map_network(policy: Any, obs: Observation, spec: str, limit_s: float = math.inf) -> None:
    """forward(x) on the tensor the adapter builds from the probe observation, within `limit_s` seconds: its
    outputs against the contract, and a channel mismatch named as the input kind to set."""
    import torch

    from graspsim.time_limit import PolicyTimeout, call_with_time_limit

    def forward(x: Any) -> Any:
        with torch.no_grad():  # inside the call: a watchdog's thread has its own grad mode
            return policy.module(x)

    x, _ = policy.network_input(obs)
    try:
        outputs = forward(x) if math.isinf(limit_s) else call_with_time_limit(forward, x, limit_s)
    except PolicyTimeout:
        raise _timed_out(spec, "forward(x)", limit_s) from None
    except Exception as exc:
        raise _forward_failed(policy, x, exc, spec) from exc
    problem = _output_problem(outputs, policy.input_size)
    if problem:
        raise PolicyError(f"--policy {spec!r}: {MAP_CONTRACT}; {problem}")


def is_map_network(policy: object) -> bool:
    """Whether the policy is a map network behind graspsim's adapter.  Without importing the adapter: it
    imports torch, a second of start-up that a policy built without it (the oracle, a heuristic) never needs,
    and no MapNetworkPolicy can exist before its module is imported."""
    adapter = sys.modules.get("graspsim.map_adapter")
    return adapter is not None and isinstance(policy, adapter.MapNetworkPolicy)


_VERDICTS: dict[tuple[Any, ...], Any] = {}  # (weights, feed, camera) -> the probe bars' verdict, per process


def probe_verdict(policy: Any, config: AttemptConfig, spec: str) -> Any:
    """graspsim.feed_check.judge, once per process for the same weights, feed and camera: a run, its resume and
    a sweep's cells load the same network again, and its verdict is a pure function of these."""
    import hashlib

    digest = hashlib.sha1()
    for tensor in policy.module.state_dict().values():
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    key = (digest.hexdigest(), policy.feed, config.sensor.camera, config.sensor.mount)
    if key not in _VERDICTS:
        _VERDICTS[key] = judge(policy, config, spec)
    verdict = _VERDICTS[key]
    if verdict.refusal:  # the sentence names the policy as this caller typed it
        renamed = verdict.refusal.replace(verdict.spec_text, f"--policy {spec!r}")
        return Verdict(refusal=renamed, note=verdict.note, report=verdict.report)
    return verdict


def check_policy(policy: Any, config: AttemptConfig, spec: str) -> list[str]:
    """Raise PolicyError unless the policy takes a probe observation of the protocol's camera and returns
    what the contract says (for a map network, its forward's outputs too) within the per-attempt time limit.
    A map network also grasps the probe bars of graspsim.feed_check: one fed against its conventions (a
    mirrored or turned angle, another scale, grasps beside the bars) is refused naming what to set.  Returns the
    notes a run's header carries where the evidence is weaker than a refusal (another channel order grasps the
    bars better, a crop overriding its profile's)."""
    from graspsim.time_limit import PolicyTimeout, call_with_time_limit

    needs = _check_needs(policy, spec)
    obs = probe_observation(config, needs)
    limit_s = config.execution.policy_timeout_s
    if is_map_network(policy):
        # the user's part of a map network is its forward; predict around it is graspsim's adapter, so one
        # forward (which for a large network costs seconds on a CPU) is the contract's check, and the probe
        # bars are the feed's
        check_map_network(policy, obs, spec, limit_s)
        verdict = probe_verdict(policy, config, spec)
        if verdict.refusal:
            raise PolicyError(verdict.refusal)
        policy.note = verdict.note
        return [verdict.note] if verdict.note else []
    try:
        raw = call_with_time_limit(policy.predict, obs, limit_s)
    except PolicyTimeout:
        raise _timed_out(spec, "predict()", limit_s) from None
    except Exception as exc:
        raise PolicyError(
            f"--policy {spec!r}: predict() raised {_last_line(exc)} on a probe observation (a desk with one box,"
            f" {obs.width}x{obs.height} {config.sensor.camera}; needs {sorted(needs) or 'nothing extra'})"
        ) from exc
    check_predictions(raw, spec)
    return []


__all__ = [
    "MAP_CONTRACT",
    "PREDICT_CONTRACT",
    "check_map_network",
    "check_policy",
    "check_predictions",
    "probe_verdict",
    "probe_observation",
]
