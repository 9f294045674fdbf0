"""Offline scoring of a policy on a dataset's held-out scenes by the Cornell rectangle metric.

Each test scene is shown to the policy as the Observation it would have met in the attempt that made the scene
(the same depth, colour under the chosen light level, camera, mask and extras), its top-1 prediction becomes a
GraspRectangle (a prediction without a jaw size takes half its width, as GG-CNN's evaluation does: Morrison,
Corke, Leitner, "Closing the Loop for Robotic Grasping: A Real-time, Generative Grasp Synthesis Approach",
RSS 2018) and it is correct when it matches one of the scene's positive rectangles by graspsim.rectangles.matches
(within 30 degrees modulo 180, IoU above 0.25).  Image-wise and object-wise accuracy are Cornell's two
evaluations (Jiang, Moseson, Saxena, "Efficient Grasping from RGBD Images: Learning using a new Rectangle
Representation", ICRA 2011): held-out scenes, and scenes of held-out objects.

A policy that raises, returns nothing or an invalid grasp is wrong on that scene: the benchmark scores what a
policy delivers, and the failures are counted beside the accuracy so a broken policy is not mistaken for a
poor one.  A scene without a positive label cannot be scored and is counted apart (a fault of the data).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspsim.config import AttemptConfig
from graspsim.dataset.store import Dataset, positive_rectangles
from graspsim.errors import SpecError
from graspsim.grasp import coerce_prediction, validate_prediction
from graspsim.policy import policy_needs
from graspsim.rectangles import ANGLE_TOLERANCE_DEG, IOU_THRESHOLD, GraspRectangle, matches
from graspsim.report.summary import wilson_interval
from graspsim.scene.target_rule import target_class
from graspsim.sensors.observation import Light, Observation, carries_rgb

SPLIT_LABELS = {"image": "image-wise", "object": "object-wise"}
_RNG_STREAM = 4  # SeedSequence([s, i, 4]): a policy's seed for scene i of a dataset whose labels carry none


@dataclass(frozen=True)
class Verdict:
    """One scene under one light level: correct, wrong (error: why the policy failed), or unscored (None)."""

    scene: int
    light: str
    correct: bool | None
    error: str | None = None


@dataclass(frozen=True)
class CellResult:
    """Accuracy of one split under one light level, with its Wilson 95 % interval and its failures."""

    split: str
    light: str
    correct: int
    scenes: int  # scored scenes (with a positive label)
    failed: int  # scored scenes where the policy raised or returned no valid grasp
    unscored: int  # test scenes without a positive label
    errors: tuple[tuple[str, int], ...]  # the failures' messages, most frequent first

    @property
    def accuracy(self) -> float | None:
        return self.correct / self.scenes if self.scenes else None

    @property
    def ci95(self) -> tuple[float, float]:
        return wilson_interval(self.correct, self.scenes)

    def to_dict(self) -> dict[str, Any]:
        accuracy = self.accuracy
        return {
            "split": self.split,
            "light": self.light,
            "correct": self.correct,
            "scenes": self.scenes,
            "accuracy": None if accuracy is None else round(accuracy, 6),
            "ci95": [round(v, 6) for v in self.ci95],
            "failed": self.failed,
            "unscored": self.unscored,
            "errors": [{"message": m, "count": n} for m, n in self.errors],
        }


def _scene_seed(labels: dict[str, Any], seed: int, scene: int) -> int:
    """The policy's rng_seed: the labels' own if the generator kept it, else one drawn from (seed, scene)."""
    if "rng_seed" in labels:
        return int(labels["rng_seed"])
    return int(np.random.default_rng(np.random.SeedSequence([seed, scene, _RNG_STREAM])).integers(0, 2**63 - 1))


class ObservationBuilder:
    """The Observation of a dataset scene for a policy's needs, read from the scene's files.

    Only the ground truth is not on disk: where a policy needs it (the oracle), the scene is laid out again,
    exactly, by Rig(config).reset(seed, scene) as the generator laid it out (built on first use)."""

    def __init__(self, dataset: Dataset, needs: frozenset[str]) -> None:
        self.dataset = dataset
        self.needs = needs
        self.config = AttemptConfig.from_dict(dataset.manifest["config"])
        self.seed = int(dataset.manifest["settings"]["seed"])
        self._rig: Any = None
        self._truth: tuple[int, dict[str, Any]] | None = None  # the last scene's: the same under every level

    def __call__(self, scene: int, labels: dict[str, Any], level: str) -> Observation:
        camera = labels["camera"]
        rgb = self.dataset.rgb(scene, level) if carries_rgb(self.needs) else None
        meta: dict[str, Any] = {
            "workspace_px": [float(v) for v in labels["workspace_px"]],
            "rng_seed": _scene_seed(labels, self.seed, scene),
        }
        if rgb is not None and level in labels.get("gain", {}):  # the colour sensor's auto-gain, where kept
            meta["gain"] = float(labels["gain"][level])
        family = self.requested_class(labels)
        if family is not None:
            meta["target_class"] = family
        mask = None
        if "mask" in self.needs:
            mask = self.dataset.mask(scene)
            families = {int(o["instance"]): o["family"] for o in labels["objects"]}
            meta["instance_classes"] = {int(i): families[int(i)] for i in np.unique(mask) if int(i) in families}
        if "ground_truth" in self.needs:
            if self._truth is None or self._truth[0] != scene:
                self._truth = (scene, self.ground_truth(scene, labels))
            meta["ground_truth"] = dict(self._truth[1])
        return Observation(
            rgb,
            self.dataset.depth(scene),
            np.asarray(camera["K"], dtype=float),
            np.asarray(camera["T_world_cam"], dtype=float),
            Light(level, 1.0),
            mask,
            meta,
        )

    def requested_class(self, labels: dict[str, Any]) -> str | None:
        """The class the scene's attempt asks for, as Rig.requested_class decides it."""
        family = target_class(self.config.scene.target_rule)
        if family is None and "target_class" in self.needs:
            family = next(o["family"] for o in labels["objects"] if o["object_id"] == labels["target"])
        return family

    def ground_truth(self, scene: int, labels: dict[str, Any]) -> dict[str, Any]:
        """The target's true geometry as Rig._add_extras gives it, from the scene laid out again."""
        from graspsim.protocol.rig import Rig

        if self._rig is None:
            self._rig = Rig(self.config)
        placement = self._rig.reset(self.seed, scene)
        if placement.target.object_id != labels["target"]:
            raise SpecError(
                str(self.dataset.root),
                f"scenes/{scene:06d}/labels.json target",
                labels["target"],
                f"laying the scene out again gives {placement.target.object_id}: this graspsim does not reproduce "
                "the dataset's scenes, so the ground truth cannot be given",
            )
        s = self._rig.scene
        return {
            "object_id": s.target.id,
            "com": s.target_com().tolist(),
            "footprint_world": s.target_footprint_world().tolist(),
            "top_z": s.target_top_z(),
        }


