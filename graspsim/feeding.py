"""How a map network is fed and read: every convention that decides its physical score, declared once.

A network trained elsewhere (on Cornell or Jacquard) was fed by its authors' code, and graspsim cannot see which
conventions that code used: the channel order, which way a positive angle turns, whether the angle is the
closing direction or the jaws' axis, the width's unit, z-depth or Euclidean range, hole filling, the
normalisation, the crop and the scale of the training images.  Each one left at graspsim's default when the
network wanted the other costs points (the authors' Cornell GR-ConvNet: 41 % with graspsim's channel order, 48 %
with its angle sign, 73 % fed as its authors fed it) without any error.  A `Feed` names all of them; a profile
bundles a reference pipeline's, each value with where in that code it comes from.

Declared the ways a network file is declared (graspsim.policy: `--policy-arg`, a `graspsim.json` inside the file,
a sidecar, module attributes) under the keys of FEED_KEYS; `profile=NAME` supplies every key not declared.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

INPUT_KINDS = ("depth", "rgb", "rgbd")
CHANNEL_ORDERS = ("rgb-first", "depth-first")  # graspsim's own networks: RGB then depth; GR-ConvNet's: depth first
# "y-down": positive turns from the image's x axis towards its y axis (rows down), graspsim's convention;
# "y-up": anticlockwise as the image is displayed, the Cornell reference code's arctan2(-dy, dx)
ANGLE_DIRECTIONS = ("y-down", "y-up")
ANGLE_MEASURES = ("closing", "jaw-axis")  # the direction the jaws close along (Cornell's width edge), or across it
DEPTH_KINDS = ("z", "range")  # z along the optical axis (graspsim's Observation), or Euclidean range (Cornell)
HOLE_FILLINGS = ("inpaint", "none")  # OpenCV Navier-Stokes inpainting of missing readings, or zeros left
DEPTH_NORMS = ("mean-clip", "none")  # minus the crop's mean, clipped to [-1, 1] (both reference codes), or metres
# "table": the table square resized to the input (graspsim's own networks); "native": the input side at the
# training scale around the work area's centre; "object": the same window centred on what stands above the desk
# (found from depth); "tiles": such windows tiled over the work area, the best peak winning
CROP_MODES = ("table", "native", "object", "tiles")
MAX_INPUT_SIZE = 2048

FEED_KEYS = (
    "input",
    "size",
    "channels",
    "angle",
    "angle_of",
    "width_unit",
    "depth",
    "holes",
    "depth_norm",
    "rgb_centred",
    "crop",
    "scale",
)
PROFILE_KEY = "profile"

CHOICES: dict[str, tuple[str, ...]] = {
    "input": INPUT_KINDS,
    "channels": CHANNEL_ORDERS,
    "angle": ANGLE_DIRECTIONS,
    "angle_of": ANGLE_MEASURES,
    "depth": DEPTH_KINDS,
    "holes": HOLE_FILLINGS,
    "depth_norm": DEPTH_NORMS,
    "crop": CROP_MODES,
}
MEANING: dict[str, str] = {
    "input": "the images fed: depth, rgb or rgbd",
    "size": "the input side S in pixels",
    "channels": "the RGB-D channel order: graspsim's rgb-first, GR-ConvNet's depth-first",
    "angle": "which way a positive angle turns: y-down towards the image's rows (graspsim), y-up anticlockwise"
    " as displayed (the Cornell reference code)",
    "angle_of": "what the angle measures: the jaws' closing direction, or their jaw-axis across it",
    "width_unit": "pixels of the network input per unit of the width map (150 in both reference codes)",
    "depth": "z along the optical axis, or Euclidean range as Cornell's depth images hold it",
    "holes": "missing readings inpainted (Navier-Stokes, as both reference codes) or left as none",
    "depth_norm": "mean-clip: minus the crop's mean, clipped to [-1, 1]; none: metres",
    "rgb_centred": "RGB /255 then minus its mean (true) or left in [0, 1] (false)",
    "crop": "the window the network sees",
    "scale": "millimetres per pixel at the desk in the training images (none: the camera's own pixels)",
}


class FeedError(ValueError):
    """A declared value that is not one of its key's; the message names the key, the value and where."""


