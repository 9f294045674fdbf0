"""Videos of attempts: the protocol side of `graspsim run --video K` and `graspsim show --video FILE`.

An attempt is run again on a Rig exactly as a run runs it (run_attempt, the same seed and index), with the
executor's step hook rendering the side camera every N physics steps: a fixed rate of simulated time (25 frames
a second of it at speed 1; speed 0.25 films four times as many, a slow motion).  Rendering only reads MjData,
so the physics, and the record, are those of the run (tests/test_video.py holds this).  graspsim.report.video
composes and encodes the frames.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from graspsim.control.phases import ExecutionContext
from graspsim.errors import InvalidPredictionError
from graspsim.grasp import coerce_prediction
from graspsim.map_adapter import table_crop
from graspsim.policy import load_policy, policy_needs
from graspsim.protocol.attempt import jsonable, run_attempt
from graspsim.protocol.request import RunRequest
from graspsim.protocol.rig import Rig
from graspsim.records import ATTEMPTS_FILE, read_journal
from graspsim.report.video import VIDEO_FPS, AttemptVideo, VideoStats, choose_attempts, publish, video_name
from graspsim.scene.lights import get_light_level
from graspsim.studies.inspect import SIDE_CAMERA

VIDEO_W, VIDEO_H = 480, 360  # the side camera's frames: modest, so a video costs seconds on a software rasteriser
VIDEOS_DIR = "videos"
VIEWER_LAMP = ((0.35, 0.35, 0.35), (0.55, 0.55, 0.55), (0.1, 0.1, 0.1))  # the side view's headlight in a dark room


@dataclass(frozen=True)
class VideoSettings:
    """How an attempt is filmed: `speed` is simulated seconds per second of video (1: as fast as it happened).

    `shadows` off by default: on llvmpipe the key light's shadow pass costs two to three times the rest of a
    side-camera frame (household30, 480 x 360), and the oblique side view shows the jaws' height without it."""

    speed: float = 1.0
    shadows: bool = False
    fps: int = VIDEO_FPS
    width: int = VIDEO_W
    height: int = VIDEO_H

    def steps_per_frame(self, timestep: float) -> int:
        """Physics steps between two frames: speed / fps seconds of simulated time, at least one step."""
        return max(1, int(round(self.speed / (self.fps * timestep))))


@dataclass
class FilmedAttempt:
    """An attempt filmed: its record, the video's figures, and what `graspsim show` also draws as a strip (the
    side view at each phase hook, the policy camera's image when it looked)."""

    record: dict[str, Any]
    stats: VideoStats
    strip_frames: list[tuple[str, np.ndarray]] = field(default_factory=list)
    policy_view: np.ndarray | None = None


class _Camera:
    """The side camera, its renderer and its cost; render() reads MjData and changes nothing."""

    def __init__(self, rig: Rig, settings: VideoSettings) -> None:
        model, self.data = rig.scene.model, rig.scene.data
        self.renderer = mujoco.Renderer(model, height=settings.height, width=settings.width)
        self.camera = model.camera(SIDE_CAMERA).id
        self.shadows = settings.shadows
        self.lamp = get_light_level(rig.light.level).room * rig.light.scale < 1.0  # the room is dark or dimmed
        self.seconds, self.count = 0.0, 0

    def render(self) -> np.ndarray:
        start = time.perf_counter()
        self.renderer.update_scene(self.data, camera=self.camera)
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        if self.lamp:
            _viewer_lamp(self.renderer.scene)
        image = self.renderer.render().copy()
        self.seconds += time.perf_counter() - start
        self.count += 1
        return image


def _viewer_lamp(scene: mujoco.MjvScene) -> None:
    """Light the side view for the viewer where the attempt's room is dark (light levels A-D): the video
    renderer's own headlight, set in its mjvScene only (the model, the policy camera and the physics keep the
    attempt's light; the policy's panel shows the image it got)."""
    for k in range(scene.nlight):
        if scene.lights[k].headlight:
            scene.lights[k].ambient, scene.lights[k].diffuse, scene.lights[k].specular = VIEWER_LAMP