def top_rectangle(policy: Any, obs: Observation) -> GraspRectangle:
    """The policy's top-1 prediction as a rectangle; raises whatever the policy or its output gets wrong."""
    prediction = coerce_prediction(policy.predict(obs))
    validate_prediction(prediction, obs)
    return GraspRectangle.from_prediction(prediction)


def judge_scene(policy: Any, obs: Observation, positives: Sequence[GraspRectangle], scene: int) -> Verdict:
    """The policy's top-1 grasp on one observation against the scene's positive rectangles (at least one)."""
    level = obs.light.level
    try:
        rectangle = top_rectangle(policy, obs)
    except Exception as exc:  # the policy's failure is a wrong answer on this scene, counted as such
        return Verdict(scene, level, False, f"{type(exc).__name__}: {exc}")
    return Verdict(scene, level, matches(rectangle, positives, ANGLE_TOLERANCE_DEG, IOU_THRESHOLD))


def cell_result(split: str, light: str, verdicts: Iterable[Verdict]) -> CellResult:
    """One split under one light level counted from its scenes' verdicts: correct among the scored, failures
    among them, and the unscored (no positive label) apart, so a fault of the data never counts as a miss."""
    verdicts = list(verdicts)
    scored = [v for v in verdicts if v.correct is not None]
    errors = Counter(" ".join(v.error.split())[:200] for v in scored if v.error is not None)
    return CellResult(
        split,
        light,
        sum(bool(v.correct) for v in scored),
        len(scored),
        sum(v.error is not None for v in scored),
        len(verdicts) - len(scored),
        tuple(errors.most_common()),
    )


