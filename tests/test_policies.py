"""The policy interface: network sizes, the map adapter on known maps, loading, the heuristic."""

import math

import numpy as np
import pytest
import torch

from graspsim.config import AttemptConfig
from graspsim.errors import PolicyError
from graspsim.map_adapter import WIDTH_UNIT_PX, MapNetworkPolicy, decode_maps, find_peaks, prepare_input, table_crop
from graspsim.policy import PolicyRef, load_policy, policy_needs
from graspsim.protocol import run_attempt
from graspsim.registry import registered_policies
from graspsim_policies.networks import GGCNN, GGCNN2, GRConvNet


@pytest.mark.parametrize(
    "cls, channels, size, expected",
    [(GGCNN, 1, 300, 62_420), (GGCNN2, 1, 300, 66_676), (GRConvNet, 4, 224, 1_900_900)],
)
def test_parameter_counts_and_shapes_match_the_papers(cls, channels, size, expected):
    net = cls(channels)
    assert sum(p.numel() for p in net.parameters()) == expected
    outputs = net(torch.zeros(2, channels, size, size))
    assert len(outputs) == 4
    assert all(tuple(o.shape) == (2, 1, size, size) for o in outputs)


def _synthetic_maps(size, row, col, angle, width_px):
    q = np.zeros((size, size))
    q[row, col] = 1.0
    from scipy.ndimage import gaussian_filter

    q = gaussian_filter(q, 3.0)
    q /= q.max()
    cos2 = np.full((size, size), math.cos(2 * angle))
    sin2 = np.full((size, size), math.sin(2 * angle))
    width = np.full((size, size), width_px / WIDTH_UNIT_PX)
    return q, cos2, sin2, width


@pytest.mark.parametrize("angle", [0.0, 0.6, -1.2, math.pi / 2 - 0.01])
def test_decode_maps_finds_a_known_peak(angle):
    maps = _synthetic_maps(224, 70, 150, angle, 42.0)
    (g,) = decode_maps(*maps, k=1)
    assert (g.row, g.col) == (70, 150)
    assert g.angle == pytest.approx(angle, abs=1e-6)
    assert g.width_px == pytest.approx(42.0, rel=1e-6)


def test_top_k_peaks_are_suppressed_and_ordered():
    q = np.zeros((100, 100))
    q[20, 20], q[22, 22], q[70, 60] = 1.0, 0.9, 0.8  # the second is within the first's suppression radius
    peaks = find_peaks(q, k=3, min_distance=10, threshold=0.1)
    assert peaks == [(20, 20), (70, 60)]


class _PeakNet(torch.nn.Module):
    """A fake map network whose peak sits at a fixed network pixel."""

    def __init__(self, size, row, col, angle, width_px):
        super().__init__()
        self.maps = [
            torch.tensor(m, dtype=torch.float32)[None, None] for m in _synthetic_maps(size, row, col, angle, width_px)
        ]

    def forward(self, x):
        return tuple(self.maps)


def test_adapter_maps_the_peak_back_to_observation_pixels(ec66_rig):
    obs = ec66_rig.observe(0, 0)
    size = 224
    policy = MapNetworkPolicy(_PeakNet(size, 100, 40, 0.5, 30.0), "rgbd", size)
    (pred,) = policy.predict(obs)
    crop = table_crop(obs, size)
    assert pred.u == pytest.approx(crop.u0 + (40 + 0.5) * crop.side / size - 0.5)
    assert pred.v == pytest.approx(crop.v0 + (100 + 0.5) * crop.side / size - 0.5)
    assert pred.angle == pytest.approx(0.5, abs=1e-6)
    assert pred.width == pytest.approx(30.0 * crop.side / size)
    # the crop covers the whole table
    u0, v0, u1, v1 = obs.meta["workspace_px"]
    assert crop.u0 <= u0 + 1 and crop.v0 <= v0 + 1
    assert crop.u0 + crop.side >= u1 and crop.v0 + crop.side >= v1


def test_input_normalisation(ec66_rig):
    obs = ec66_rig.observe(0, 0)
    x, _ = prepare_input(obs, "rgbd", 224)
    assert tuple(x.shape) == (1, 4, 224, 224)
    assert float(x[0, :3].mean()) == pytest.approx(0.0, abs=1e-4)  # centred RGB
    depth = x[0, 3]
    assert float(depth.min()) >= -1.0 and float(depth.max()) <= 1.0
    assert float(depth.mean()) == pytest.approx(0.0, abs=1e-4)


def test_torchscript_policy_runs_an_attempt(tmp_path, ec66_rig):
    module = torch.jit.script(GGCNN2(1).eval())
    path = tmp_path / "ggcnn2.pt"
    torch.jit.save(module, str(path))
    policy = load_policy(PolicyRef(str(path)))
    assert isinstance(policy, MapNetworkPolicy)
    assert ec66_rig.config == AttemptConfig()  # the default attempt
    record = run_attempt(ec66_rig, policy, 0, 0)
    assert record["outcome"]["category"] not in ("policy_error", "error"), record["error"]
    assert record["prediction"] is not None


