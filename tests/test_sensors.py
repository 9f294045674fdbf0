"""Cameras, light levels, the low-light sensor model, depth noise and the interferences."""

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

from graspsim.cli import main
from graspsim.config import AttemptConfig, SensorConfig
from graspsim.errors import SpecError
from graspsim.feed_check import camera_pose
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.rig import Rig
from graspsim.sensors.camera import CAMERAS, MOUNTS, desk_metres_per_pixel, desk_scale_text
from graspsim.sensors.depth_noise import DepthNoiseModel
from graspsim.sensors.observation import Light
from graspsim.sensors.perturb import PERTURBATIONS, apply_perturbations, parse_perturbation
from graspsim.sensors.pipeline import SensorPipeline
from graspsim.sensors.streams import NoiseStreams
from graspsim.studies.inspect import render_light_sheet
from graspsim.world import DESK_TOP_Z, FIXED_CAMERA_POS, WRIST_OBSERVATION_CAMERA_POS, capture_height_m

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", sorted(CAMERAS))
def test_rendered_image_matches_K_within_a_pixel(name):
    """Small spheres at known points land where K projects them (principal point off-centre included)."""
    spec = CAMERAS[name]
    attrs = spec.mjcf_attributes()
    fmt = lambda v: " ".join(f"{x:.6g}" for x in v)  # noqa: E731
    points = [(0.18, 0.12, 0.0), (-0.25, -0.15, 0.0), (0.05, -0.2, 0.1), (0.0, 0.0, 0.0)]
    spheres = "".join(
        f'<geom type="sphere" size="0.003" pos="{fmt(p)}" rgba="1 0 0 1" contype="0" conaffinity="0"/>' for p in points
    )
    xml = f"""<mujoco><visual><global offwidth="{spec.width}" offheight="{spec.height}"/></visual><worldbody>
      <light pos="0 0 2" dir="0 0 -1" directional="true"/>
      <camera name="c" pos="0 0 0.7" resolution="{fmt(attrs["resolution"])}" focalpixel="{fmt(attrs["focalpixel"])}"
              principalpixel="{fmt(attrs["principalpixel"])}" sensorsize="{fmt(attrs["sensorsize"])}"/>
      {spheres}</worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, spec.height, spec.width) as renderer:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, camera="c")
        seg = renderer.render()[..., 0]
    K = spec.K
    for gid, (x, y, z) in enumerate(points):
        # OpenCV camera frame of a camera at height 0.7 looking down with image up = world +y
        X, Y, Z = x, -y, 0.7 - z
        u, v = K[0, 0] * X / Z + K[0, 2], K[1, 1] * Y / Z + K[1, 2]
        rows, cols = np.nonzero(seg == gid)
        assert len(rows) > 3
        assert abs(cols.mean() - u) < 1.0 and abs(rows.mean() - v) < 1.0, (name, gid, cols.mean(), u, rows.mean(), v)


@pytest.fixture(scope="module")
def rig() -> Rig:
    return Rig(AttemptConfig())


@pytest.fixture(scope="module")
def light_stats(rig, tmp_path_factory):
    return render_light_sheet(rig, 0, 0, ["normal", "A", "B", "C", "D"], tmp_path_factory.mktemp("sheet"))


def test_brightness_falls_and_noise_rises_with_the_light(light_stats):
    brightness = [row["mean_brightness"] for row in light_stats]
    noise = [row["noise"] for row in light_stats]
    assert all(a > b for a, b in zip(brightness, brightness[1:], strict=False)), brightness
    assert all(a < b for a, b in zip(noise, noise[1:], strict=False)), noise
    # active depth does not degrade with the light
    valid = [row["depth_valid"] for row in light_stats]
    assert max(valid) - min(valid) < 0.01


def test_sheet_files_are_written(rig, tmp_path_factory):
    out = tmp_path_factory.mktemp("sheet2")
    render_light_sheet(rig, 1, 0, ["normal", "C"], out, (("brightness", 1.2),))
    assert (out / "sheet.png").exists() and (out / "rgb_C.png").exists()
    import cv2

    from graspsim.report.sheet import SCALE_BAR_H, TILE_W

    sheet = cv2.imread(str(out / "sheet.png"))
    tile_h = round(rig.scene.camera_spec.height * TILE_W / rig.scene.camera_spec.width)
    # per level: RGB, depth (with its scale bar), the brightness interference
    assert sheet.shape[:2] == (3 * tile_h + SCALE_BAR_H, 2 * TILE_W)
    depth = np.load(out / "depth_C.npy")
    assert depth.dtype == np.float32 and depth.ndim == 2 and 0.5 < np.median(depth[depth > 0]) < 1.5


def test_same_seed_gives_bit_identical_images(rig):
    a = rig.observe(7, 2)
    rig.reset(7, 2)  # a fresh reset of the same attempt
    b = rig.observe(7, 2)
    c = rig.observe(8, 2)
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
    assert not np.array_equal(a.rgb, c.rgb)


def test_depth_is_bit_identical_at_every_light_level_and_rgb_is_not(rig):
    """The colour model's draws depend on the light (Poisson where few electrons arrive); with one shared
    stream they shifted the depth noise's.  Each stage now has its own stream."""
    captures = {level: rig.observe(5, 3, light=Light(level, 1.0)) for level in ("normal", "A", "D")}
    normal = captures["normal"]
    assert (normal.depth > 0).mean() > 0.9  # a real, noisy depth image, not an empty one
    for level in ("A", "D"):
        assert np.array_equal(captures[level].depth, normal.depth), level
        assert not np.array_equal(captures[level].rgb, normal.rgb), level
    again = rig.observe(5, 3, light=Light("D", 1.0))  # and the same seed twice is the same, bit for bit
    assert np.array_equal(again.rgb, captures["D"].rgb) and np.array_equal(again.depth, captures["D"].depth)


