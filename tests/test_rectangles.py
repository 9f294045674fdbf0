"""The Cornell rectangle metric against cases computed by hand: IoU of known overlaps, the angle taken modulo
180 degrees (across +-90 too), the criterion at both of its edges, corners read back, and the accuracy's
interval as graspsim.dataset.evaluate counts it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspsim.dataset.evaluate import CellResult, Verdict, cell_result
from graspsim.grasp import GraspPrediction
from graspsim.rectangles import GraspRectangle, angle_difference, matches, rectangle_iou

DEG = math.pi / 180


def rect(u: float = 200.0, v: float = 150.0, angle_deg: float = 0.0, width: float = 40.0, height: float = 20.0):
    return GraspRectangle(u, v, angle_deg * DEG, width, height)


def shifted(r: GraspRectangle, along: float) -> GraspRectangle:
    """r moved by `along` px in its own closing direction."""
    return GraspRectangle(r.u + along * math.cos(r.angle), r.v + along * math.sin(r.angle), r.angle, r.width, r.height)


def sampled_iou(a: GraspRectangle, b: GraspRectangle, step: float = 0.1) -> float:
    """IoU by counting grid points inside each rectangle in its own frame: independent of OpenCV and of
    corners(), so it pins down which way the angle turns."""
    reach = max(a.width, a.height, b.width, b.height)
    lo_u, hi_u = min(a.u, b.u) - reach, max(a.u, b.u) + reach
    lo_v, hi_v = min(a.v, b.v) - reach, max(a.v, b.v) + reach
    x, y = np.meshgrid(np.arange(lo_u, hi_u, step), np.arange(lo_v, hi_v, step))

    def inside(r: GraspRectangle) -> np.ndarray:
        dx, dy = x - r.u, y - r.v
        along = dx * math.cos(r.angle) + dy * math.sin(r.angle)
        across = -dx * math.sin(r.angle) + dy * math.cos(r.angle)
        return (np.abs(along) <= r.width / 2) & (np.abs(across) <= r.height / 2)

    ia, ib = inside(a), inside(b)
    return float((ia & ib).sum() / (ia | ib).sum())


# --- IoU of configurations computed by hand ---


def test_identical_rectangles_have_iou_one():
    assert rectangle_iou(rect(angle_deg=37.0), rect(angle_deg=37.0)) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("angle_deg", [0.0, 17.0, 45.0, -60.0, 89.9, 90.0])
def test_shifted_by_half_its_width_is_one_third(angle_deg: float):
    # overlap w/2 * h, union 3/2 w * h
    r = rect(angle_deg=angle_deg)
    assert rectangle_iou(r, shifted(r, r.width / 2)) == pytest.approx(1 / 3, abs=1e-5)


def test_square_turned_90_degrees_is_itself():
    assert rectangle_iou(rect(width=30, height=30), rect(angle_deg=90, width=30, height=30)) == pytest.approx(1.0)


def test_two_to_one_rectangle_turned_90_degrees():
    # 40 x 20 crossed with 20 x 40: overlap 20 x 20 = 400, union 800 + 800 - 400 = 1200
    assert rectangle_iou(rect(), rect(angle_deg=90)) == pytest.approx(400 / 1200, abs=1e-6)


def test_disjoint_and_edge_touching_rectangles_have_iou_zero():
    assert rectangle_iou(rect(), rect(u=500.0)) == 0.0
    assert rectangle_iou(rect(), shifted(rect(), 40.0)) == pytest.approx(0.0, abs=1e-9)  # sharing one edge


def test_nested_rectangles_give_the_area_ratio():
    assert rectangle_iou(rect(), rect(width=20, height=10)) == pytest.approx(200 / 800)
    inner = rect(angle_deg=45, width=20, height=10)  # turned, well inside a 100 px square
    assert rectangle_iou(rect(width=100, height=100), inner) == pytest.approx(200 / 10000)
    assert rectangle_iou(inner, rect(width=100, height=100)) == pytest.approx(200 / 10000)  # symmetric


@pytest.mark.parametrize(
    ("a", "b"),
    [
        (rect(angle_deg=20), rect(u=212.0, v=141.0, angle_deg=-35, width=50, height=14)),
        (rect(angle_deg=70, width=60), rect(u=190.0, v=160.0, angle_deg=10, height=30)),
        (rect(angle_deg=89), rect(u=203.0, v=152.0, angle_deg=-89, width=45)),  # straddling +-90
    ],
)
def test_iou_agrees_with_counting_points(a: GraspRectangle, b: GraspRectangle):
    assert rectangle_iou(a, b) == pytest.approx(sampled_iou(a, b), abs=0.01)


def test_rectangles_straddling_90_degrees_overlap_as_their_small_angle_says():
    # 89 and -89 degrees are 2 degrees apart, as 1 and -1 are
    assert rectangle_iou(rect(angle_deg=89), rect(angle_deg=-89)) == pytest.approx(
        rectangle_iou(rect(angle_deg=1), rect(angle_deg=-1)), abs=1e-5
    )


# --- angles ---


@pytest.mark.parametrize(
    ("a_deg", "b_deg", "expected_deg"),
    [(89, -89, 2), (-89, 89, 2), (0, 180, 0), (10, -170, 0), (90, -90, 0), (0, 90, 90), (45, -45, 90), (30, 0, 30)],
)
def test_angle_difference_is_modulo_180_degrees(a_deg: float, b_deg: float, expected_deg: float):
    assert angle_difference(a_deg * DEG, b_deg * DEG) == pytest.approx(expected_deg * DEG, abs=1e-9)


def test_rectangle_angle_is_wrapped_to_the_half_open_range():
    assert rect(angle_deg=-90).angle == pytest.approx(math.pi / 2)
    assert rect(angle_deg=190).angle == pytest.approx(10 * DEG)
    assert rect(angle_deg=-100).angle == pytest.approx(80 * DEG)
    assert rect(angle_deg=-100).width == 40.0  # the sizes do not change


# --- corners ---


def test_corners_by_hand():
    # closing along x: p0 -> p1 spans the opening, p1 -> p2 is a jaw
    np.testing.assert_allclose(
        GraspRectangle(10, 20, 0.0, 4, 2).corners(), [[8, 19], [12, 19], [12, 21], [8, 21]], atol=1e-12
    )
    # closing along image +y: the opening runs down the image
    np.testing.assert_allclose(
        GraspRectangle(10, 20, math.pi / 2, 4, 2).corners(), [[11, 18], [11, 22], [9, 22], [9, 18]], atol=1e-12
    )


def test_from_corners_by_hand():
    # opening (4, 3): 5 px at atan2(3, 4); jaw (-6, 8): 10 px
    r = GraspRectangle.from_corners([[0, 0], [4, 3], [-2, 11], [-6, 8]])
    assert (r.u, r.v) == pytest.approx((-1.0, 5.5))
    assert r.angle == pytest.approx(math.atan2(3, 4))
    assert (r.width, r.height) == pytest.approx((5.0, 10.0))


def test_from_corners_reads_either_winding_and_either_start_of_the_first_edge():
    # the first edge's direction is all that sets the angle, and a grasp turned by 180 degrees is the same
    forward = GraspRectangle.from_corners([[0, 0], [4, 3], [-2, 11], [-6, 8]])
    backward = GraspRectangle.from_corners([[4, 3], [0, 0], [-6, 8], [-2, 11]])
    assert backward.angle == pytest.approx(forward.angle)
    assert rectangle_iou(forward, backward) == pytest.approx(1.0)


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, -45.0, 89.0, 90.0, -89.999, 135.0])
def test_corners_round_trip(angle_deg: float):
    r = GraspRectangle(321.5, 87.25, angle_deg * DEG, 55.0, 12.5)
    back = GraspRectangle.from_corners(r.corners())
    assert (back.u, back.v, back.width, back.height) == pytest.approx((r.u, r.v, r.width, r.height))
    assert angle_difference(back.angle, r.angle) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(back.corners(), r.corners(), atol=1e-9)


# --- predictions ---


def test_from_prediction_takes_the_jaw_size_or_a_default():
    pred = GraspPrediction(u=100.0, v=80.0, angle=0.3, width=40.0)
    assert GraspRectangle.from_prediction(pred).height == 20.0  # GG-CNN's rule: half the width
    assert GraspRectangle.from_prediction(pred, default_height=7.0).height == 7.0
    with_height = GraspPrediction(u=100.0, v=80.0, angle=0.3, width=40.0, height=11.0)
    assert GraspRectangle.from_prediction(with_height, default_height=7.0).height == 11.0
    assert GraspRectangle.from_prediction(pred) == GraspRectangle(100.0, 80.0, 0.3, 40.0, 20.0)


def test_a_prediction_turned_by_180_degrees_matches_the_same_labels():
    labels = [rect(angle_deg=80), rect(u=400.0, angle_deg=-20)]
    for angle_deg in (80.0, 80.0 - 180.0, 80.0 + 180.0):
        pred = GraspPrediction(u=203.0, v=152.0, angle=angle_deg * DEG, width=40.0, height=20.0)
        assert matches(GraspRectangle.from_prediction(pred), labels)


# --- the criterion at its edges ---


def test_criterion_angle_edge():
    label = rect(width=60, height=30)
    near, far = rect(angle_deg=29, width=60, height=30), rect(angle_deg=31, width=60, height=30)
    assert rectangle_iou(near, label) > 0.25 and rectangle_iou(far, label) > 0.25  # only the angle decides
    assert matches(near, [label])
    assert not matches(far, [label])
    assert matches(rect(angle_deg=30, width=60, height=30), [label])  # the tolerance is inclusive


def test_criterion_angle_edge_across_90_degrees():
    label = rect(angle_deg=89, width=60, height=30)
    assert matches(rect(angle_deg=-62, width=60, height=30), [label])  # 151 degrees: 29 modulo 180
    assert not matches(rect(angle_deg=-60, width=60, height=30), [label])  # 149 degrees: 31 modulo 180


def test_criterion_iou_edge():
    # same angle, shifted by d along a 100 px opening: IoU = (100 - d) / (100 + d), 0.25 at d = 60
    label = rect(width=100, height=50)
    above, exact, below = shifted(label, 59.9), shifted(label, 60.0), shifted(label, 60.1)
    assert rectangle_iou(above, label) == pytest.approx(40.1 / 159.9, abs=1e-6)
    assert rectangle_iou(below, label) == pytest.approx(39.9 / 160.1, abs=1e-6)
    assert matches(above, [label])
    assert not matches(below, [label])
    assert rectangle_iou(exact, label) == 0.25
    assert not matches(exact, [label])  # the IoU must exceed the threshold


def test_any_one_label_is_enough_but_angle_and_iou_must_hold_for_the_same_one():
    pred = rect()
    turned_on_top = rect(angle_deg=60)  # overlaps, but 60 degrees off
    aligned_far = rect(u=320.0)  # aligned, but disjoint
    assert not matches(pred, [turned_on_top, aligned_far])
    assert matches(pred, [turned_on_top, aligned_far, shifted(pred, 5.0)])


# --- accuracy, as graspsim.dataset.evaluate counts the matches ---


def counted(per_image: list[tuple[GraspRectangle, list[GraspRectangle]]]) -> CellResult:
    """The images' top-1 predictions judged and counted as evaluate_policy does (no positive label: unscored)."""
    verdicts = [
        Verdict(index, "normal", matches(pred, labels) if labels else None)
        for index, (pred, labels) in enumerate(per_image)
    ]
    return cell_result("image", "normal", verdicts)


