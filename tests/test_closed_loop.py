"""Closed-loop grasping (`--mode closed-loop`) and moving targets (`--push`): graspsim/control/closed_loop.py.

Open loop must be untouched by it; closed loop must grasp a still object as open loop does, follow a pushed one
that open loop misses, and repeat itself bit for bit under a set latency.  The oracle reads the target's true
pose in every re-render, so it follows the object wherever the push takes it.
"""

from __future__ import annotations

import json
import math
from functools import cache

import cv2
import mujoco
import numpy as np
import pytest
import torch

from graspsim.config import AttemptConfig, ExecutionConfig, SceneConfig, SensorConfig
from graspsim.control.closed_loop import JumpFilter, Push, Target, draw_push
from graspsim.control.ik import top_down_rotation
from graspsim.control.phases import phase_names
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.request import config_identity
from graspsim.protocol.rig import Rig
from graspsim.protocol.seeds import push_rng

WRIST = SensorConfig(mount="wrist")
LATENCY = ExecutionConfig(mode="closed-loop", latency_s=0.02)
PUSHED = 2  # attempt (0, 2) of household30: the water bottle, which a 6 cm push takes out of the open-loop grasp


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@cache
def _oracle():
    return load_policy(PolicyRef("oracle"))


@cache
def _rig(objects: str, mode: str, push_m: float = 0.0) -> Rig:
    execution = LATENCY if mode == "closed-loop" else ExecutionConfig()
    return Rig(AttemptConfig(scene=SceneConfig(objects=objects, push_m=push_m), sensor=WRIST, execution=execution))


def _without_timings(record: dict) -> dict:
    return json.loads(json.dumps({k: v for k, v in record.items() if k != "timings"}))


@pytest.mark.slow  # attempts
def test_open_loop_is_the_default_and_records_nothing_new():
    """The default phases and record keys are open loop's; a closed-loop field set away from its default in open
    loop changes nothing in the record; run.json of an open-loop run records none of the new fields."""
    rig = _rig("primitives", "open-loop")
    assert phase_names(rig.executor.phases) == ["open", "pregrasp", "descend", "close", "lift", "hold"]
    plain = run_attempt(rig, _oracle(), 0, 1)
    assert not {"closed_loop", "push"} & set(plain) and "replans" not in plain["timings"]
    tuned = Rig(
        AttemptConfig(
            scene=SceneConfig(objects="primitives"), sensor=WRIST, execution=ExecutionConfig(replan_hz=3.0, jump_m=0.1)
        )
    )
    assert _without_timings(run_attempt(tuned, _oracle(), 0, 1)) == _without_timings(plain)
    identity = config_identity(AttemptConfig())
    assert "mode" not in identity["execution"] and "push_m" not in identity["scene"]
    assert config_identity(AttemptConfig(sensor=WRIST, execution=LATENCY))["execution"]["mode"] == "closed-loop"


def test_closed_loop_needs_the_wrist_camera():
    with pytest.raises(SpecError) as err:
        AttemptConfig(execution=ExecutionConfig(mode="closed-loop"))
    assert err.value.field == "mode" and "wrist" in str(err.value)


@pytest.mark.slow  # a closed-loop attempt
def test_closed_loop_grasps_a_still_object_and_records_its_predictions():
    """A still object: closed loop succeeds where open loop does, re-predicting at about the set rate."""
    rig, open_rig = _rig("primitives", "closed-loop"), _rig("primitives", "open-loop")
    assert "approach" in phase_names(rig.executor.phases) and "pregrasp" not in phase_names(rig.executor.phases)
    for index in (0, 1):
        record = run_attempt(rig, _oracle(), 0, index)
        assert record["outcome"]["success"] == run_attempt(open_rig, _oracle(), 0, index)["outcome"]["success"]
        assert record["outcome"]["success"], record["outcome"]
        loop = record["closed_loop"]
        assert loop["count"] >= 5 and loop["count"] == len(record["timings"]["replans"]["render_s"])
        assert 8.0 <= loop["rate_hz"] <= 10.5  # 10 Hz asked, a control period lost per re-render at most
        assert loop["moved_target"] >= 1
        times = [p["render_s"] for p in loop["predictions"]]
        assert all(b - a >= 0.1 - 1e-9 for a, b in zip(times, times[1:], strict=False))


