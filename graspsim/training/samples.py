"""From a dataset to training batches: scenes cut to what the network sees, augmented, with their targets.

A sample is one scene under one light level.  Its network input is made exactly as at inference: an
Observation of the stored images, the map adapter's table crop (graspsim.map_adapter.table_crop) and its
normalisation (prepare_input), or the recipe's input_fn.  Its targets are drawn from the positive rectangles
in network pixels (graspsim.dataset.targets.rectangle_in_crop, grasp_maps), never resized maps.

Augmentation moves the scene, not the crop: a rotation about the crop's centre, a zoom and a shift of a few
network pixels are one affine warp of the images (OpenCV, replicated border; nearest neighbour for depth and
mask, where an interpolated value would be a surface no camera saw) and the same transform of the rectangles,
then the interferences of graspsim.sensors.perturb as `graspsim run --perturb` applies them to a capture.
Every draw comes from a generator seeded by (seed, epoch, sample position), so a resumed run repeats it.

A recipe may learn only some positives (SampleSpec.grasp_filter: DrGNet, which sees the masked target alone,
learns the target's), and its input_fn may refuse a sample by raising ValueError (DrGNet's target turned or
shifted out of the crop): the augmentation is then drawn again from the same generator, up to MAX_REDRAWS
times, then the sample is taken unaugmented, and a sample even that refuses is left out of its batch, so
the same samples are left out every time.

Decoding every PNG each epoch would cost more than a small network's step on 2 cores, so each scene's window
(the crop and a margin for the augmentation) is decoded once and kept in memory when the whole set fits the
cache budget; a larger set is read from disk each time.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from graspsim.dataset import store
from graspsim.dataset.targets import grasp_maps, rectangle_in_crop
from graspsim.grasp import WIDTH_UNIT_PX
from graspsim.map_adapter import Crop, prepare_input, table_crop
from graspsim.rectangles import GraspRectangle
from graspsim.sensors.observation import Light, Observation
from graspsim.sensors.perturb import apply_perturbations
from graspsim.sensors.streams import NoiseStreams

WINDOW_MARGIN = 0.3  # of the crop's side, each way: room for a full-circle turn and a 0.9 zoom-out before the border
BATCH_TENSORS = ("x", "maps", "height", "mask", "reference")  # stacked into tensors; the rest stay lists
MAX_REDRAWS = 8  # augmentation draws tried for a sample the recipe's input_fn refuses, before none at all

GraspFilter = store.GraspFilter  # (grasp label, scene labels) -> learnt


class UnusableSampleError(Exception):
    """The recipe's input_fn refused the sample (its ValueError is the cause): redrawn, or left out."""


@dataclass(frozen=True)
class Augmentation:
    """The geometric and image augmentation of training samples; validation samples take none."""

    rotation_deg: float = 180.0  # uniform in [-r, r]: 180 is the full circle
    zoom: tuple[float, float] = (0.9, 1.1)
    shift_px: float = 8.0  # uniform in [-s, s] network pixels along each axis
    perturb: tuple[tuple[str, float], ...] = ()  # graspsim.sensors.perturb names and values, in order
    perturb_probability: float = 0.5  # each interference applies to a sample with this probability

    def draw(self, rng: np.random.Generator) -> tuple[float, float, tuple[float, float], tuple[tuple[str, float], ...]]:
        """(angle rad, zoom, (du, dv) network px, the interferences applied), in a fixed order of draws."""
        angle = math.radians(rng.uniform(-self.rotation_deg, self.rotation_deg))
        zoom = float(rng.uniform(*self.zoom))
        du, dv = (float(x) for x in rng.uniform(-self.shift_px, self.shift_px, 2))
        chosen = tuple(p for p in self.perturb if rng.random() < self.perturb_probability)
        return angle, zoom, (du, dv), chosen


NO_AUGMENTATION = Augmentation(rotation_deg=0.0, zoom=(1.0, 1.0), shift_px=0.0)


@dataclass
class SceneWindow:
    """A scene cut to its crop window plus margin: images, camera, crop and positives in window pixels."""

    index: int
    origin: tuple[int, int]  # (u, v) of the window's top-left pixel in the observation
    rgb: dict[str, np.ndarray]  # light level -> uint8 (h, w, 3); empty for a depth-only network
    depth: np.ndarray  # float32 (h, w) metres
    mask: np.ndarray | None  # int32 (h, w) instance ids, when the recipe needs masks
    K: np.ndarray
    T_world_cam: np.ndarray
    workspace_px: list[float]
    positives: list[GraspRectangle]
    labels: dict[str, Any] = field(repr=False)

    @property
    def nbytes(self) -> int:
        images = [*self.rgb.values(), self.depth] + ([self.mask] if self.mask is not None else [])
        return sum(a.nbytes for a in images)


