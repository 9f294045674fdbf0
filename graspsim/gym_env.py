"""Gymnasium environments over the benchmark: an episode with seed s and index i is attempt (s, i).

    import gymnasium, graspsim.gym_env            # the import registers both ids
    env = gymnasium.make("graspsim/Grasp-v0", protocol="ci-gate")
    obs, info = env.reset(seed=0, options={"index": 3})
    obs, reward, terminated, truncated, info = env.step(np.array([u, v, angle, width]))

`graspsim/Grasp-v0` is one grasp per episode (open loop); `graspsim/GraspClosedLoop-v0` is the closed loop on the
wrist camera: the first observation is the attempt's first capture, each later one a re-render, each action a
(re-)prediction, and the episode ends when the executor does.  Gymnasium 1.x loads no plugins, so importing this
module is what registers the ids (register_envs; `gymnasium.make("graspsim.gym_env:graspsim/Grasp-v0")` imports it).

Why a thread: the episode is run_attempt itself, not a copy of it, so a gym loop and `graspsim run` give the same
records.  The attempt runs in a thread of its own (which owns the Rig, and so its GL context) with a policy whose
predict(obs) hands the observation to reset()/step() and waits for the action the next step() brings: one side
runs at a time, so the hand-off adds nothing to the attempt but the agent's answer.  The agent's time to answer is
policy.predict's, under execution.policy_timeout_s (a slower answer is the attempt's policy_error, as in a run; raise
the limit in the config for interactive use), and in the closed loop it is the latency where latency_s is unset.
"""

from __future__ import annotations

import math
import queue
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspsim.config import AttemptConfig, ExecutionConfig, SensorConfig, validate_scene
from graspsim.errors import GraspsimError, SpecError
from graspsim.grasp import MAX_WIDTH_PX, GraspPrediction
from graspsim.protocol.attempt import record_attempt
from graspsim.protocol.protocol_file import load_protocol
from graspsim.protocol.rig import NEEDS, Rig
from graspsim.records import Record
from graspsim.sensors.camera import CameraSpec, get_camera
from graspsim.sensors.observation import IMAGES, Observation, carries_rgb

try:
    import gymnasium
    from gymnasium import spaces
except ImportError:  # the optional extra: this module is gymnasium's adapter, nothing else imports it
    raise GraspsimError("graspsim.gym_env needs gymnasium: pip install 'graspsim[gym]'") from None

GRASP_ID = "graspsim/Grasp-v0"
CLOSED_LOOP_ID = "graspsim/GraspClosedLoop-v0"
SOURCE = "graspsim.gym_env"  # what a refused argument's SpecError names
# the closed loop's default: the wrist D435i of the closed-loop papers, a set latency (20 ms, GG-CNN's pipeline)
# so that every episode repeats on any machine (unset, the agent's measured answer time is the latency)
CLOSED_LOOP_DEFAULT = AttemptConfig(
    sensor=SensorConfig(camera="d435i", mount="wrist"), execution=ExecutionConfig(mode="closed-loop", latency_s=0.02)
)
DEPTH_MARGIN_M = 1.0  # above the camera's range: the noise models err by centimetres at its far end
POSE_BOUND = 10.0  # T_world_cam's entries: a rotation's lie in [-1, 1], the desk world spans a few metres


def register_envs() -> None:
    """Register both ids with gymnasium (again: nothing; a register of an id already there would warn)."""
    for env_id, entry in ((GRASP_ID, "GraspEnv"), (CLOSED_LOOP_ID, "GraspClosedLoopEnv")):
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point=f"{__name__}:{entry}", nondeterministic=False)


# ---- what an episode is made of ------------------------------------------------------------------------------


def episode_config(config: AttemptConfig | None, protocol: str | Path | None, mode: str) -> tuple[AttemptConfig, int]:
    """The attempt config and default seed of an env: a protocol's (a shipped name or a file, run in `mode` as
    `graspsim run --mode` would), a config as given (its mode must be the id's), else the id's default."""
    if config is not None and protocol is not None:
        raise SpecError(SOURCE, "protocol", protocol, "give a config or a protocol, not both")
    if protocol is not None:
        loaded = load_protocol(protocol)
        if loaded.base.execution.mode != mode:
            loaded = loaded.with_overrides({"execution.mode": mode}, f"{SOURCE} (the id's mode)")
        return loaded.config(), loaded.seed
    if config is None:
        return (CLOSED_LOOP_DEFAULT if mode == "closed-loop" else AttemptConfig()), 0
    if not isinstance(config, AttemptConfig):
        raise SpecError(SOURCE, "config", type(config).__name__, "must be a graspsim.config.AttemptConfig")
    if config.execution.mode != mode:
        other = GRASP_ID if config.execution.mode == "open-loop" else CLOSED_LOOP_ID
        raise SpecError(SOURCE, "config.execution.mode", config.execution.mode, f"must be {mode!r} here; use {other}")
    return config, 0


