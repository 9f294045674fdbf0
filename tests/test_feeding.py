"""The feed contract (graspsim.feeding) and the crops found from depth (graspsim.map_adapter).

Each convention a network trained elsewhere was fed with must reach its input and come back out of its maps as
declared: the channel order, the angle's direction and meaning, the width unit, range depth, and windows that hold
the object, found from depth alone."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from graspsim.feeding import FEED_KEYS, PROFILES, Feed, FeedError, feed_from
from graspsim.map_adapter import (
    MapNetworkPolicy,
    crops_for,
    desk_plane,
    feed_input,
    range_depth,
    standing_centre,
)
from graspsim.sensors.observation import Light, Observation

K = np.array([[504.0, 0.0, 319.5], [0.0, 504.0, 287.5], [0.0, 0.0, 1.0]])
DESK_Z = 0.70


def _observation(box_uv: tuple[int, int] | None = (420, 200), tilt: float = 0.0) -> Observation:
    """A desk 0.70 m below the camera (optionally tilted along u), one 40 x 40 px box 50 mm tall on it."""
    h, w = 576, 640
    u = np.arange(w, dtype=np.float32)[None, :].repeat(h, 0)
    depth = (DESK_Z + tilt * (u - 319.5) / 640).astype(np.float32)
    rgb = np.full((h, w, 3), 200, dtype=np.uint8)
    if box_uv is not None:
        bu, bv = box_uv
        depth[bv - 20 : bv + 20, bu - 20 : bu + 20] -= 0.05
        rgb[bv - 20 : bv + 20, bu - 20 : bu + 20] = (180, 40, 40)
    meta = {"workspace_px": [103.0, 107.0, 536.0, 468.0], "rng_seed": 0}
    return Observation(rgb=rgb, depth=depth, K=K, T_world_cam=np.eye(4), light=Light("normal", 1.0), meta=meta)


class Echo(torch.nn.Module):
    """Q peaks at one network pixel; cos/sin encode a fixed angle; width 0.2 (30 px of the input)."""

    def __init__(self, angle: float = 0.3, row: int = 50, col: int = 60) -> None:
        super().__init__()
        self.angle, self.row, self.col = angle, row, col

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        q = torch.zeros_like(x[:, :1])
        q[:, :, self.row - 2 : self.row + 3, self.col - 2 : self.col + 3] = 1.0
        cos = torch.full_like(q, math.cos(2 * self.angle))
        sin = torch.full_like(q, math.sin(2 * self.angle))
        return q, cos, sin, torch.full_like(q, 0.2)


def test_every_profile_names_a_source_for_every_key() -> None:
    for name, profile in PROFILES.items():
        assert set(profile.sources) == set(FEED_KEYS), name


def test_a_profile_supplies_what_is_not_declared_and_a_declared_key_wins() -> None:
    feed, sources = feed_from({"profile": ("grconvnet-cornell", "--policy-arg profile"), "angle": ("y-down", "x")})
    assert feed.channels == "depth-first" and feed.depth == "range" and feed.crop == "object"
    assert feed.angle == "y-down" and sources["angle"] == "x"
    assert sources["channels"] == "profile grconvnet-cornell (--policy-arg profile)"


@pytest.mark.parametrize(
    ("declared", "expected"),
    [
        ({"profile": ("cornell", "graspsim.json")}, r"profile = 'cornell' is not a profile.*\(graspsim\.json\)"),
        ({"angle": ("up", "--policy-arg angle")}, r"angle = 'up' must be one of y-down, y-up .*\(--policy-arg angle\)"),
        ({"scale": (-1, "sidecar")}, r"scale = -1 must be millimetres per pixel .*\(sidecar\)"),
        ({"width_unit": (0, "attributes")}, r"width_unit = 0.0 must be a positive number"),
    ],
)
def test_a_bad_declaration_names_the_key_the_value_and_where(declared: dict, expected: str) -> None:
    with pytest.raises(FeedError, match=expected):
        feed_from(declared)


@pytest.mark.parametrize(
    ("angle", "angle_of", "network_deg", "graspsim_deg"),
    [
        ("y-down", "closing", 30, 30),
        ("y-up", "closing", 30, -30),
        ("y-down", "jaw-axis", 30, -60),
        ("y-up", "jaw-axis", 30, 60),
    ],
)
def test_the_decoded_angle_is_turned_into_graspsim_s_convention(
    angle: str, angle_of: str, network_deg: float, graspsim_deg: float
) -> None:
    obs = _observation()
    feed = Feed(input="depth", size=128, angle=angle, angle_of=angle_of, crop="native")
    [grasp] = MapNetworkPolicy(Echo(math.radians(network_deg)), feed=feed).predict(obs)
    assert math.degrees(grasp.angle) == pytest.approx(graspsim_deg, abs=0.5)


def test_the_channel_order_reaches_the_input() -> None:
    obs = _observation()
    crop = crops_for(obs, Feed(input="rgbd", size=96, crop="native"))[0]
    rgb_first = feed_input(obs, Feed(input="rgbd", size=96, crop="native"), crop)
    depth_first = feed_input(obs, Feed(input="rgbd", size=96, crop="native", channels="depth-first"), crop)
    assert torch.equal(rgb_first[:, 3], depth_first[:, 0]) and torch.equal(rgb_first[:, :3], depth_first[:, 1:])


def test_the_width_unit_scales_the_opening() -> None:
    obs = _observation()
    base = MapNetworkPolicy(Echo(), feed=Feed(size=96, crop="native")).predict(obs)[0]
    other = MapNetworkPolicy(Echo(), feed=Feed(size=96, crop="native", width_unit=300.0)).predict(obs)[0]
    assert other.width == pytest.approx(2 * base.width) and base.width == pytest.approx(0.2 * 150)


def test_range_depth_is_the_distance_along_each_ray() -> None:
    obs = _observation(None)
    r = range_depth(obs)
    assert r[287, 319] == pytest.approx(DESK_Z, abs=1e-3)  # on the optical axis range is z
    x, y = (0 - 319.5) / 504, (0 - 287.5) / 504
    assert r[0, 0] == pytest.approx(DESK_Z * math.sqrt(1 + x * x + y * y), rel=1e-5)


@pytest.mark.parametrize("tilt", [0.0, 0.05])
def test_the_object_window_is_centred_on_what_stands_above_the_desk(tilt: float) -> None:
    obs = _observation((420, 200), tilt)
    desk = desk_plane(obs)
    assert desk is not None and float(desk.depth_at(100, 300)) == pytest.approx(obs.depth[300, 100], abs=2e-3)
    cu, cv = standing_centre(obs, desk)
    assert (cu, cv) == pytest.approx((419.5, 199.5), abs=1.0)
    [crop] = crops_for(obs, Feed(size=224, crop="object"))
    assert crop.u0 <= 400 and crop.u0 + crop.side >= 440 and crop.v0 <= 180 and crop.v0 + crop.side >= 220
    assert abs(crop.u0 + crop.side / 2 - 420) <= 1 and abs(crop.v0 + crop.side / 2 - 200) <= 1


def test_an_empty_desk_centres_the_object_window_on_the_work_area() -> None:
    obs = _observation(None)
    assert standing_centre(obs) is None
    [crop] = crops_for(obs, Feed(size=224, crop="object"))
    assert crop.u0 + crop.side / 2 == pytest.approx((103 + 536) / 2, abs=1)


def test_a_stated_scale_sizes_the_window_by_the_desk_it_holds() -> None:
    obs = _observation()
    [crop] = crops_for(obs, Feed(size=224, crop="object", scale_mm=2.0))
    assert crop.side == round(224 * 2.0 / (1000 * DESK_Z / 504))  # 2 mm of desk per network pixel
    assert crop.size == 224


def test_tiles_cover_the_whole_work_area_and_the_best_peak_wins() -> None:
    obs = _observation()
    feed = Feed(size=160, crop="tiles")
    tiles = crops_for(obs, feed)
    assert len(tiles) > 1
    covered = np.zeros((obs.height, obs.width), dtype=bool)
    for t in tiles:
        covered[t.v0 : t.v0 + t.side, t.u0 : t.u0 + t.side] = True
    assert covered[107:469, 103:537].all()
    grasps = MapNetworkPolicy(Echo(), feed=feed, top_k=1).predict(obs)
    assert len(grasps) == 1 and grasps[0].window is not None