def _shift_rect(rect: GraspRectangle, du: float, dv: float) -> GraspRectangle:
    return replace(rect, u=rect.u + du, v=rect.v + dv)


def window_box(shape: tuple[int, int], workspace_px: Sequence[float], margin: float = WINDOW_MARGIN) -> tuple[int, ...]:
    """(u0, v0, u1, v1) of the window kept: the table crop's square grown by `margin` of its side, in the image."""
    h, w = shape
    obs = Observation(None, np.zeros((h, w), np.float32), np.eye(3), np.eye(4), meta={"workspace_px": workspace_px})
    crop = table_crop(obs, 8)
    grow = int(math.ceil(margin * crop.side))
    return (
        max(0, crop.u0 - grow),
        max(0, crop.v0 - grow),
        min(w, crop.u0 + crop.side + grow),
        min(h, crop.v0 + crop.side + grow),
    )


def load_window(
    dataset: store.Dataset,
    index: int,
    levels: Sequence[str],
    with_mask: bool,
    grasp_filter: GraspFilter | None = None,
) -> SceneWindow:
    """One scene's window, decoded: RGB only for `levels` (none for a depth-only network: its PNGs are not
    read), depth always, the instance mask when asked; the positives `grasp_filter` keeps."""
    labels = dataset.labels(index)
    depth = dataset.depth(index)
    u0, v0, u1, v1 = window_box(depth.shape, labels["workspace_px"])
    cut = (slice(v0, v1), slice(u0, u1))
    K = np.array(labels["camera"]["K"], dtype=np.float64)
    K[0, 2] -= u0  # the window's own principal point, so back-projection of a window pixel stays right
    K[1, 2] -= v0
    u_min, v_min, u_max, v_max = labels["workspace_px"]
    return SceneWindow(
        index=index,
        origin=(u0, v0),
        rgb={level: np.ascontiguousarray(dataset.rgb(index, level)[cut]) for level in levels},
        depth=np.ascontiguousarray(depth[cut]),
        mask=np.ascontiguousarray(dataset.mask(index)[cut]) if with_mask else None,
        K=K,
        T_world_cam=np.array(labels["camera"]["T_world_cam"], dtype=np.float64),
        workspace_px=[u_min - u0, v_min - v0, u_max - u0, v_max - v0],
        positives=[_shift_rect(r, -u0, -v0) for r in store.positive_rectangles(labels, grasp_filter)],
        labels=labels,
    )


def window_observation(
    win: SceneWindow, rgb: np.ndarray | None, depth: np.ndarray, mask: np.ndarray | None, level: str
) -> Observation:
    """The window as an observation (after augmentation K is the window's, only approximately the warped
    image's: nothing the map networks read)."""
    return Observation(
        rgb=rgb,
        depth=depth,
        K=win.K,
        T_world_cam=win.T_world_cam,
        light=Light(level, 1.0),
        mask=None if mask is None else mask.astype(np.int32),
        meta={"workspace_px": list(win.workspace_px)},
    )


def affine_about(centre: tuple[float, float], angle: float, zoom: float, shift: tuple[float, float]) -> np.ndarray:
    """2 x 3 matrix of p -> centre + zoom * R(angle) (p - centre) + shift, in pixel-centre coordinates (OpenCV's);
    R turns image +u towards +v, the way graspsim measures a rectangle's angle."""
    c, s = math.cos(angle) * zoom, math.sin(angle) * zoom
    a = np.array([[c, -s], [s, c]])
    centre_v = np.asarray(centre, dtype=np.float64)
    b = centre_v + np.asarray(shift, dtype=np.float64) - a @ centre_v
    return np.hstack([a, b[:, None]])


def transform_rectangle(rect: GraspRectangle, matrix: np.ndarray, angle: float, zoom: float) -> GraspRectangle:
    u, v = matrix[:, :2] @ np.array([rect.u, rect.v]) + matrix[:, 2]
    return GraspRectangle(float(u), float(v), rect.angle + angle, rect.width * zoom, rect.height * zoom)


