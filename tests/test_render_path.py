"""The render path: one pass gives RGB-D exactly as mujoco.Renderer's two passes do, and a policy pays only for
the images it declares it reads (`inputs`), with the same depth whatever was rendered."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from graspsim.config import AttemptConfig, SensorConfig
from graspsim.errors import PolicyError
from graspsim.policy import PolicyRef, load_policy, policy_inputs, policy_needs
from graspsim.policy_check import check_policy, probe_observation
from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.rig import Rig
from graspsim.protocol.seeds import sensor_streams
from graspsim.sensors.camera import CAMERAS, RGBDCamera
from graspsim.sensors.observation import Light
from graspsim.sensors.perturb import PERTURBATIONS
from graspsim.sensors.pipeline import SensorPipeline


def _two_pass_reference(rig: Rig, spec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RGB, depth (clipped to the working range) and geom ids as mujoco.Renderer renders them, one pass each."""
    model, data = rig.scene.model, rig.scene.data
    camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, rig.scene.camera_name)
    with mujoco.Renderer(model, height=spec.height, width=spec.width) as renderer:
        renderer.update_scene(data, camera=camera)
        rgb = renderer.render().copy()
        renderer.enable_depth_rendering()
        renderer.update_scene(data, camera=camera)
        depth = renderer.render().astype(np.float32)
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, camera=camera)
        seg = renderer.render()
    depth[(depth < spec.min_depth_m) | (depth > spec.max_depth_m)] = 0.0
    ids = seg[..., 0].astype(np.int32)
    ids[seg[..., 1] != int(mujoco.mjtObj.mjOBJ_GEOM)] = -1
    return rgb, depth, ids


@pytest.mark.parametrize("name", sorted(CAMERAS))
def test_one_pass_rgbd_is_the_two_pass_render_to_the_bit(ec66_rig, name, render_passes):
    ec66_rig.reset(0, 2)
    spec = CAMERAS[name]
    rgb, depth, ids = _two_pass_reference(ec66_rig, spec)
    camera = RGBDCamera(ec66_rig.scene.model, ec66_rig.scene.camera_name, spec)
    try:
        assert camera.depth_from_colour_pass  # the tabletop does not multisample (tabletop.xml <quality>)
        render_passes.clear()
        frames = camera.render(ec66_rig.scene.data)
        assert len(render_passes) == 1
        with_mask = camera.render(ec66_rig.scene.data, segmentation=True)
        assert len(render_passes) == 3  # the mask adds the segment pass, nothing else
    finally:
        camera.close()
    assert frames.rgb.dtype == np.uint8 and np.array_equal(frames.rgb, rgb)
    assert frames.depth.dtype == np.float32 and np.array_equal(frames.depth, depth)
    assert (depth > 0).mean() > 0.9  # the desk fills the view: the comparison is over real readings
    assert np.array_equal(with_mask.segmentation, ids) and np.array_equal(with_mask.depth, depth)
    assert len(set(np.unique(ids)) - {-1}) > 3  # desk, objects, robot: ids worth comparing


def test_a_multisampled_model_takes_depth_from_the_segment_pass(ec66_rig, render_passes):
    """With offsamples > 0 the colour pass's depth buffer is one sample's, not the pixel centre's: depth then
    comes from the segment pass, so the images are still mujoco.Renderer's."""
    model, spec = ec66_rig.scene.model, ec66_rig.scene.camera_spec
    ec66_rig.reset(0, 2)
    samples = model.vis.quality.offsamples
    model.vis.quality.offsamples = 4
    try:
        rgb, depth, _ = _two_pass_reference(ec66_rig, spec)
        camera = RGBDCamera(model, ec66_rig.scene.camera_name, spec)
    finally:
        model.vis.quality.offsamples = samples
    try:
        assert not camera.depth_from_colour_pass
        render_passes.clear()
        frames = camera.render(ec66_rig.scene.data)
        assert len(render_passes) == 2
    finally:
        camera.close()
    assert np.array_equal(frames.rgb, rgb) and np.array_equal(frames.depth, depth)
    assert not np.array_equal(rgb, ec66_rig.camera.render_rgb(ec66_rig.scene.data))  # multisampling shows


def test_depth_alone_is_one_segment_pass(ec66_rig, render_passes):
    ec66_rig.reset(0, 2)
    render_passes.clear()
    frames = ec66_rig.camera.render(ec66_rig.scene.data, rgb=False)
    assert len(render_passes) == 1 and frames.rgb is None and frames.segmentation is None
    assert np.array_equal(frames.depth, ec66_rig.camera.render(ec66_rig.scene.data).depth)


@pytest.fixture(scope="module")
def noisy_rig() -> Rig:
    """Every stage that draws on: colour model, depth noise, and interferences that draw for colour and depth
    from one stream (gaussian_noise draws its colour noise first)."""
    sensor = SensorConfig(perturbations=(("gaussian_noise", 0.02), ("salt_pepper", 0.04), ("brightness", 0.2)))
    return Rig(AttemptConfig(sensor=sensor))


