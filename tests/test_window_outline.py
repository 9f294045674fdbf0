"""The network's window outlined on every policy view (issue 26): show's strip and the report's gallery
(compose_strip), and the video's panel (AttemptVideo.set_policy_view), all through strip.draw_network_window.
No physics: records and images are synthetic."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from graspsim.grasp import GraspPrediction
from graspsim.report.html import GalleryItem, gallery_note
from graspsim.report.strip import WINDOW_COLOUR, compose_strip, draw_network_window, overhead_panel
from graspsim.report.video import AttemptVideo

GREY = 120
VIEW_H, VIEW_W = 480, 640  # the policy camera's image
FRAME_H, FRAME_W = 300, 400  # the side frame: the strip's panel is 300 high, so the view is scaled by 0.625


def _record(window: tuple[float, float, float, float] | None) -> dict[str, Any]:
    pred = GraspPrediction(u=320.0, v=240.0, angle=0.3, width=40.0, window=window).to_dict()
    outcome = {"category": "missed", "success": False, "measurements": {}}
    return {"seed": 0, "index": 3, "scenario": {"target": "box"}, "prediction": pred, "outcome": outcome}


def _view() -> np.ndarray:
    return np.full((VIEW_H, VIEW_W, 3), GREY, np.uint8)


def _is_window(pixels: np.ndarray) -> np.ndarray:
    return (pixels == np.array(WINDOW_COLOUR, np.uint8)).all(axis=-1)


def _edges(x0: int, y0: int, x1: int, y1: int) -> list[np.ndarray]:
    """The outline's four edges as (row, column) pairs, corners included."""
    xs, ys = np.arange(x0, x1 + 1), np.arange(y0, y1 + 1)
    return [
        np.stack([np.full_like(xs, y0), xs], 1),
        np.stack([np.full_like(xs, y1), xs], 1),
        np.stack([ys, np.full_like(ys, x0)], 1),
        np.stack([ys, np.full_like(ys, x1)], 1),
    ]


def _strip_panel(record: dict[str, Any], tmp_path) -> np.ndarray:
    """The policy-view panel of the strip show and the gallery write (right of the one side frame)."""
    frame = np.full((FRAME_H, FRAME_W, 3), 200, np.uint8)
    sheet = compose_strip(record, [("end", frame)], _view(), tmp_path / "strip.png")
    return sheet[-FRAME_H:, FRAME_W:]


def test_the_strip_outlines_the_window_scaled_as_the_panel_and_changes_nothing_else(tmp_path):
    panel = _strip_panel(_record((160.0, 120.0, 480.0, 360.0)), tmp_path)
    bare = _strip_panel(_record(None), tmp_path)
    assert panel.shape == bare.shape == (FRAME_H, 400, 3)
    x0, y0, x1, y1 = 100, 75, 299, 224  # (160, 120) and (480, 360) exclusive, times 0.625
    for edge in _edges(x0, y0, x1, y1):
        assert _is_window(panel[edge[:, 0], edge[:, 1]]).all()
    for row, col in ((y0 - 1, 150), (y0 + 1, 150), (150, x0 - 1), (150, x1 + 1), (y1 + 1, 150)):
        assert (panel[row, col] == GREY).all()  # one pixel wide
    changed = (panel != bare).any(axis=-1)
    outline = np.zeros_like(changed)
    for edge in _edges(x0, y0, x1, y1):
        outline[edge[:, 0], edge[:, 1]] = True
    label = np.zeros_like(changed)
    label[y1 - 30 : y1, x0 + 2 : x1] = True  # its label sits inside the lower-left corner
    assert changed[outline].all() and not (changed & ~outline & ~label).any()
    assert changed[label].any()


def test_without_a_window_nothing_is_outlined(tmp_path):
    record = _record(None)
    assert "window" not in record["prediction"]
    panel = _strip_panel(record, tmp_path)
    assert not _is_window(panel).any()
    assert np.array_equal(
        panel, _strip_panel({**record, "prediction": {**record["prediction"], "window": None}}, tmp_path)
    )
    assert not _is_window(overhead_panel(_view(), {"prediction": None}, FRAME_H)).any()


def test_a_window_past_the_border_is_clipped_not_drawn_along_it():
    panel = np.full((FRAME_H, 400, 3), GREY, np.uint8)
    assert draw_network_window(panel, [-100.0, -50.0, 320.0, 900.0], (0.625, 0.625))
    x1 = 199  # 320 * 0.625 - 1: the only edge on the panel
    assert _is_window(panel[:, x1]).all()
    drawn = _is_window(panel)
    assert not drawn[:, 0].any() and not drawn[0, :x1].any() and not drawn[-1, :x1].any()  # none faked at the border
    assert not drawn[:, x1 + 1 :].any()


@pytest.mark.parametrize(
    "window",
    [
        [900.0, 700.0, 1200.0, 900.0],  # wholly past the panel
        [-1e12, -1e12, 1e12, 1e12],  # around it, far out
        [float("nan"), 0.0, 10.0, 10.0],
        [10.0, 10.0, 5.0, 20.0],  # u1 before u0
        [1.0, 2.0, 3.0],
        "not a window",
    ],
)
def test_an_odd_window_never_raises(window):
    panel = np.full((FRAME_H, 400, 3), GREY, np.uint8)
    drew = draw_network_window(panel, window, (0.5, 0.5))
    assert drew == (window[0] == -1e12)
    if not drew:
        assert (panel == GREY).all()


def test_the_video_panel_outlines_the_window_within_its_square(tmp_path):
    video = AttemptVideo(tmp_path / "a.mp4", (360, 480), "seed 0  index 3")
    try:
        pred = _record((220.0, 140.0, 420.0, 340.0))["prediction"]
        video.set_policy_view(_view(), pred, (120, 40, 400), "policy's input")  # 400 px shown as 360: 0.9
        assert video.panel.shape == (360, 360, 3)
        for edge in _edges(90, 90, 269, 269):  # ((220, 140) - (120, 40)) * 0.9, and (420, 340) exclusive
            assert _is_window(video.panel[edge[:, 0], edge[:, 1]]).all()
        video.set_policy_view(_view(), _record(None)["prediction"], (120, 40, 400))
        assert not _is_window(video.panel).any()
    finally:
        video.close()


def test_the_gallery_note_names_the_outline():
    item = GalleryItem("ggcnn A", "runs/a", 3, "box", "missed", "closed on nothing", Path("a.png"), "missed", True, "")
    assert "outlined in cyan (network window)" in gallery_note([item], 3, 3)


def test_the_video_panel_grows_to_hold_a_window_past_the_work_area() -> None:
    from graspsim.sensors.observation import Light, Observation
    from graspsim.studies.video_capture import _panel_square

    K = np.array([[504.0, 0.0, 319.5], [0.0, 504.0, 287.5], [0.0, 0.0, 1.0]])
    depth = np.full((576, 640), 0.7, dtype=np.float32)
    meta = {"workspace_px": [103.0, 107.0, 536.0, 468.0]}
    obs = Observation(rgb=None, depth=depth, K=K, T_world_cam=np.eye(4), light=Light("normal", 1.0), meta=meta)
    plain = _panel_square(obs, 240, None)
    u0, v0, side = _panel_square(obs, 240, {"window": [450.0, 300.0, 630.0, 480.0]})
    assert plain is not None and side > plain[2]
    assert u0 <= 450 and u0 + side >= 630 and v0 <= 300 and v0 + side >= 480  # the whole window is in the panel
    assert u0 >= 0 and u0 + side <= 640 and v0 >= 0 and v0 + side <= 576
