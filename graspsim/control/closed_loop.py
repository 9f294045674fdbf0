"""Closed-loop grasping: re-predicting from the wrist camera during the approach, and targets that move.

`ClosedLoopApproach` replaces the open-loop "pregrasp" move (`with_closed_loop`, DESIGN.md section 2d).  The TCP
moves along the straight line toward the current target, pointing straight down; every 1 / `replan_hz` s of
simulated time, and no sooner than the last prediction's latency after it, the wrist camera re-renders the scene
where it is now and the policy re-predicts.  The new grasp reaches the arm only after its latency (the arm keeps
driving toward the previous target meanwhile), through `JumpFilter`, and re-planning toward it with the
executor's IK; an unreachable update is refused, not an attempt failure.  The arm tracks no lower than where the
camera stands `replan_floor_m` above the grasp and waits there while the target moves; once it holds still the arm
goes down blind to the pre-grasp, and the descent and the close run as in open loop.

`Push` moves the target during the approach in every mode alike: a hidden pusher under the desk servos the
object's planar pose along a minimum-jerk path (a horizontal force at the desk's height, and a torque about the
vertical only where a turn is asked, through xfrc_applied, never a teleport), so open and closed loop meet the same
motion.

control/ never imports the policy or the Rig: run_attempt hands the phase two callables through the context,
`observe(k)` (the k-th re-render) and `predict_world(obs)` (the policy under its time limit, then to_world).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from graspsim.config import AttemptConfig
from graspsim.control.ik import top_down_rotation
from graspsim.control.phases import (
    ExecutionContext,
    Phase,
    joint_speed_caps,
    measure_pre_close,
    min_jerk,
    path_duration,
)
from graspsim.grasp import GraspPose
from graspsim.robots.gripper import gripper_facts
from graspsim.scene.scene import Scene
from graspsim.scene.tabletop import object_name
from graspsim.world import DESK_TOP_Z, WRIST_CAMERA_POS

# ---- the jump filter ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Target:
    """A grasp target in the world: TCP position (m) and jaw yaw (rad, a grasp and its turn by pi are one)."""

    position: tuple[float, float, float]
    yaw: float


def yaw_difference(a: float, b: float) -> float:
    """|a - b| for jaw directions, modulo pi: in [0, pi/2]."""
    d = (a - b) % math.pi
    return min(d, math.pi - d)


def _median_position(values: Sequence[Any]) -> tuple[float, float, float]:
    return tuple(float(np.median([v[i] for v in values])) for i in range(3))  # type: ignore[return-value]


def _mean_yaw(values: Sequence[Any]) -> float:
    """The circular mean of jaw directions (their doubled angles averaged: a yaw and its turn by pi agree)."""
    return 0.5 * math.atan2(sum(math.sin(2 * v) for v in values), sum(math.cos(2 * v) for v in values))


def _distance(a: Any, b: Any) -> float:
    return float(np.linalg.norm(np.subtract(a, b)))


@dataclass
class Gate:
    """One channel of the jump filter (the position, or the yaw).

    A value within `limit` of the current one is accepted and the current value becomes the `central` (median,
    circular mean) of the last `filter_n` accepted values.  A farther one is a jump and refused, unless `confirm_n`
    consecutive jumps agree with one another (each within `limit` of the one before): then the channel moves there,
    its history restarting from those values."""

    value: Any
    limit: float
    distance: Callable[[Any, Any], float]
    central: Callable[[Sequence[Any]], Any]
    confirm_n: int = 2
    filter_n: int = 3
    history: list[Any] = field(default_factory=list)
    pending: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.history:
            self.history = [self.value]

    def spread(self) -> float:
        """The largest distance of an accepted value in the history from the current one."""
        return max(self.distance(v, self.value) for v in self.history)

    def offer(self, candidate: Any) -> str:
        """One prediction's value; the verdict: "accepted", "confirmed" (a jump taken) or "jump" (refused)."""
        if self.distance(candidate, self.value) <= self.limit:
            self.history, self.pending = [*self.history, candidate][-self.filter_n :], []
            self.value = self.central(self.history)
            return "accepted"
        agrees = bool(self.pending) and self.distance(candidate, self.pending[-1]) <= self.limit
        self.pending = [*self.pending, candidate] if agrees else [candidate]
        if len(self.pending) < self.confirm_n:
            return "jump"
        self.history, self.pending = self.pending[-self.filter_n :], []
        self.value = self.central(self.history)
        return "confirmed"


