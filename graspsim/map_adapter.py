"""The map adapter: one implementation that feeds any map network and decodes its output.

A map network has forward(x) -> (q, cos 2θ, sin 2θ, width), each [B, 1, S, S] (DESIGN.md section 3).  How it
is fed is a graspsim.feeding.Feed (channel order, angle convention, width unit, depth kind, hole filling,
normalisation, crop and the training images' scale).  The adapter crops the observation (CROP_MODES: "table",
the largest square around the table resized to S; "native", S pixels at the training scale around the work
area's centre; "object", the same window centred on what stands above the desk, found from depth; "tiles",
such windows over the whole work area, the best peak winning), normalises each modality, runs the module in
eval mode under no_grad, post-processes the maps (decode_maps), turns the angle into graspsim's convention and
maps the grasps back to observation pixels, each carrying the window the network saw.

Public for policy writers who feed a network of their own: the crop, the normalisation, the input tensor, and
the map post-processing (filter_maps, find_peaks, decode_maps, WIDTH_UNIT_PX) that a custom decoder reuses.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from graspsim.errors import PolicyError
from graspsim.feeding import CROP_MODES, INPUT_KINDS, Feed
from graspsim.grasp import WIDTH_UNIT_PX, GraspPrediction, MapGrasp, decode_maps, filter_maps, find_peaks
from graspsim.sensors.observation import Observation
from graspsim.toolkit import workspace_box
from graspsim.world import square_side_px

__all__ = [
    "CROP_MODES",
    "INPUT_KINDS",
    "WIDTH_UNIT_PX",
    "Crop",
    "Desk",
    "Feed",
    "MapGrasp",
    "MapNetworkPolicy",
    "check_crop_mode",
    "crop_for",
    "crops_for",
    "decode_maps",
    "desk_plane",
    "feed_input",
    "filter_maps",
    "find_peaks",
    "images_needed",
    "native_crop",
    "normalise_depth",
    "normalise_rgb",
    "prepare_input",
    "range_depth",
    "standing_centre",
    "table_crop",
]

# what stands this far above the fitted desk counts as an object for the "object" crop: about 5 sigma of the
# overhead ToF's depth noise at 0.7 m, and lower than the flattest household object (a table knife)
STANDING_HEIGHT_M = 0.006
MIN_STANDING_PX = 20  # a smaller blob above the desk is noise, not an object
DESK_FIT_STEP_PX = 4  # the desk plane is fitted on every 4th pixel of the work area: ample for three unknowns


@dataclass(frozen=True)
class Crop:
    """A square crop of the observation and its scale to the network input."""

    u0: int
    v0: int
    side: int
    size: int

    @property
    def scale(self) -> float:
        """Observation pixels per network pixel."""
        return self.side / self.size

    def cut(self, array: np.ndarray, interpolation: int) -> np.ndarray:
        """The crop's window of an observation-sized array, resized to size x size: what the network sees of it
        (prepare_input feeds images through this; training targets are cut the same way, so they line up).  A
        window reaching past the image's border (a re-render's view_px) gets the border's pixels repeated."""
        h, w = array.shape[:2]
        u0, v0, u1, v1 = self.u0, self.v0, self.u0 + self.side, self.v0 + self.side
        pads = (max(0, -v0), max(0, v1 - h), max(0, -u0), max(0, u1 - w))
        if any(pads):
            array = cv2.copyMakeBorder(np.ascontiguousarray(array), *pads, cv2.BORDER_REPLICATE)
            u0, v0, u1, v1 = u0 + pads[2], v0 + pads[0], u1 + pads[2], v1 + pads[0]
        window = np.ascontiguousarray(array[v0:v1, u0:u1])
        return cv2.resize(window, (self.size, self.size), interpolation=interpolation)

    def fits(self, width: int, height: int) -> bool:
        """Whether the window lies wholly inside a width x height image."""
        return self.u0 >= 0 and self.v0 >= 0 and self.u0 + self.side <= width and self.v0 + self.side <= height

    def to_observation(self, row: float, col: float) -> tuple[float, float]:
        # pixel centres: network pixel c covers observation [u0 + c*s, u0 + (c+1)*s)
        s = self.scale
        return self.u0 + (col + 0.5) * s - 0.5, self.v0 + (row + 0.5) * s - 0.5


