"""The colour sensor model and the depth noise model against straightforward reference implementations.

The models sample their distributions in fast ways (a per-level inverse-CDF table for colour, Box-Muller and
sparse grazing tests for depth); these tests hold them to the physical model written out plainly here."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from graspsim.errors import SpecError
from graspsim.sensors.camera import CAMERAS
from graspsim.sensors.depth_noise import DepthNoiseModel
from graspsim.sensors.lowlight import POISSON_BELOW_E, ColourSensorModel
from graspsim.sensors.pipeline import depth_noise_model

CAMERA_OF_KIND = {"tof": "femto_w", "stereo": "d435i", "structured_light": "kinect_v1"}


def reference_colour(
    rgb: np.ndarray, model: ColourSensorModel, rng: np.random.Generator, poisson_below: float = POISSON_BELOW_E
) -> tuple[np.ndarray, float]:
    """The colour model drawn the plain way: electrons, then noise, gain, clip, gamma, quantise (float64)."""
    linear = (rgb / 255.0) ** 2.2
    gain = float(np.clip(model.target_mean / max(linear.mean(), 1e-9), 1.0, model.max_gain))
    expected = linear * model.full_well_e
    electrons = expected + np.sqrt(expected) * rng.standard_normal(expected.shape)
    few = expected < poisson_below
    electrons[few] = rng.poisson(expected[few])
    electrons += model.read_noise_e * rng.standard_normal(expected.shape)
    exposed = np.clip(electrons * gain / model.full_well_e, 0.0, 1.0)
    return np.round(exposed ** (1 / 2.2) * 255).astype(np.uint8), gain


def level_frame(levels: np.ndarray, copies: int) -> np.ndarray:
    """An (H, W, 3) uint8 frame holding each level `copies` times."""
    values = np.repeat(levels.astype(np.uint8), copies)
    return values.reshape(-1, 50, 3)


def compare_per_level(rgb: np.ndarray, ours: np.ndarray, reference: np.ndarray) -> list[str]:
    """Per input level: output mean and std of the model against the reference's; the failures, described."""
    failures = []
    for level in np.unique(rgb):
        at = rgb == level
        a, b = ours[at].astype(np.float64), reference[at].astype(np.float64)
        scale = max(a.std(), b.std(), 0.05)
        mean_tol = 4.5 * scale * np.sqrt(2.0 / at.sum()) + 0.01
        std_tol = 0.06 * scale + 0.02
        if abs(a.mean() - b.mean()) > mean_tol or abs(a.std() - b.std()) > std_tol:
            failures.append(f"level {level}: mean {a.mean():.3f} vs {b.mean():.3f}, std {a.std():.3f} vs {b.std():.3f}")
    return failures