class JumpFilter:
    """Which re-predictions move the target, and where to: a position gate (3-D distance, `jump_m`) and a yaw gate
    (modulo pi, `jump_rad`), each a `Gate` of its own, so a round object's arbitrary jaw direction never holds
    back its position (its yaw just stays put unless confirm_n predictions agree on a new one)."""

    def __init__(self, target: Target, jump_m: float, jump_rad: float, confirm_n: int = 2, filter_n: int = 3) -> None:
        self.position = Gate(tuple(target.position), jump_m, _distance, _median_position, confirm_n, filter_n)
        self.yaw = Gate(float(target.yaw), jump_rad, yaw_difference, _mean_yaw, confirm_n, filter_n)

    @property
    def target(self) -> Target:
        return Target(self.position.value, self.yaw.value)

    def steady(self, tolerance_m: float) -> bool:
        """Whether the target holds still: a full history of accepted positions, all within tolerance_m of it."""
        return len(self.position.history) >= self.position.filter_n and self.position.spread() <= tolerance_m

    def offer(self, candidate: Target) -> tuple[str, str]:
        """Update with one prediction; the position's verdict and the yaw's."""
        return self.position.offer(tuple(candidate.position)), self.yaw.offer(float(candidate.yaw))


# ---- the approach phase -------------------------------------------------------------------------------------

APPROACH_ACCEL_M_S2 = 1.0  # the TCP's commanded point accelerates at most this much (a smooth, re-targetable move)
YAW_RATE_RAD_S = 1.5  # the jaws turn toward a new target's yaw at most this fast
ARRIVE_TOL_M = 0.001  # the approach has arrived once the commanded TCP is this close to the pre-grasp ...
ARRIVE_TOL_RAD = 0.01  # ... and turned this close to its yaw
HOVER_TOL_M = 0.005  # the camera is at its floor above the target once the TCP is this close to the point there


@dataclass
class _InFlight:
    """A prediction computed from the render at `render_s`, reaching the arm at `ready_s`."""

    entry: dict[str, Any]
    pose: GraspPose | None
    ready_s: float


@dataclass
class _Goal:
    """Where the approach drives the TCP: the current target's pre-grasp point and the jaw yaw the plan chose
    there (the target's or its turn by pi, whichever the arm reaches with less motion)."""

    position: np.ndarray
    yaw: float