def table_crop(obs: Observation, size: int) -> Crop:
    """The largest square around the table that fits the image (the image centre without workspace_px); a
    closed-loop re-render's meta["view_px"] instead: the desk at the first observation's scale, reaching past the
    image's border where the wrist camera has come near (Crop.cut repeats the border there)."""
    h, w = obs.height, obs.width
    if "view_px" in obs.meta:
        u_min, v_min, u_max, v_max = obs.meta["view_px"]
        side = max(8, int(round(u_max - u_min)) + 1)
        return Crop(int(round(u_min)), int(round(v_min)), side, size)
    if "workspace_px" in obs.meta:
        u_min, v_min, u_max, v_max = obs.meta["workspace_px"]
        side = square_side_px(obs.meta["workspace_px"], w, h)
        cu, cv = 0.5 * (u_min + u_max), 0.5 * (v_min + v_max)
    else:
        side, cu, cv = max(8, min(h, w)), 0.5 * (w - 1), 0.5 * (h - 1)
    u0 = int(np.clip(round(cu - (side - 1) / 2), 0, w - side))
    v0 = int(np.clip(round(cv - (side - 1) / 2), 0, h - side))
    return Crop(u0, v0, side, size)


def _work_area_centre(obs: Observation) -> tuple[float, float]:
    """(u, v) of the work area's centre: meta["workspace_px"]'s box centre, else the image centre."""
    if "workspace_px" in obs.meta:
        u_min, v_min, u_max, v_max = obs.meta["workspace_px"]
        return 0.5 * (u_min + u_max), 0.5 * (v_min + v_max)
    return 0.5 * (obs.width - 1), 0.5 * (obs.height - 1)


def _window_at(obs: Observation, cu: float, cv: float, side: int, size: int) -> Crop:
    """A side x side window centred on (cu, cv), shifted into the image where it fits (else centred there: Crop.cut
    repeats the border), resized to size."""
    h, w = obs.height, obs.width
    u0 = round(cu - (side - 1) / 2)
    v0 = round(cv - (side - 1) / 2)
    u0 = int(np.clip(u0, 0, w - side)) if side <= w else int(round((w - side) / 2))
    v0 = int(np.clip(v0, 0, h - side)) if side <= h else int(round((h - side) / 2))
    return Crop(u0, v0, side, size)


@dataclass(frozen=True)
class Desk:
    """The desk's plane in the image, fitted to depth alone: inverse depth is linear in (u, v) for any plane
    seen through a pinhole, so 1 / z = a u + b v + c holds across the whole desk whatever the camera's tilt."""

    a: float
    b: float
    c: float

    def depth_at(self, u: np.ndarray | float, v: np.ndarray | float) -> np.ndarray | float:
        return 1.0 / np.maximum(self.a * np.asarray(u) + self.b * np.asarray(v) + self.c, 1e-6)


def _work_box(obs: Observation) -> tuple[int, int, int, int]:
    """The work area's pixel box (u0, v0, u1, v1), exclusive ends; the whole image without workspace_px."""
    u_min, v_min, u_max, v_max = workspace_box(obs)  # clipped to the image, inclusive
    return int(u_min), int(v_min), int(u_max) + 1, int(v_max) + 1