class _Tap:
    """The attempt's frame source: the run_attempt hook (start, phase hooks), the executor's step hook (a frame
    every `every` steps), and the policy seen through a wrapper (its view for the panel)."""

    def __init__(self, rig: Rig, policy: Any, video: AttemptVideo, camera: _Camera, every: int) -> None:
        self.rig, self.policy, self.video, self.camera, self.every = rig, policy, video, camera, every
        self.timestep = float(rig.scene.model.opt.timestep)
        self.steps = 0  # physics steps since the settled scene: the video's clock
        self.started = self.predicted = False
        self.first: np.ndarray | None = None  # the settled scene, written once the panel is what it will be
        self.strip: list[tuple[str, np.ndarray]] = []
        self.policy_view: np.ndarray | None = None

    def hook(self, name: str) -> None:
        """run_attempt's hook: "before" starts the clock; every phase hook adds a strip frame."""
        image = self.camera.render()
        self.strip.append((name, image))
        if name == "before":
            self.started, self.first = True, image
            self.video.title += f"  target {self.rig.scene.target.id}"

    def flush_first(self) -> None:
        if self.first is not None:
            self.video.add(self.first, "settled", 0.0)
            self.first = None

    def on_step(self, ctx: ExecutionContext) -> None:
        if not self.started:
            return
        self.flush_first()
        self.steps += 1
        if self.steps % self.every:
            return
        phase = ctx.trace.phase_reached if self.predicted else "observation pose"
        if ctx.trace.stop_force_n is not None:
            phase = f"protective stop in {ctx.trace.stop_phase}"
        self.video.add(self.camera.render(), phase, self.steps * self.timestep)

    def predict(self, obs: Any) -> Any:
        """The policy's prediction; the panel gets the image it was given (the policy camera's image as lit, for
        a depth-only policy) with the grasp drawn, even where the policy raises (run_attempt records that)."""
        self.policy_view = self.rig.camera.render_rgb(self.rig.scene.data)  # the strip's view, as show draws it
        self.predicted = True
        shown = None
        try:
            raw = self.policy.predict(obs)
            shown = _drawable(raw)
            return raw
        finally:
            seen, label = (obs.rgb, "policy's input") if obs.rgb is not None else (self.policy_view, "policy camera")
            self.video.set_policy_view(seen, shown, _panel_square(obs, self.video.side_h, shown), label)


