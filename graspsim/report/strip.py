"""A strip of side-camera frames through one attempt, with the outcome written on it (`graspsim show`).

Composes images it is given: graspsim.studies.inspect.capture_attempt_frames runs the attempt and renders.
The banner says what the record says, in words a reader can check against the frames: the category, its
cause (what collided and how hard, why the IK refused, how far the target rose), and the measurements, with
"—" where the record has none.
"""

from __future__ import annotations

import math
import numbers
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from graspsim.config import ScoringConfig
from graspsim.report.labels import draw_label, label_height, wrap_fields

FRAME_W, FRAME_H = 400, 300  # the size of an empty strip and of the policy-view panel
MISSING = "—"
BANNER_SCALE = 0.6
BANNER_GREY = 30
WINDOW_COLOUR = (0, 230, 255)  # cyan: apart from the grasp's red and the closed loop's green and orange dots
WINDOW_LABEL = "network window"
WINDOW_LABEL_SCALE = 0.4


def number(value: Any, scale: float = 1.0, digits: int = 1) -> str:
    """`value * scale` with `digits` decimals; "—" for None, NaN or a non-number; never "-0.0"."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        return MISSING
    text = f"{value * scale:.{digits}f}"
    return text.lstrip("-") if float(text) == 0 else text


def quantity(value: Any, unit: str, scale: float = 1.0, digits: int = 1) -> str:
    """A number and its unit ("14.4 cm"), or "—" alone when the record has no value."""
    text = number(value, scale, digits)
    return text if text == MISSING else f"{text} {unit}"


def _collision_cause(meas: dict[str, Any], rules: ScoringConfig) -> str:
    """Each collision rule the attempt broke, with the measured value and the limit; a protective stop, which
    halted the arm, is the whole cause."""
    stop_n = meas.get("stop_force_n")
    if isinstance(stop_n, numbers.Real):
        return (
            f"protective stop: the robot pressed on {meas.get('stop_touched') or MISSING} with {number(stop_n)} N "
            f"(stop at {number(rules.protective_stop_n, digits=0)} N) during {meas.get('stop_phase') or MISSING}; "
            "the arm halted"
        )
    causes = []
    target_n, table_n, push_m = (meas.get(k) for k in ("target_force_n", "table_force_n", "target_push_m"))
    if isinstance(target_n, numbers.Real) and target_n > rules.strike_force_limit_n:
        causes.append(
            f"the gripper pressed on the target with {number(target_n)} N "
            f"(limit {number(rules.strike_force_limit_n, digits=0)} N) before closing"
        )
    if isinstance(table_n, numbers.Real) and table_n > rules.table_force_limit_n:
        causes.append(
            f"the robot hit the desk with {number(table_n)} N (limit {number(rules.table_force_limit_n, digits=0)} N)"
        )
    if isinstance(push_m, numbers.Real) and push_m > rules.push_limit_m:
        causes.append(
            f"pushed the target {number(push_m, 1000, 0)} mm "
            f"(limit {number(rules.push_limit_m, 1000, 0)} mm) before closing"
        )
    return "; ".join(causes) or "a collision limit was broken (the record holds no force or push above one)"


def outcome_cause(record: dict[str, Any], rules: ScoringConfig) -> str:
    """One sentence on why the attempt ended in its category, from the record's measurements."""
    outcome = record.get("outcome") or {}
    category, meas = outcome.get("category", "?"), outcome.get("measurements") or {}
    rise, peak = quantity(meas.get("lift_height_m"), "cm", 100), quantity(meas.get("max_rise_m"), "cm", 100)
    grip = quantity(meas.get("grip_width_m"), "mm", 1000, 0)
    needed = f"{number(rules.lift_height_m, 100, 0)} cm for {number(rules.hold_s)} s"
    if category == "success":
        return f"held at least {number(rules.lift_height_m, 100, 0)} cm up with both jaws for {number(rules.hold_s)} s"
    if category == "collision":
        return _collision_cause(meas, rules)
    if category == "unreachable":
        return f"no IK solution: {meas.get('ik_failure') or MISSING}"
    if category == "slipped":
        return (
            f"grasped (jaws at {grip}), rose at most {peak}, ended at {rise}, "
            f"held {quantity(meas.get('hold_s'), 's')} (needs {needed})"
        )
    if category == "missed":
        return f"the jaws closed to {grip} on nothing; the target rose at most {peak}"
    if category == "wrong_object":
        return f"lifted {', '.join(meas.get('lifted_others') or []) or MISSING} instead of the target"
    if category == "sim_unstable":
        return f"the simulation became unstable: {meas.get('unstable') or record.get('error') or MISSING}"
    error = str(record.get("error") or MISSING).strip().splitlines()
    return error[-1] if error else MISSING  # a traceback's last line is the exception