def _check_choices(dataset: Dataset, splits: Sequence[str], lights: Sequence[str]) -> None:
    for split in splits:
        if split not in SPLIT_LABELS:
            raise SpecError("command line", "--split", split, f"must be one of {', '.join(SPLIT_LABELS)} or both")
    for level in lights:
        if level not in dataset.lights:
            raise SpecError(
                str(dataset.root / "manifest.json"), "lights", level, f"is not rendered: {', '.join(dataset.lights)}"
            )


def evaluate_policy(
    dataset: Dataset,
    policy: Any,
    splits: Sequence[str] = ("image", "object"),
    lights: Sequence[str] | None = None,
    progress: Callable[[Verdict], None] | None = None,
) -> list[CellResult]:
    """Top-1 rectangle accuracy of `policy` on each split's test scenes under each light level (default: every
    level the dataset rendered).  A scene in both splits' test parts is predicted once per level."""
    lights = list(lights or dataset.lights)
    _check_choices(dataset, splits, lights)
    chosen = {split: dataset.split(split, "test") for split in splits}
    scenes = sorted(set().union(*chosen.values()))
    build = ObservationBuilder(dataset, policy_needs(policy))
    verdicts: dict[tuple[int, str], Verdict] = {}
    for scene in scenes:
        labels = dataset.labels(scene)
        positives = positive_rectangles(labels, family=build.requested_class(labels))
        for level in lights:
            if positives:
                verdict = judge_scene(policy, build(scene, labels, level), positives, scene)
            else:  # nothing to match: no observation is built and the policy is not asked
                verdict = Verdict(scene, level, None)
            verdicts[scene, level] = verdict
            if progress is not None:
                progress(verdict)
    return [
        cell_result(split, level, (verdicts[scene, level] for scene in chosen[split]))
        for split in splits
        for level in lights
    ]


def total_predictions(dataset: Dataset, splits: Sequence[str], lights: Sequence[str] | None) -> int:
    """How many predictions evaluate_policy makes (for a progress bar)."""
    scenes = set().union(*(dataset.split(split, "test") for split in splits))
    return len(scenes) * len(lights or dataset.lights)


def format_table(cells: Sequence[CellResult]) -> str:
    """split x light: correct / scenes, accuracy, Wilson 95 % interval, failed predictions, unscored scenes."""
    lines = [f"{'split':<13}{'light':<8}{'correct / scenes':>17}{'accuracy':>10}  {'95 % CI':<15}{'failed':>7}"]
    for cell in cells:
        low, high = cell.ci95
        accuracy = "-" if cell.accuracy is None else f"{100 * cell.accuracy:.1f} %"
        note = f"  ({cell.unscored} without a positive label)" if cell.unscored else ""
        lines.append(
            f"{SPLIT_LABELS[cell.split]:<13}{cell.light:<8}{cell.correct:>8} / {cell.scenes:<6}{accuracy:>10}"
            f"  [{100 * low:4.1f}, {100 * high:5.1f}]  {cell.failed:>7}{note}"
        )
    errors: Counter[str] = Counter()
    for cell in cells:
        errors.update(dict(cell.errors))
    for message, count in errors.most_common(3):
        lines.append(f"failed predictions: {count} x {message}")
    return "\n".join(lines)


def criterion() -> dict[str, Any]:
    """The metric's settings, for the JSON report."""
    return {
        "angle_tolerance_deg": ANGLE_TOLERANCE_DEG,
        "iou_threshold": IOU_THRESHOLD,
        "default_height": "half the predicted width",
        "top": 1,
    }


def result_json(cells: Sequence[CellResult], **context: Any) -> dict[str, Any]:
    return {**context, "criterion": criterion(), "results": [cell.to_dict() for cell in cells]}


__all__ = [
    "SPLIT_LABELS",
    "CellResult",
    "ObservationBuilder",
    "Verdict",
    "cell_result",
    "evaluate_policy",
    "format_table",
    "judge_scene",
    "result_json",
    "top_rectangle",
    "total_predictions",
]
