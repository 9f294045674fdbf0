"""Target-object grasping after "A Grasping CNN with Image Segmentation for Mobile Manipulating Robot"
(section II and Algorithm 1): segment the target class, isolate one object by K-means on its point cloud, mask
the grayscale and depth images to that object, and let DrGNet (graspsim_policies.networks.drgnet) choose the grasp
on it.

The steps, each a function here: the class mask (the renderer's instances of the class with oracle_mask, else
the FPN segmenter's argmax: oracle_class_mask, segmenter_class_mask); the instance (isolate_instance, in
graspsim_policies/instance_isolation.py, with its settings TargetConfig and the choices behind them: the class
mask's pixels back-projected with depth, K and T_world_cam, clustered by K-means, one candidate kept); the
masked images (masked_images: g_o and d_o outside the instance); the network input (network_input: depth then
grayscale, Algorithm 1 line 10); and the grasp, the peak of Q over the instance's pixels only (decode_on_target),
with W and H as the jaw opening and jaw size in pixels.  The policy declares "target_class" in its needs, so its
observation's meta["target_class"] names the class to grasp, and "mask" too with oracle_mask (obs.mask and
meta["instance_classes"]).

Choices where the paper is silent:
- Grasp centres keep 2 network pixels inside the object's rim (a seam pixel of a touching neighbour may have
  joined the cluster through the median filter).
- g_o = 0 (black, grayscale in [0, 1]) and d_o = the median valid depth outside the object within the table's
  bounding box (the surface it stands on), so the network sees the object alone on an empty table.
- Network input: graspsim's table crop (graspsim.map_adapter.table_crop, recentred on the object if it lies
  outside), 300 px by default (GG-CNN's Cornell crop, divisible by 12 so the four scales are exact); depth
  normalised as graspsim's other map networks (missing readings inpainted, mean subtracted, clipped to [-1, 1]),
  grayscale centred on its mean.  Depth and the object's mask are sampled at the observation pixel each network
  pixel's centre maps back to, so a grasp decoded on the object's network pixels lands on its pixels.
- The segmenter sees the full RGB image (sec. II: "the RGB image is sent to FPN"), or with segmenter_size the
  table crop resized to that side, its labels pasted back (background outside); ImageNet normalisation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch
from scipy import ndimage

from graspsim import GraspPrediction, Observation
from graspsim.map_adapter import (
    WIDTH_UNIT_PX,
    Crop,
    check_crop_mode,
    crop_for,
    filter_maps,
    find_peaks,
    normalise_depth,
    table_crop,
)
from graspsim.toolkit import object_families, workspace_mask, wrap_angle
from graspsim_policies.instance_isolation import (
    DEFAULT_TARGET_CONFIG,
    InstanceSelection,
    TargetConfig,
    isolate_instance,
)
from graspsim_policies.networks.fpn_seg import IMAGENET_MEAN, IMAGENET_STD

BACKGROUND = "background"


@dataclass(frozen=True)
class TargetGrasp:
    """A grasp read off DrGNet's maps, in network-input pixels."""

    row: int
    col: int
    angle: float
    width_px: float
    height_px: float
    quality: float


# ---- class mask -------------------------------------------------------------------------------------------


def target_class(obs: Observation) -> str:
    if "target_class" not in obs.meta:
        raise ValueError("the observation has no meta['target_class']: this policy grasps an object of a named class")
    return str(obs.meta["target_class"])


def oracle_class_mask(obs: Observation, cls: str) -> np.ndarray:
    """Union of the renderer's instances of class `cls` (instance 0 is background)."""
    if obs.mask is None or "instance_classes" not in obs.meta:
        raise ValueError("oracle_mask needs obs.mask and meta['instance_classes'] (the policy must declare 'mask')")
    ids = [int(i) for i, c in obs.meta["instance_classes"].items() if c == cls and int(i) != 0]
    return np.isin(obs.mask, ids)


def segmenter_input(obs: Observation, size: int | None = None) -> tuple[torch.Tensor, Crop | None]:
    """The RGB image as the segmenter takes it, [1, 3, H, W]: the full image, or the table crop resized to size."""
    crop = None if size is None else table_crop(obs, size)
    rgb = obs.rgb if crop is None else _crop_resize(obs.rgb, crop, cv2.INTER_AREA)
    x = (rgb.astype(np.float32) / 255.0 - np.array(IMAGENET_MEAN, np.float32)) / np.array(IMAGENET_STD, np.float32)
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))[None], crop