def test_network_without_checkpoint_says_so():
    unshipped = [n for n, e in registered_policies().items() if e.needs_checkpoint and not e.checkpoint_present()]
    assert {"bcmfn", "mmfusion"} <= set(unshipped)  # too large to train on 2 cores: a documented command only
    for name in unshipped[:3]:
        with pytest.raises(PolicyError, match=f"checkpoint.*graspsim train --policy {name}"):
            load_policy(PolicyRef(name))


def test_shipped_checkpoints_are_small_and_say_how_they_were_trained():
    import torch

    shipped = [e for e in registered_policies().values() if e.checkpoint_present()]
    assert "ggcnn" in {e.name for e in shipped}  # make run's network
    for entry in shipped:
        assert entry.checkpoint.stat().st_size <= 10 * 2**20, entry.name
        payload = torch.load(entry.checkpoint, map_location="cpu", weights_only=True)
        assert (payload["arch"], payload["input"]) == (entry.architecture, entry.inputs), entry.name
        training = payload["training"]
        assert training["command"].startswith("graspsim train") and len(training["dataset_manifest_sha256"]) == 64
        assert "optimiser_state" not in payload


def test_every_network_is_listed_with_paper_architecture_and_parameters():
    networks = [e for e in registered_policies().values() if e.needs_checkpoint]
    assert len(networks) >= 15
    for entry in networks:
        assert entry.paper is not None and entry.architecture and entry.adapter in ("map", "grid", "target")
        assert entry.parameter_count() > 0, entry.name


def test_heuristic_grasps_across_the_minor_axis(ec66_rig):
    """The principal-axis grasp of a 120 x 40 mm box closes across its 40 mm side, through its centre."""
    scene = ec66_rig.scene
    scene.place("box_long_120x40x50", 0.05, 0.02, 0.3)
    heuristic = load_policy(PolicyRef("heuristic"))
    obs = ec66_rig.capture(needs=policy_needs(heuristic))  # the scene as placed, no attempt's reset
    pred = heuristic.predict(obs)
    centre = scene.target_com()
    u, v, _ = obs.project(np.array([[centre[0], centre[1], scene.target_top_z()]]))[0]
    assert math.hypot(pred.u - u, pred.v - v) < 4.0
    # long axis at yaw 0.3 in the world; the camera looks down with image y = -world y
    closing_world = 0.3 + math.pi / 2
    closing_image = -closing_world
    diff = (pred.angle - closing_image + math.pi / 2) % math.pi - math.pi / 2
    assert abs(diff) < math.radians(5)
    width_m = pred.width * (obs.T_world_cam[2, 3] - scene.target_top_z()) / obs.K[0, 0]
    assert 0.04 < width_m < 0.075


def _flat_observation(meta=None):
    from graspsim import Observation

    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
    T[2, 3] = 0.7
    depth = np.full((48, 64), 0.7, dtype=np.float32)
    depth[10, 20] = 0.0
    K = np.array([[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]])
    return Observation(np.zeros((48, 64, 3), np.uint8), depth, K, T, meta=meta or {})


def test_toolkit_workspace_box_is_clipped_to_the_image():
    from graspsim.toolkit import workspace_box, workspace_mask

    obs = _flat_observation({"workspace_px": [-5.0, 3.4, 70.0, 20.6]})
    assert workspace_box(obs) == (0.0, 3.4, 63.0, 20.6)
    mask = workspace_mask(obs)
    assert mask.shape == (48, 64) and mask[3:22].all() and not mask[:3].any() and not mask[22:].any()
    assert workspace_box(_flat_observation()) == (0.0, 0.0, 63.0, 47.0)


def test_toolkit_back_projection_matches_the_observation():
    from graspsim.toolkit import camera_points, robust_depth, world_points

    obs = _flat_observation()
    rows, cols = np.array([0, 24, 47]), np.array([5, 32, 60])
    expected = np.array([obs.back_project(c, r, float(obs.depth[r, c])) for r, c in zip(rows, cols, strict=True)])
    np.testing.assert_allclose(world_points(obs, rows, cols), expected, atol=1e-12)
    np.testing.assert_allclose(world_points(obs, rows, cols)[:, 2], 0.0, atol=1e-6)  # all on the desk
    cam = camera_points(obs.depth, obs.K)
    assert cam.shape == (48, 64, 3) and np.all(cam[10, 20] == 0.0)
    assert robust_depth(obs.depth, 20, 10) == pytest.approx(0.7)  # the hole is outvoted by its neighbours


def test_toolkit_grasp_across_wraps_the_angle():
    from graspsim.toolkit import grasp_across

    g = grasp_across((10.0, 10.0), (10.0, 0.0), (10.0, 20.0), quality=0.5)  # closing along -v: same as +v
    assert (g.u, g.v, g.width, g.quality) == (10.0, 10.0, 20.0, 0.5)
    assert g.angle == pytest.approx(math.pi / 2)
