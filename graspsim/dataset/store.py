"""The on-disk format of a graspsim dataset (docs/dataset.md): reading and writing, nothing else.

    DIR/manifest.json                     generation settings, versions, objects and their splits
    DIR/scenes/NNNNNN/rgb_LEVEL.png       8-bit RGB, one per light level, the same scene and noise seed
    DIR/scenes/NNNNNN/depth.png           16-bit depth in DEPTH_UNIT_M (0: no reading), the sensor's output
    DIR/scenes/NNNNNN/mask.png            16-bit instance ids (0: background; 1 + the object's index in the set)
    DIR/scenes/NNNNNN/labels.json         objects, camera, and every labelled grasp (rectangle, world pose, outcome)

A scene is complete when its labels.json exists: it is written last, through a temporary file and a rename, so
an interrupted generator leaves either a whole scene or one that is generated again.  Every reader error names
the file, the field and the value.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from graspsim.atomic import hold, write_bytes
from graspsim.atomic import write_json as atomic_write_json
from graspsim.errors import SpecError
from graspsim.rectangles import GraspRectangle

FORMAT = "graspsim-dataset/1"
DEPTH_UNIT_M = 1e-4  # 0.1 mm per count: 6.5 m of range in 16 bits, finer than any depth sensor's noise
MANIFEST = "manifest.json"
SCENES = "scenes"
LABELS = "labels.json"
SPLIT_KINDS = ("image", "object")
# for training: scenes in the train part of both splits, so that both test parts stay unseen
TRAIN_SPLITS = (*SPLIT_KINDS, "both")
SPLIT_PARTS = ("train", "test")
GraspFilter = Callable[[dict[str, Any], dict[str, Any]], bool]  # (grasp label, scene labels) -> kept
_HINT = "the scenes written before are kept: run the same command again to resume"


def scene_dir(root: Path, index: int) -> Path:
    return Path(root) / SCENES / f"{index:06d}"


def _write_png(path: Path, image: np.ndarray) -> None:
    """Encoded in memory, then written whole (graspsim.atomic): cv2.imwrite says only False on a full disk,
    where this names the file and the reason."""
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise SpecError(str(path), "image", f"{image.dtype} {image.shape}", "OpenCV cannot encode it as PNG")
    write_bytes(path, encoded.tobytes(), hint=_HINT)


def write_json(path: Path, data: Any) -> None:
    """Whole or not at all (graspsim.atomic): a scene counts once its labels.json exists, so never half of one."""
    atomic_write_json(path, data, indent=1, hint=_HINT)


def held(root: str | Path) -> AbstractContextManager[Path]:
    """The dataset folder held by this process while it generates (graspsim.atomic.hold): a second generator
    into it is refused naming the first, so two never write one manifest with different settings."""
    return hold(root, "dataset directory")


def encode_depth(depth_m: np.ndarray) -> np.ndarray:
    """Metres to DEPTH_UNIT_M counts (uint16), 0 kept as no reading; beyond the range saturates."""
    counts = np.round(np.nan_to_num(depth_m, nan=0.0) / DEPTH_UNIT_M)
    return np.clip(counts, 0, 65535).astype(np.uint16)


def decode_depth(counts: np.ndarray) -> np.ndarray:
    return counts.astype(np.float32) * np.float32(DEPTH_UNIT_M)


def write_scene(
    root: Path, index: int, rgb: dict[str, np.ndarray], depth_m: np.ndarray, mask: np.ndarray, labels: dict
) -> None:
    """One scene's images and labels; labels.json last, so the scene counts only once it is whole."""
    folder = scene_dir(root, index)
    folder.mkdir(parents=True, exist_ok=True)
    for level, image in rgb.items():
        _write_png(folder / f"rgb_{level}.png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    _write_png(folder / "depth.png", encode_depth(depth_m))
    _write_png(folder / "mask.png", np.asarray(mask).astype(np.uint16))
    write_json(folder / LABELS, labels)


def completed_scenes(root: Path) -> set[int]:
    """Indices of the scenes whose labels.json exists."""
    base = Path(root) / SCENES
    if not base.is_dir():
        return set()
    return {int(p.parent.name) for p in base.glob(f"*/{LABELS}") if p.parent.name.isdigit()}


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise SpecError(str(path), "file", str(path), "does not exist") from None
    except json.JSONDecodeError as exc:
        raise SpecError(str(path), "json", f"line {exc.lineno}", f"is not valid JSON: {exc.msg}") from None
    except UnicodeDecodeError:
        raise SpecError(str(path), "json", None, "is not UTF-8 text") from None


def _field(source: Path, data: dict, name: str, kind: type | tuple[type, ...]) -> Any:
    if name not in data:
        raise SpecError(str(source), name, "missing", "is required")
    value = data[name]
    if not isinstance(value, kind):
        raise SpecError(str(source), name, repr(value)[:60], f"must be {getattr(kind, '__name__', kind)}")
    return value


@dataclass(frozen=True)
class Dataset:
    """An opened dataset: its folder and manifest, with the splits checked."""

    root: Path
    manifest: dict[str, Any]

    @classmethod
    def open(cls, root: str | Path) -> Dataset:
        root = Path(root)
        if not root.is_dir():
            raise SpecError("command line", "--data", str(root), "is not a folder")
        path = root / MANIFEST
        manifest = _read_json(path)
        if not isinstance(manifest, dict):
            raise SpecError(str(path), "manifest", type(manifest).__name__, "must be a JSON object")
        if manifest.get("format") != FORMAT:
            raise SpecError(str(path), "format", repr(manifest.get("format")), f"must be {FORMAT!r}")
        _field(path, manifest, "lights", list)
        split = _field(path, manifest, "split", dict)
        for kind in SPLIT_KINDS:
            part = _field(path, split, kind, dict)
            for name in SPLIT_PARTS:
                _field(path, part, name, list)
        return cls(root, manifest)

    @property
    def lights(self) -> tuple[str, ...]:
        return tuple(self.manifest["lights"])

    def scenes(self) -> list[int]:
        """The complete scenes, in index order."""
        return sorted(completed_scenes(self.root))

    def split(self, kind: str, part: str) -> list[int]:
        """The complete scenes of split `kind` ("image": scenes drawn at random; "object": by object id; "both":
        train = the scenes in both train parts, test = those in either test part) in `part` ("train"/"test")."""
        if kind == "both":
            image, objects = (set(self.split(k, part)) for k in SPLIT_KINDS)
            return sorted(image & objects if part == "train" else image | objects)
        if kind not in SPLIT_KINDS:
            raise SpecError("command line", "--split", kind, f"must be one of {', '.join(TRAIN_SPLITS)}")
        if part not in SPLIT_PARTS:
            raise SpecError("command line", "split part", part, f"must be one of {', '.join(SPLIT_PARTS)}")
        done = completed_scenes(self.root)
        chosen = self.manifest["split"][kind][part]
        if kind == "image":
            return sorted(done & {int(i) for i in chosen})
        objects = set(chosen)
        return [i for i in sorted(done) if self.labels(i)["target"] in objects]

    def labels(self, index: int) -> dict[str, Any]:
        return _read_json(scene_dir(self.root, index) / LABELS)

    def rgb(self, index: int, level: str) -> np.ndarray:
        if level not in self.lights:
            raise SpecError(str(self.root / MANIFEST), "lights", level, f"is not one of {', '.join(self.lights)}")
        return cv2.cvtColor(_read_png(scene_dir(self.root, index) / f"rgb_{level}.png"), cv2.COLOR_BGR2RGB)

    def depth(self, index: int) -> np.ndarray:
        return decode_depth(_read_png(scene_dir(self.root, index) / "depth.png"))

    def mask(self, index: int) -> np.ndarray:
        return _read_png(scene_dir(self.root, index) / "mask.png").astype(np.int32)


def _read_png(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise SpecError(str(path), "image", str(path), "is missing or not a readable PNG")
    return image


def grasp_rectangle(grasp: dict[str, Any]) -> GraspRectangle:
    """A label's rectangle in observation pixels."""
    r = grasp["rectangle"]
    return GraspRectangle(r["u"], r["v"], r["angle"], r["width"], r["height"])


def rectangles(labels: dict[str, Any], positive: bool | None = True) -> list[GraspRectangle]:
    """The scene's rectangles: the positives (default), the negatives (False) or all (None), in label order."""
    return [grasp_rectangle(g) for g in labels["grasps"] if positive is None or bool(g["success"]) == positive]


def positive_rectangles(
    labels: dict[str, Any], grasp_filter: GraspFilter | None = None, family: str | None = None
) -> list[GraspRectangle]:
    """The scene's successful grasps' rectangles (observation pixels): for a class-asking attempt (`family`)
    only those on objects of that class, and only those `grasp_filter` keeps (all: None).  Training draws its
    targets from these and offline evaluation scores against them, so both read the same positives."""
    families = {o["object_id"]: o["family"] for o in labels["objects"]} if family is not None else {}
    return [
        grasp_rectangle(g)
        for g in labels["grasps"]
        if bool(g["success"])
        and (family is None or families.get(g["object_id"]) == family)
        and (grasp_filter is None or grasp_filter(g, labels))
    ]


__all__ = [
    "DEPTH_UNIT_M",
    "FORMAT",
    "Dataset",
    "GraspFilter",
    "completed_scenes",
    "decode_depth",
    "encode_depth",
    "grasp_rectangle",
    "held",
    "positive_rectangles",
    "rectangles",
    "scene_dir",
    "write_json",
    "write_scene",
]