@dataclass(frozen=True)
class Feed:
    """Every convention between an observation and a map network's input and output (module docstring).

    scale_mm: millimetres of desk per pixel of the images the network was trained on; the native, object and
    tiles crops cut a window of size * scale_mm of desk and resize it to size.  None cuts `size` of the
    camera's own pixels unresized (scale 1), the table crop ignores it."""

    input: str = "depth"
    size: int = 224
    channels: str = "rgb-first"
    angle: str = "y-down"
    angle_of: str = "closing"
    width_unit: float = 150.0
    depth: str = "z"
    holes: str = "inpaint"
    depth_norm: str = "mean-clip"
    rgb_centred: bool = True
    crop: str = "table"
    scale_mm: float | None = None

    def __post_init__(self) -> None:
        for key, choices in CHOICES.items():
            value = getattr(self, key)
            if not isinstance(value, str) or value not in choices:
                raise FeedError(f"{key} = {value!r} must be one of {', '.join(choices)} ({MEANING[key]})")
        if isinstance(self.size, bool) or not isinstance(self.size, int) or not 8 <= self.size <= MAX_INPUT_SIZE:
            raise FeedError(f"size = {self.size!r} must be an integer side in pixels, 8 to {MAX_INPUT_SIZE}")
        if not isinstance(self.rgb_centred, bool):
            raise FeedError(f"rgb_centred = {self.rgb_centred!r} must be true or false")
        if not _positive(self.width_unit):
            raise FeedError(f"width_unit = {self.width_unit!r} must be a positive number ({MEANING['width_unit']})")
        if self.scale_mm is not None and not (_positive(self.scale_mm) and self.scale_mm <= 100):
            raise FeedError(f"scale = {self.scale_mm!r} must be millimetres per pixel in (0, 100], or none")

    def declared(self) -> dict[str, Any]:
        """The feed as its declaration keys (FEED_KEYS), as graspsim.json or a --policy-arg would give them."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "scale_mm"}
        out["scale"] = self.scale_mm
        return out

    def to_image_angle(self, angle: float) -> float:
        """A network's decoded angle (its own convention) as graspsim's: the closing direction, towards image y."""
        if self.angle_of == "jaw-axis":
            angle += math.pi / 2
        if self.angle == "y-up":
            angle = -angle
        return 0.5 * math.atan2(math.sin(2 * angle), math.cos(2 * angle))

    def summary(self) -> str:
        """One line for a run's header."""
        scale = "camera pixels" if self.scale_mm is None else f"{self.scale_mm:g} mm/px"
        order = f" {self.channels}" if self.input == "rgbd" else ""
        return (
            f"{self.input}{order} {self.size} px, crop {self.crop} at {scale}, angle {self.angle} {self.angle_of},"
            f" width x{self.width_unit:g}, depth {self.depth} ({self.holes}, {self.depth_norm})"
        )


