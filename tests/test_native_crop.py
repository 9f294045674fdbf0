"""The map adapter's native-scale centre crop beside the table crop.

A network trained on Cornell-style crops (GG-CNN's loader cuts 300 native pixels, GR-ConvNet's 224, neither
resizes) expects objects at native pixel scale; crop="native" feeds it that way, crop="table" (the default)
stays what it was.  Observations are built by hand: no scene is compiled.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from graspsim.config import AttemptConfig
from graspsim.errors import PolicyError
from graspsim.map_adapter import (
    CROP_MODES,
    Crop,
    MapNetworkPolicy,
    check_crop_mode,
    crop_for,
    native_crop,
    prepare_input,
    table_crop,
)
from graspsim.policy import PolicyRef, load_policy, parse_policy_args
from graspsim.policy_check import check_policy
from graspsim.sensors.observation import Observation

WIDTH, HEIGHT = 640, 576
WORKSPACE = (100, 81, 541, 520)  # centre (320.5, 300.5): a native crop of even side starts on whole pixels
BUMP_UV = (250, 260)  # a raised square nearer the camera than the table, inside both crops


def _observation(workspace: tuple[float, float, float, float] | None = WORKSPACE) -> Observation:
    """A 640 x 576 depth image of a flat table 0.70 m away with a 13 px square 5 cm nearer at BUMP_UV."""
    depth = np.full((HEIGHT, WIDTH), 0.70, np.float32)
    u, v = BUMP_UV
    depth[v - 6 : v + 7, u - 6 : u + 7] = 0.65
    K = np.array([[500.0, 0.0, WIDTH / 2], [0.0, 500.0, HEIGHT / 2], [0.0, 0.0, 1.0]])
    meta = {} if workspace is None else {"workspace_px": workspace}
    return Observation(None, depth, K, np.eye(4), meta=meta)


class PeakAt(torch.nn.Module):
    """Q is a 5 x 5 plateau centred on one network pixel; angle 0, width 0.2 (30 px of the input)."""

    def __init__(self, row: int, col: int, crop: str = "native") -> None:
        super().__init__()
        self.row, self.col = row, col
        self.graspsim_input = "depth"
        self.graspsim_size = 64
        self.graspsim_crop = crop

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        q = torch.zeros_like(x[:, :1])
        q[:, :, self.row - 2 : self.row + 3, self.col - 2 : self.col + 3] = 1.0
        return q, torch.ones_like(q), torch.zeros_like(q), torch.full_like(q, 0.2)


class NearestIsBest(torch.nn.Module):
    """Q is the negated depth input: the peak is whatever lies nearest the camera, wherever the crop put it."""

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        q = -x[:, :1]
        return q, torch.ones_like(q), torch.zeros_like(q), torch.full_like(q, 0.2)


def _save_scripted(module: torch.nn.Module, path: Path, feed: dict | None = None) -> Path:
    extra = {"graspsim.json": json.dumps(feed)} if feed else {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.jit.save(torch.jit.script(module.eval()), str(path), _extra_files=extra)
    return path


# ---- the crop itself --------------------------------------------------------------------------------------


def test_native_crop_is_a_size_square_at_scale_one_centred_on_the_work_area() -> None:
    obs = _observation()
    crop = native_crop(obs, 300)
    assert crop == Crop(u0=171, v0=151, side=300, size=300) and crop.scale == 1.0
    assert (crop.u0 + (crop.side - 1) / 2, crop.v0 + (crop.side - 1) / 2) == (320.5, 300.5)
    window = crop.cut(obs.depth, 0)
    assert window.shape == (300, 300)
    assert np.array_equal(window, obs.depth[151:451, 171:471])  # native pixels, not resampled


def test_native_crop_without_workspace_is_centred_on_the_image() -> None:
    assert native_crop(_observation(None), 224) == Crop(u0=208, v0=176, side=224, size=224)


@pytest.mark.parametrize(
    ("workspace", "corner"),
    [((500, 450, 639, 575), (340, 276)), ((0, 0, 40, 40), (0, 0)), ((600, 0, 639, 30), (340, 0))],
)
def test_native_crop_is_clipped_into_the_image(workspace: tuple[int, int, int, int], corner: tuple[int, int]) -> None:
    crop = native_crop(_observation(workspace), 300)
    assert (crop.u0, crop.v0) == corner and crop.side == crop.size == 300
    assert crop.u0 + crop.side <= WIDTH and crop.v0 + crop.side <= HEIGHT


def test_a_native_crop_maps_network_pixels_back_one_to_one() -> None:
    crop = native_crop(_observation(), 300)
    for row, col in [(0, 0), (10, 250), (299, 299), (137.5, 42.25)]:
        assert crop.to_observation(row, col) == pytest.approx((crop.u0 + col, crop.v0 + row))


def test_a_native_crop_larger_than_the_image_is_refused() -> None:
    with pytest.raises(ValueError, match=r"native crop of 600 px does not fit the 640 x 576 observation"):
        native_crop(_observation(), 600)


def test_table_mode_is_unchanged() -> None:
    obs = _observation()
    # the largest square around the table: side max(441, 439) + 1, centred on (320.5, 300.5), clipped at v
    assert table_crop(obs, 224) == Crop(u0=100, v0=80, side=442, size=224)
    assert crop_for(obs, 224) == crop_for(obs, 224, "table") == table_crop(obs, 224)
    x_default, crop_default = prepare_input(obs, "depth", 224)
    x_table, crop_table = prepare_input(obs, "depth", 224, crop="table")
    assert crop_default == crop_table and torch.equal(x_default, x_table)
    assert MapNetworkPolicy(NearestIsBest(), "depth", 224).crop == "table"


def test_native_input_is_the_unresized_window() -> None:
    obs = _observation()
    x, crop = prepare_input(obs, "depth", 300, crop="native")
    assert x.shape == (1, 1, 300, 300) and crop == native_crop(obs, 300)
    bump = np.argwhere(x[0, 0].numpy() < x[0, 0].numpy().max())  # the 13 px square, at native scale
    assert bump.min(axis=0).tolist() == [260 - 6 - 151, 250 - 6 - 171] and len(bump) == 13 * 13


# ---- a map network policy under both modes ------------------------------------------------------------------


@pytest.mark.parametrize("mode", CROP_MODES)
def test_the_q_peak_comes_back_at_the_right_observation_pixel(mode: str) -> None:
    obs = _observation()
    row, col, size = 40, 100, 224
    policy = MapNetworkPolicy(PeakAt(row, col), "depth", size, crop=mode)
    [grasp] = policy.predict(obs)
    crop = policy.windows(obs)[0]  # tiles: every window peaks alike, and the first of equals wins
    # pixel centres: network pixel c covers observation [u0 + c*s, u0 + (c+1)*s) (s = 1 unresized)
    expected = (crop.u0 + (col + 0.5) * crop.scale - 0.5, crop.v0 + (row + 0.5) * crop.scale - 0.5)
    assert (grasp.u, grasp.v) == pytest.approx(expected)
    assert grasp.window == (crop.u0, crop.v0, crop.u0 + crop.side, crop.v0 + crop.side)
    assert grasp.width == pytest.approx(0.2 * 150 * crop.scale, rel=1e-3)
    assert grasp.angle == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize(("mode", "tolerance_px"), [("native", 0.5), ("table", 1.5)])
def test_either_crop_finds_the_nearest_object_where_it_is(mode: str, tolerance_px: float) -> None:
    """What the network sees and where its answer lands agree: the cut and to_observation are one mapping."""
    [grasp] = MapNetworkPolicy(NearestIsBest(), "depth", 224, crop=mode).predict(_observation())
    assert abs(grasp.u - BUMP_UV[0]) <= tolerance_px and abs(grasp.v - BUMP_UV[1]) <= tolerance_px


def test_a_native_crop_too_large_for_the_image_names_what_chose_it() -> None:
    policy = MapNetworkPolicy(NearestIsBest(), "depth", 600, crop="native", crop_source="my checkpoint")
    with pytest.raises(PolicyError, match=r"does not fit the 640 x 576 observation.*from my checkpoint"):
        policy.predict(_observation())


# ---- bad modes --------------------------------------------------------------------------------------------


def test_a_bad_mode_is_refused_naming_the_value_and_the_modes() -> None:
    obs = _observation()
    expected = r"crop must be one of 'table', 'native', 'object', 'tiles', got 'centre'"
    for call in (
        lambda: check_crop_mode("centre"),
        lambda: crop_for(obs, 224, "centre"),
        lambda: prepare_input(obs, "depth", 224, crop="centre"),
        lambda: MapNetworkPolicy(NearestIsBest(), "depth", 224, crop="centre"),
    ):
        with pytest.raises(ValueError, match=expected):
            call()


# ---- network files ------------------------------------------------------------------------------------------


def test_a_torchscript_file_declaring_graspsim_crop_native_loads_as_native(tmp_path: Path) -> None:
    path = _save_scripted(PeakAt(20, 30, crop="native"), tmp_path / "native.pt")
    policy = load_policy(PolicyRef(str(path)))
    assert isinstance(policy, MapNetworkPolicy)
    assert (policy.crop, policy.input_size, policy.input_kind) == ("native", 64, "depth")
    assert "graspsim_* attributes" in policy.crop_source
    [grasp] = policy.predict(_observation())
    crop = native_crop(_observation(), 64)
    assert (grasp.u, grasp.v) == pytest.approx((crop.u0 + 30, crop.v0 + 20))


def test_a_policy_arg_overrides_the_files_crop(tmp_path: Path) -> None:
    path = _save_scripted(PeakAt(20, 30, crop="native"), tmp_path / "native.pt")
    policy = load_policy(PolicyRef(str(path), parse_policy_args(["crop=table"])))
    assert (policy.crop, policy.crop_source) == ("table", "--policy-arg")


def test_graspsim_json_declares_the_crop_and_nothing_means_table(tmp_path: Path) -> None:
    module = NearestIsBest()
    declared = load_policy(PolicyRef(str(_save_scripted(module, tmp_path / "a.pt", {"crop": "native"}))))
    assert declared.crop == "native" and "graspsim.json" in declared.crop_source
    default = load_policy(PolicyRef(str(_save_scripted(module, tmp_path / "b.pt"))))
    assert default.crop == "table" and "nothing declares graspsim_crop" in default.crop_source


def test_a_file_with_a_bad_crop_is_refused_at_load(tmp_path: Path) -> None:
    path = _save_scripted(PeakAt(20, 30, crop="centre"), tmp_path / "bad.pt")
    expected = r"crop = 'centre' must be one of table, native, object, tiles .*\(the module's graspsim_\* attributes\)"
    with pytest.raises(PolicyError, match=expected):
        load_policy(PolicyRef(str(path)))


def test_the_load_check_passes_a_native_network_on_the_default_camera(tmp_path: Path) -> None:
    policy = load_policy(PolicyRef(str(_save_scripted(PeakAt(20, 30, crop="native"), tmp_path / "n.pt"))))
    check_policy(policy, AttemptConfig(), "n.pt")  # raises on a crop that does not fit or a wrong output


def test_the_load_check_refuses_a_native_crop_wider_than_the_camera_image(tmp_path: Path) -> None:
    path = _save_scripted(NearestIsBest(), tmp_path / "wide.pt", {"crop": "native", "size": 600})
    policy = load_policy(PolicyRef(str(path)))
    with pytest.raises(PolicyError, match=r"native crop of 600 px does not fit .* from graspsim.json inside wide.pt"):
        check_policy(policy, AttemptConfig(), str(path))


# ---- built-in networks ------------------------------------------------------------------------------------


def test_a_built_in_map_network_takes_crop_native() -> None:
    from graspsim.registry import policy_entry

    policy = policy_entry("ggcnn").untrained(seed=0, crop="native")
    assert isinstance(policy, MapNetworkPolicy) and policy.crop == "native" and policy.input_size == 300
    with pytest.raises(PolicyError, match=r"crop 'centre' .* is not a crop mode; accepted: table, native"):
        policy_entry("ggcnn").untrained(seed=0, crop="centre")


def test_a_checkpoint_says_its_crop_and_the_policy_arg_wins(tmp_path: Path) -> None:
    from graspsim_policies.networks.factories import build_network, load_network_policy
    from graspsim_policies.registry import ARCHITECTURES

    arch = ARCHITECTURES["ggcnn"]
    path = tmp_path / "ggcnn.pt"
    state = build_network(arch, "depth").state_dict()
    torch.save({"arch": "ggcnn", "input": "depth", "size": 300, "crop": "native", "state_dict": state}, path)
    trained_native = load_network_policy(arch, "depth", "ggcnn", path)
    assert trained_native.crop == "native" and "'crop' key of checkpoint" in trained_native.crop_source
    assert load_network_policy(arch, "depth", "ggcnn", path, crop="table").crop == "table"
    torch.save({"arch": "ggcnn", "input": "depth", "size": 300, "crop": "wide", "state_dict": state}, path)
    with pytest.raises(PolicyError, match=r"crop 'wide' \(the 'crop' key of checkpoint .*\) is not a crop mode"):
        load_network_policy(arch, "depth", "ggcnn", path)


def test_the_grid_and_target_adapters_take_the_crop() -> None:
    from graspsim_policies.mmfusion_policy import GridRegressionPolicy
    from graspsim_policies.target_selection import target_crop

    assert GridRegressionPolicy(torch.nn.Identity(), "depth", 224, crop="native").crop == "native"
    with pytest.raises(ValueError, match="got 'centre'"):
        GridRegressionPolicy(torch.nn.Identity(), "depth", 224, crop="centre")
    obs = _observation()
    on_bump = obs.depth < 0.7
    assert target_crop(obs, on_bump, 300, "native") == native_crop(obs, 300)
    assert target_crop(obs, on_bump, 300) == table_crop(obs, 300)
    far = np.zeros_like(on_bump)
    far[560:570, 620:630] = True  # outside the native square: recentred on the object, same side, scale 1
    assert target_crop(obs, far, 300, "native") == Crop(u0=340, v0=276, side=300, size=300)