@pytest.mark.parametrize(
    "sensor", [SensorConfig(perturbations=(("brightness", 0.2),)), SensorConfig(sensor_model=False)]
)
def test_depth_is_bit_identical_with_colour_only_changes(rig, sensor):
    """An interference that touches only colour, or the colour model switched off, changes no depth pixel."""
    other = Rig(dataclasses.replace(AttemptConfig(), sensor=sensor))
    base, changed = rig.observe(2, 4), other.observe(2, 4)
    assert np.array_equal(base.depth, changed.depth)
    assert not np.array_equal(base.rgb, changed.rgb)


def test_each_interference_draws_from_its_own_stream():
    """Adding brightness before gaussian_noise, or reordering, leaves the noise's draws (and depth) alone."""
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 200, (40, 50, 3)).astype(np.uint8)
    depth = rng.uniform(0.6, 0.8, (40, 50)).astype(np.float32)
    noise = NoiseStreams((9, 9, 1))
    alone = apply_perturbations(rgb, depth, (("gaussian_noise", 0.02),), noise)
    after = apply_perturbations(rgb, depth, (("brightness", 0.2), ("gaussian_noise", 0.02)), noise)
    assert np.array_equal(alone[1], after[1]) and not np.array_equal(alone[0], after[0])
    twice = apply_perturbations(rgb, depth, (("gaussian_noise", 0.02), ("gaussian_noise", 0.02)), noise)
    assert not np.array_equal(twice[1], alone[1])  # a repeat draws afresh, not the first one's values again
    assert [p.name for p in PERTURBATIONS.values() if not p.touches_depth] == ["brightness"]
    for p in PERTURBATIONS.values():
        out = apply_perturbations(rgb, depth, ((p.name, p.default),), noise)[1]
        assert np.array_equal(out, depth) != p.touches_depth, p.name


def test_the_pipeline_stages_do_not_share_draws():
    """Straight on the pipeline: depth noise with and without the colour model, from the same streams."""
    spec = CAMERAS["femto_w"]
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 40, (60, 80, 3)).astype(np.uint8)
    depth = np.full((60, 80), 0.7, np.float32)
    noise = NoiseStreams((1, 2, 1))
    on = SensorPipeline(spec, SensorConfig()).process(rgb, depth, spec.K, noise)
    off = SensorPipeline(spec, SensorConfig(sensor_model=False)).process(rgb, depth, spec.K, noise)
    assert np.array_equal(on[1], off[1]) and not np.array_equal(on[1], depth)
    assert np.array_equal(off[0], rgb) and not np.array_equal(on[0], rgb)