def test_a_long_latency_replans_less_often():
    """Each prediction's latency holds back the next render: at 0.35 s, at most one per 0.35 s."""
    config = AttemptConfig(
        scene=SceneConfig(objects="primitives"),
        sensor=WRIST,
        execution=ExecutionConfig(mode="closed-loop", latency_s=0.35),
    )
    loop = run_attempt(Rig(config), _oracle(), 0, 0)["closed_loop"]
    times = [p["render_s"] for p in loop["predictions"]]
    assert len(times) >= 2 and all(b - a >= 0.35 - 1e-9 for a, b in zip(times, times[1:], strict=False))
    assert loop["rate_hz"] < 1 / 0.35 + 0.1


@pytest.mark.slow  # a closed-loop attempt, twice
def test_closed_loop_repeats_itself_under_a_set_latency():
    rig = _rig("primitives", "closed-loop")
    first, second = run_attempt(rig, _oracle(), 0, 1), run_attempt(rig, _oracle(), 0, 1)
    assert _without_timings(first) == _without_timings(second)


@pytest.mark.slow  # attempts open and closed loop
def test_the_push_moves_the_target_and_only_closed_loop_follows():
    """A 6 cm push: the target slides about 6 cm in both modes alike (the same push), open loop misses it, closed
    loop grasps it; the push shifts no other draw (the scene is the same as without it)."""
    still = run_attempt(_rig("household30", "open-loop"), _oracle(), 0, PUSHED)
    open_loop = run_attempt(_rig("household30", "open-loop", 0.06), _oracle(), 0, PUSHED)
    closed = run_attempt(_rig("household30", "closed-loop", 0.06), _oracle(), 0, PUSHED)
    assert still["outcome"]["success"] and still["scenario"] == open_loop["scenario"]
    for record in (open_loop, closed):
        assert record["push"]["moved_m"] == pytest.approx(0.06, abs=0.006), record["push"]
        assert record["push"]["start_s"] == open_loop["push"]["start_s"]
    assert not open_loop["outcome"]["success"], open_loop["outcome"]
    assert closed["outcome"]["success"], closed["outcome"]
    verdicts = {p.get("verdict") for p in closed["closed_loop"]["predictions"]}
    assert "accepted" in verdicts


def test_push_draws_come_from_their_own_stream():
    assert draw_push(0.0, 0.0, push_rng(0, 1)) is None
    first, again = draw_push(0.05, 10.0, push_rng(0, 1)), draw_push(0.05, 10.0, push_rng(0, 1))
    assert isinstance(first, Push) and first == again and first != draw_push(0.05, 10.0, push_rng(0, 2))
    assert 0.6 <= first.start_s <= 1.3 and math.hypot(*first.direction) == pytest.approx(1.0)
    assert abs(math.degrees(first.turn_rad)) == pytest.approx(10.0)


def _filter() -> JumpFilter:
    return JumpFilter(Target((0.0, 0.0, 0.1), 0.0), jump_m=0.04, jump_rad=math.radians(30), confirm_n=2, filter_n=3)


def test_jump_filter_rejects_a_single_outlier_and_takes_a_confirmed_jump():
    flt = _filter()
    assert flt.offer(Target((0.01, 0.0, 0.1), 0.0)) == ("accepted", "accepted")
    assert flt.target.position[0] == pytest.approx(0.005)  # the median of (0, 0.01)
    assert flt.offer(Target((0.20, 0.0, 0.1), 0.0))[0] == "jump"  # one outlier: refused
    assert flt.target.position[0] == pytest.approx(0.005)
    assert flt.offer(Target((0.012, 0.0, 0.1), 0.0))[0] == "accepted"  # back near: the outlier is forgotten
    assert flt.offer(Target((0.20, 0.0, 0.1), 0.0))[0] == "jump"
    assert flt.offer(Target((0.21, 0.0, 0.1), 0.0))[0] == "confirmed"  # two in a row that agree: taken
    assert flt.target.position[0] == pytest.approx(0.205)


