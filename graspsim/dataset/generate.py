"""`graspsim dataset generate`: physics-labelled grasp data, scene by scene (the format: docs/dataset.md).

Scene i of seed s is attempt (s, i) of the Rig: the same layout, randomisation and sensor noise a protocol run
of that seed would meet.  It is rendered under every requested light level (one depth image: the depth sensor
does not see the light), its object's antipodal candidates and hard negatives are sampled from the object's
solid where the physics left it, and each grasp is labelled by a floating-gripper trial of the object with the
mass and friction the scene drew.  Candidates come from their own stream, SeedSequence([s, i, DATASET_STREAM]),
so a scene's labels depend on (s, i) only, whatever the number of workers or the order scenes finish in.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

import graspsim
from graspsim.config import AttemptConfig
from graspsim.dataset.candidates import (
    Candidate,
    candidate_rectangle,
    candidate_to_pose,
    hard_negatives,
    sample_candidates,
)
from graspsim.dataset.floating import FloatingGripperRig, PosedObject
from graspsim.dataset.store import FORMAT, MANIFEST, completed_scenes, held, write_json, write_scene
from graspsim.errors import SpecError
from graspsim.protocol.backends import prepare_worker_process, spawn_pool, windowed_results
from graspsim.protocol.request import config_identity
from graspsim.protocol.rig import Rig
from graspsim.scene.objects import load_object_set
from graspsim.sensors.observation import Light, Observation

DATASET_STREAM = 2  # SeedSequence([s, i, 2]): the candidates' stream (1 is the sensor noise's, seeds.py)
_SPLIT_STREAM = 3  # SeedSequence([s, 3]): the object-wise and image-wise splits


@dataclass(frozen=True)
class GenerateRequest:
    """What to generate: the attempt config (objects, layout, robot, camera, sensors), how many scenes, which
    light levels, how many candidates and hard negatives per object, and the share held out for testing."""

    config: AttemptConfig
    scenes: int
    seed: int = 0
    lights: tuple[str, ...] = ("normal",)
    candidates: int = 10
    negatives: int = 5
    test_fraction: float = 0.2
    command: str = ""

    def __post_init__(self) -> None:
        if self.scenes < 1 or self.candidates < 1 or self.negatives < 0:
            raise SpecError("command line", "--scenes/--candidates/--negatives", str(self), "must be positive")
        if not 0.0 <= self.test_fraction < 1.0:
            raise SpecError("command line", "--test-fraction", str(self.test_fraction), "must be in [0, 1)")

    def settings(self) -> dict[str, Any]:
        return {
            "objects": self.config.scene.objects,
            "layout": self.config.scene.layout,
            "scenes": self.scenes,
            "seed": self.seed,
            "candidates": self.candidates,
            "negatives": self.negatives,
            "test_fraction": self.test_fraction,
        }


def object_split(objects: Sequence[tuple[str, str]], seed: int, fraction: float) -> dict[str, list[str]]:
    """Held-out objects, about `fraction` of every family (at least one from a family of three or more, none
    from a smaller one, so every family is also trained on), drawn from the seed."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, _SPLIT_STREAM]))
    families: dict[str, list[str]] = {}
    for object_id, family in sorted(objects):
        families.setdefault(family, []).append(object_id)
    test: list[str] = []
    for family in sorted(families):
        ids = families[family]
        count = max(1, round(fraction * len(ids))) if len(ids) >= 3 and fraction > 0 else 0
        test += [ids[int(k)] for k in rng.permutation(len(ids))[:count]]
    return {"train": sorted(i for i, _ in objects if i not in test), "test": sorted(test)}


def image_split(scenes: int, seed: int, fraction: float) -> dict[str, list[int]]:
    """Scenes held out at random (Cornell's image-wise split), each by its own draw, so a dataset extended with
    more scenes keeps every earlier scene on its side."""
    test = [
        i
        for i in range(scenes)
        if np.random.default_rng(np.random.SeedSequence([seed, _SPLIT_STREAM, 1, i])).random() < fraction
    ]
    held = set(test)
    return {"train": [i for i in range(scenes) if i not in held], "test": test}