def desk_plane(obs: Observation) -> Desk | None:
    """The desk under the work area from depth (never from ground truth): a least-squares plane in inverse depth,
    refitted three times on the points within a few millimetres of it, so objects standing on it drop out.
    None where too few pixels have a reading."""
    u0, v0, u1, v1 = _work_box(obs)
    vv, uu = np.mgrid[v0:v1:DESK_FIT_STEP_PX, u0:u1:DESK_FIT_STEP_PX]
    z = obs.depth[vv, uu].astype(np.float64)
    keep = z > 0
    if keep.sum() < 50:
        return None
    uu, vv, w = uu[keep].astype(np.float64), vv[keep].astype(np.float64), 1.0 / z[keep]
    inliers = np.ones(w.shape, dtype=bool)
    tolerance = 0.003 * float(np.median(w)) ** 2  # 3 mm of depth, in inverse depth
    coef = np.zeros(3)
    for _ in range(4):
        design = np.stack([uu[inliers], vv[inliers], np.ones(int(inliers.sum()))], axis=1)
        coef = np.linalg.lstsq(design, w[inliers], rcond=None)[0]
        residual = w - (coef[0] * uu + coef[1] * vv + coef[2])
        inliers = np.abs(residual) < (tolerance if _ else 4 * tolerance)
        if inliers.sum() < 30:
            break
    return Desk(float(coef[0]), float(coef[1]), float(coef[2]))