def _warp(image: np.ndarray, matrix: np.ndarray, interpolation: int) -> np.ndarray:
    h, w = image.shape[:2]
    return cv2.warpAffine(image, matrix, (w, h), flags=interpolation, borderMode=cv2.BORDER_REPLICATE)


@dataclass(frozen=True)
class SampleSpec:
    """What a recipe's samples are: the network input, the batch keys and the class list for masks."""

    input_kind: str
    size: int
    needs: frozenset[str]
    centre_rgb: bool = True
    input_fn: Any = None  # recipe.input_fn(obs, crop, context) -> (C, S, S) float32, or None: prepare_input
    classes: tuple[str, ...] | None = None  # mask class names: index 0 background, then families
    grasp_filter: GraspFilter | None = None  # which positives the targets are drawn from (None: all)
    focus_side: int | None = None  # training samples: a focus_side square of the input around the object

    @property
    def reads_rgb(self) -> bool:
        return self.input_kind in ("rgb", "rgbd")


class SampleSource:
    """The samples of a list of scenes: windows loaded once (cached when they fit `cache_bytes`), then
    augmented and turned into the network's input and targets."""

    def __init__(
        self,
        dataset: store.Dataset,
        scenes: Sequence[int],
        spec: SampleSpec,
        lights: Sequence[str],
        augmentation: Augmentation = NO_AUGMENTATION,
        cache_bytes: float = 4e9,
    ) -> None:
        if not scenes:
            raise ValueError("no scenes to sample from")
        self.dataset = dataset
        self.scenes = list(scenes)
        self.spec = spec
        self.lights = tuple(lights)
        self.augmentation = augmentation
        wanted = set(self.lights) | ({"normal"} if "reference" in spec.needs else set())
        self.rgb_levels = tuple(sorted(wanted)) if spec.reads_rgb else ()
        self.with_mask = "mask" in spec.needs or spec.input_fn is not None
        first = self._load(0)
        self.cache: dict[int, SceneWindow] | None = None
        if first.nbytes * len(self.scenes) <= cache_bytes:
            self.cache = {0: first}

    def _load(self, position: int, levels: Sequence[str] | None = None) -> SceneWindow:
        levels = self.rgb_levels if levels is None else levels
        return load_window(self.dataset, self.scenes[position], levels, self.with_mask, self.spec.grasp_filter)

    def window(self, position: int, level: str | None = None) -> SceneWindow:
        """The scene's window: from the cache, or (uncached) read with `level`'s RGB alone, and the normal
        light's where a reference is needed."""
        if self.cache is None:
            wanted = {level, "normal"} if "reference" in self.spec.needs else {level}
            levels = None if level is None else tuple(sorted(wanted)) if self.rgb_levels else ()
            return self._load(position, levels)
        if position not in self.cache:
            self.cache[position] = self._load(position)
        return self.cache[position]

    def __len__(self) -> int:
        return len(self.scenes)

    def sample(
        self,
        position: int,
        rng: np.random.Generator | None,
        noise_root: tuple[int, ...] = (0,),
        level: str | None = None,
    ) -> dict[str, Any]:
        """Scene `position` as one sample, its light drawn from `rng` (or `level`), augmented by draws from
        `rng` (None: no augmentation), its interferences' noise from NoiseStreams(noise_root).  A sample the
        input_fn refuses is drawn again from `rng` (MAX_REDRAWS times), then unaugmented; UnusableSampleError
        when even that is refused."""
        if level is None:
            level = self.lights[int(rng.integers(len(self.lights)))] if rng is not None else self.lights[0]
        win = self.window(position, level)
        for _ in range(MAX_REDRAWS if rng is not None else 0):
            with contextlib.suppress(UnusableSampleError):
                return self.make_sample(win, level, rng, noise_root)
        return self.make_sample(win, level, None, noise_root)

    def make_sample(
        self, win: SceneWindow, level: str, rng: np.random.Generator | None, noise_root: tuple[int, ...]
    ) -> dict[str, Any]:
        spec = self.spec
        crop = table_crop(window_observation(win, None, win.depth, None, level), spec.size)
        angle, zoom, shift, perturb = self.augmentation.draw(rng) if rng is not None else (0.0, 1.0, (0.0, 0.0), ())
        centre = (crop.u0 + 0.5 * (crop.side - 1), crop.v0 + 0.5 * (crop.side - 1))
        matrix = affine_about(centre, angle, zoom, (shift[0] * crop.scale, shift[1] * crop.scale))
        moved = (angle, zoom, shift) != (0.0, 1.0, (0.0, 0.0))

        def warp(image: np.ndarray | None, interpolation: int) -> np.ndarray | None:
            return _warp(image, matrix, interpolation) if image is not None and moved else image

        depth = warp(win.depth, cv2.INTER_NEAREST)
        mask = warp(None if win.mask is None else win.mask.astype(np.uint16), cv2.INTER_NEAREST)
        rects = [transform_rectangle(r, matrix, angle, zoom) for r in win.positives] if moved else win.positives
        net_rects = [rectangle_in_crop(r, crop) for r in rects]
        context = {"labels": win.labels, "light": level, "training": rng is not None, "classes": spec.classes}

        def network_input(light: str) -> np.ndarray:
            rgb = warp(win.rgb[light], cv2.INTER_LINEAR) if spec.reads_rgb else None
            rgb_p, depth_p = perturbed(rgb, depth, perturb, noise_root)
            obs = window_observation(win, rgb_p, depth_p, mask, light)
            return self._input(obs, crop, context)

        sample: dict[str, Any] = {"x": network_input(level), "light": level}
        if "reference" in spec.needs:
            sample["reference"] = sample["x"] if level == "normal" else network_input("normal")
        if "maps" in spec.needs:
            sample["maps"] = grasp_maps(net_rects, (spec.size, spec.size)).stack()
        if "height" in spec.needs:
            sample["height"] = height_map(net_rects, spec.size)[None]
        if "rectangles" in spec.needs:
            sample["rectangles"] = net_rects
        if "mask" in spec.needs:
            sample["mask"] = class_mask(mask, win.labels, spec.classes, crop)
        if rng is not None and spec.focus_side is not None and spec.focus_side < spec.size:
            return focus_window(sample, net_rects, spec.focus_side, rng)
        return sample

    def _input(self, obs: Observation, crop: Crop, context: dict[str, Any]) -> np.ndarray:
        """The network input as at inference: recipe.input_fn, else the map adapter's prepare_input (whose
        table crop of the window is `crop`, the observation's table crop moved with the window)."""
        if self.spec.input_fn is not None:
            try:
                x = np.asarray(self.spec.input_fn(obs, crop, context), dtype=np.float32)
            except ValueError as exc:
                raise UnusableSampleError(f"scene {context['labels'].get('scene')}: {exc}") from exc
        else:
            tensor, used = prepare_input(obs, self.spec.input_kind, self.spec.size, self.spec.centre_rgb)
            if used != crop:
                raise RuntimeError(f"the adapter cut {used}, the targets were drawn for {crop}")
            x = tensor[0].numpy()
        return x