def _panel_square(obs: Any, size: int, shown: dict[str, Any] | None) -> tuple[int, int, int] | None:
    """(u0, v0, side) of the policy panel: the work area's square, as graspsim's networks see it, grown to hold the
    window a network saw where the prediction carries one, so its outline is never cut; None (the middle of the
    frame) where that square does not fit the image."""
    crop = table_crop(obs, size)
    if not crop.fits(obs.width, obs.height):
        return None
    u0, v0, u1, v1 = crop.u0, crop.v0, crop.u0 + crop.side, crop.v0 + crop.side
    window = (shown or {}).get("window")
    if window is not None and len(window) == 4:
        u0, v0 = min(u0, int(window[0])), min(v0, int(window[1]))
        u1, v1 = max(u1, int(math.ceil(window[2]))), max(v1, int(math.ceil(window[3])))
    side = max(u1 - u0, v1 - v0)
    if side > min(obs.width, obs.height):
        return None
    u0 = min(max(0, u0 - (side - (u1 - u0)) // 2), obs.width - side)
    v0 = min(max(0, v0 - (side - (v1 - v0)) // 2), obs.height - side)
    return u0, v0, side


def _drawable(raw: Any) -> dict[str, Any] | None:
    """The prediction as the record gives it, or None where it is none (run_attempt then says why)."""
    try:
        return jsonable(coerce_prediction(raw).to_dict())
    except (InvalidPredictionError, TypeError, ValueError):
        return None


def _title(rig: Rig, seed: int, index: int, policy_name: str) -> str:
    scene = rig.config.scene
    return f"seed {seed}  index {index}  policy {policy_name}  {scene.robot}  {scene.objects}  light {rig.light.level}"


def film_attempt(
    rig: Rig,
    policy: Any,
    seed: int,
    index: int,
    out: str | Path,
    settings: VideoSettings | None = None,
    policy_name: str = "",
) -> FilmedAttempt:
    """Run attempt (seed, index) with `policy` on `rig` and write its video to `out` (an .mp4).

    The record is the one a run writes for this attempt: the frames are rendered between physics steps and
    never step or set anything."""
    settings = settings or VideoSettings()
    start = time.perf_counter()
    title = _title(rig, seed, index, policy_name or type(policy).__name__)
    camera = _Camera(rig, settings)
    side_label = "side camera, lit for the viewer (the room is dark)" if camera.lamp else "side camera"
    video = AttemptVideo(out, (settings.height, settings.width), title, settings.fps, side_label)
    tap = _Tap(rig, policy, video, camera, settings.steps_per_frame(float(rig.scene.model.opt.timestep)))
    try:
        record = run_attempt(rig, tap, seed, index, hook=tap.hook, needs=policy_needs(policy), step_hook=tap.on_step)
        tap.flush_first()
        stats = video.finish(record, rig.config.scoring)
    finally:
        video.close()
        camera.renderer.close()
    stats.timings = {
        "total_s": round(time.perf_counter() - start, 4),
        "side_render_s": round(camera.seconds, 4),
        "side_renders": camera.count,
        "compose_encode_s": stats.seconds,
        "mj_step_s": round(sum((record.get("timings") or {}).get("mj_step", {}).values()), 4),
    }
    return FilmedAttempt(record, stats, tap.strip, tap.policy_view)


@dataclass(frozen=True)
class RunVideo:
    """One of a run's videos: where it is, and either the attempt filmed now or None where it was already there
    (a resumed run keeps the videos it has)."""

    index: int
    path: Path
    filmed: FilmedAttempt | None


def existing_video(videos: Path, seed: int, index: int) -> Path | None:
    """A finished video of attempt (seed, index) in `videos`, whatever its category; None if there is none."""
    found = sorted(videos.glob(f"attempt-{seed}-{index}-*.mp4"))
    return found[0] if found else None


def film_run(
    request: RunRequest,
    run_dir: str | Path,
    count: int,
    settings: VideoSettings | None = None,
    on_video: Callable[[RunVideo], None] | None = None,
) -> list[RunVideo]:
    """`graspsim run --video K`: film `count` of the run's journalled attempts (report.video.choose_attempts
    says which) into RUN_DIR/videos/attempt-SEED-INDEX-CATEGORY.mp4, the category the one filmed.

    Each is written under a hidden name and moved into place when finished, so a killed run leaves no torn
    video; one already there is kept.  The Rig and the policy are built only if some video is missing."""
    journal = read_journal(Path(run_dir) / ATTEMPTS_FILE)
    videos = Path(run_dir) / VIDEOS_DIR
    rig, policy = None, None
    made = []
    for index in choose_attempts(list(journal.values()), count):
        path = existing_video(videos, request.seed, index)
        filmed = None
        if path is None:
            if rig is None:
                rig, policy = Rig(request.config), load_policy(request.policy)
            partial = videos / f".filming-{request.seed}-{index}.mp4"
            filmed = film_attempt(rig, policy, request.seed, index, partial, settings, request.policy.spec)
            category = str(filmed.record["outcome"]["category"])
            path = publish(partial, videos / video_name(request.seed, index, category))
        made.append(RunVideo(index, path, filmed))
        if on_video is not None:
            on_video(made[-1])
    return made


__all__ = [
    "VIDEOS_DIR",
    "VIDEO_H",
    "VIDEO_W",
    "FilmedAttempt",
    "RunVideo",
    "VideoSettings",
    "existing_video",
    "film_attempt",
    "film_run",
]