@dataclass(frozen=True)
class ClosedLoopApproach:
    """The approach with re-predictions (module docstring); the Trace gets every prediction in `predictions`.

    The TCP moves in Cartesian space, pointing straight down, along the straight line to the current target's
    pre-grasp (speed `approach_speed_m_s`, each control tick's joints from one warm-started IK step), so the
    wrist camera looks straight down all the way, as in the views the networks learnt from; a joint-space move
    tilted it by up to 15 degrees, and the desk's slope then read as graspable edges.  The arm tracks down to
    where the camera is `replan_floor_m` above the grasp and waits there until the target holds still; then the
    re-predictions stop and it goes down blind to the pre-grasp.

    A re-prediction moves the target's x, y and yaw; the TCP's height stays the first prediction's, made at the
    observation pose: close to the object the wrist camera looks at it from the side, and the depth under the
    grasp centre is then a side's or the desk's beside it (a mug's rim-based height fell 4 cm that way)."""

    name: str = "approach"
    hook: str | None = "pre-grasp"
    monitors: tuple = (measure_pre_close,)

    def run(self, ctx: ExecutionContext) -> bool:
        cfg = ctx.cfg
        pose: GraspPose = ctx.pose
        flt = JumpFilter(
            Target(pose.position, pose.yaw), cfg.jump_m, math.radians(cfg.jump_deg), cfg.confirm_n, cfg.filter_n
        )
        d, h = ctx.scene.data, ctx.scene.handles
        ik = ctx.planner.ik
        caps = np.asarray(joint_speed_caps(cfg, ctx.scene.robot.joint_speed_limits_rad_s), dtype=float)
        ctrl = d.ctrl[h.arm_actuators].copy()
        tcp, rotation = ik.tcp_pose(ctrl)
        tcp_yaw = _yaw(rotation)
        goal = self._goal(ik, ctx.paths["pregrasp"][-1], tcp_yaw)
        velocity = np.zeros(3)
        camera_above_tcp = float(gripper_facts().tcp_offset[2] - WRIST_CAMERA_POS[2])  # pointing straight down
        start = ctx.sim_time_s
        next_render, flight, renders = start + 1.0 / cfg.replan_hz, None, 0
        ctx.trace.predictions = []
        live = ctx.observe is not None and ctx.predict_world is not None  # else (an executor run alone): no re-plans
        tracking = live
        while ctx.sim_time_s - start < cfg.approach_max_s:
            now = ctx.sim_time_s
            if tracking and flight is None and now >= next_render:
                renders += 1
                flight = self._predict(ctx, renders, now, start, flt.target.position)
                next_render = max(now + 1.0 / cfg.replan_hz, flight.ready_s)
            if flight is not None and now >= flight.ready_s:
                pose, moved_goal = self._take(ctx, flt, flight, pose, tcp_yaw)
                goal = moved_goal or goal
                flight = None
            aim = goal.position.copy()
            if tracking:  # hold the camera at the floor above the target while it still moves
                aim[2] = max(aim[2], pose.position[2] + cfg.replan_floor_m - camera_above_tcp)
            tcp, velocity = _servo_point(tcp, velocity, aim, cfg.approach_speed_m_s, ctx.dt_ctrl)
            tcp_yaw += float(np.clip(goal.yaw - tcp_yaw, -YAW_RATE_RAD_S * ctx.dt_ctrl, YAW_RATE_RAD_S * ctx.dt_ctrl))
            step = ik.solve(tcp, top_down_rotation(tcp_yaw), ctrl)
            if step.converged:  # else the servo targets hold this tick (the commanded point moves on)
                ctrl = ctrl + np.clip(step.qpos - ctrl, -caps * ctx.dt_ctrl, caps * ctx.dt_ctrl)
            d.ctrl[h.arm_actuators] = ctrl
            if not ctx.step(self.monitors):
                return False
            off_aim = float(np.linalg.norm(aim - tcp))
            if tracking and flight is None and off_aim < HOVER_TOL_M:
                tracking = not flt.steady(cfg.settle_m)  # at the floor: go down once the target holds still
                if not tracking:
                    ctx.trace.tracking_s = ctx.sim_time_s - start
            elif not tracking and off_aim < ARRIVE_TOL_M and abs(goal.yaw - tcp_yaw) < ARRIVE_TOL_RAD:
                break
        ctx.trace.approach_s = ctx.sim_time_s - start
        if ctx.trace.tracking_s is None and live:  # re-predicted to the end (approach_max_s)
            ctx.trace.tracking_s = ctx.trace.approach_s
        return self._finish(ctx, pose, ctrl)

    @staticmethod
    def _goal(ik: Any, q_pre: np.ndarray, tcp_yaw: float) -> _Goal:
        """The pre-grasp joints' TCP point and yaw, the yaw unwrapped to the nearest turn of the present one."""
        position, rotation = ik.tcp_pose(q_pre)
        yaw = _yaw(rotation)
        return _Goal(np.asarray(position, dtype=float), tcp_yaw + math.remainder(yaw - tcp_yaw, 2 * math.pi))

    def _predict(
        self, ctx: ExecutionContext, k: int, now: float, start: float, target: tuple[float, float, float]
    ) -> _InFlight:
        """Render re-render k from the wrist camera where it is now and ask the policy; of several grasps it
        returns, the one nearest the current target (`nearest_candidate`); the entry for the record (`render_s`:
        simulated seconds since the approach began; `candidates` and `chosen` where there were several)."""
        entry: dict[str, Any] = {"k": k, "render_s": round(now - start, 6)}
        t0 = time.perf_counter()
        obs = ctx.observe(k)
        t1 = time.perf_counter()
        pose = None
        try:
            candidates = ctx.predict_world(obs)
            chosen = nearest_candidate([c[0].position for c in candidates], target, ctx.cfg.jump_m)
            pose, prediction = candidates[chosen]
            entry["prediction"] = prediction
            entry["position"] = [round(float(p), 6) for p in pose.position]
            entry["yaw"] = round(float(pose.yaw), 6)
            if len(candidates) > 1:
                entry["candidates"], entry["chosen"] = len(candidates), chosen
        except Exception as exc:  # an unusable prediction is refused like a jump; the approach goes on
            entry["verdict"] = f"refused: {type(exc).__name__}: {exc}"
        t2 = time.perf_counter()
        ctx.trace.replan_wall_s.append((t1 - t0, t2 - t1))
        latency = ctx.cfg.latency_s if ctx.cfg.latency_s is not None else t2 - t1
        entry["latency_s"] = round(latency, 6)
        ctx.trace.predictions.append(entry)
        return _InFlight(entry, pose, now + latency)

    def _take(
        self, ctx: ExecutionContext, flt: JumpFilter, flight: _InFlight, pose: GraspPose, tcp_yaw: float
    ) -> tuple[GraspPose, _Goal | None]:
        """Offer a landed prediction to the filter; re-plan toward a moved target (refused where IK cannot): the
        pose and the new goal, or None where the goal stays."""
        if flight.pose is None:
            return pose, None
        trial = copy.deepcopy(flt)
        flight.entry["verdict"], flight.entry["yaw_verdict"] = trial.offer(
            Target(flight.pose.position, flight.pose.yaw)
        )
        if trial.target == flt.target:  # a refused jump moves nothing, but the filter remembers it (confirmation)
            flt.position, flt.yaw = trial.position, trial.yaw
            return pose, None
        x, y, _ = trial.target.position  # the height stays the first prediction's (ClosedLoopApproach's docstring)
        moved = dataclasses.replace(pose, position=(x, y, pose.position[2]), yaw=trial.target.yaw)
        q_now = ctx.scene.data.ctrl[ctx.scene.handles.arm_actuators].copy()
        paths, failure = ctx.planner.plan(moved, q_now)
        if failure is not None:
            flight.entry["verdict"] = f"unreachable: {failure}"
            return pose, None
        flt.position, flt.yaw = trial.position, trial.yaw
        ctx.paths = paths
        return moved, self._goal(ctx.planner.ik, paths["pregrasp"][-1], tcp_yaw)

    def _finish(self, ctx: ExecutionContext, pose: GraspPose, ctrl: np.ndarray) -> bool:
        """Plan the descent from where the arm stands toward the final target; a last short move onto its
        pre-grasp (the servo targets may still be a little short of it), then the servos settle."""
        ctx.trace.final_target = {"position": [round(float(p), 6) for p in pose.position], "yaw": round(pose.yaw, 6)}
        paths, failure = ctx.planner.plan(pose, ctrl)
        if failure is not None:
            ctx.trace.reached, ctx.trace.ik_failure = False, f"closed loop: {failure}"
            return False
        ctx.paths = paths
        limits = ctx.scene.robot.joint_speed_limits_rad_s
        seconds = path_duration(ctx.cfg, paths["pregrasp"], limits, min_s=ctx.dt_ctrl)
        return ctx.follow(paths["pregrasp"], seconds, self.monitors)