_SPATIAL_KEYS = ("x", "reference", "maps", "height")


def focus_window(
    sample: dict[str, Any], rects: Sequence[GraspRectangle], side: int, rng: np.random.Generator
) -> dict[str, Any]:
    """The sample cut to a side x side square of the network input around the object (the positives' mean
    centre, moved up to a quarter side at random), as the reference loaders of GG-CNN and GR-ConvNet cut their
    training crops around an image's grasps.  The input is normalised on the whole crop first (as at inference)
    and the object keeps the pixel scale it has at inference; a fully convolutional network then learns from a
    window in which the object's grasp pixels are not a few per thousand of the loss, and trains faster."""
    size = sample["x"].shape[-1]
    if rects:
        cu, cv = float(np.mean([r.u for r in rects])), float(np.mean([r.v for r in rects]))
    else:
        cu, cv = rng.uniform(0, size - 1, 2)
    du, dv = rng.uniform(-side / 4, side / 4, 2)
    u0 = int(np.clip(round(cu + du - (side - 1) / 2), 0, size - side))
    v0 = int(np.clip(round(cv + dv - (side - 1) / 2), 0, size - side))
    out = dict(sample)
    for key in _SPATIAL_KEYS:
        if key in out:
            out[key] = np.ascontiguousarray(out[key][..., v0 : v0 + side, u0 : u0 + side])
    if "mask" in out:
        out["mask"] = np.ascontiguousarray(out["mask"][v0 : v0 + side, u0 : u0 + side])
    if "rectangles" in out:
        out["rectangles"] = [_shift_rect(r, -u0, -v0) for r in out["rectangles"]]
    return out