def _positive(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0


GRASPSIM_FEED = Feed()


@dataclass(frozen=True)
class Profile:
    """A reference pipeline's feed, with where in its code (or measurement) each value comes from."""

    name: str
    feed: Feed
    description: str
    sources: Mapping[str, str] = field(default_factory=dict)


# Where the reference code states a value, the source names the file and function.  Neither code states the
# training images' scale (a 300 px Cornell crop holds about 0.3 m of table: about 1.0 mm per pixel, zoomed by
# 0.5-1.0 in training), and the probe bars' openings cannot pick it (Cornell's rectangles are drawn wider than the
# objects, so the opening never falls to an object's width at a usable scale).  It is measured on the authors'
# network (experiments/results/feed-scale): household30 at normal light is flat from 0.8 to 2.0 mm per network
# pixel and falls below; at normal, B and D together, on seed 1 (scenes other than the published seed 0's), 1.4 mm
# scored 397 of 600, 1.0 mm 372 and 2.0 mm 373, 1.4 best or level at every light.
CORNELL_SCALE_MM = 1.4
# what both reference Cornell pipelines share (GR-ConvNet's code grew from GG-CNN's): each profile adds its input
CORNELL_FEED = Feed(
    angle="y-up",
    angle_of="closing",
    width_unit=150.0,
    depth="range",
    holes="inpaint",
    depth_norm="mean-clip",
    rgb_centred=True,
    crop="object",
    scale_mm=CORNELL_SCALE_MM,
)

PROFILES: dict[str, Profile] = {
    p.name: p
    for p in (
        Profile(
            "graspsim",
            GRASPSIM_FEED,
            "graspsim's own networks: trained on graspsim's renders through the table crop",
            {key: "graspsim.map_adapter (DESIGN.md section 3)" for key in FEED_KEYS},
        ),
        Profile(
            "grconvnet-cornell",
            replace(CORNELL_FEED, input="rgbd", size=224, channels="depth-first"),
            "GR-ConvNet as its authors trained it on Cornell (Kumra, Joshi, Sahin, IROS 2020; skumra/robotic-grasping)",
            {
                "input": "inference/models/grconvnet3.py GenerativeResnet(input_channels=4) for RGB-D",
                "size": "train_network.py --input-size 224 (CornellDataset output_size)",
                "channels": "utils/data/grasp_data.py GraspDatasetBase.__getitem__: np.concatenate((depth, rgb))",
                "angle": "utils/dataset_processing/grasp.py GraspRectangle.angle: arctan2(-dy, dx), y up",
                "angle_of": "utils/dataset_processing/grasp.py: the rectangle's width edge, the jaws' closing",
                "width_unit": "post_process.py post_process_output: width * 150.0",
                "depth": "utils/dataset_processing/image.py DepthImage.from_pcd: sqrt(x^2 + y^2 + z^2)",
                "holes": "utils/dataset_processing/image.py DepthImage.inpaint: cv2.inpaint(..., cv2.INPAINT_NS)",
                "depth_norm": "utils/dataset_processing/image.py DepthImage.normalise: clip(img - mean, -1, 1)",
                "rgb_centred": "utils/dataset_processing/image.py Image.normalise: img / 255 - mean",
                "crop": "utils/data/cornell_data.py CornellDataset._get_crop_attrs: centred on the grasps' centre",
                "scale": "not stated (Cornell's pixels are about 1.0 mm of table, zoomed 0.5-1.0 by grasp_data.py"
                " random_zoom): measured on the authors' network, experiments/results/feed-scale",
            },
        ),
        Profile(
            "ggcnn-cornell",
            replace(CORNELL_FEED, input="depth", size=300),
            "GG-CNN as its authors trained it on Cornell (Morrison, Corke, Leitner, RSS 2018; dougsm/ggcnn)",
            {
                "input": "models/ggcnn.py GGCNN(input_channels=1): depth only",
                "size": "train_ggcnn.py --input-size 300 (CornellDataset output_size)",
                "channels": "depth only: no order",
                "angle": "utils/dataset_processing/grasp.py GraspRectangle.angle: arctan2(-dy, dx), y up",
                "angle_of": "utils/dataset_processing/grasp.py: the rectangle's width edge, the jaws' closing",
                "width_unit": "models/common.py post_process_output: width_img * 150.0",
                "depth": "utils/dataset_processing/image.py DepthImage.from_pcd: sqrt(x^2 + y^2 + z^2)",
                "holes": "utils/dataset_processing/image.py DepthImage.inpaint: cv2.inpaint(..., cv2.INPAINT_NS)",
                "depth_norm": "utils/dataset_processing/image.py DepthImage.normalise: clip(img - mean, -1, 1)",
                "rgb_centred": "depth only: not used",
                "crop": "utils/data/cornell_data.py CornellDataset._get_crop_attrs: centred on the grasps' centre",
                "scale": "not stated: as measured on GR-ConvNet, trained on the same images"
                " (experiments/results/feed-scale)",
            },
        ),
    )
}


def profile(name: object) -> Profile:
    """The profile of that name, or a FeedError listing the profiles there are."""
    if not isinstance(name, str) or name not in PROFILES:
        raise FeedError(f"profile = {name!r} is not a profile; there are: {', '.join(PROFILES)}")
    return PROFILES[name]


def _parsed(key: str, value: Any) -> Any:
    """A declared value as the Feed field takes it (a --policy-arg's text, JSON's numbers and nulls)."""
    if key == "scale":
        if value is None or (isinstance(value, str) and value.lower() in ("none", "native", "camera")):
            return None
        return value
    if key == "width_unit" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def feed_from(declared: Mapping[str, tuple[Any, str]], default: Feed = GRASPSIM_FEED) -> tuple[Feed, dict[str, str]]:
    """The Feed that `declared` ({key: (value, where it was declared)}, first found already chosen) asks for:
    its profile's values where it names one, else `default`'s, under every key it declares.  Returns the feed
    and, per key, where its value came from; a bad value raises FeedError naming the key, value and where."""
    base, base_source = default, "by default (graspsim's own networks' feed)"
    if PROFILE_KEY in declared:
        value, where = declared[PROFILE_KEY]
        try:
            base = profile(value).feed
        except FeedError as exc:
            raise FeedError(f"{exc} ({where})") from None
        base_source = f"profile {value} ({where})"
    sources = {key: base_source for key in FEED_KEYS}
    changes: dict[str, Any] = {}
    for key in FEED_KEYS:
        if key in declared:
            value, where = declared[key]
            changes["scale_mm" if key == "scale" else key] = _parsed(key, value)
            sources[key] = where
    try:
        return replace(base, **changes), sources
    except FeedError as exc:
        key = str(exc).split(" ", 1)[0]
        raise FeedError(f"{exc} ({sources.get(key, 'declared')})") from None
    except TypeError as exc:  # a value of a type no field takes (a list, say)
        raise FeedError(f"{exc}") from None


__all__ = [
    "ANGLE_DIRECTIONS",
    "ANGLE_MEASURES",
    "CHANNEL_ORDERS",
    "CROP_MODES",
    "DEPTH_KINDS",
    "DEPTH_NORMS",
    "FEED_KEYS",
    "HOLE_FILLINGS",
    "INPUT_KINDS",
    "PROFILES",
    "PROFILE_KEY",
    "Feed",
    "FeedError",
    "Profile",
    "feed_from",
    "profile",
]