def banner_groups(record: dict[str, Any], rules: ScoringConfig | None = None) -> list[list[str]]:
    """The banner's text as groups of fields, in reading order: which attempt and its outcome, the cause,
    the measurements ("—" for any the record lacks).  A banner too narrow for one line starts each group on
    a line of its own."""
    rules = rules or ScoringConfig()
    outcome = record.get("outcome") or {}
    meas = outcome.get("measurements") or {}
    target = (record.get("scenario") or {}).get("target") or MISSING
    seed, index = record.get("seed"), record.get("index")
    return [
        [
            f"seed {MISSING if seed is None else seed}",
            f"index {MISSING if index is None else index}",
            str(target),
            f"-> {str(outcome.get('category', MISSING)).upper()}:",
        ],
        [outcome_cause(record, rules)],
        [
            f"rise {quantity(meas.get('lift_height_m'), 'cm', 100)}",
            f"grip {quantity(meas.get('grip_width_m'), 'mm', 1000, 0)}",
            f"hold {quantity(meas.get('hold_s'), 's')}",
            f"phase reached {meas.get('phase_reached') or MISSING}",
        ],
    ]


def banner_fields(record: dict[str, Any], rules: ScoringConfig | None = None) -> list[str]:
    """banner_groups, flattened: the banner's fields as one line would show them."""
    return [text for group in banner_groups(record, rules) for text in group]


def banner_lines(record: dict[str, Any], width: int, rules: ScoringConfig | None = None) -> list[str]:
    """The banner's lines for an image `width` pixels wide: one line if everything fits, else each group
    wrapped on lines of its own."""
    one_line = wrap_fields(banner_fields(record, rules), width, BANNER_SCALE)
    if len(one_line) == 1:
        return one_line
    return [line for group in banner_groups(record, rules) for line in wrap_fields(group, width, BANNER_SCALE)]


def _window_box(window: Any) -> tuple[float, float, float, float] | None:
    """A record's `window` as four finite numbers, or None where it has none (older records) or it is malformed:
    a view drawn from a record never raises over it."""
    if not isinstance(window, (list, tuple)) or len(window) != 4:
        return None
    if not all(isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x) for x in window):
        return None
    u0, v0, u1, v1 = (float(x) for x in window)
    return (u0, v0, u1, v1) if u1 > u0 and v1 > v0 else None


def draw_network_window(
    panel: np.ndarray,
    window: Any,
    scale: tuple[float, float] = (1.0, 1.0),
    offset: tuple[float, float] = (0.0, 0.0),
) -> bool:
    """Outline in place the part of the observation a map network saw (the prediction's `window`: u0, v0, u1, v1
    in observation pixels, u1 and v1 exclusive), labelled "network window", so a reader sees when the object lay
    outside it.  Every policy view (show's strip, the report's gallery, videos) draws it here, so they agree.

    The panel shows the observation from pixel `offset` on, resized by `scale` (x, y); the outline is drawn after
    that resize, one pixel wide and crisp at any panel size.  Edges past the panel's border are clipped away (never
    drawn along the border, which would read as the window's end).  Returns whether any of it is on the panel."""
    box = _window_box(window)
    if box is None:
        return False
    (sx, sy), (ou, ov) = scale, offset
    x0, x1 = round((box[0] - ou) * sx), round((box[2] - ou) * sx) - 1
    y0, y1 = round((box[1] - ov) * sy), round((box[3] - ov) * sy) - 1
    h, w = panel.shape[:2]
    if x1 < 0 or y1 < 0 or x0 >= w or y0 >= h:
        return False
    far = 4 * (w + h)  # edges far past the panel are clipped by OpenCV; keep their ends within int range
    corners = [(min(max(x, -far), far), min(max(y, -far), far)) for x, y in ((x0, y0), (x1, y1))]
    cv2.rectangle(panel, corners[0], corners[1], WINDOW_COLOUR, 1, cv2.LINE_8)
    label_y = min(y1, h - 1) - label_height(WINDOW_LABEL_SCALE) - 1  # inside its lower-left corner, clear of the
    label_x = min(max(x0, 0) + 2, w - 1)  # panel's own label at the top left
    draw_label(panel, WINDOW_LABEL, label_x, max(label_y, 0), WINDOW_LABEL_SCALE, WINDOW_COLOUR)
    return True