def test_depth_noise_models():
    tof = DepthNoiseModel("tof", 504.0)
    assert tof.sigma(np.array(0.4)) == pytest.approx(0.0012)
    assert tof.sigma(np.array(1.4)) == pytest.approx(0.0012 + 0.0019)
    stereo = DepthNoiseModel("stereo", 400.0, baseline_m=0.05)
    assert stereo.sigma(np.array(1.0)) == pytest.approx(1.0 * 0.08 / (400 * 0.05))
    rng = np.random.default_rng(0)
    K = np.array([[400.0, 0, 49.5], [0, 400.0, 49.5], [0, 0, 1]])
    flat = np.full((100, 100), 0.8, np.float32)
    flat[40:60, 40:60] = 0.7  # a box: its edges are discontinuities
    noisy = tof.apply(flat, K, rng)
    assert (noisy[40, 40:60] == 0).any()  # readings lost at the jump
    inner = noisy[5:35, 5:35]
    assert 0.5 * tof.sigma(np.array(0.8)) < inner[inner > 0].std() < 2.0 * tof.sigma(np.array(0.8))


def test_depth_noise_off_gives_ideal_depth():
    config = dataclasses.replace(AttemptConfig(), sensor=SensorConfig(depth_noise="off", sensor_model=False))
    ideal = Rig(config)
    obs = ideal.observe(0, 0)
    assert np.array_equal(obs.depth, ideal.camera.render_depth(ideal.scene.data))
    assert np.array_equal(obs.rgb, ideal.camera.render_rgb(ideal.scene.data))


@pytest.mark.parametrize("name", sorted(PERTURBATIONS))
def test_each_interference_changes_the_images(name):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 200, (60, 80, 3)).astype(np.uint8)
    depth = rng.uniform(0.6, 0.8, (60, 80)).astype(np.float32)
    n, v = parse_perturbation(name)
    out_rgb, out_depth = apply_perturbations(rgb, depth, ((n, v),), np.random.default_rng(1))
    assert out_rgb.shape == rgb.shape and out_rgb.dtype == np.uint8
    assert out_depth.shape == depth.shape
    assert not np.array_equal(out_rgb, rgb)
    if name == "brightness":
        assert out_rgb.mean() == pytest.approx(min(255, 1.2 * rgb.mean()), rel=0.02)


def test_perturbation_errors_name_field_and_value():
    with pytest.raises(SpecError, match="nonsense"):
        parse_perturbation("nonsense")
    with pytest.raises(SpecError, match="salt_pepper.*7"):
        parse_perturbation("salt_pepper=7")


def test_dark_levels_use_only_the_flashlight(rig):
    scene = rig.scene
    m = scene.model
    scene.lights.apply(Light("C", 1.0))
    active = {m.light(i).name: bool(m.light_active[i]) for i in range(m.nlight)}
    assert active == {"key": False, "fill": False, "flashlight": True}
    assert np.allclose(m.vis.headlight.ambient, 0) and np.allclose(m.vis.headlight.diffuse, 0)
    scene.lights.apply(scene.light)
    assert bool(m.light_active[m.light("key").id])


def test_wrist_camera_attempt():
    """Eye in hand (D435i): the arm moves to its observation pose in the physics, captures, then grasps."""
    config = dataclasses.replace(AttemptConfig(), sensor=SensorConfig(camera="d435i"))
    wrist = Rig(config)
    assert wrist.mount == "wrist"
    record = run_attempt(wrist, load_policy(PolicyRef("oracle")), 0, 1)
    assert record["outcome"]["category"] == "success", record["outcome"]
    assert "observe_pose" in record["timings"]
    obs = wrist.observe(0, 1)  # the Rig moves the arm to its observation pose before it captures
    assert abs(obs.T_world_cam[2, 3] - 0.62) < 0.01  # camera at the observation height
    assert obs.T_world_cam[2, 2] < -0.99  # looking straight down


@pytest.mark.parametrize("name", [p.name for p in PERTURBATIONS.values() if p.touches_depth])
def test_no_interference_makes_a_reading_out_of_a_missing_one(name):
    """Depth without a reading (0, as at a dark or specular spot) stays no reading or becomes one in the scene's
    range: a blur that mixed the zeros in made readings millimetres from the lens, and the harness then placed
    the grasp there (household30 under gaussian_blur: 20 of 100 attempts unreachable, most of the rest missed)."""
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 255, (60, 80, 3)).astype(np.uint8)
    depth = rng.uniform(0.6, 0.8, (60, 80)).astype(np.float32)
    depth[20:26, 30:36] = 0.0  # a hole
    depth[40, 10] = 0.0  # a single missing pixel
    out = apply_perturbations(rgb, depth, ((name, PERTURBATIONS[name].default),), NoiseStreams((4, 4, 1)))[1]
    read = out[out > 0]
    assert read.min() > 0.5 and read.max() < 0.9, (name, float(read.min()), float(read.max()))