def build_manifest(request: GenerateRequest) -> dict[str, Any]:
    import mujoco

    objects = [(o.id, o.family) for o in load_object_set(request.config.scene.objects)]
    return {
        "format": FORMAT,
        "graspsim": graspsim.__version__,
        "mujoco": mujoco.__version__,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": request.command,
        "settings": request.settings(),
        "config": config_identity(request.config),  # older datasets compare equal (request.LATE_FIELDS)
        "lights": list(request.lights),
        "objects": [{"id": i, "family": f} for i, f in objects],
        "split": {
            "object": object_split(objects, request.seed, request.test_fraction),
            "image": image_split(request.scenes, request.seed, request.test_fraction),
        },
    }


def _same_dataset(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """The fields that make the scenes: any difference means the folder holds another dataset."""
    return [k for k in ("format", "config", "lights", "objects") if old.get(k) != new.get(k)] + [
        f"settings.{k}" for k in new["settings"] if k != "scenes" and old["settings"].get(k) != new["settings"][k]
    ]


def open_output(out: Path, request: GenerateRequest) -> dict[str, Any]:
    """The folder's manifest: written for a new dataset; for an existing one checked to describe the same
    generation (then the run resumes; more --scenes extends it), else refused naming what differs."""
    import json

    manifest = json.loads(json.dumps(build_manifest(request)))  # tuples as the file holds them: lists
    path = out / MANIFEST
    if path.exists():
        old = json.loads(path.read_text())
        differs = _same_dataset(old, manifest)
        if differs:
            raise SpecError(
                str(path),
                differs[0],
                "",
                f"differs from this command's ({', '.join(differs)}): use another --out, or the command that made it",
            )
        if old["settings"]["scenes"] >= request.scenes:
            return old
        manifest["created"] = old.get("created", manifest["created"])
    out.mkdir(parents=True, exist_ok=True)
    write_json(path, manifest)
    return manifest


# ---- one scene ---------------------------------------------------------------------------------------------


def _world_solid(rig: Rig, k: int) -> trimesh.Trimesh:
    """Object k's solid where the physics left it (the candidates are sampled on this)."""
    position, quat = rig.scene.object_pose(k)
    T = trimesh.transformations.quaternion_matrix(quat)
    T[:3, 3] = position
    return rig.scene.objects[k].geometry.solid.copy().apply_transform(T)


def _rectangle(c: Candidate, obs: Observation) -> dict[str, float]:
    r = candidate_rectangle(c, obs.K, obs.T_world_cam)
    return {"u": r.u, "v": r.v, "angle": r.angle, "width": r.width, "height": r.height}


class SceneLabeller:
    """A Rig for the scenes and a floating gripper for the trials, built once per worker."""

    def __init__(self, request: GenerateRequest) -> None:
        self.request = request
        self.rig = Rig(request.config)
        self.floating = FloatingGripperRig(request.config)

    def images(self) -> tuple[dict[str, np.ndarray], Observation, dict[str, float]]:
        """The scene's RGB under every level, the first level's observation (depth, mask, camera) and the colour
        sensor's auto-gain per level (what a policy finds in obs.meta["gain"])."""
        rgb: dict[str, np.ndarray] = {}
        gains: dict[str, float] = {}
        first: Observation | None = None
        for level in self.request.lights:
            needs = frozenset({"rgb", "depth", "mask"} if first is None else {"rgb", "depth"})
            obs = self.rig.capture_attempt(needs, Light(level, 1.0))
            rgb[level] = obs.rgb
            gains[level] = round(float(obs.meta.get("gain", 1.0)), 6)
            first = first or obs
        assert first is not None
        return rgb, first, gains

    def grasps(self, k: int, rng: np.random.Generator) -> list[Candidate]:
        """Object k's antipodal candidates, then hard negatives spoiled from them."""
        scene, cfg = self.rig.scene, self.request.config.execution
        friction = max(scene.pad_friction(), scene.drawn_properties(k)[1])
        mesh = _world_solid(self.rig, k)
        found = sample_candidates(
            mesh, rng, self.request.candidates, friction=friction, max_opening_m=cfg.max_opening_m, execution=cfg
        )
        return found + hard_negatives(found, rng, self.request.negatives, execution=cfg)

    def label(self, seed: int, index: int) -> tuple[dict[str, np.ndarray], Observation, dict[str, Any]]:
        """Scene (seed, index): its images, and its grasps labelled (in clutter, those of every object left on
        the desk, each tried in the whole pile)."""
        t0 = time.perf_counter()
        placement = self.rig.reset(seed, index)
        rgb, obs, gains = self.images()
        t1 = time.perf_counter()
        scene = self.rig.scene
        rng = np.random.default_rng(np.random.SeedSequence([seed, index, DATASET_STREAM]))
        on_desk = [p for p in placement.objects if scene.on_table(scene.object_index(p.object_id))]
        candidates = [(p, c) for p in on_desk for c in self.grasps(scene.object_index(p.object_id), rng)]
        t2 = time.perf_counter()
        pile = [self._posed(p.object_id) for p in placement.objects]
        grasps = [self._trial(c, placed, pile, obs) for placed, c in candidates]
        labels = self._labels(seed, index, placement, obs, grasps)
        labels["rng_seed"], labels["gain"] = int(obs.meta["rng_seed"]), gains
        labels["timing"] = {
            "render_s": round(t1 - t0, 4),
            "candidates_s": round(t2 - t1, 4),
            "trials_s": round(time.perf_counter() - t2, 4),
        }
        return rgb, obs, labels

    def _posed(self, object_id: str) -> PosedObject:
        scene = self.rig.scene
        k = scene.object_index(object_id)
        position, quat = scene.object_pose(k)
        mass, friction = scene.drawn_properties(k)
        return PosedObject(object_id, tuple(position), tuple(quat), mass, friction)  # type: ignore[arg-type]

    def _trial(self, c: Candidate, placed: Any, pile: list[PosedObject], obs: Observation) -> dict:
        pose = candidate_to_pose(c, self.request.config.execution)
        if self.request.config.scene.layout == "single":  # dropped as the arm's scene drops it (agreement measured)
            own = next(o for o in pile if o.object_id == placed.object_id)
            placement = (placed.x, placed.y, placed.yaw)
            result = self.floating.trial(placed.object_id, placement, pose, (own.mass_kg, own.friction))
        else:
            result = self.floating.trial_in_pile(placed.object_id, pile, pose)
        return {
            "object_id": placed.object_id,
            "kind": c.kind,
            "rectangle": _rectangle(c, obs),
            "pose": {
                "position": [round(float(v), 6) for v in pose.position],
                "yaw": round(pose.yaw, 6),
                "opening_m": round(pose.opening_m, 6),
                "surface_z": round(float(pose.surface_z), 6),
            },
            "quality": round(c.quality, 4),
            "success": result.success,
            "category": result.category,
            "reason": result.reason,
            "trial": {
                "steps": result.steps,
                "sim_time_s": result.sim_time_s,
                "close_opening_m": None if math.isnan(result.close_opening_m) else round(result.close_opening_m, 5),
            },
        }

    def _labels(self, seed: int, index: int, placement: Any, obs: Observation, grasps: list[dict]) -> dict:
        scene = self.rig.scene
        objects = []
        for placed in placement.objects:
            k = scene.object_index(placed.object_id)
            position, quat = scene.object_pose(k)
            mass, friction = scene.drawn_properties(k)
            objects.append(
                {
                    "object_id": placed.object_id,
                    "family": scene.objects[k].family,
                    "instance": k + 1,
                    "position": [round(float(v), 6) for v in position],
                    "quat": [round(float(v), 6) for v in quat],
                    "mass_kg": round(mass, 5),
                    "friction": round(friction, 4),
                }
            )
        return {
            "scene": index,
            "seed": seed,
            "layout": self.request.config.scene.layout,
            "target": placement.target.object_id,
            "objects": objects,
            "camera": {
                "name": self.request.config.sensor.camera,
                "width": obs.width,
                "height": obs.height,
                "K": np.asarray(obs.K).tolist(),
                "T_world_cam": np.asarray(obs.T_world_cam).tolist(),
            },
            "workspace_px": [float(v) for v in obs.meta["workspace_px"]],
            "grasps": grasps,
        }

    def write(self, out: Path, seed: int, index: int) -> dict[str, Any]:
        rgb, obs, labels = self.label(seed, index)
        assert obs.mask is not None
        write_scene(out, index, rgb, obs.depth, obs.mask, labels)
        return _scene_summary(labels)


def _scene_summary(labels: dict[str, Any]) -> dict[str, Any]:
    grasps = labels["grasps"]
    return {
        "scene": labels["scene"],
        "grasps": len(grasps),
        "positives": sum(g["success"] for g in grasps),
        "antipodal": sum(g["kind"] == "antipodal" for g in grasps),
        "antipodal_positives": sum(g["success"] and g["kind"] == "antipodal" for g in grasps),
        "seconds": sum(labels["timing"].values()),
        **{k: labels["timing"][k] for k in labels["timing"]},
    }


# ---- many scenes -------------------------------------------------------------------------------------------

_LABELLER: SceneLabeller | None = None


def _init_worker(request: GenerateRequest, threads: int) -> None:
    global _LABELLER
    prepare_worker_process(threads)
    _LABELLER = SceneLabeller(request)


def _write_in_worker(out: str, seed: int, index: int) -> dict[str, Any]:
    assert _LABELLER is not None, "worker not initialised"
    return _LABELLER.write(Path(out), seed, index)


def _labelled_scene(labeller: SceneLabeller, index: int, *, seed: int) -> tuple[int, Any, Any, Any, dict[str, Any]]:
    """On a Ray actor: scene (seed, index)'s images and labels, for the driver to write (a node's disk may not
    be the driver's)."""
    rgb, obs, labels = labeller.label(seed, index)
    return index, rgb, obs.depth, obs.mask, labels


def _scene_results(
    request: GenerateRequest, out: Path, pending: list[int], workers: int, ray: Any = None
) -> Iterator[dict]:
    if ray is not None:  # scenes labelled on Ray actors, written here
        from graspsim.protocol.ray_cluster import task_results

        label = functools.partial(_labelled_scene, seed=request.seed)
        scenes = task_results(ray, SceneLabeller, (request,), label, pending, len(pending))
        for index, rgb, depth, mask, labels in scenes:
            write_scene(out, index, rgb, depth, mask, labels)
            yield _scene_summary(labels)
        return
    if workers <= 1:
        labeller = SceneLabeller(request)
        for index in pending:
            yield labeller.write(out, request.seed, index)
        return
    with spawn_pool(workers, _init_worker, request) as pool:
        yield from windowed_results(
            lambda i: pool.submit(_write_in_worker, str(out), request.seed, i), pending, 2 * workers
        )


@dataclass
class GenerationReport:
    """What one generate command did: scenes written now and before, grasps and positives, time."""

    written: int = 0
    skipped: int = 0
    grasps: int = 0
    positives: int = 0
    antipodal: int = 0
    antipodal_positives: int = 0
    seconds: float = 0.0
    scene_seconds: list[float] = field(default_factory=list)

    def add(self, summary: dict[str, Any]) -> None:
        self.written += 1
        for key in ("grasps", "positives", "antipodal", "antipodal_positives"):
            setattr(self, key, getattr(self, key) + summary[key])
        self.scene_seconds.append(summary["seconds"])


def generate(
    request: GenerateRequest,
    out: Path,
    workers: int = 1,
    on_scene: Callable[[dict[str, Any]], None] | None = None,
    ray: Any = None,
) -> GenerationReport:
    """Write the scenes of `request` not yet in `out` (resuming an interrupted run), in parallel.  The folder is
    held for the whole run (store.held), so a second generator into it is refused before its manifest is read.
    ray: RaySettings to label the scenes on Ray actors (this process writes them), else `workers` processes here."""
    t0 = time.perf_counter()
    with held(out):
        open_output(out, request)
        done = completed_scenes(out)
        pending = [i for i in range(request.scenes) if i not in done]
        report = GenerationReport(skipped=request.scenes - len(pending))
        for summary in _scene_results(request, out, pending, workers, ray):
            report.add(summary)
            if on_scene is not None:
                on_scene(summary)
    report.seconds = time.perf_counter() - t0
    return report


__all__ = [
    "DATASET_STREAM",
    "GenerateRequest",
    "GenerationReport",
    "SceneLabeller",
    "build_manifest",
    "generate",
    "image_split",
    "object_split",
    "open_output",
]