def standing_centre(obs: Observation, desk: Desk | None = None) -> tuple[float, float] | None:
    """(u, v): the centroid of the largest blob standing at least STANDING_HEIGHT_M above the desk inside the work
    area, from depth alone (the "object" crop centres on it, as the Cornell crops centre on the object's grasps);
    None where nothing stands there."""
    desk = desk if desk is not None else desk_plane(obs)
    if desk is None:
        return None
    u0, v0, u1, v1 = _work_box(obs)
    z = obs.depth[v0:v1, u0:u1]
    vv, uu = np.mgrid[v0:v1, u0:u1]
    above = (z > 0) & (desk.depth_at(uu, vv) - z > STANDING_HEIGHT_M)
    above = cv2.morphologyEx(above.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    count, _, stats, centroids = cv2.connectedComponentsWithStats(above, connectivity=8)
    if count < 2:
        return None
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[best, cv2.CC_STAT_AREA] < MIN_STANDING_PX:
        return None
    return float(centroids[best][0] + u0), float(centroids[best][1] + v0)


def desk_mm_per_px(obs: Observation, u: float, v: float, desk: Desk | None = None) -> float:
    """Millimetres of desk per image pixel at (u, v): the desk's depth there over the focal length (the camera's
    z-depth of the fitted desk; without one, the median reading)."""
    desk = desk if desk is not None else desk_plane(obs)
    if desk is not None:
        z = float(desk.depth_at(u, v))
    else:
        valid = obs.depth[obs.depth > 0]
        z = float(np.median(valid)) if valid.size else 1.0
    return 1000.0 * z / float(obs.K[0, 0])


def window_side(obs: Observation, feed: Feed, u: float, v: float, desk: Desk | None = None) -> int:
    """The window's side in observation pixels: feed.size at the training scale (feed.scale_mm of desk per
    network pixel), or feed.size camera pixels where the feed states no scale."""
    if feed.scale_mm is None:
        return int(feed.size)
    return max(8, int(round(feed.size * feed.scale_mm / desk_mm_per_px(obs, u, v, desk))))


def native_crop(obs: Observation, size: int, feed: Feed | None = None) -> Crop:
    """A window around the work area's centre: `size` native pixels, clipped into the image and never resized
    (scale 1), the reference Cornell pipelines' crop (GG-CNN 300 px, GR-ConvNet 224 px); with a feed that states
    its training scale, the window holding that much desk, resized to size."""
    h, w = obs.height, obs.width
    size = int(size)
    cu, cv = _work_area_centre(obs)
    if feed is not None and feed.scale_mm is not None:
        return _window_at(obs, cu, cv, window_side(obs, feed, cu, cv), size)
    if not 8 <= size <= min(h, w):
        raise ValueError(
            f"a native crop of {size} px does not fit the {w} x {h} observation: it takes that many image pixels"
            f" unresized, so the input side must be 8 to {min(h, w)}; use crop 'table' to resize the table square"
        )
    return _window_at(obs, cu, cv, size, size)


def object_crop(obs: Observation, feed: Feed) -> Crop:
    """The training-scale window centred on what stands above the desk (standing_centre, from depth), so the object
    is never outside what the network sees; the work area's centre where nothing stands."""
    desk = desk_plane(obs)
    centre = standing_centre(obs, desk) or _work_area_centre(obs)
    return _window_at(obs, *centre, window_side(obs, feed, *centre, desk), feed.size)


def tile_crops(obs: Observation, feed: Feed) -> list[Crop]:
    """Training-scale windows covering the whole work area, overlapping by half a window: each is fed, and the
    best peak of all wins (for piles, where no one centre shows every object)."""
    desk = desk_plane(obs)
    u0, v0, u1, v1 = _work_box(obs)
    side = window_side(obs, feed, 0.5 * (u0 + u1), 0.5 * (v0 + v1), desk)

    def centres(lo: int, hi: int) -> list[float]:
        span = hi - lo
        if span <= side:
            return [0.5 * (lo + hi - 1)]
        n = int(math.ceil((span - side) / (side / 2))) + 1
        first, last = lo + (side - 1) / 2, hi - 1 - (side - 1) / 2
        return [first + (last - first) * k / (n - 1) for k in range(n)]

    return [_window_at(obs, cu, cv, side, feed.size) for cv in centres(v0, v1) for cu in centres(u0, u1)]


def check_crop_mode(mode: object) -> str:
    """The crop mode, or a ValueError naming the value and the modes there are."""
    if not isinstance(mode, str) or mode not in CROP_MODES:
        raise ValueError(f"crop must be one of {', '.join(map(repr, CROP_MODES))}, got {mode!r}")
    return mode


def crops_for(obs: Observation, feed: Feed) -> list[Crop]:
    """The windows the feed's crop cuts (one, or the tiles)."""
    if feed.crop == "tiles":
        return tile_crops(obs, feed)
    if feed.crop == "object":
        return [object_crop(obs, feed)]
    if feed.crop == "native":
        return [native_crop(obs, feed.size, feed)]
    return [table_crop(obs, feed.size)]


def crop_for(obs: Observation, size: int, mode: str = "table") -> Crop:
    """The crop of `mode` (CROP_MODES) for a network input of side `size`, in camera pixels ("tiles" gives
    several windows: crops_for)."""
    if check_crop_mode(mode) == "tiles":
        raise ValueError("crop 'tiles' cuts several windows: only the map adapter (crops_for) feeds them")
    if mode == "native":
        return native_crop(obs, size)
    return crops_for(obs, Feed(size=int(size), crop=mode))[0]


def fill_depth_holes(depth: np.ndarray) -> np.ndarray:
    """Missing readings (0) filled by Navier-Stokes inpainting, on depth scaled into [0, 1] as OpenCV needs."""
    d = depth.astype(np.float32)
    missing = (d <= 0).astype(np.uint8)
    if not missing.any():
        return d
    valid = d[missing == 0]
    fill = float(np.median(valid)) if valid.size else 0.0
    scale = max(float(np.abs(d).max()), 1e-6)
    d_scaled = np.where(missing == 1, fill, d) / scale
    return cv2.inpaint(d_scaled.astype(np.float32), missing, 1, cv2.INPAINT_NS) * scale


def normalise_depth(depth: np.ndarray, fill_holes: bool = True, centre_clip: bool = True) -> np.ndarray:
    """Missing readings filled by inpainting, then mean-subtracted and clipped to [-1, 1] (GG-CNN, GR-ConvNet);
    either step can be left out (Feed.holes, Feed.depth_norm)."""
    d = fill_depth_holes(depth) if fill_holes else depth.astype(np.float32)
    return np.clip(d - d.mean(), -1.0, 1.0) if centre_clip else d


def range_depth(obs: Observation) -> np.ndarray:
    """Euclidean range from the camera, sqrt(x^2 + y^2 + z^2), of every reading (0 stays 0): what Cornell's depth
    images hold (made from its point clouds), where graspsim's Observation holds z along the optical axis."""
    h, w = obs.depth.shape
    K = obs.K
    x = (np.arange(w, dtype=np.float32) - K[0, 2]) / K[0, 0]
    y = (np.arange(h, dtype=np.float32) - K[1, 2]) / K[1, 1]
    stretch = np.sqrt(1.0 + x[None, :] ** 2 + y[:, None] ** 2).astype(np.float32)
    return obs.depth.astype(np.float32) * stretch


def normalise_rgb(rgb: np.ndarray, centre: bool = True) -> np.ndarray:
    """[0, 1], then centred on the image mean (channels first).  A network that must see how bright the
    scene is (LAH-Net's illumination gate) takes it uncentred and centres it itself."""
    x = rgb.astype(np.float32) / 255.0
    return ((x - x.mean()) if centre else x).transpose(2, 0, 1)


def images_needed(kind: str) -> frozenset[str]:
    """What an observation must carry for a network fed `kind` input."""
    if kind not in INPUT_KINDS:
        raise ValueError(f"input kind must be one of {INPUT_KINDS}, got {kind!r}")
    return frozenset({"rgb", "depth"} if kind == "rgbd" else {kind})


def feed_input(obs: Observation, feed: Feed, crop: Crop, depth: np.ndarray | None = None) -> torch.Tensor:
    """The network's input [1, C, S, S] for one window, fed as `feed` says.  depth: the observation's depth in the
    feed's kind, where the caller computed it once for several windows."""
    channels = []
    if feed.input in ("rgb", "rgbd"):
        channels.append(normalise_rgb(crop.cut(obs.rgb, cv2.INTER_AREA), feed.rgb_centred))
    if feed.input in ("depth", "rgbd"):
        if depth is None:
            depth = range_depth(obs) if feed.depth == "range" else obs.depth
        d = normalise_depth(crop.cut(depth, cv2.INTER_NEAREST), feed.holes == "inpaint", feed.depth_norm == "mean-clip")
        channels.append(d[None])
    if feed.input == "rgbd" and feed.channels == "depth-first":
        channels.reverse()
    x = np.concatenate(channels, axis=0)[None]
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))