def checked_needs(needs: Iterable[str] | None) -> frozenset[str]:
    """The images and extras each observation carries (a policy's policy_needs; default rgb and depth)."""
    if needs is None:
        return frozenset(IMAGES)
    if isinstance(needs, str):
        needs = [needs]
    chosen = frozenset(needs)
    unknown = sorted(str(n) for n in chosen - NEEDS - IMAGES)
    if unknown:
        known = ", ".join(sorted(NEEDS | IMAGES))
        raise SpecError(SOURCE, "needs", unknown[0], f"not an image or extra; known: {known}")
    return chosen


def observation_space(config: AttemptConfig, camera: CameraSpec, needs: frozenset[str]) -> spaces.Dict:
    """The Observation's images, intrinsics and camera pose: depth (m, 0: no reading), K, T_world_cam (OpenCV
    axes), rgb where the observation carries it, mask (instance ids, 0: background) where `needs` asks."""
    h, w = camera.height, camera.width
    noisy = any(name == "gaussian_noise" for name, _ in config.sensor.perturbations)  # unbounded, either sign
    low, high = (-np.inf, np.inf) if noisy else (0.0, camera.max_depth_m + DEPTH_MARGIN_M)
    fields: dict[str, spaces.Space[Any]] = {
        "depth": spaces.Box(low, high, (h, w), np.float32),
        "K": spaces.Box(0.0, 10.0 * max(camera.fx, camera.fy, w, h), (3, 3), np.float64),
        "T_world_cam": spaces.Box(-POSE_BOUND, POSE_BOUND, (4, 4), np.float64),
    }
    if carries_rgb(needs):
        fields["rgb"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
    if "mask" in needs:
        fields["mask"] = spaces.Box(0, np.iinfo(np.int32).max, (h, w), np.int32)
    return spaces.Dict(fields)


def action_space(camera: CameraSpec) -> spaces.Box:
    """A planar grasp in image pixels, [u, v, angle (rad), width (px)]: the centre in the image, the angle in
    (-pi/2, pi/2] (the benchmark takes any angle mod pi), the width up to graspsim's largest (0 px is invalid)."""
    low = np.array([0.0, 0.0, -math.pi / 2, 0.0])
    high = np.array([camera.width - 1.0, camera.height - 1.0, math.pi / 2, MAX_WIDTH_PX])
    return spaces.Box(low, high, dtype=np.float64)


def as_prediction(action: Any) -> Any:
    """What the attempt gets from an action: a GraspPrediction (or a policy's list of them, best first) as it is;
    4 numbers [u, v, angle, width] (a 5th: quality) as a GraspPrediction; anything else as it came, so the attempt
    scores it as `graspsim run` scores such a return: invalid_prediction, as it does a NaN or a centre off the image."""
    if isinstance(action, GraspPrediction):
        return action
    if isinstance(action, (list, tuple)) and action and isinstance(action[0], GraspPrediction):
        return action
    try:
        numbers = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        return action
    if numbers.shape not in ((4,), (5,)):
        return action
    return GraspPrediction(*(float(x) for x in numbers))


def observation_dict(obs: Observation, space: spaces.Dict) -> dict[str, np.ndarray]:
    """An Observation as the space's dict, every array a copy (an agent may keep and change what it gets)."""
    arrays = {"depth": obs.depth, "K": obs.K, "T_world_cam": obs.T_world_cam, "rgb": obs.rgb, "mask": obs.mask}
    return {key: np.array(arrays[key], dtype=box.dtype) for key, box in space.spaces.items()}


def blank_observation(space: spaces.Dict) -> dict[str, np.ndarray]:
    """The observation of an attempt that ended before its capture (its settling blew up, the wrist camera's pose
    was out of reach): zeros, within the space; the record comes with it."""
    return {key: np.zeros(box.shape, dtype=box.dtype) for key, box in space.spaces.items()}


def without_timings(record: Record) -> Record:
    """The record less `timings` (wall-clock seconds, the one part of a record that differs between runs)."""
    return {key: value for key, value in record.items() if key != "timings"}


# ---- the attempt thread ----------------------------------------------------------------------------------------


class _Abandoned(BaseException):
    """Unwinds an attempt the env no longer wants (reset() or close() mid-episode): a BaseException, so neither
    run_attempt nor the closed loop takes it for the policy's failure."""


_ABANDON = object()  # put into a waiting prediction's slot: the attempt is abandoned


@dataclass
class _Event:
    """What the attempt thread reports: an observation to answer (with the slot its answer goes into), the
    record of a finished attempt, an abandoned attempt, or the error that kept it from running."""

    kind: str  # "observation" | "record" | "abandoned" | "error"
    observation: Observation | None = None
    slot: queue.SimpleQueue[Any] | None = None
    record: Record | None = None
    error: BaseException | None = None


class _HandOff:
    """The policy run_attempt calls: predict(obs) gives obs to the env and returns the answer the env puts into
    its slot.  `abandoned` makes every later call unwind at once."""

    def __init__(self, events: queue.SimpleQueue[_Event]) -> None:
        self.events = events
        self.abandoned = False

    def predict(self, obs: Observation) -> Any:
        if self.abandoned:
            raise _Abandoned
        slot: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.events.put(_Event("observation", observation=obs, slot=slot))
        answer = slot.get()
        if answer is _ABANDON:
            raise _Abandoned
        return answer


class AttemptThread:
    """A thread that owns a Rig (built on its first attempt: the Rig's GL context belongs to the thread that made
    it) and runs attempts one at a time, talking to the env through the hand-off."""

    def __init__(self, config: AttemptConfig, needs: frozenset[str]) -> None:
        self.config, self.needs = config, needs
        self.jobs: queue.SimpleQueue[tuple[int, int] | None] = queue.SimpleQueue()
        self.events: queue.SimpleQueue[_Event] = queue.SimpleQueue()
        self.hand_off = _HandOff(self.events)
        self.thread = threading.Thread(target=self._serve, name="graspsim-attempt", daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        rig: Rig | None = None
        try:
            while (job := self.jobs.get()) is not None:
                try:
                    rig = rig or Rig(self.config)
                    record = record_attempt(rig, self.hand_off, *job, needs=self.needs).to_dict()
                    self.events.put(_Event("record", record=record))
                except _Abandoned:
                    self.events.put(_Event("abandoned"))
                except BaseException as exc:  # the Rig could not be built (run_attempt itself never raises)
                    self.events.put(_Event("error", error=exc))
        finally:
            if rig is not None:
                rig.camera.close()  # in the thread whose context it is

    def start(self, seed: int, index: int) -> _Event:
        """Begin attempt (seed, index); its first event (an observation, or the record of one that ended first)."""
        self.hand_off.abandoned = False
        self.jobs.put((seed, index))
        return self.next_event()

    def next_event(self) -> _Event:
        while True:
            try:
                event = self.events.get(timeout=1.0)
            except queue.Empty:
                if not self.thread.is_alive():
                    raise RuntimeError("graspsim.gym_env: the attempt thread has died") from None
                continue
            if event.kind == "error":
                raise event.error or RuntimeError("graspsim.gym_env: the attempt failed")
            return event

    def abandon(self, slot: queue.SimpleQueue[Any] | None) -> None:
        """Unwind the attempt waiting on `slot` (and any answer it asks for after), until the thread is idle."""
        self.hand_off.abandoned = True
        while slot is not None:
            slot.put(_ABANDON)
            event = self.next_event()
            slot = event.slot if event.kind == "observation" else None

    def stop(self) -> None:
        self.jobs.put(None)
        self.thread.join(timeout=30.0)


# ---- the environments ----------------------------------------------------------------------------------------


class GraspEnv(gymnasium.Env):
    """graspsim/Grasp-v0: one grasp per episode.  reset(seed=s, options={"index": i}) lays out attempt (s, i) and
    returns its observation; step(action) executes the grasp and ends the episode, reward 1.0 for a success, else
    0.0, info["record"] the attempt's record (less its wall-clock `timings`; `env.unwrapped.record` has them: the
    line `graspsim run` writes to attempts.jsonl).  Without options["index"] the episodes count 0, 1, 2, ... from
    the last seed given (default: the protocol's, else 0).

    config / protocol (a shipped name or a file; default AttemptConfig(): the Femto W overhead, primitives);
    needs: what each observation carries (policy_needs of the policy to mirror; default rgb and depth).  The
    Observation itself, with meta (ground truth, rng_seed), is `env.unwrapped.observation`."""

    metadata: dict[str, Any] = {"render_modes": []}
    mode = "open-loop"

    def __init__(
        self,
        config: AttemptConfig | None = None,
        protocol: str | Path | None = None,
        needs: Iterable[str] | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise SpecError(SOURCE, "render_mode", render_mode, "none: the observation is the image")
        self.config, self.default_seed = episode_config(config, protocol, self.mode)
        validate_scene(self.config)  # an object set that cannot hold the scene fails here, not at the first reset
        self.needs = checked_needs(needs)
        camera = get_camera(self.config.sensor.camera)
        self.observation_space = observation_space(self.config, camera, self.needs)
        self.action_space = action_space(camera)
        self.observation: Observation | None = None  # the last observation handed out
        self.record: Record | None = None  # the last finished attempt's record, timings included
        self._attempts: AttemptThread | None = None
        self._seed, self._next_index = self.default_seed, 0
        self._episode: tuple[int, int] | None = None
        self._slot: queue.SimpleQueue[Any] | None = None  # where the pending observation's answer goes
        self._ended: Record | None = None  # an attempt that ended before its capture, for the next step
        self._captures = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        index = self._index(seed, options)
        super().reset(seed=seed)
        self._abandon()
        if self._attempts is None:
            self._attempts = AttemptThread(self.config, self.needs)
        self._episode, self._captures, self.record = (self._seed, index), 0, None
        event = self._attempts.start(self._seed, index)
        info: dict[str, Any] = {"seed": self._seed, "index": index}
        if event.kind == "record":  # over before its capture: the next step returns the record
            self._ended = event.record
            return blank_observation(self.observation_space), info | {"ended": True}
        return self._observe(event), info | {"capture": 0}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        if self._episode is None:
            raise RuntimeError("graspsim.gym_env: call reset() before step() (the last episode has ended)")
        if self._ended is not None:
            record, self._ended = self._ended, None
            return self._finish(record, blank_observation(self.observation_space))
        if self._attempts is None or self._slot is None:
            raise RuntimeError("graspsim.gym_env: no observation is waiting for an action")
        slot, self._slot = self._slot, None
        slot.put(as_prediction(action))
        event = self._attempts.next_event()
        if event.kind == "observation":  # the closed loop's next re-render
            self._captures += 1
            return self._observe(event), 0.0, False, False, {**self._where(), "capture": self._captures}
        assert event.record is not None and self.observation is not None
        return self._finish(event.record, observation_dict(self.observation, self.observation_space))

    def close(self) -> None:
        self._abandon()
        if self._attempts is not None:
            self._attempts.stop()
            self._attempts = None

    # ---- helpers ----------------------------------------------------------------------------------------------

    def _index(self, seed: int | None, options: dict[str, Any] | None) -> int:
        """The episode's index (options["index"], else the count since the last seed), both checked before
        either is taken."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise SpecError(SOURCE, "reset(seed)", seed, "must be a whole number, zero or more")
        options = dict(options or {})
        unknown = sorted(set(options) - {"index"}, key=str)
        if unknown:
            raise SpecError(SOURCE, f"reset(options[{unknown[0]!r}])", options[unknown[0]], "known options: index")
        index = options.get("index", 0 if seed is not None else self._next_index)
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
            raise SpecError(SOURCE, "reset(options['index'])", index, "must be a whole number, zero or more")
        if seed is not None:
            self._seed = int(seed)
        self._next_index = int(index) + 1
        return int(index)

    def _observe(self, event: _Event) -> dict[str, np.ndarray]:
        assert event.observation is not None
        self.observation, self._slot = event.observation, event.slot
        return observation_dict(event.observation, self.observation_space)

    def _where(self) -> dict[str, Any]:
        assert self._episode is not None
        return {"seed": self._episode[0], "index": self._episode[1]}

    def _finish(
        self, record: Record, obs: dict[str, np.ndarray]
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """The episode's last step: the observation the last action answered, the reward, the record."""
        info = {**self._where(), "record": without_timings(record)}
        self.record, self._episode = record, None
        return obs, 1.0 if record["outcome"]["success"] else 0.0, True, False, info

    def _abandon(self) -> None:
        """Unwind an attempt still waiting for an action, so the next one starts from an idle thread."""
        if self._attempts is not None and self._slot is not None:
            self._attempts.abandon(self._slot)
        self._slot, self._ended, self._episode = None, None, None


class GraspClosedLoopEnv(GraspEnv):
    """graspsim/GraspClosedLoop-v0: the closed loop on the wrist camera.  reset gives the attempt's first capture;
    each step's action is a (re-)prediction, answered by the next re-render (reward 0.0) until the executor
    finishes (terminated, reward 1.0 for a success, info["record"]); an invalid re-prediction is refused, as in a
    run, and the approach goes on.  Default config: the wrist D435i on primitives, latency_s 0.02; a protocol is
    run in closed loop (as `graspsim run --mode closed-loop`)."""

    mode = "closed-loop"


register_envs()

__all__ = [
    "CLOSED_LOOP_DEFAULT",
    "CLOSED_LOOP_ID",
    "GRASP_ID",
    "AttemptThread",
    "GraspClosedLoopEnv",
    "GraspEnv",
    "action_space",
    "as_prediction",
    "checked_needs",
    "episode_config",
    "observation_space",
    "register_envs",
    "without_timings",
]