def test_accuracy_and_its_wilson_interval_on_a_small_set():
    label = rect()
    per_image = [
        (rect(), [label]),
        (shifted(label, 10.0), [label]),
        (rect(angle_deg=-20), [rect(u=500.0), label]),
        (rect(angle_deg=45), [label]),  # 45 degrees off: wrong
    ]
    assert [matches(pred, labels) for pred, labels in per_image] == [True, True, True, False]
    result = counted(per_image)
    assert (result.correct, result.scenes, result.accuracy) == (3, 4, 0.75)
    assert result.ci95 == pytest.approx((0.3006, 0.9544), abs=1e-4)  # Wilson score interval for 3 of 4


def test_accuracy_thresholds_are_passed_through():
    assert not matches(rect(angle_deg=45), [rect()])
    assert matches(rect(angle_deg=45), [rect()], angle_tolerance_deg=50.0)
    assert not matches(rect(), [shifted(rect(), 10.0)], iou_threshold=0.7)  # IoU 0.6


# --- bad input ---


@pytest.mark.parametrize(
    ("fields", "named"),
    [
        ({"width": 0.0}, "width"),
        ({"height": -3.0}, "height"),
        ({"u": float("nan")}, "u"),
        ({"angle": float("inf")}, "angle"),
        ({"v": "12"}, "v"),
    ],
)
def test_bad_rectangles_are_refused_by_name(fields: dict, named: str):
    values = {"u": 1.0, "v": 2.0, "angle": 0.0, "width": 10.0, "height": 5.0} | fields
    with pytest.raises(ValueError, match=rf"^{named} is"):
        GraspRectangle(**values)