def test_jump_filter_yaw_is_gated_apart_and_modulo_pi():
    flt = _filter()
    assert flt.offer(Target((0.0, 0.0, 0.1), math.pi - 0.05)) == ("accepted", "accepted")  # -0.05 modulo pi
    assert abs(flt.target.yaw) == pytest.approx(0.025, abs=1e-9)
    assert flt.offer(Target((0.01, 0.0, 0.1), 0.8)) == ("accepted", "jump")  # the position moves, the yaw stays
    assert flt.position.history[-1][0] == 0.01 and abs(flt.target.yaw) < 0.05
    yaws = [flt.offer(Target((0.01 * k, 0.0, 0.1), float(np.pi / 2)))[1] for k in range(2, 4)]
    assert yaws == ["jump", "confirmed"] and flt.target.yaw == pytest.approx(np.pi / 2)


@pytest.mark.slow  # a closed-loop attempt
def test_the_approach_keeps_the_camera_looking_down_and_stops_re_predicting_at_the_floor():
    """Through the closed-loop approach the TCP points straight down (the wrist camera's view stays the kind the
    networks learnt from; a joint-space move tilted it by up to 15 degrees), every re-render is made with the
    camera at least replan_floor_m above the grasp, and the approach ends on the pre-grasp."""
    rig = _rig("household30", "closed-loop")
    tilts, heights = [], []
    tcp_site = rig.scene.model.site(rig.scene.robot.tcp_site).id
    camera_above_tcp = 0.14 - 0.075  # the gripper's TCP and the wrist camera along its approach axis

    def watch(ctx) -> None:
        if ctx.trace.phase_reached == "approach":
            tilts.append(float(np.degrees(np.arccos(-ctx.scene.data.site_xmat[tcp_site].reshape(3, 3)[2, 2]))))
            heights.append(float(ctx.scene.data.site_xpos[tcp_site][2]) + camera_above_tcp)

    record = run_attempt(rig, _oracle(), 0, 1, step_hook=watch)
    assert record["outcome"]["success"], record["outcome"]
    loop = record["closed_loop"]
    assert max(tilts) < 2.0, max(tilts)
    grasp_z = record["pose"]["position"][2]
    steps_per_s = 1.0 / rig.scene.model.opt.timestep
    for entry in loop["predictions"]:
        camera_z = heights[min(len(heights) - 1, int(round(entry["render_s"] * steps_per_s)))]
        assert camera_z - grasp_z >= rig.config.execution.replan_floor_m - 0.01, entry
    assert 0 < loop["tracking_s"] < loop["approach_s"]  # then the blind way down to the pre-grasp


def test_jump_filter_is_steady_once_its_history_holds_still():
    flt = _filter()
    assert not flt.steady(0.01)  # one value is not a history yet
    for x in (0.004, 0.006):
        flt.offer(Target((x, 0.0, 0.1), 0.0))
    assert flt.steady(0.01)
    flt.offer(Target((0.03, 0.0, 0.1), 0.0))  # a move within the gate: taken, and the history spreads
    assert not flt.steady(0.01)


def test_the_commanded_point_moves_straight_capped_and_stops_on_the_goal():
    from graspsim.control.closed_loop import _servo_point

    point, velocity, goal = np.zeros(3), np.zeros(3), np.array([0.3, -0.2, -0.1])
    path = []
    for _ in range(400):
        point, velocity = _servo_point(point, velocity, goal, 0.25, 0.01)
        path.append(point)
    speeds = np.linalg.norm(np.diff(np.array(path), axis=0), axis=1) / 0.01
    assert np.allclose(point, goal) and speeds.max() <= 0.25 + 1e-9
    off_line = [np.linalg.norm(np.cross(p, goal)) / np.linalg.norm(goal) for p in path]
    assert max(off_line) < 1e-9  # on the straight line from the start to the goal


def test_a_crop_past_the_border_repeats_it():
    from graspsim.map_adapter import Crop

    image = np.arange(12, dtype=np.float32).reshape(3, 4)
    window = Crop(-2, -1, 6, 6).cut(image, cv2.INTER_NEAREST)  # 2 columns left, 1 row above, 1 row below
    assert window.shape == (6, 6)
    assert (window[1:4, 2:6] == image).all()  # the image itself, unshifted
    assert (window[0, 2:6] == image[0]).all() and (window[4, 2:6] == image[2]).all()  # rows repeated
    assert (window[1:4, 0] == image[:, 0]).all()  # the first column repeated
    assert Crop(0, 0, 3, 3).fits(4, 3) and not Crop(-2, -1, 6, 6).fits(4, 3)


