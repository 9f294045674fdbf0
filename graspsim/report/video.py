"""Videos of attempts: frames composed into an MP4 through imageio (its ffmpeg plugin, imageio-ffmpeg).

Composes images it is given: graspsim.studies.video_capture runs the attempt and renders.  A frame is the side
camera beside the policy's view with the predicted grasp drawn on it (the strip's panel, report/strip.py), over
a caption bar: the attempt, the phase and the simulated time.  The video ends on an outcome card, the last frame
dimmed under the strip's banner (category, cause, measurements), so a reader sees why it ended as it did.

Frames are written as they come (streamed, never all in memory: a slow-motion video holds hundreds), so the
frame's size is fixed when the video opens; the policy panel is a placeholder until the policy has looked.

Which attempts of a run get a video (`choose_attempts`) is decided here too, from the records alone.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from graspsim.config import ScoringConfig
from graspsim.report.labels import draw_label, label_height, text_size
from graspsim.report.strip import BANNER_SCALE, banner_lines, overhead_panel

VIDEO_FPS = 25  # frames per second of the MP4; with speed 1, one frame every 40 ms of simulated time
END_CARD_S = 2.0  # seconds of video the outcome card stays up
CAPTION_SCALE = 0.55
MACRO_BLOCK = 16  # H.264 codes 16 x 16 blocks: the frame is padded to a multiple, so ffmpeg never rescales it
PLACEHOLDER_GREY = 45
DIM = 0.35  # the end card's brightness of the last frame under the banner


def video_name(seed: int, index: int, category: str) -> str:
    """A run's video file: attempt-SEED-INDEX-CATEGORY.mp4 (RUN_DIR/videos/)."""
    return f"attempt-{seed}-{index}-{category}.mp4"


# ---- which attempts --------------------------------------------------------------------------------------


def evenly(items: list[Any], count: int) -> list[Any]:
    """`count` of `items` spread evenly over them (the middle of each of `count` equal stretches), in order."""
    count = min(count, len(items))
    return [items[int((k + 0.5) * len(items) / count)] for k in range(count)]


def choose_attempts(records: list[dict[str, Any]], count: int) -> list[int]:
    """The indices of `count` attempts to film, sorted.

    The rule: where the run has both failures and successes, half the picks (rounded up) are failures and the
    rest successes (either side topping up where the other runs short); the failures' picks are dealt to their
    categories in turn, most frequent category first (ties by name), so each category is seen before any is
    seen twice; within a category and among successes the picks are spread evenly over the run's indices.
    A run of only successes or only failures is filmed evenly over its indices."""
    records = sorted(records, key=lambda r: int(r["index"]))
    failures = [r for r in records if not (r.get("outcome") or {}).get("success")]
    successes = [r for r in records if (r.get("outcome") or {}).get("success")]
    count = min(count, len(records))
    take_failures = min(len(failures), max(math.ceil(count / 2), count - len(successes)))
    chosen = [int(r["index"]) for r in evenly(successes, count - take_failures)]
    by_category: dict[str, list[dict[str, Any]]] = {}
    for r in failures:
        by_category.setdefault(str((r.get("outcome") or {}).get("category")), []).append(r)
    order = sorted(by_category, key=lambda c: (-len(by_category[c]), c))
    share: Counter[str] = Counter()
    while sum(share.values()) < take_failures:
        for category in order:
            if sum(share.values()) < take_failures and share[category] < len(by_category[category]):
                share[category] += 1
    for category, picks in share.items():
        chosen += [int(r["index"]) for r in evenly(by_category[category], picks)]
    return sorted(chosen)


# ---- frames ------------------------------------------------------------------------------------------------


def _padded(size: int) -> int:
    return int(math.ceil(size / MACRO_BLOCK) * MACRO_BLOCK)


def _placeholder(height: int, width: int, text: str) -> np.ndarray:
    panel = np.full((height, width, 3), PLACEHOLDER_GREY, np.uint8)
    draw_label(panel, text, 4, height // 2 - 10)
    return panel


@dataclass
class VideoStats:
    """What a video cost and holds: `frames` written (the end card's included), `sim_frames` (frames of the
    attempt at the fixed simulated rate), `seconds` (wall, composing and encoding: rendering is the capture's)."""

    path: str
    frames: int = 0
    sim_frames: int = 0
    size: tuple[int, int] = (0, 0)  # width, height
    fps: int = VIDEO_FPS
    seconds: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)