def overhead_panel(
    obs_rgb: np.ndarray, record: dict[str, Any], height: int, square: tuple[int, int, int] | None = None
) -> np.ndarray:
    """The policy's view with its predicted rectangle drawn on it, `height` pixels high, and the network's
    window outlined where the prediction carries one; `square` (u0, v0, side) shows only that part of the view
    (the video's panel)."""
    img = obs_rgb.copy()
    pred = record.get("prediction")
    if pred:
        u, v, a, w = pred["u"], pred["v"], pred["angle"], pred["width"]
        h = pred.get("height") or max(8.0, 0.4 * w)
        box = cv2.boxPoints(((u, v), (w, h), float(np.degrees(a))))
        cv2.polylines(img, [box.astype(np.int32)], True, (255, 40, 40), 2, cv2.LINE_AA)
        cv2.circle(img, (int(round(u)), int(round(v))), 3, (255, 40, 40), -1)
    _mark_re_predictions(img, record)
    u0, v0 = 0, 0
    if square is not None:
        u0, v0, side = square
        img = img[v0 : v0 + side, u0 : u0 + side]
    width = int(img.shape[1] * height / img.shape[0])  # integers multiplied first: a square stays square
    panel = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
    if pred:
        draw_network_window(panel, pred.get("window"), (width / img.shape[1], height / img.shape[0]), (u0, v0))
    return panel


def _mark_re_predictions(img: np.ndarray, record: dict[str, Any]) -> None:
    """Closed loop: a small dot per re-predicted grasp where it lies in the first view, green where it moved the
    target (accepted or a confirmed jump), orange where the jump filter refused it; the last one taken ringed."""
    loop = record.get("closed_loop") or {}
    for entry in loop.get("predictions") or []:
        if entry.get("first_view_px") is None:
            continue
        taken = entry.get("verdict") in ("accepted", "confirmed")
        u, v = (int(round(c)) for c in entry["first_view_px"])
        cv2.circle(img, (u, v), 2, (60, 220, 60) if taken else (255, 160, 0), -1, cv2.LINE_AA)
    moves = [
        e
        for e in loop.get("predictions") or []
        if e.get("first_view_px") and e.get("verdict") in ("accepted", "confirmed")
    ]
    if moves:
        u, v = (int(round(c)) for c in moves[-1]["first_view_px"])
        cv2.circle(img, (u, v), 6, (60, 220, 60), 1, cv2.LINE_AA)


def _banner(record: dict[str, Any], width: int, rules: ScoringConfig | None) -> np.ndarray:
    """The outcome banner, as many lines high as its text needs at this width."""
    lines = banner_lines(record, width - 16, rules)
    line_h = label_height(BANNER_SCALE)
    banner = np.full((8 + line_h * len(lines), width, 3), BANNER_GREY, np.uint8)
    colour = (120, 255, 120) if (record.get("outcome") or {}).get("success") else (255, 140, 140)
    y = 4
    for line in lines:
        y = draw_label(banner, line, 4, y, BANNER_SCALE, colour, box=None)
    return banner


def compose_strip(
    record: dict[str, Any],
    frames: list[tuple[str, np.ndarray]],
    policy_view: np.ndarray | None,
    out: str | Path,
    rules: ScoringConfig | None = None,
) -> np.ndarray:
    """Write the strip of one attempt as PNG: its labelled frames, the policy's view with the prediction
    drawn on it, and a banner with the outcome (limits from `rules`, default ScoringConfig()).  Returns the
    RGB image written."""
    panels = []
    for phase, img in frames:
        img = np.ascontiguousarray(img.copy())
        draw_label(img, phase, 4, 4)
        panels.append(img)
    if policy_view is not None:  # what the policy saw, with its prediction drawn on it
        height = frames[0][1].shape[0] if frames else FRAME_H
        view = np.ascontiguousarray(overhead_panel(policy_view, record, height))
        draw_label(view, "policy view", 4, 4)
        panels.append(view)
    strip = np.concatenate(panels, axis=1) if panels else np.zeros((FRAME_H, FRAME_W, 3), np.uint8)
    sheet = np.concatenate([_banner(record, strip.shape[1], rules), strip], axis=0)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    return sheet