def test_bad_corners_are_refused():
    with pytest.raises(ValueError, match=r"shape \(3, 2\)"):
        GraspRectangle.from_corners([[0, 0], [1, 0], [1, 1]])
    with pytest.raises(ValueError, match="non-finite"):
        GraspRectangle.from_corners([[float("nan"), 0], [4, 3], [-2, 11], [-6, 8]])
    with pytest.raises(ValueError, match="width is 0.0"):
        GraspRectangle.from_corners([[1, 1], [1, 1], [1, 5], [1, 5]])


def test_iou_of_a_rectangle_whose_area_underflows_is_an_error():
    with pytest.raises(ValueError, match="area 0.0"):
        rectangle_iou(rect(), GraspRectangle(0.0, 0.0, 0.0, 1e-200, 1e-200))


def test_bad_matching_input_is_refused():
    with pytest.raises(ValueError, match="no labelled rectangle"):
        matches(rect(), [])
    with pytest.raises(TypeError, match="from_prediction"):
        matches(GraspPrediction(u=1.0, v=1.0, angle=0.0, width=5.0), [rect()])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="angle_tolerance_deg is 0"):
        matches(rect(), [rect()], angle_tolerance_deg=0)
    with pytest.raises(ValueError, match="iou_threshold is 1.5"):
        matches(rect(), [rect()], iou_threshold=1.5)


def test_an_image_without_a_positive_label_is_counted_apart():
    result = counted([(rect(), [rect()]), (rect(), [])])
    assert (result.correct, result.scenes, result.unscored) == (1, 1, 1)
    empty = counted([])
    assert (empty.accuracy, empty.ci95) == (None, (0.0, 1.0))  # the accuracy of no image is undefined