# ---- the Kinect v1 preset, and the desk's scale per camera and mount --------------------------------------------


def test_kinect_v1_renders_640_by_480_with_its_K_and_the_projector_shadow():
    """A scene under --camera kinect_v1: the Observation has the preset's size and K, and its depth loses a
    band on the object's -u side (the projector's shadow, about f b (1/z_top - 1/z_desk) wide), not on its +u
    side, where only the edge's dropouts are."""
    spec = CAMERAS["kinect_v1"]
    rig = Rig(AttemptConfig(sensor=SensorConfig(camera="kinect_v1")))
    obs = rig.observe(0, 0)
    assert obs.rgb.shape == (480, 640, 3) and obs.depth.shape == (480, 640)
    assert np.array_equal(obs.K, spec.K) and (spec.fx, spec.fy, spec.cx, spec.cy) == (525.0, 525.0, 319.5, 239.5)
    assert np.array_equal(rig.observe(0, 0).depth, obs.depth)  # the same draws again
    ideal = rig.camera.render_depth(rig.scene.data)
    desk = float(np.median(ideal))
    raised = (ideal > 0) & (ideal < desk - 0.02)
    rows = np.flatnonzero(raised.sum(axis=1) > 10)
    left = right = expected = 0.0
    for row in rows:
        cols = np.flatnonzero(raised[row])
        left += (obs.depth[row, cols[0] - 12 : cols[0]] == 0).sum()
        right += (obs.depth[row, cols[-1] + 1 : cols[-1] + 13] == 0).sum()
        expected += spec.fx * spec.baseline_m * (1 / ideal[row, cols[0]] - 1 / desk)
    assert len(rows) > 20 and left > 3 * right, (left, right)
    assert abs(left - expected) < 1.5 * len(rows), (left / len(rows), expected / len(rows))


@pytest.mark.parametrize("mount", MOUNTS)
@pytest.mark.parametrize("name", sorted(CAMERAS))
def test_desk_metres_per_pixel_is_the_pinhole_scale(name, mount):
    """Height above the desk over f, and what K makes of 10 cm of desk seen from where the camera captures."""
    spec = CAMERAS[name]
    height = (FIXED_CAMERA_POS if mount == "fixed" else WRIST_OBSERVATION_CAMERA_POS)[2] - DESK_TOP_Z
    per_px = desk_metres_per_pixel(name, mount)
    assert per_px == pytest.approx(height / spec.fx, rel=1e-12)
    assert desk_metres_per_pixel(spec) == desk_metres_per_pixel(name, spec.mount)
    T = camera_pose(AttemptConfig(sensor=SensorConfig(camera=name, mount=mount)), spec)
    desk_points = np.array([[0.0, 0.0, DESK_TOP_Z], [0.1, 0.0, DESK_TOP_Z]])
    in_camera = (desk_points - T[:3, 3]) @ T[:3, :3]
    u = spec.fx * in_camera[:, 0] / in_camera[:, 2] + spec.cx
    assert 0.1 / (u[1] - u[0]) == pytest.approx(per_px, rel=1e-9)


def test_render_prints_the_desk_scale(tmp_path, capsys):
    assert main(["render", "--camera", "kinect_v1", "--lights", "normal", "--out", str(tmp_path)]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first == desk_scale_text("kinect_v1", "fixed")
    assert first == "kinect_v1 fixed: 1.33 mm/px at the desk, 224 px = 0.30 m, 300 px = 0.40 m"
    assert np.load(tmp_path / "depth_normal.npy").shape == (480, 640)


def desk_scale_rows() -> list[str]:
    """The README's scale table, row by row, from desk_metres_per_pixel: each preset on its own mount first."""
    rows = []
    for name, spec in CAMERAS.items():
        for mount in sorted(MOUNTS, key=lambda m: m != spec.mount):
            per_px = desk_metres_per_pixel(spec, mount)
            cells = (
                f"`{name}`",
                f"{mount} (its own)" if mount == spec.mount else mount,
                f"{spec.width} × {spec.height}",
                f"{spec.fx:g}",
                f"{capture_height_m(mount):.2f} m",
                f"{1000 * per_px:.2f}",
                f"{224 * per_px:.2f} m",
                f"{300 * per_px:.2f} m",
            )
            rows.append("| " + " | ".join(cells) + " |")
    return rows


def test_the_readme_scale_table_is_the_functions():
    readme = (REPO / "README.md").read_text()
    rows = desk_scale_rows()
    assert [row for row in rows if row not in readme] == []