@pytest.mark.parametrize("extras", [frozenset(), frozenset({"mask", "ground_truth"})])
def test_a_depth_only_capture_sees_the_depth_of_the_full_capture(noisy_rig, extras):
    full = noisy_rig.observe(3, 5, extras)
    depth_only = noisy_rig.observe(3, 5, extras | {"depth"})
    assert depth_only.rgb is None and full.rgb is not None and full.rgb.shape[:2] == full.depth.shape
    assert np.array_equal(depth_only.depth, full.depth) and depth_only.depth.dtype == np.float32
    assert (full.depth == 0).mean() > 0.02  # salt and pepper blanked readings: the interference stream ran
    assert "gain" in full.meta and "gain" not in depth_only.meta
    assert {k: v for k, v in full.meta.items() if k != "gain"} == depth_only.meta
    assert np.array_equal(depth_only.K, full.K) and np.array_equal(depth_only.T_world_cam, full.T_world_cam)
    if "mask" in extras:
        assert np.array_equal(depth_only.mask, full.mask) and depth_only.mask.max() > 0
    # and another attempt's depth differs: the equality above is not a constant image
    assert not np.array_equal(noisy_rig.observe(3, 6, extras | {"depth"}).depth, full.depth)


def test_a_depth_only_capture_ignores_the_light(noisy_rig):
    normal = noisy_rig.observe(1, 2, frozenset({"depth"}))
    dark = noisy_rig.observe(1, 2, frozenset({"depth"}), light=Light("D", 1.0))
    assert np.array_equal(normal.depth, dark.depth) and dark.light == Light("D", 1.0)


def test_rgb_and_rgbd_policies_get_the_images_they_got_before(noisy_rig):
    """needs naming no image (every caller before `inputs`), rgb, or both: the same observation."""
    reference = noisy_rig.observe(2, 1)
    for needs in ({"rgb"}, {"rgb", "depth"}):
        obs = noisy_rig.observe(2, 1, frozenset(needs))
        assert np.array_equal(obs.rgb, reference.rgb) and np.array_equal(obs.depth, reference.depth)
        assert obs.meta == reference.meta


# ---- what policies declare ---------------------------------------------------------------------------------


class _Bare:
    def predict(self, obs):  # pragma: no cover - never called
        raise AssertionError


def test_built_in_baselines_read_depth_only_and_a_bare_policy_gets_both():
    for name in ("oracle", "oracle-spoiled", "random", "heuristic"):
        policy = load_policy(PolicyRef(name))
        assert policy_inputs(policy) == "depth"
        assert "depth" in policy_needs(policy) and "rgb" not in policy_needs(policy)
    assert policy_inputs(_Bare()) == "rgbd" and {"rgb", "depth"} <= policy_needs(_Bare())


@pytest.mark.parametrize("name", ["ggcnn", "grconvnet", "grconvnet-rgb", "drgnet"])
def test_networks_declare_the_inputs_of_their_registry_row(name):
    from graspsim.registry import registered_policies

    entry = registered_policies()[name]
    assert policy_inputs(entry.untrained()) == entry.inputs


def test_an_attempt_gives_a_depth_only_policy_no_rgb(ec66_rig, recorder):
    recorder = recorder(inputs="depth")
    record = run_attempt(ec66_rig, recorder, 0, 2)
    assert record["outcome"]["category"] == "success", record["outcome"]
    (obs,) = recorder.seen
    assert obs.rgb is None and obs.mask is not None
    assert np.array_equal(obs.depth, ec66_rig.observe(0, 2).depth)


def test_the_probe_gives_a_depth_only_policy_no_rgb_so_reading_it_fails_at_load():
    class ReadsRgbAnyway:
        inputs = "depth"

        def predict(self, obs):
            return obs.rgb.mean()

    assert probe_observation(AttemptConfig(), frozenset({"depth"})).rgb is None
    assert probe_observation(AttemptConfig()).rgb is not None
    with pytest.raises(PolicyError, match="predict\\(\\) raised"):
        check_policy(ReadsRgbAnyway(), AttemptConfig(), "reads-rgb")


@pytest.mark.parametrize(
    "inputs, needs, message",
    [("colour", (), "inputs must be one of rgb, depth, rgbd, got 'colour'"), ("depth", {"rgb"}, "needs names 'rgb'")],
)
def test_bad_inputs_are_refused_at_load(inputs, needs, message):
    policy = type("Declared", (_Bare,), {"inputs": inputs, "needs": frozenset(needs)})()
    with pytest.raises(PolicyError, match=message):
        check_policy(policy, AttemptConfig(), "declared")


@pytest.mark.parametrize("perturbation", [(), *[((name, p.default),) for name, p in sorted(PERTURBATIONS.items())]])
def test_the_pipeline_without_rgb_gives_the_depth_it_gives_with_rgb(perturbation):
    spec = CAMERAS["femto_w"]
    rng = np.random.default_rng(4)
    rgb = rng.integers(0, 256, (spec.height, spec.width, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 0.8, (spec.height, spec.width)).astype(np.float32)
    pipeline = SensorPipeline(spec, SensorConfig(perturbations=perturbation))
    with_rgb = pipeline.process(rgb, depth, spec.K, sensor_streams(2, 9))
    without = pipeline.process(None, depth, spec.K, sensor_streams(2, 9))
    assert without[0] is None and without[2] is None and with_rgb[2] is not None
    assert np.array_equal(without[1], with_rgb[1]) and not np.array_equal(without[1], depth)