def max_cdf_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sample Kolmogorov-Smirnov statistic of two samples of output levels."""
    grid = np.arange(257)
    ca = np.searchsorted(np.sort(a), grid, side="right") / a.size
    cb = np.searchsorted(np.sort(b), grid, side="right") / b.size
    return float(np.abs(ca - cb).max())


DIM_LEVELS = np.arange(0, 48)  # a frame this dark saturates the gain; levels below 35 get < 50 electrons


@pytest.mark.parametrize(
    "name, model, levels, copies",
    [
        ("normal light", ColourSensorModel(), np.arange(256), 3000),
        ("dim frame", ColourSensorModel(), DIM_LEVELS, 12000),
        ("dim, low read noise", ColourSensorModel(read_noise_e=0.5), DIM_LEVELS, 12000),  # Poisson's shape shows
    ],
)
def test_colour_model_matches_the_reference_per_level(name, model, levels, copies):
    rgb = level_frame(levels, copies)
    ours, gain = model.apply(rgb, np.random.default_rng(1))
    reference, reference_gain = reference_colour(rgb, model, np.random.default_rng(2))
    assert ours.dtype == np.uint8 and ours.shape == rgb.shape
    assert gain == pytest.approx(reference_gain, rel=1e-12)
    if name.startswith("dim"):
        assert gain == model.max_gain  # the gain saturates: few electrons, amplified
        assert (model.full_well_e * (levels / 255) ** 2.2 < POISSON_BELOW_E).sum() > 30  # exact Poisson levels
    else:
        assert gain == 1.0
    assert compare_per_level(rgb, ours, reference) == []
    # the whole distribution, level by level, not only its first two moments (KS at p ~ 0.001 per level)
    for level in levels:
        at = rgb == level
        assert max_cdf_gap(ours[at], reference[at]) < 1.95 * np.sqrt(2.0 / at.sum()), (name, level)


def test_colour_comparison_catches_a_wrong_model():
    """The per-level comparison fails for a model that is close but not the same (the test can fail)."""
    rgb = level_frame(DIM_LEVELS, 12000)
    reference, _ = reference_colour(rgb, ColourSensorModel(), np.random.default_rng(2))
    for wrong in (ColourSensorModel(read_noise_e=3.6), ColourSensorModel(full_well_e=3600.0)):
        ours, _ = wrong.apply(rgb, np.random.default_rng(1))
        assert compare_per_level(rgb, ours, reference) != [], wrong
    # and the Poisson levels are Poisson: a normal approximation everywhere is told apart at low read noise
    model = ColourSensorModel(read_noise_e=0.5)
    gaussian, _ = reference_colour(rgb, model, np.random.default_rng(2), poisson_below=0.0)
    ours, _ = model.apply(rgb, np.random.default_rng(1))
    assert len(compare_per_level(rgb, ours, gaussian)) > 3


def test_colour_output_cdf_is_the_reference_distribution():
    """The table the sampler inverts: per level, P(output <= k) against a large reference sample at gain 3."""
    model = ColourSensorModel()
    cdf = model.output_cdf(3.0)
    assert cdf.shape == (256, 255) and np.all(np.diff(cdf, axis=1) >= 0)
    rng = np.random.default_rng(5)
    for level in (0, 3, 20, 34, 35, 60, 128, 255):
        rgb = np.full(200_000, level, np.uint8)
        expected = (level / 255.0) ** 2.2 * model.full_well_e
        if expected < POISSON_BELOW_E:
            electrons = rng.poisson(expected, rgb.size).astype(np.float64)
        else:
            electrons = expected + np.sqrt(expected) * rng.standard_normal(rgb.size)
        electrons += model.read_noise_e * rng.standard_normal(rgb.size)
        out = np.round(np.clip(electrons * 3.0 / model.full_well_e, 0, 1) ** (1 / 2.2) * 255)
        empirical = np.searchsorted(np.sort(out), np.arange(255), side="right") / out.size
        assert np.abs(empirical - cdf[level]).max() < 0.006, level


def test_colour_model_is_deterministic_per_generator_state():
    rgb = np.random.default_rng(0).integers(0, 256, (48, 64, 3)).astype(np.uint8)
    model = ColourSensorModel()
    a, gain_a = model.apply(rgb, np.random.default_rng(7))
    b, gain_b = model.apply(rgb, np.random.default_rng(7))
    c, _ = model.apply(rgb, np.random.default_rng(8))
    assert np.array_equal(a, b) and gain_a == gain_b
    assert not np.array_equal(a, c)
    dim = (rgb // 10).astype(np.uint8)  # the ambiguous-cell refinement draws too: still deterministic
    assert np.array_equal(model.apply(dim, np.random.default_rng(3))[0], model.apply(dim, np.random.default_rng(3))[0])


def test_colour_model_rejects_bad_input():
    with pytest.raises(SpecError, match="bits"):
        ColourSensorModel(bits=12)
    with pytest.raises(SpecError, match="full_well_e"):
        ColourSensorModel(full_well_e=0.0)
    with pytest.raises(SpecError, match="uint8"):
        ColourSensorModel().apply(np.zeros((4, 4, 3), np.float32), np.random.default_rng(0))


# ---- depth --------------------------------------------------------------------------------------------------


def reference_depth(depth: np.ndarray, K: np.ndarray, model: DepthNoiseModel, rng: np.random.Generator) -> np.ndarray:
    """The depth model drawn the plain way (float64, numpy.gradient normals, a uniform per pixel)."""
    z = depth.astype(np.float64)
    noisy = model.quantise(z + rng.standard_normal(z.shape) * model.sigma(z))
    jump = reference_jumps(z, model.edge_jump_m)
    drop = jump & (rng.random(z.shape) < model.edge_dropout)
    lost = ~(z > 0) | drop | (reference_grazing(z, K, model.grazing_deg) & ~jump)
    return np.where(lost, 0.0, noisy)


def reference_jumps(z: np.ndarray, jump_m: float) -> np.ndarray:
    jump = np.zeros(z.shape, bool)
    horizontal = np.abs(np.diff(z, axis=1)) > jump_m
    vertical = np.abs(np.diff(z, axis=0)) > jump_m
    jump[:, 1:] |= horizontal
    jump[:, :-1] |= horizontal
    jump[1:] |= vertical
    jump[:-1] |= vertical
    return jump


def reference_grazing(z: np.ndarray, K: np.ndarray, grazing_deg: float) -> np.ndarray:
    h, w = z.shape
    xn = ((np.arange(w) - K[0, 2]) / K[0, 0])[None, :]
    yn = ((np.arange(h) - K[1, 2]) / K[1, 1])[:, None]
    points = np.stack(np.broadcast_arrays(xn * z, yn * z, z), axis=-1)
    normal = np.cross(np.gradient(points, axis=1), np.gradient(points, axis=0))
    ray = np.stack(np.broadcast_arrays(xn, yn, np.ones_like(z)), axis=-1)
    with np.errstate(invalid="ignore"):  # no normal (0 / 0): not grazing, as in the model
        cos = np.abs((normal * ray).sum(-1)) / (np.linalg.norm(normal, axis=-1) * np.linalg.norm(ray, axis=-1))
    return cos < np.cos(np.radians(grazing_deg))


def tilted_plane(K: np.ndarray, shape: tuple[int, int], tilt_deg: float, distance: float) -> np.ndarray:
    """Depth of a plane through (0, 0, distance) whose normal is tilted tilt_deg from the optical axis (about
    an axis between the image's x and y), 0 where it lies behind the camera or beyond 4 m."""
    h, w = shape
    a = ((np.arange(w) - K[0, 2]) / K[0, 0])[None, :]
    b = ((np.arange(h) - K[1, 2]) / K[1, 1])[:, None]
    t = np.radians(tilt_deg)
    normal = np.array([np.sin(t) * 0.8, np.sin(t) * 0.6, np.cos(t)])
    z = distance * normal[2] / (normal[0] * a + normal[1] * b + normal[2])
    return np.where((z > 0) & (z < 4.0), z, 0.0).astype(np.float32)


@pytest.mark.parametrize("kind", sorted(CAMERA_OF_KIND))
@pytest.mark.parametrize("distance", [0.5, 1.0, 2.0])
def test_depth_sigma_on_a_flat_plane_matches_the_reference(kind, distance):
    spec = CAMERAS[CAMERA_OF_KIND[kind]]
    model = depth_noise_model(spec)
    plane = np.full((spec.height, spec.width), distance, np.float32)
    ours = model.apply(plane, spec.K, np.random.default_rng(1))
    reference = reference_depth(plane, spec.K, model, np.random.default_rng(2))
    assert ours.dtype == np.float32 and ours.shape == plane.shape
    assert (ours > 0).all()  # no edges, no grazing: every reading kept
    error, reference_error = ours.astype(np.float64) - distance, reference - distance
    assert error.std() == pytest.approx(reference_error.std(), rel=0.02)
    step = 0.001 if kind == "tof" else distance**2 / (8 * model.focal_px * model.baseline_m)
    expected = np.hypot(float(model.sigma(np.array(distance))), step / np.sqrt(12))  # plus quantisation
    assert error.std() == pytest.approx(expected, rel=0.12)
    assert abs(error.mean() - reference_error.mean()) < 4 * error.std() / np.sqrt(error.size) + 1e-5
    # Gaussian in shape: tails and kurtosis of the standardised error (tof: its 1 mm steps are small at 2 m)
    if kind == "tof" and distance == 2.0:
        standard = (error - error.mean()) / error.std()
        assert (np.abs(standard) > 3).mean() == pytest.approx(0.0027, abs=0.0005)
        assert (standard**4).mean() == pytest.approx(3.0, abs=0.1)


@pytest.mark.parametrize("kind", sorted(CAMERA_OF_KIND))
def test_depth_is_quantised_in_the_sensor_steps(kind):
    spec = CAMERAS[CAMERA_OF_KIND[kind]]
    model = depth_noise_model(spec)
    rows, cols = np.mgrid[0:200, 0:300]
    depth = (0.5 + 0.002 * cols + 0.001 * rows).astype(np.float32)  # a gentle slope from 0.5 to 1.3 m
    out = model.apply(depth, spec.K, np.random.default_rng(1)).astype(np.float64)
    kept = out[out > 0]
    assert kept.size == out.size
    steps = kept * 1000.0 if kind == "tof" else model.focal_px * model.baseline_m / kept * 8.0  # mm, or 1/8 px
    assert np.abs(steps - np.round(steps)).max() < 2e-3


def test_structured_light_steps_grow_with_the_square_of_depth():
    """Khoshelham & Elberink's resolution: a 1/8 px disparity step is z^2 / (8 f b) of depth."""
    model = depth_noise_model(CAMERAS["kinect_v1"])
    steps = []
    for z in (0.6, 1.2, 2.4):
        levels = np.unique(model.quantise(np.linspace(z - 0.02, z + 0.02, 40_001)))
        steps.append(float(np.median(np.diff(levels))))
        assert steps[-1] == pytest.approx(z**2 / (8 * 580.0 * 0.075), rel=0.01), z
    assert steps[1] / steps[0] == pytest.approx(4.0, rel=0.02) and steps[2] / steps[1] == pytest.approx(4.0, rel=0.02)
    assert steps[0] == pytest.approx(0.0010, abs=0.0001)  # about 1 mm at 0.6 m, 1.6 cm at 2.4 m


def reference_shadow(z: np.ndarray, K: np.ndarray, baseline_m: float, samples: int = 600) -> np.ndarray:
    """Pixels the projector (baseline_m along the camera's +x) cannot light, by marching its ray to each
    pixel's point: lit unless some point of the ray lies behind what the camera sees there (the scene as a
    height field: a depth image's surfaces are solid behind)."""
    h, w = z.shape
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    x, y = (cols - cx) / fx * z, (rows - cy) / fy * z
    shadowed = np.zeros(z.shape, bool)
    near = z[z > 0].min()
    for t in np.linspace(0.0, 1.0, samples)[:-1]:
        s = near / np.where(z > 0, z, 1.0) * (1 - t) + t  # from the nearest surface's depth to the point
        qx, qy, qz = baseline_m + s * (x - baseline_m), s * y, s * z
        u = np.rint(fx * qx / qz + cx).astype(int)
        v = np.rint(fy * qy / qz + cy).astype(int)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        seen = np.where(inside, z[np.clip(v, 0, h - 1), np.clip(u, 0, w - 1)], np.inf)
        shadowed |= (seen > 0) & (seen < qz - 1e-4)
    return shadowed & (z > 0)


@pytest.mark.parametrize("top", [0.55, 0.62])
def test_projector_shadow_is_a_band_left_of_a_raised_box(top):
    """A box top at `top` on a desk at 0.70 m: the band on its -u side is f b (1/top - 1/desk) pixels wide,
    and nothing else is lost (no dropout asked for, no grazing surface)."""
    spec = CAMERAS["kinect_v1"]
    model = dataclasses.replace(depth_noise_model(spec), edge_dropout=0.0)
    depth = np.full((spec.height, spec.width), 0.70, np.float32)
    depth[150:300, 250:400] = top
    lost = model.apply(depth, spec.K, np.random.default_rng(0)) == 0
    width = spec.fx * 0.075 * (1 / top - 1 / 0.70)
    band = lost[150:300, :250]
    assert np.abs(band.sum(axis=1) - width).max() <= 1.0, (band.sum(axis=1), width)
    assert band[:, 250 - int(width) :].all()  # against the box's edge
    lost[150:300, :250] = False
    assert not lost.any()  # the box's top, its other sides, the desk elsewhere: every reading kept


def test_projector_shadow_matches_marched_rays_on_a_cluttered_desk():
    """Boxes, a cylinder-like step and a ramp on a tilted desk: the per-row scan is the ray-marched shadow."""
    spec = CAMERAS["kinect_v1"].resized(200, 150)
    z = tilted_plane(spec.K, (150, 200), 20.0, 0.72).astype(np.float64)
    z[30:70, 40:80] -= 0.12
    z[90:130, 120:150] -= 0.05
    rows, cols = np.mgrid[0:150, 0:200]
    z[(rows - 50) ** 2 + (cols - 150) ** 2 < 15**2] -= 0.08
    z[100:140, 20:70] -= np.linspace(0.0, 0.1, 50)[None, :]  # rising towards +u: its far end casts a band
    z = z.astype(np.float32)
    model = dataclasses.replace(depth_noise_model(spec), edge_dropout=0.0, grazing_deg=90.0)
    ours = model.apply(z, spec.K, np.random.default_rng(0)) == 0
    expected = reference_shadow(z.astype(np.float64), spec.K, model.baseline_m)
    assert expected.sum() > 150  # bands worth comparing
    assert (ours != expected).sum() <= 0.02 * expected.sum(), ((ours & ~expected).sum(), (expected & ~ours).sum())


def test_depth_dropout_at_a_step_edge():
    spec = CAMERAS["femto_w"]
    model = DepthNoiseModel("tof", spec.fx)
    depth = np.full((2000, 300), 0.7, np.float32)
    depth[:, 150:] = 0.8  # a 10 cm step: columns 149 and 150 are discontinuity pixels
    K = spec.K.copy()
    K[1, 2] = 999.5
    out = model.apply(depth, K, np.random.default_rng(4))
    edge = out[:, 149:151]
    assert (edge == 0).mean() == pytest.approx(model.edge_dropout, abs=0.03)
    rest = np.delete(out, [149, 150], axis=1)
    assert (rest > 0).all()
    never = DepthNoiseModel("tof", spec.fx, edge_dropout=0.0).apply(depth, K, np.random.default_rng(4))
    assert (never > 0).all()
    always = DepthNoiseModel("tof", spec.fx, edge_dropout=1.0).apply(depth, K, np.random.default_rng(4))
    assert (always[:, 149:151] == 0).all() and (np.delete(always, [149, 150], axis=1) > 0).all()


@pytest.mark.parametrize("tilt", [60.0, 72.0, 76.0, 80.0])
def test_grazing_mask_matches_the_reference_on_a_tilted_plane(tilt):
    spec = CAMERAS["femto_w"]
    model = DepthNoiseModel("tof", spec.fx, edge_dropout=0.0)  # zeros: no reading or grazing only
    plane = tilted_plane(spec.K, (spec.height, spec.width), tilt, 0.9)
    ours = model.apply(plane, spec.K, np.random.default_rng(0)) == 0
    z = plane.astype(np.float64)
    expected = ~(z > 0) | (reference_grazing(z, spec.K, model.grazing_deg) & ~reference_jumps(z, model.edge_jump_m))
    assert (ours != expected).mean() < 1e-4, (tilt, (ours != expected).sum())
    if tilt in (76.0, 80.0):  # the limit (78 deg) crosses the image: both kinds of pixel, many of each
        assert 0.05 < expected.mean() < 0.95


def test_grazing_mask_on_a_rendered_frame_is_the_reference():
    """Edges, object faces and the desk together (a synthetic scene: boxes on a tilted desk)."""
    spec = CAMERAS["kinect_v2"]
    z = tilted_plane(spec.K, (spec.height, spec.width), 35.0, 0.8).astype(np.float64)
    z[100:180, 120:260] -= 0.06  # a box top
    z[250:330, 300:420] = np.linspace(0.5, 2.0, 120)[None, :]  # a steep ramp face
    model = DepthNoiseModel("tof", spec.fx, edge_dropout=0.0)
    ours = model.apply(z.astype(np.float32), spec.K, np.random.default_rng(0)) == 0
    z32 = z.astype(np.float32).astype(np.float64)
    expected = ~(z32 > 0) | (reference_grazing(z32, spec.K, 78.0) & ~reference_jumps(z32, 0.03))
    assert 0.2 < expected[250:330, 300:420].mean() < 0.9  # the limit crosses the ramp
    assert (ours != expected).sum() <= 2


def test_missing_depth_stays_zero():
    spec = CAMERAS["femto_w"]
    model = DepthNoiseModel("tof", spec.fx)
    depth = np.full((120, 160), 0.7, np.float32)
    depth[30:60, 40:90] = 0.0
    out = model.apply(depth, spec.K, np.random.default_rng(2))
    assert (out[30:60, 40:90] == 0).all()
    border = reference_jumps(depth.astype(np.float64), model.edge_jump_m)
    assert (out[~border & (depth > 0)] > 0).all()  # elsewhere only the hole's rim may lose readings


def test_depth_noise_is_deterministic_per_generator_state():
    spec = CAMERAS["d435i"]
    model = DepthNoiseModel("stereo", spec.fx, spec.baseline_m)
    depth = tilted_plane(spec.K, (spec.height, spec.width), 50.0, 0.6)
    depth[100:200, 100:300] -= 0.1
    before = depth.copy()
    a = model.apply(depth, spec.K, np.random.default_rng(9))
    b = model.apply(depth, spec.K, np.random.default_rng(9))
    c = model.apply(depth, spec.K, np.random.default_rng(10))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.array_equal(depth, before)  # the input is not written to


def test_depth_model_rejects_bad_input():
    with pytest.raises(SpecError, match="kind"):
        DepthNoiseModel("lidar", 500.0)
    with pytest.raises(SpecError, match="edge_dropout"):
        DepthNoiseModel("tof", 500.0, edge_dropout=1.5)
    with pytest.raises(SpecError, match="depth"):
        DepthNoiseModel("tof", 500.0).apply(np.zeros(10, np.float32), np.eye(3), np.random.default_rng(0))