def prepare_input(
    obs: Observation, kind: str, size: int, centre_rgb: bool = True, crop: str = "table"
) -> tuple[torch.Tensor, Crop]:
    """The network's input tensor [1, C, size, size] for `kind` input, cut by the `crop` mode, and that Crop:
    graspsim's own feed (RGB then depth, z-depth), as its networks are trained."""
    if kind not in INPUT_KINDS:
        raise ValueError(f"input kind must be one of {INPUT_KINDS}, got {kind!r}")
    window = crop_for(obs, size, crop)
    return feed_input(obs, Feed(input=kind, size=int(size), rgb_centred=centre_rgb, crop=crop), window), window


def _in_eval_mode(module: torch.nn.Module) -> torch.nn.Module:
    """module.eval(); a torch.export program's module() has no train/eval switch (the mode it was exported
    in is baked into its graph), so it is taken as it is."""
    try:
        return module.eval()
    except NotImplementedError:
        return module


class MapNetworkPolicy:
    """Any map network as a graspsim policy.

    feed: every convention of its input and output (graspsim.feeding.Feed); without one, graspsim's own feed of
    `input_kind` at `input_size` with `rgb_centred` and `crop`.  rgb_centred None reads the module's
    `graspsim_rgb_centred` attribute (default True).  input_source and crop_source say where the input kind and
    the crop came from, feed_sources where every feed key came from, so the load check can name what to change.
    note: what the load check found that a run's header should say (set by graspsim.policy_check)."""

    def __init__(
        self,
        module: torch.nn.Module,
        input_kind: str = "depth",
        input_size: int = 224,
        name: str = "map-network",
        top_k: int = 1,
        threads: int | None = None,
        rgb_centred: bool | None = None,
        input_source: str = "the caller",
        crop: str = "table",
        crop_source: str = "the caller",
        feed: Feed | None = None,
        feed_sources: Mapping[str, str] | None = None,
    ) -> None:
        if feed is None:
            if rgb_centred is None:
                rgb_centred = bool(getattr(module, "graspsim_rgb_centred", True))
            images_needed(input_kind)  # raises for an unknown kind
            feed = Feed(input=input_kind, size=int(input_size), rgb_centred=rgb_centred, crop=check_crop_mode(crop))
        self.feed = feed
        self.feed_sources = dict(feed_sources or {})
        self.needs = images_needed(feed.input)
        self.crop_source = self.feed_sources.get("crop", crop_source)
        self.inputs = feed.input  # the images the Rig renders for it (a depth network gets no RGB render)
        self.module = _in_eval_mode(module)
        self.input_source = self.feed_sources.get("input", input_source)
        self.name = name
        self.top_k = top_k
        self.note = ""
        if threads is not None:
            torch.set_num_threads(threads)

    @property
    def input_kind(self) -> str:
        return self.feed.input

    @property
    def input_size(self) -> int:
        return self.feed.size

    @property
    def crop(self) -> str:
        return self.feed.crop

    @property
    def centre_rgb(self) -> bool:
        return self.feed.rgb_centred

    def windows(self, obs: Observation) -> list[Crop]:
        """The windows the network is fed for this observation; a native crop too large for the image names what
        chose it."""
        try:
            return crops_for(obs, self.feed)
        except ValueError as exc:
            raise PolicyError(f"{self.name}: {exc} (crop {self.crop!r} from {self.crop_source})") from None

    def network_input(self, obs: Observation) -> tuple[torch.Tensor, Crop]:
        """The tensor forward(x) gets for this observation (the first window's), and the crop it was cut from."""
        crop = self.windows(obs)[0]
        return feed_input(obs, self.feed, crop), crop

    def maps(self, x: torch.Tensor) -> tuple[np.ndarray, ...]:
        with torch.no_grad():
            outputs = self.module(x)
        return tuple(o[0, 0].detach().cpu().numpy() for o in outputs)

    def window_grasps(self, obs: Observation, crop: Crop, depth: np.ndarray | None = None) -> list[GraspPrediction]:
        """The network's grasps in one window, best first, in graspsim's convention and observation pixels."""
        q, cos2, sin2, width = self.maps(feed_input(obs, self.feed, crop, depth))[:4]
        width_factor = self.feed.width_unit / WIDTH_UNIT_PX  # decode_maps reads the width map in units of 150 px
        window = (float(crop.u0), float(crop.v0), float(crop.u0 + crop.side), float(crop.v0 + crop.side))
        out = []
        for g in decode_maps(q, cos2, sin2, width, k=self.top_k):
            u, v = crop.to_observation(g.row, g.col)
            angle = self.feed.to_image_angle(g.angle)
            out.append(GraspPrediction(u, v, angle, g.width_px * width_factor * crop.scale, g.quality, window=window))
        return out

    def predict(self, obs: Observation) -> list[GraspPrediction]:
        crops = self.windows(obs)
        depth = None
        if self.feed.input != "rgb" and self.feed.depth == "range":
            depth = range_depth(obs)  # once for every window
        grasps = [g for crop in crops for g in self.window_grasps(obs, crop, depth)]
        if len(crops) > 1:  # tiles: the best peaks of every window, best first
            grasps.sort(key=lambda g: -g.quality)
        return grasps[: self.top_k]