def segment(segmenter: torch.nn.Module, obs: Observation, size: int | None = None) -> np.ndarray:
    """Per-pixel class index (H, W) of the observation, 0 (background) outside the segmented crop."""
    x, crop = segmenter_input(obs, size)
    with torch.no_grad():
        labels = segmenter(x)[0].argmax(0).cpu().numpy().astype(np.int32)
    if crop is None:
        return labels
    full = np.zeros((obs.height, obs.width), np.int32)
    full[_slice(crop)] = cv2.resize(labels, (crop.side, crop.side), interpolation=cv2.INTER_NEAREST)
    return full


def segmenter_class_mask(
    segmenter: torch.nn.Module, obs: Observation, cls: str, classes: Sequence[str], size: int | None = None
) -> np.ndarray:
    if cls not in classes:
        raise ValueError(f"target class {cls!r} is not one the segmenter knows: {', '.join(classes)}")
    return segment(segmenter, obs, size) == list(classes).index(cls)


def default_classes() -> tuple[str, ...]:
    """Background, then graspsim's object families in name order (the segmenter's class indices)."""
    return (BACKGROUND, *object_families())


# ---- masked inputs and decoding ---------------------------------------------------------------------------


def background_depth(obs: Observation, target_mask: np.ndarray) -> float:
    """Median valid depth outside the object, within the table's bounding box when meta gives it."""
    valid = obs.depth[workspace_mask(obs) & ~target_mask & (obs.depth > 0)]
    if valid.size == 0:
        valid = obs.depth[~target_mask & (obs.depth > 0)]
    if valid.size == 0:
        return float(obs.depth[target_mask].max())
    return float(np.median(valid))


def masked_images(
    obs: Observation, target_mask: np.ndarray, g_o: float = 0.0, d_o: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Grayscale in [0, 1] and depth in metres (H, W), set to g_o and d_o outside the object (sec. II-B)."""
    gray = cv2.cvtColor(obs.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    d_o = background_depth(obs, target_mask) if d_o is None else float(d_o)
    gray_f = np.where(target_mask, gray, np.float32(g_o)).astype(np.float32)
    depth_f = np.where(target_mask, obs.depth, np.float32(d_o)).astype(np.float32)
    return gray_f, depth_f


def target_crop(obs: Observation, target_mask: np.ndarray, size: int, mode: str = "table") -> Crop:
    """The crop of `mode` (graspsim.map_adapter.CROP_MODES: the table square, or `size` native pixels around
    the work area's centre), or one of the same side centred on the object if none of it lies inside."""
    crop = crop_for(obs, size, mode)
    if target_mask[_slice(crop)].any():
        return crop
    rows, cols = np.nonzero(target_mask)
    u0 = int(np.clip(round(cols.mean() - (crop.side - 1) / 2), 0, obs.width - crop.side))
    v0 = int(np.clip(round(rows.mean() - (crop.side - 1) / 2), 0, obs.height - crop.side))
    return Crop(u0, v0, crop.side, size)


def sample_nearest(image: np.ndarray, crop: Crop) -> np.ndarray:
    """The crop at the network's size, each network pixel taking the observation pixel its centre maps to
    (Crop.to_observation, rounded), so a network pixel and the grasp decoded on it see the same pixel."""
    u, v = crop.to_observation(np.arange(crop.size)[:, None], np.arange(crop.size)[None, :])
    h, w = image.shape[:2]
    return image[np.clip(np.rint(v), 0, h - 1).astype(int), np.clip(np.rint(u), 0, w - 1).astype(int)]


def network_input(gray: np.ndarray, depth: np.ndarray, crop: Crop) -> torch.Tensor:
    """[1, 2, S, S]: depth (normalised as graspsim's map networks), then grayscale centred on its mean."""
    g = _crop_resize(gray, crop, cv2.INTER_AREA)
    d = sample_nearest(depth, crop)
    x = np.stack([normalise_depth(d), g - g.mean()])[None]
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))


def network_mask(target_mask: np.ndarray, crop: Crop) -> np.ndarray:
    """The object's network pixels (sample_nearest), so a grasp decoded on one lands on the object; any
    coverage counts for an object too thin to hold a pixel centre."""
    on = sample_nearest(target_mask, crop)
    if on.any():
        # a grasp centre belongs inside the object: off its rim, where a seam pixel of a touching
        # neighbour may have joined the cluster (the colour is median-filtered)
        inner = ndimage.binary_erosion(on, iterations=2)
        return inner if inner.any() else on
    m = target_mask[_slice(crop)].astype(np.float32)
    return cv2.resize(m, (crop.size, crop.size), interpolation=cv2.INTER_AREA) > 0


