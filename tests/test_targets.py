"""GG-CNN-style targets against cases counted by hand: the filled centre third, the angle decoded back by the
map adapter's rule (across +-90 degrees too), width units and clipping, the later rectangle winning an overlap,
clipping at the image border, and round trips through the adapter's crop and peak decoding that the Cornell
criterion accepts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspsim.dataset.targets import FILL_FRACTION, GraspMaps, crop_and_resize, grasp_maps, rectangle_in_crop
from graspsim.grasp import WIDTH_UNIT_PX, GraspPrediction, decode_maps
from graspsim.map_adapter import Crop, prepare_input
from graspsim.rectangles import GraspRectangle, angle_difference, matches
from graspsim.sensors.observation import Observation

DEG = math.pi / 180
SHAPE = (100, 120)
ANGLES_DEG = [0.0, 30.0, -30.0, 45.0, -60.0, 89.0, 89.9, 90.0, -89.0, -89.9]


def filled(maps: GraspMaps) -> set[tuple[int, int]]:
    return {(int(r), int(c)) for r, c in zip(*np.nonzero(maps.quality), strict=True)}


def box(rows: range, cols: range) -> set[tuple[int, int]]:
    return {(r, c) for r in rows for c in cols}


def test_axis_aligned_rectangle_fills_its_centre_third_edges_included():
    # opening 30 px along x -> a third is 10: u in [45, 55]; jaw 10 px along y: v in [35, 45]; 11 x 11 pixels
    maps = grasp_maps([GraspRectangle(50, 40, 0.0, 30, 10)], SHAPE)
    assert filled(maps) == box(range(35, 46), range(45, 56))
    assert int(maps.quality.sum()) == 121


def test_fractional_edges_take_the_pixel_centres_inside():
    # centre u 50.5, opening 36 -> third 12: u in [44.5, 56.5] -> 45..56; jaw 7: v in [36.5, 43.5] -> 37..43
    maps = grasp_maps([GraspRectangle(50.5, 40, 0.0, 36, 7)], SHAPE)
    assert filled(maps) == box(range(37, 44), range(45, 57))


def test_vertical_rectangle_shrinks_along_image_y():
    # angle 90 degrees: the opening (60 -> 20) runs along v: v in [30, 50]; the jaw (10) along u: [45, 55]
    maps = grasp_maps([GraspRectangle(50, 40, math.pi / 2, 60, 10)], SHAPE)
    assert filled(maps) == box(range(30, 51), range(45, 56))


def test_fill_fraction_one_fills_the_whole_rectangle():
    maps = grasp_maps([GraspRectangle(50, 40, 0.0, 30, 10)], SHAPE, fill_fraction=1.0)
    assert filled(maps) == box(range(35, 46), range(35, 66))
    assert FILL_FRACTION == 1 / 3


def test_rotated_rectangle_area_is_a_third_of_its_own():
    rect = GraspRectangle(60, 50, 37 * DEG, 90, 30)
    count = int(grasp_maps([rect], SHAPE).quality.sum())
    assert abs(count - rect.area / 3) < 0.1 * rect.area / 3  # rasterised: the pixels the edges cut differ


@pytest.mark.parametrize("angle_deg", ANGLES_DEG)
def test_angle_decodes_back_by_the_adapter_rule(angle_deg: float):
    rect = GraspRectangle(60, 50, angle_deg * DEG, 45, 20)
    maps = grasp_maps([rect], SHAPE)
    inside = maps.quality == 1
    decoded = 0.5 * np.arctan2(maps.sin2[inside], maps.cos2[inside])
    assert max(angle_difference(float(a), rect.angle) for a in decoded) < 1e-6
    if 5 < abs(angle_deg) < 85:  # graspsim's sign (towards +y), not GG-CNN's: the mirrored angle is far off
        assert angle_difference(float(decoded[0]), -rect.angle) > 5 * DEG


def test_width_is_the_whole_opening_in_units_of_the_scale_and_clipped():
    maps = grasp_maps([GraspRectangle(30, 30, 0.0, 75, 10)], SHAPE)
    assert set(np.unique(maps.width[maps.quality == 1])) == {np.float32(0.5)}  # 75 / 150, not the third's 25
    wide = grasp_maps([GraspRectangle(60, 50, 0.0, 300, 10)], SHAPE)
    assert wide.width.max() == 1.0 and set(np.unique(wide.width)) == {0.0, 1.0}
    scaled = grasp_maps([GraspRectangle(30, 30, 0.0, 50, 10)], SHAPE, width_scale_px=100.0)
    assert set(np.unique(scaled.width[scaled.quality == 1])) == {np.float32(0.5)}
    assert WIDTH_UNIT_PX == 150.0


def test_later_rectangle_overwrites_an_overlap_on_every_map():
    first = GraspRectangle(50, 40, 0.0, 30, 10)  # fills u 45..55, v 35..45
    second = GraspRectangle(58, 40, math.pi / 2, 60, 4)  # fills u 56..60, v 30..50: no overlap yet
    overlapping = GraspRectangle(53, 40, math.pi / 2, 90, 6)  # fills u 50..56, v 25..55
    for later, earlier in ((overlapping, first), (first, overlapping)):
        maps = grasp_maps([earlier, later], SHAPE)
        alone = grasp_maps([later], SHAPE)
        mask = alone.quality == 1
        for name in ("quality", "cos2", "sin2", "width"):
            assert np.array_equal(getattr(maps, name)[mask], getattr(alone, name)[mask]), name
    maps = grasp_maps([first, overlapping], SHAPE)
    assert maps.cos2[40, 47] == pytest.approx(1.0) and maps.cos2[40, 53] == pytest.approx(-1.0)
    assert maps.width[40, 47] == pytest.approx(30 / 150) and maps.width[40, 53] == pytest.approx(90 / 150)
    disjoint = grasp_maps([first, second], SHAPE)
    assert int(disjoint.quality.sum()) == 121 + 5 * 21


def test_empty_list_gives_the_background_only():
    maps = grasp_maps([], SHAPE)
    assert not maps.quality.any() and not maps.sin2.any() and not maps.width.any()
    assert np.all(maps.cos2 == 1.0)  # the reference's angle 0 off grasps: cos 2*0


def test_dtype_shape_and_stack():
    maps = grasp_maps([GraspRectangle(50, 40, 0.3, 30, 10)], SHAPE)
    for array in (maps.quality, maps.cos2, maps.sin2, maps.width):
        assert array.dtype == np.float32 and array.shape == SHAPE
    assert maps.shape == SHAPE
    stacked = maps.stack()
    assert stacked.shape == (4, *SHAPE) and stacked.dtype == np.float32
    assert np.array_equal(stacked[2], maps.sin2)


def test_rectangle_partly_or_wholly_outside_is_clipped():
    corner = grasp_maps([GraspRectangle(0, 0, 0.0, 30, 10)], SHAPE)  # u, v in [-5, 5]: 6 x 6 inside
    assert filled(corner) == box(range(0, 6), range(0, 6))
    far = grasp_maps([GraspRectangle(-100, 500, 0.7, 30, 10), GraspRectangle(119, 99, 0.0, 30, 10)], SHAPE)
    assert filled(far) == box(range(94, 100), range(114, 120))


def test_bad_arguments_are_refused():
    rect = GraspRectangle(50, 40, 0.0, 30, 10)
    with pytest.raises(ValueError, match="shape"):
        grasp_maps([rect], (0, 10))
    with pytest.raises(ValueError, match="shape"):
        grasp_maps([rect], (10.0, 10))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="width_scale_px"):
        grasp_maps([rect], SHAPE, width_scale_px=0.0)
    with pytest.raises(ValueError, match="fill_fraction"):
        grasp_maps([rect], SHAPE, fill_fraction=0.0)
    with pytest.raises(TypeError, match="positives\\[0\\]"):
        grasp_maps([GraspPrediction(50, 40, 0.0, 30, 1.0)], SHAPE)  # type: ignore[list-item]


CROP = Crop(u0=80, v0=0, side=480, size=224)  # a 640 x 480 observation's centre square, as table_crop cuts it
OBS_SHAPE = (480, 640)


def test_rectangle_in_crop_inverts_to_observation():
    rect = GraspRectangle(301.3, 207.9, 0.4, 90, 45)
    inner = rectangle_in_crop(rect, CROP)
    assert CROP.to_observation(inner.v, inner.u) == pytest.approx((rect.u, rect.v))
    assert inner.width * CROP.scale == pytest.approx(rect.width) and inner.angle == rect.angle


def decode_to_observation(maps: GraspMaps) -> GraspRectangle:
    """The map adapter's decoding of its predict(): peak, then back to observation pixels."""
    g = decode_maps(maps.quality, maps.cos2, maps.sin2, maps.width)[0]
    u, v = CROP.to_observation(g.row, g.col)
    return GraspRectangle.from_prediction(GraspPrediction(u, v, g.angle, g.width_px * CROP.scale, g.quality))