def perturbed(
    rgb: np.ndarray | None, depth: np.ndarray, perturb: tuple[tuple[str, float], ...], noise_root: tuple[int, ...]
) -> tuple[np.ndarray | None, np.ndarray]:
    """The interferences as the sensor pipeline applies them (graspsim.sensors.pipeline): one noise stream
    each, and for a depth-only sample a black colour stand-in, so the depth draws are those with colour."""
    if not perturb:
        return rgb, depth
    noise = NoiseStreams(tuple(noise_root))
    if rgb is not None:
        return apply_perturbations(rgb, depth, perturb, noise)
    stand_in = np.zeros((*depth.shape, 3), dtype=np.uint8)
    return None, apply_perturbations(stand_in, depth, perturb, noise)[1]


def height_map(rects: Sequence[GraspRectangle], size: int) -> np.ndarray:
    """The jaw size / WIDTH_UNIT_PX over each rectangle's filled part, drawn like the width map (later
    rectangles overwrite earlier ones), clipped to [0, 1]."""
    out = np.zeros((size, size), np.float32)
    for rect in rects:
        inside = grasp_maps([rect], (size, size)).quality > 0
        out[inside] = min(max(rect.height / WIDTH_UNIT_PX, 0.0), 1.0)
    return out


def class_mask(
    mask: np.ndarray | None, labels: dict[str, Any], classes: Sequence[str] | None, crop: Crop
) -> np.ndarray:
    """(S, S) int64 class ids: 0 background, else the object's family's index in `classes` (its instance id
    where no class list is given), cut like the images."""
    if mask is None:
        raise ValueError("the recipe needs masks but the scene window was loaded without one")
    lut = np.zeros(int(mask.max()) + 1, np.uint16)
    for obj in labels["objects"]:
        instance = int(obj["instance"])
        if instance < lut.size:
            family = obj["family"]
            lut[instance] = (classes.index(family) if family in classes else 0) if classes else instance
    return crop.cut(lut[mask], cv2.INTER_NEAREST).astype(np.int64)


def collate(samples: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """A batch: the image-like keys stacked into tensors, the rest (lights, rectangles) kept as lists."""
    import torch

    batch: dict[str, Any] = {}
    for key in samples[0]:
        values = [s[key] for s in samples]
        batch[key] = torch.from_numpy(np.stack(values)) if key in BATCH_TENSORS else values
    return batch


def epoch_order(count: int, seed: int, epoch: int) -> np.ndarray:
    """The scene positions in epoch `epoch`'s order (a permutation drawn from (seed, epoch))."""
    return np.random.default_rng(np.random.SeedSequence([seed, epoch, 1])).permutation(count)


def sample_rng(seed: int, epoch: int, position: int) -> np.random.Generator:
    """The augmentation draws of the epoch's `position`-th sample (keys end in 1: SeedSequence pads with 0s)."""
    return np.random.default_rng(np.random.SeedSequence([seed, epoch, 2, position, 1]))


def steps_per_epoch(count: int, batch_size: int) -> int:
    return -(-count // batch_size)


def training_batch(source: SampleSource, seed: int, epoch: int, step: int, batch_size: int) -> dict[str, Any]:
    """Batch `step` of epoch `epoch`: the same samples, light levels and augmentation however often asked."""
    order = epoch_order(len(source), seed, epoch)
    positions = range(step * batch_size, min((step + 1) * batch_size, len(source)))
    samples = _usable(
        lambda k: source.sample(int(order[k]), sample_rng(seed, epoch, k), noise_root=(seed, epoch, 3, k, 1)),
        positions,
    )
    if not samples:
        scenes = [source.scenes[int(order[k])] for k in positions]
        raise RuntimeError(f"epoch {epoch} step {step}: the recipe refused every sample of scenes {scenes}")
    return collate(samples)


def _usable(make: Callable[[int], dict[str, Any]], positions: Sequence[int]) -> list[dict[str, Any]]:
    """make(k) for each position, leaving out the samples the recipe refuses (UnusableSampleError)."""
    samples = []
    for k in positions:
        with contextlib.suppress(UnusableSampleError):
            samples.append(make(k))
    return samples


def validation_batches(source: SampleSource, batch_size: int) -> list[dict[str, Any]]:
    """Every scene once, unaugmented, the lights taken in turn (scene k under lights[k mod n])."""
    samples = _usable(lambda k: source.sample(k, None, level=source.lights[k % len(source.lights)]), range(len(source)))
    return [collate(samples[i : i + batch_size]) for i in range(0, len(samples), batch_size)]