def decode_on_target(
    q: np.ndarray,
    cos2: np.ndarray,
    sin2: np.ndarray,
    width: np.ndarray,
    height: np.ndarray,
    on_target: np.ndarray,
    k: int = 1,
) -> list[TargetGrasp]:
    """The k best grasps with their centre on the object: graspsim's map filtering, Q peaks over on_target only."""
    if not on_target.any():
        raise ValueError("the target has no pixel at the network input")
    q_f, angle, width_f = filter_maps(q, cos2, sin2, width)
    height_f = ndimage.gaussian_filter(np.asarray(height, dtype=np.float64) * WIDTH_UNIT_PX, 1.0)
    q_on = np.where(on_target, q_f, -np.inf)
    return [
        TargetGrasp(
            r,
            c,
            wrap_angle(float(angle[r, c])),
            max(float(width_f[r, c]), 0.0),
            max(float(height_f[r, c]), 0.0),
            float(q_f[r, c]),
        )
        for r, c in find_peaks(q_on, k)
    ]


def _slice(crop: Crop) -> tuple[slice, slice]:
    return np.s_[crop.v0 : crop.v0 + crop.side, crop.u0 : crop.u0 + crop.side]


def _crop_resize(image: np.ndarray, crop: Crop, interpolation: int) -> np.ndarray:
    return cv2.resize(image[_slice(crop)], (crop.size, crop.size), interpolation=interpolation)


# ---- the policy -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Prepared:
    """Everything predict() computes before the network: for inspection and tests."""

    cls: str
    selection: InstanceSelection
    crop: Crop
    x: torch.Tensor
    on_target: np.ndarray


class TargetGraspPolicy:
    """Grasp an object of meta['target_class']: class mask, K-means instance, masked DrGNet (Algorithm 1)."""

    inputs = "rgbd"  # the segmenter and the K-means point cloud read colour, DrGNet gray + depth

    def __init__(
        self,
        grasp_net: torch.nn.Module,
        segmenter: torch.nn.Module | None = None,
        classes: Sequence[str] | None = None,
        oracle_mask: bool = False,
        input_size: int = 300,
        name: str = "drgnet",
        top_k: int = 1,
        config: TargetConfig = DEFAULT_TARGET_CONFIG,
        crop: str = "table",
    ) -> None:
        self.crop = check_crop_mode(crop)  # DrGNet's input crop; the segmenter keeps its own (segmenter_size)
        if not oracle_mask and segmenter is None:
            raise ValueError("without oracle_mask the policy needs a segmenter to find the target class")
        self.grasp_net = grasp_net.eval()
        self.segmenter = None if segmenter is None else segmenter.eval()
        self.classes = tuple(classes) if classes is not None else (() if oracle_mask else default_classes())
        if self.segmenter is not None and self.classes and self.classes[0] != BACKGROUND:
            raise ValueError(f"classes must start with {BACKGROUND!r} (class 0), got {self.classes[0]!r}")
        self.oracle_mask = bool(oracle_mask)
        self.input_size = int(input_size)
        self.name = name
        self.top_k = int(top_k)
        self.config = config
        # target_class: the observation's meta["target_class"] names the class to grasp (the target rule's
        # `class:FAMILY`, or else the family of the attempt's target); any object of that class counts
        self.needs = frozenset({"rgb", "depth", "target_class"} | ({"mask"} if oracle_mask else set()))

    def class_mask(self, obs: Observation, cls: str) -> np.ndarray:
        if self.oracle_mask:
            return oracle_class_mask(obs, cls)
        assert self.segmenter is not None
        return segmenter_class_mask(self.segmenter, obs, cls, self.classes, self.config.segmenter_size)

    def prepare(self, obs: Observation) -> Prepared:
        cls = target_class(obs)
        mask = self.class_mask(obs, cls)
        if not mask.any():
            raise ValueError(f"no pixel of the target class {cls!r} is visible")
        rng = np.random.default_rng(int(obs.meta.get("rng_seed", 0)))
        selection = isolate_instance(obs, mask, rng, self.config)
        gray, depth = masked_images(obs, selection.target_mask, self.config.g_o, self.config.d_o)
        crop = target_crop(obs, selection.target_mask, self.input_size, self.crop)
        x = network_input(gray, depth, crop)
        return Prepared(cls, selection, crop, x, network_mask(selection.target_mask, crop))

    def predict(self, obs: Observation) -> list[GraspPrediction]:
        prepared = self.prepare(obs)
        with torch.no_grad():
            maps = [o[0, 0].detach().cpu().numpy() for o in self.grasp_net(prepared.x)]
        crop = prepared.crop
        out = []
        for g in decode_on_target(*maps, prepared.on_target, k=self.top_k):
            u, v = crop.to_observation(g.row, g.col)
            out.append(GraspPrediction(u, v, g.angle, g.width_px * crop.scale, g.quality, g.height_px * crop.scale))
        return out