@pytest.mark.parametrize("angle_deg", ANGLES_DEG)
def test_round_trip_through_the_adapter_decoding_matches(angle_deg: float):
    rect = GraspRectangle(330, 260, angle_deg * DEG, 96, 48)  # height = width / 2, the adapter's default
    maps = grasp_maps([rectangle_in_crop(rect, CROP)], (CROP.size, CROP.size))
    got = decode_to_observation(maps)
    assert matches(got, [rect])
    assert angle_difference(got.angle, rect.angle) < 0.5 * DEG
    assert got.width == pytest.approx(rect.width, rel=0.01)
    # Q is a plateau over the filled third: its peak may be anywhere on it, not only at the centre
    du, dv = got.u - rect.u, got.v - rect.v
    along = du * math.cos(rect.angle) + dv * math.sin(rect.angle)
    across = dv * math.cos(rect.angle) - du * math.sin(rect.angle)
    assert abs(along) <= rect.width * FILL_FRACTION / 2 + CROP.scale
    assert abs(across) <= rect.height / 2 + CROP.scale


def test_maps_drawn_in_the_observation_and_cropped_decode_alike():
    rect = GraspRectangle(330, 260, 60 * DEG, 96, 48)
    # drawn in observation pixels with the width unit scaled, then cut as the adapter cuts the observation
    full = grasp_maps([rect], OBS_SHAPE, width_scale_px=WIDTH_UNIT_PX * CROP.scale)
    cropped = crop_and_resize(full, CROP)
    assert isinstance(cropped, GraspMaps) and cropped.shape == (CROP.size, CROP.size)
    assert set(np.unique(cropped.quality)) == {0.0, 1.0}  # nearest: no blended labels
    got = decode_to_observation(cropped)
    assert matches(got, [rect]) and angle_difference(got.angle, rect.angle) < 0.5 * DEG
    direct = grasp_maps([rectangle_in_crop(rect, CROP)], (CROP.size, CROP.size))
    assert np.mean(cropped.quality != direct.quality) < 0.01  # the two routes differ only along the edges


def test_crop_and_resize_lines_up_with_the_network_input():
    depth = np.full(OBS_SHAPE, 1.0, np.float32)
    depth[200:260, 300:400] = 0.9  # an object the network should see where its label is
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    obs = Observation(None, depth, K, np.eye(4))
    x, crop = prepare_input(obs, "depth", 224)
    assert crop == CROP
    seen = x[0, 0].numpy() < x[0, 0].numpy().max()
    assert np.array_equal(crop_and_resize((depth < 1.0).astype(np.uint8), crop) == 1, seen)
    rgb = np.zeros((*OBS_SHAPE, 3), np.uint8)
    assert crop_and_resize(rgb, crop).shape == (224, 224, 3)


def test_crop_and_resize_refuses_a_crop_of_another_image_or_size():
    with pytest.raises(ValueError, match="does not fit"):
        crop_and_resize(np.zeros((100, 100), np.float32), CROP)
    with pytest.raises(ValueError, match="size"):
        crop_and_resize(np.zeros(OBS_SHAPE, np.float32), CROP, size=300)
    with pytest.raises(ValueError, match="shape"):
        crop_and_resize(np.zeros((*OBS_SHAPE, 2), np.float32), CROP)