def test_a_re_render_shows_the_desk_at_the_first_observations_scale():
    """At the observation pose a re-render's view_px is the first capture's table crop (same width of desk);
    brought nearer, the box grows past the image by the ratio of the camera's heights, and the table crop follows
    it, so the network's input keeps its metres per pixel."""
    from graspsim.map_adapter import table_crop
    from graspsim.world import DESK_TOP_Z

    rig = _rig("primitives", "closed-loop")
    rig.reset(0, 0)
    first = rig.capture_attempt()
    at_pose = rig.recapture(1)
    crop = table_crop(first, 300)
    u_min, v_min, u_max, v_max = at_pose.meta["view_px"]
    assert u_max - u_min == pytest.approx(crop.side, abs=2.0) and v_max - v_min == pytest.approx(crop.side, abs=2.0)
    metres_per_px = crop.side / first.K[0, 0] * (first.T_world_cam[2, 3] - DESK_TOP_Z) / 300
    executor = rig.executor
    lower = rig.scene.data.ctrl[rig.scene.handles.arm_actuators].copy()
    tcp, _ = executor.ik.tcp_pose(lower)
    nearer = executor.ik.solve(tcp - np.array([0.0, 0.0, 0.25]), top_down_rotation(0.0), lower)
    assert nearer.converged
    rig.scene.data.qpos[rig.scene.handles.arm_qpos_adr] = nearer.qpos
    mujoco.mj_forward(rig.scene.model, rig.scene.data)
    close = rig.recapture(2)
    near_crop = table_crop(close, 300)
    assert not near_crop.fits(close.width, close.height)  # the desk's width no longer fits the image
    near_metres_per_px = near_crop.side / close.K[0, 0] * (close.T_world_cam[2, 3] - DESK_TOP_Z) / 300
    assert near_metres_per_px == pytest.approx(metres_per_px, rel=0.02)


@pytest.mark.slow  # a pushed attempt
def test_a_slide_does_not_spin_a_standing_glue_stick_up():
    """Attempt (0, 114) of household30 stands the glue stick (12 mm radius, 95 mm tall, 30-45 g) up; pushed 6 cm
    it wobbles, and a turning servo that fought the wobble spun it up to 484 m/s.  A slide has no turning servo."""
    record = run_attempt(_rig("household30", "open-loop", 0.06), _oracle(), 0, 114)
    assert record["scenario"]["target"] == "glue_stick"
    assert record["outcome"]["category"] != "sim_unstable", record["outcome"]
    assert record["push"]["moved_m"] == pytest.approx(0.06, abs=0.006)


def test_of_several_grasps_the_one_nearest_the_target_is_followed():
    from graspsim.control.closed_loop import nearest_candidate

    target = (0.10, 0.00, 0.05)
    best_elsewhere = [(0.30, 0.0, 0.05), (0.11, 0.01, 0.05), (0.095, 0.0, 0.05)]  # best first
    assert nearest_candidate(best_elsewhere, target, 0.04) == 2  # the nearest, not the best
    assert nearest_candidate([(0.30, 0.0, 0.05), (0.25, 0.0, 0.05)], target, 0.04) == 0  # none near: the best
    assert nearest_candidate([(0.12, 0.0, 0.05)], target, 0.04) == 0


@pytest.mark.slow  # a closed-loop attempt
def test_a_later_candidate_that_is_no_valid_grasp_is_left_out():
    """predict_world keeps the best grasp and every later valid one; a later item that is not a grasp, or a grasp
    outside the image, is dropped, and the re-prediction still stands."""
    from graspsim import GraspPrediction

    oracle = _oracle()

    class Padded:
        needs = oracle.needs

        def predict(self, obs):
            best = oracle.predict(obs)
            best = best[0] if isinstance(best, list) else best
            return [best, "not a grasp", GraspPrediction(-50.0, -50.0, 0.0, 30.0), best]

    record = run_attempt(_rig("primitives", "closed-loop"), Padded(), 0, 0)
    predictions = record["closed_loop"]["predictions"]
    assert predictions and all("refused" not in str(p.get("verdict")) for p in predictions), predictions
    assert all(p.get("candidates") == 2 for p in predictions)