class AttemptVideo:
    """One attempt's MP4, written frame by frame: side view | policy view, over a caption bar.

    `side` is the (height, width) of the side camera's frames; the policy panel is a square as high;
    `title` heads the caption (which attempt).  add() takes each side frame with its phase and simulated time,
    set_policy_view() the policy's image and prediction once it has looked, finish() the record (the card)."""

    def __init__(
        self, path: str | Path, side: tuple[int, int], title: str, fps: int = VIDEO_FPS, side_label: str = "side camera"
    ) -> None:
        import imageio.v2 as imageio  # imports ffmpeg's plugin only for a video

        self.side_h, self.side_w = side
        self.panel_w = self.side_h
        self.caption_h = 2 * label_height(CAPTION_SCALE) + 6
        self.width = _padded(self.side_w + self.panel_w)
        self.height = _padded(self.side_h + self.caption_h)
        self.title, self.fps, self.side_label = title, fps, side_label
        self.panel = _placeholder(self.side_h, self.panel_w, "policy view: not captured yet")
        self.stats = VideoStats(str(path), size=(self.width, self.height), fps=fps)
        self._last: tuple[np.ndarray, float] | None = None  # the last side frame and its simulated time
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._writer = imageio.get_writer(
            str(path), format="FFMPEG", fps=fps, codec="libx264", quality=7, macro_block_size=MACRO_BLOCK
        )

    def set_policy_view(
        self,
        rgb: np.ndarray,
        prediction: dict[str, Any] | None,
        square: tuple[int, int, int] | None = None,
        label: str = "policy view",
    ) -> None:
        """The policy's view with its predicted grasp drawn (or "no valid prediction") and the network's window
        outlined where the prediction carries one, for every later frame: the square (u0, v0, side) of it around
        the work area where given (the table crop), else the middle."""
        start = time.perf_counter()
        if square is None:
            h, w = rgb.shape[:2]
            side = min(h, w)
            square = ((w - side) // 2, (h - side) // 2, side)
        panel = overhead_panel(rgb, {"prediction": prediction}, self.side_h, square)
        if panel.shape[:2] != (self.side_h, self.panel_w):  # a square cut short by the image's edge
            panel = cv2.resize(panel, (self.panel_w, self.side_h), interpolation=cv2.INTER_AREA)
        panel = np.ascontiguousarray(panel)
        draw_label(panel, label + ("" if prediction else ": no valid prediction"), 4, 4)
        self.panel = panel
        self._timed(start)

    def _compose(self, side_rgb: np.ndarray, caption: str) -> np.ndarray:
        frame = np.zeros((self.height, self.width, 3), np.uint8)
        frame[: self.side_h, : self.side_w] = side_rgb
        draw_label(frame, self.side_label, 4, 4)
        frame[: self.side_h, self.side_w : self.side_w + self.panel_w] = self.panel
        y = self.side_h + 3
        y = draw_label(frame, self.title, 4, y, CAPTION_SCALE, box=None)
        draw_label(frame, caption, 4, y, CAPTION_SCALE, box=None)
        return frame

    def _write(self, frame: np.ndarray, repeat: int = 1) -> None:
        for _ in range(repeat):
            self._writer.append_data(frame)
        self.stats.frames += repeat

    def _timed(self, start: float) -> None:
        self.stats.seconds = round(self.stats.seconds + time.perf_counter() - start, 5)

    def add(self, side_rgb: np.ndarray, phase: str, sim_time_s: float) -> None:
        """One frame of the attempt: the side view now, the policy panel as it stands, the phase and time."""
        start = time.perf_counter()
        frame = self._compose(side_rgb, f"phase: {phase}    t = {sim_time_s:5.2f} s simulated")
        self._write(frame)
        self.stats.sim_frames += 1
        self._last = (side_rgb, sim_time_s)
        self._timed(start)

    def finish(self, record: dict[str, Any], rules: ScoringConfig | None = None) -> VideoStats:
        """The outcome card, held END_CARD_S: the last frame's images dimmed under the banner (category, cause,
        measurements), the caption ending on the category; closes the file."""
        start = time.perf_counter()
        side, sim_time_s = self._last or (np.zeros((self.side_h, self.side_w, 3), np.uint8), 0.0)
        outcome = record.get("outcome") or {}
        category = str(outcome.get("category", "?")).upper()
        card = self._compose(side, f"ended at t = {sim_time_s:5.2f} s simulated    -> {category}")
        card[: self.side_h] = (card[: self.side_h].astype(np.float32) * DIM).astype(np.uint8)
        colour = (120, 255, 120) if outcome.get("success") else (255, 150, 150)
        y = 12
        for line in banner_lines(record, self.width - 24, rules):
            y = draw_label(card, line, 8, y, BANNER_SCALE, colour, box=None)
        _, tall = text_size(category, 1.2)
        cv2.putText(card, category, (8, y + tall + 8), cv2.FONT_HERSHEY_SIMPLEX, 1.2, colour, 2, cv2.LINE_AA)
        self._write(card, max(1, int(round(END_CARD_S * self.fps))))
        self.close()
        self._timed(start)
        return self.stats

    def close(self) -> None:
        """Close the file (finish() does; call it alone to abandon a video)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def publish(partial: str | Path, final: str | Path) -> Path:
    """Move a finished video to its name in one step, so a killed run never leaves a torn file under it."""
    os.replace(partial, final)
    return Path(final)


__all__ = [
    "END_CARD_S",
    "VIDEO_FPS",
    "AttemptVideo",
    "VideoStats",
    "choose_attempts",
    "evenly",
    "publish",
    "video_name",
]