def _yaw(rotation: np.ndarray) -> float:
    """The heading about the vertical of a frame pointing straight down: its x axis's angle in the desk's plane."""
    return math.atan2(rotation[1, 0], rotation[0, 0])


def nearest_candidate(positions: Sequence[Any], target: Sequence[float], gate_m: float) -> int:
    """Of a prediction's grasps, best first, the one to follow: the nearest the current target, so a second
    object or a second good grasp on the same one does not pull the target over; the best where none lies
    within the jump gate (the filter then judges that one)."""
    distances = [_distance(p, target) for p in positions]
    near = [i for i, d in enumerate(distances) if d <= gate_m]
    return min(near, key=lambda i: distances[i]) if near else 0


def _servo_point(
    point: np.ndarray, velocity: np.ndarray, goal: np.ndarray, speed: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One control tick of a commanded point toward goal along the straight line: its speed capped, its
    acceleration limited, slowing so it stops at the goal; a moved goal is steered to without a restart."""
    delta = goal - point
    distance = float(np.linalg.norm(delta))
    if distance < 1e-9:
        return goal.copy(), np.zeros(3)
    wanted = delta / distance * min(speed, math.sqrt(2.0 * APPROACH_ACCEL_M_S2 * distance))
    change = wanted - velocity
    limit = APPROACH_ACCEL_M_S2 * dt
    norm = float(np.linalg.norm(change))
    velocity = velocity + (change if norm <= limit else change * (limit / norm))
    moved = point + velocity * dt
    if float(np.dot(goal - moved, delta)) <= 0.0:  # passed the goal this tick: stop on it
        return goal.copy(), np.zeros(3)
    return moved, velocity


def with_closed_loop(phases: Sequence[Phase], config: AttemptConfig) -> list[Phase]:
    """The phase list with the open-loop pre-grasp move replaced by the closed-loop approach, where the config's
    mode is closed-loop; unchanged otherwise."""
    from graspsim.control.phases import replace_phase

    if config.execution.mode != "closed-loop":
        return list(phases)
    return replace_phase(phases, "pregrasp", ClosedLoopApproach())


# ---- the moving target --------------------------------------------------------------------------------------

PUSH_WINDOW_S = (0.6, 1.3)  # the push starts this long after the execution began: the open phase (0.3 s), then in
# the first part of the approach (an open-loop pre-grasp move lasts 1.9-2.6 s on household30)
PUSH_S = 0.5  # the pusher's path lasts this long (its peak acceleration 5.77 d / T^2: 1.2 m/s^2 for 5 cm)
PUSH_SETTLE_S = 0.15  # then the pusher holds the object at the goal this long, and lets go
PUSH_HZ = 10.0  # the pusher servo's natural frequency (critically damped), so friction leaves a ~2 mm error
PUSH_MAX_G = 4.0  # the pusher's force is capped at this many times the object's weight
TURN_INERTIA_GAIN = 3.0  # the turning servo acts as if the object were 3x as inert about z (friction torque)
PUSH_MAX_TURN_ACCEL = 200.0  # rad/s^2 the turning servo asks at most (a 30 degree turn's path peaks at 12): a
# standing glue stick that wobbled spun up under an uncapped servo until the simulation blew up


@dataclass(frozen=True)
class Push:
    """A planned push: it starts `start_s` after the execution began, slides the target `distance_m` along
    `direction` (a unit vector in the desk's plane) and turns it `turn_rad` about the vertical."""

    start_s: float
    distance_m: float
    direction: tuple[float, float]
    turn_rad: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "start_s": round(self.start_s, 6),
            "distance_m": self.distance_m,
            "direction": [round(v, 6) for v in self.direction],
            "turn_deg": round(math.degrees(self.turn_rad), 6),
        }


def draw_push(distance_m: float, turn_deg: float, rng: np.random.Generator) -> Push | None:
    """The push of one attempt from its own stream (protocol.seeds.push_rng): its moment in PUSH_WINDOW_S, a
    direction uniform on the circle and the turn's sense; None where nothing is pushed."""
    if distance_m <= 0 and turn_deg <= 0:
        return None
    start = float(rng.uniform(*PUSH_WINDOW_S))
    heading = float(rng.uniform(-math.pi, math.pi))
    sense = 1.0 if rng.random() < 0.5 else -1.0
    return Push(start, distance_m, (math.cos(heading), math.sin(heading)), sense * math.radians(turn_deg))


class PushDriver:
    """Applies a Push through xfrc_applied before every physics step (ExecutionContext.before_step).

    The object's planar pose is servoed along a minimum-jerk path from where it stood at the push's start to the
    set displacement and turn: force = m (a_path + w^2 e + 2 w e'), applied at the desk's height (the torque of
    that offset added), so the push does not tip a tall object; where a turn is asked, torque about z likewise with
    the object's inertia (times TURN_INERTIA_GAIN), the turn measured by integrating its vertical angular velocity
    and the asked acceleration capped.  At the end it lets go and writes what the push did into the Trace (`push`):
    how far it moved, and how far it turned (friction turns a slid object a little)."""

    def __init__(self, push: Push, scene: Scene) -> None:
        self.push, self.scene = push, scene
        self.body = scene.model.body(object_name(scene.target.id)).id
        self.origin: np.ndarray | None = None  # the centre of mass in the desk's plane when the push began
        self.turned = 0.0  # rad about the vertical since the push began
        self.done = False

    def _state(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The target's centre of mass in the desk's plane, its planar velocity and its turning rate about z."""
        d = self.scene.data
        velocity = np.zeros(6)
        mujoco.mj_objectVelocity(self.scene.model, d, mujoco.mjtObj.mjOBJ_BODY, self.body, velocity, 0)
        return d.xipos[self.body][:2].copy(), velocity[3:5], float(velocity[2])

    def __call__(self, ctx: ExecutionContext) -> None:
        if self.done:
            return
        t = ctx.sim_time_s - self.push.start_s
        if t < 0:
            return
        xy, v, w = self._state()
        if self.origin is None:
            self.origin = xy
        else:  # the turn so far, integrated from the vertical angular velocity: a yaw read from the body's axes
            self.turned += w * float(self.scene.model.opt.timestep)  # flips as a lying cylinder rolls, and the
            # servo fighting those flips blew a glue stick up (484 m/s)
        if t > PUSH_S + PUSH_SETTLE_S:
            return self._let_go(ctx, xy)
        s = min(1.0, t / PUSH_S)
        path, rate, accel = float(min_jerk(s)), _min_jerk_rate(s) / PUSH_S, _min_jerk_accel(s) / PUSH_S**2
        direction = np.asarray(self.push.direction)
        e = self.origin + direction * self.push.distance_m * path - xy
        e_dot = direction * self.push.distance_m * rate - v
        omega = 2 * math.pi * PUSH_HZ
        m, model, d = float(self.scene.model.body_mass[self.body]), self.scene.model, self.scene.data
        force = m * (direction * self.push.distance_m * accel + omega**2 * e + 2 * omega * e_dot)
        cap = PUSH_MAX_G * m * 9.81
        force *= min(1.0, cap / max(float(np.linalg.norm(force)), 1e-12))
        torque_z = 0.0
        if self.push.turn_rad != 0.0:  # a slide alone leaves the turn to friction (no servo to fight a wobble)
            frame = d.ximat[self.body].reshape(3, 3)
            izz = TURN_INERTIA_GAIN * float((frame @ np.diag(model.body_inertia[self.body]) @ frame.T)[2, 2])
            turn_error = math.remainder(self.push.turn_rad * path - self.turned, 2 * math.pi)
            alpha = self.push.turn_rad * accel + omega**2 * turn_error + 2 * omega * (self.push.turn_rad * rate - w)
            torque_z = izz * float(np.clip(alpha, -PUSH_MAX_TURN_ACCEL, PUSH_MAX_TURN_ACCEL))
        lever = np.array([0.0, 0.0, DESK_TOP_Z - d.xipos[self.body][2]])  # from the centre of mass down to the desk
        torque = np.cross(lever, np.array([force[0], force[1], 0.0])) + np.array([0.0, 0.0, torque_z])
        d.xfrc_applied[self.body] = [force[0], force[1], 0.0, *torque]

    def _let_go(self, ctx: ExecutionContext, xy: np.ndarray) -> None:
        """Stop pushing; record how far it moved and turned; what moved the target from here on is the robot's."""
        assert self.origin is not None
        self.scene.data.xfrc_applied[self.body] = 0.0
        self.done = True
        ctx.trace.push = {
            **self.push.to_dict(),
            "moved_m": round(float(np.linalg.norm(xy - self.origin)), 6),
            "turned_deg": round(math.degrees(math.remainder(self.turned, 2 * math.pi)), 6),
            "target_push_before_m": round(ctx.trace.target_push_m, 6),
        }
        ctx.rest_com = self.scene.target_com()
        ctx.trace.target_push_m = 0.0  # the robot's own push of the target is measured from the pushed pose


def _min_jerk_rate(s: float) -> float:
    return 30 * s**2 - 60 * s**3 + 30 * s**4


def _min_jerk_accel(s: float) -> float:
    return 60 * s - 180 * s**2 + 120 * s**3


__all__ = ["ClosedLoopApproach", "Gate", "JumpFilter", "Push", "PushDriver", "Target", "draw_push", "with_closed_loop"]
