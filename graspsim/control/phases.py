"""The phases of a grasp execution, as data: a list the Executor runs in order.

Each phase has a name (the Trace's `phase_reached` and the timer's key), a duration or a stop condition,
the monitors that measure into the Trace after every control step, and an optional hook name (the point at
which `graspsim show` captures a frame).  `default_phases` is today's sequence: open, pre-grasp, descend,
close, lift, hold.  A caller may edit the list (`insert_phase`, `replace_phase`) to add, say, a re-prediction
between descend and close: a phase is anything with `name`, `hook` and `run(ctx) -> bool`.

Phases only measure.  What the measurements mean (held, lifted, struck) is graspsim.scoring's decision.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import mujoco
import numpy as np

from graspsim.config import AttemptConfig, ExecutionConfig
from graspsim.control.trace import Trace
from graspsim.scene.scene import Scene
from graspsim.scene.tabletop import object_name

STOP_HALT_S = 0.2  # after a protective stop the halted arm is simulated this long (the force still sampled)


@dataclass
class ExecutionContext:
    """The state one execution shares between its phases: the scene, the plan and the Trace.

    `stop_n` arms the protective stop (inf: none, as for the wrist camera's observation move): every physics
    step, the robot's net contact force on everything else is measured, and above stop_n the arm halts."""

    scene: Scene
    cfg: ExecutionConfig
    trace: Trace
    paths: dict[str, np.ndarray] = field(default_factory=dict)  # joint waypoints by name, from the plan
    opening_m: float = float("nan")  # the pre-shape opening of the jaws
    rest_com: np.ndarray | None = None  # the target's centre of mass before the execution
    others_rest_z: dict[int, float] = field(default_factory=dict)  # every active object's rest height
    stop_n: float = math.inf  # the protective stop's threshold on the robot's net contact force, N
    physics_steps: int = 0  # steps taken: the execution's simulated time, whatever MuJoCo does to data.time
    on_step: Callable[[ExecutionContext], None] | None = None  # after every physics step (video frames); reads only
    # before every physics step: external forces (the moving-object push, closed_loop.Push); may write xfrc_applied
    before_step: Callable[[ExecutionContext], None] | None = None
    # closed loop (closed_loop.ClosedLoopApproach): the policy's grasp from an observation, in the world (run_attempt's
    # call under the time limit, then grasp.to_world), and the executor that re-plans toward it
    observe: Callable[[int], Any] | None = None  # the k-th re-render from the camera where it is now
    predict_world: Callable[[Any], Any] | None = None  # [(GraspPose, its record)] of an observation, best first
    planner: Any = None
    pose: Any = None  # the GraspPose planned before the phases ran
    _labels: dict[int, str] = field(default_factory=dict, repr=False)  # geom id -> what the stop names
    _force_view: np.ndarray | None = field(default=None, repr=False)  # _robot_force's view of sensordata

    @property
    def dt_ctrl(self) -> float:
        return self.scene.model.opt.timestep * self.cfg.control_period_steps

    @property
    def sim_time_s(self) -> float:
        """Simulated seconds so far.  Not data.time: mj_step resets the whole state, time included, when a
        position, velocity or acceleration blows up (mjWARN_BADQPOS / BADQVEL / BADQACC), which made the
        eraser's unstable attempt record -0.494 s (0.5 s of settling, then a reset in the close)."""
        return self.physics_steps * float(self.scene.model.opt.timestep)

    def step(self, monitors: Sequence[Monitor] = ()) -> bool:
        """One control period of physics, one step at a time so the protective stop sees every step's force;
        False (and the reason in the Trace) when the state blew up or the stop halted the arm.

        The loop is physics_step written out (3,500 steps an attempt: a call per step cost more than the step's
        bookkeeping), with the force sensor's view kept and read only while the stop is armed."""
        scene, trace, stop_n = self.scene, self.trace, self.stop_n
        model, data, mj_step, clock = scene.model, scene.data, mujoco.mj_step, time.perf_counter
        before, after = self.before_step, self.on_step
        force = self._robot_force() if math.isfinite(stop_n) else None  # unarmed (the observation move): no read
        tally = self._tally()
        for _ in range(self.cfg.control_period_steps):
            if before is not None:
                before(self)
            t0 = clock()
            mj_step(model, data)
            tally[1] += clock() - t0
            tally[0] += 1
            self.physics_steps += 1
            if after is not None:
                after(self)
            if force is not None:
                fx, fy, fz = force.tolist()
                net = math.sqrt(fx * fx + fy * fy + fz * fz)
                if net > trace.robot_force_n:
                    trace.robot_force_n = net
                    if net > stop_n and scene.unstable_reason() is None:
                        return self._protective_stop(net)
        reason = scene.unstable_reason()
        if reason is not None:
            trace.unstable = reason
            return False
        for monitor in monitors:
            monitor(self)
        return True

    def _robot_force(self) -> np.ndarray:
        """A view of the robot's net contact force in sensordata (kept: a fresh view every step cost more than
        the reading)."""
        if self._force_view is None:
            adr = self.scene.robot_force_adr
            self._force_view = self.scene.data.sensordata[adr : adr + 3]
        return self._force_view

    def _tally(self) -> list:
        """The running [steps, seconds inside mj_step] of the phase running (the Trace's `physics`)."""
        return self.trace.physics.setdefault(self.trace.phase_reached, [0, 0.0])

    def physics_step(self) -> None:
        """One mj_step, counted and timed under the phase running (the Trace's `physics`: what `graspsim
        bench` sets against the physics floor to find the harness's own cost)."""
        tally = self._tally()
        scene = self.scene
        if self.before_step is not None:
            self.before_step(self)
        t0 = time.perf_counter()
        mujoco.mj_step(scene.model, scene.data)
        tally[1] += time.perf_counter() - t0
        tally[0] += 1
        self.physics_steps += 1
        if self.on_step is not None:
            self.on_step(self)

    def _protective_stop(self, force: float) -> bool:
        """Halt the arm where it is (servo targets = the joints' present angles, the jaws keep theirs), let it
        come to rest for STOP_HALT_S while the force is still sampled, and end the execution (False)."""
        scene, trace = self.scene, self.trace
        d, h = scene.data, scene.handles
        trace.stop_force_n, trace.stop_touched, trace.stop_phase = force, pressed_on(self), trace.phase_reached
        d.ctrl[h.arm_actuators] = d.qpos[h.arm_qpos_adr]
        for _ in range(max(1, int(round(STOP_HALT_S / scene.model.opt.timestep)))):
            self.physics_step()
            trace.robot_force_n = max(trace.robot_force_n, robot_net_force(self))
        trace.unstable = scene.unstable_reason()
        return False

    def label(self, geom: int) -> str:
        """What a geom is, in the record's words: "desk", an object's id, or the geom's (or its body's) name."""
        if geom not in self._labels:
            m, scene = self.scene.model, self.scene
            body = m.body(int(m.geom_bodyid[geom])).name
            ids = {object_name(o.id): o.id for o in scene.objects}
            name = "desk" if geom == scene.table_geom else ids.get(body) or m.geom(geom).name or body
            self._labels[geom] = name
        return self._labels[geom]

    def wait(self, seconds: float, monitors: Sequence[Monitor] = ()) -> bool:
        """Keep the current actuator targets for `seconds` (at least one control period)."""
        ticks = max(1, int(np.ceil(seconds / self.dt_ctrl)))
        return all(self.step(monitors) for _ in range(ticks))

    def follow(self, path: np.ndarray, seconds: float, monitors: Sequence[Monitor] = ()) -> bool:
        """Drive the arm servos along joint waypoints on a minimum-jerk clock, then let them settle."""
        d, h = self.scene.data, self.scene.handles
        ticks = max(1, int(np.ceil(seconds / self.dt_ctrl)))
        seg = len(path) - 1
        for k in range(1, ticks + 1):
            p = float(min_jerk(k / ticks)) * seg
            i = min(int(p), seg - 1)
            d.ctrl[h.arm_actuators] = path[i] + (p - i) * (path[i + 1] - path[i])
            if not self.step(monitors):
                return False
        return self.wait(self.cfg.settle_s, monitors)

    def target_rise(self) -> float:
        return float(self.scene.target_com()[2] - self.trace.rest_z)


Monitor = Callable[[ExecutionContext], None]


def robot_net_force(ctx: ExecutionContext) -> float:
    """The robot's net contact force on everything else, N: what the protective stop reads every step.

    The vector sum of the contact forces on the robot's bodies: what a wrist force sensor or a cobot's
    joint-torque estimate reads, so the jaws' squeeze on a held object cancels (as on a real arm) while
    fingertips driven onto a box, or the arm onto the desk, add up.  MuJoCo computes it inside the step: the
    scene's contact sensor over the robot's subtree with reduce="netforce" (scene/tabletop.py), which equals
    the sum of cfrc_ext over the robot's bodies after mj_rnePostConstraint to rounding (tests/test_physics.py)."""
    fx, fy, fz = ctx._robot_force().tolist()
    return math.sqrt(fx * fx + fy * fy + fz * fz)


def pressed_on(ctx: ExecutionContext) -> str:
    """What carries most of the robot's net contact force: the thing (desk, an object, another geom) whose own
    net force on the robot is the largest; "" when the robot touches nothing."""
    scene, d = ctx.scene, ctx.scene.data
    geoms = d.contact.geom[: d.ncon]
    robot_first, robot_second = scene.is_robot[geoms[:, 0]], scene.is_robot[geoms[:, 1]]
    local = np.zeros(6)
    by_thing: dict[str, np.ndarray] = {}
    for i in np.nonzero(robot_first != robot_second)[0]:
        mujoco.mj_contactForce(scene.model, d, int(i), local)
        # the contact frame's rows are its axes (normal first, from geom 1 to geom 2); the force is geom 1's
        # on geom 2, so the robot gets it as geom 2 and its opposite as geom 1
        on_robot = d.contact.frame[i].reshape(3, 3).T @ local[:3] * (1.0 if robot_second[i] else -1.0)
        thing = ctx.label(int(geoms[i, 0] if robot_second[i] else geoms[i, 1]))
        by_thing[thing] = by_thing.get(thing, np.zeros(3)) + on_robot
    return max(by_thing, key=lambda k: float(np.linalg.norm(by_thing[k]))) if by_thing else ""


def min_jerk(s: np.ndarray | float) -> np.ndarray | float:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def joint_speed_caps(cfg: ExecutionConfig, limits: Sequence[float] | None) -> np.ndarray | float:
    """Each joint's peak speed: the configured one, or the robot's own limit where that is lower."""
    if limits is None:
        return cfg.joint_speed_rad_s
    return np.minimum(np.asarray(limits, dtype=float), cfg.joint_speed_rad_s)


def move_duration(
    cfg: ExecutionConfig,
    start: np.ndarray,
    goal: np.ndarray,
    speed_limits: Sequence[float] | None = None,
    min_s: float | None = None,
) -> float:
    """Seconds for a straight joint move whose min-jerk peak (1.875 x the mean speed) stays within every
    joint's cap (`joint_speed_caps`): the slowest joint relative to its limit sets the time."""
    return path_duration(cfg, np.array([start, goal]), speed_limits, min_s)


def path_duration(
    cfg: ExecutionConfig, path: np.ndarray, speed_limits: Sequence[float] | None = None, min_s: float | None = None
) -> float:
    """Seconds for `ExecutionContext.follow` along waypoints without any joint passing its cap.

    follow() spreads the min-jerk clock evenly over the segments, so segment i moves at
    (n_segments x its span) x the clock's rate, whose peak is 1.875 / T.
    """
    steps = np.abs(np.diff(np.asarray(path, dtype=float), axis=0))
    worst = float(np.max(steps / joint_speed_caps(cfg, speed_limits))) if steps.size else 0.0
    floor = cfg.min_move_s if min_s is None else min_s
    return max(floor, 1.875 * len(steps) * worst)


# ---- monitors: what a phase measures into the Trace after each control step ------------------------------


def measure_pre_close(ctx: ExecutionContext) -> None:
    """Before the jaws close: the robot's largest force on the table and on the target, and the target's slide."""
    scene, trace = ctx.scene, ctx.trace
    table, target = scene.robot_press_forces()
    trace.table_force_n = max(trace.table_force_n, table)
    trace.target_force_n = max(trace.target_force_n, target)
    assert ctx.rest_com is not None, "the execution did not record the target's rest position"
    push = float(np.linalg.norm(scene.target_com()[:2] - ctx.rest_com[:2]))
    trace.target_push_m = max(trace.target_push_m, push)


def measure_rise(ctx: ExecutionContext) -> None:
    """The highest the target's centre of mass has been above its rest height."""
    ctx.trace.max_rise_m = max(ctx.trace.max_rise_m, ctx.target_rise())


def sample_hold(ctx: ExecutionContext) -> None:
    """One hold sample: the target's rise and which jaws touch it (scoring decides whether it was held)."""
    ctx.trace.hold_rise_m.append(ctx.target_rise())
    ctx.trace.hold_contacts.append(ctx.scene.jaw_contacts())


def sample_shake(ctx: ExecutionContext) -> None:
    """One shake sample, as a hold sample: scoring says whether the target stayed up in both jaws."""
    ctx.trace.shake_rise_m.append(ctx.target_rise())
    ctx.trace.shake_contacts.append(ctx.scene.jaw_contacts())


def note_lift_end(ctx: ExecutionContext) -> None:
    """The target's rise and jaw contacts now, overwritten every step: after the lift, its end's (the plain
    lift's result, which a shake or the hold may still undo; scoring judges it)."""
    ctx.trace.lift_end_rise_m = ctx.target_rise()
    ctx.trace.lift_end_contacts = ctx.scene.jaw_contacts()


# ---- phases ------------------------------------------------------------------------------------------------


class Phase(Protocol):
    """One step of an execution: False from run() ends the execution (the Trace says why)."""

    name: str
    hook: str | None

    def run(self, ctx: ExecutionContext) -> bool: ...


@dataclass(frozen=True)
class OpenJaws:
    """Pre-shape the jaws to the predicted opening while the arm waits."""

    name: str = "open"
    duration_s: float = 0.3
    monitors: tuple[Monitor, ...] = (measure_pre_close,)
    hook: str | None = None

    def run(self, ctx: ExecutionContext) -> bool:
        ctx.scene.data.ctrl[ctx.scene.handles.jaw_actuator] = ctx.opening_m  # the drive's target is the opening
        return ctx.wait(self.duration_s, self.monitors)


@dataclass(frozen=True)
class FollowPath:
    """Follow one of the plan's joint paths; duration_s None: as long as the move needs at the joint speed.

    A given duration_s is stretched where it would drive a joint past its speed limit (the robot's
    `joint_speed_limits_rad_s`, capped by ExecutionConfig.joint_speed_rad_s)."""

    name: str
    path: str
    duration_s: float | None = None
    monitors: tuple[Monitor, ...] = ()
    hook: str | None = None

    def run(self, ctx: ExecutionContext) -> bool:
        path = ctx.paths[self.path]
        limits = ctx.scene.robot.joint_speed_limits_rad_s
        if self.duration_s is None:
            seconds = path_duration(ctx.cfg, path, limits)
        else:
            seconds = path_duration(ctx.cfg, path, limits, min_s=self.duration_s)
        return ctx.follow(path, seconds, self.monitors)


@dataclass(frozen=True)
class CloseJaws:
    """Close the jaws until they stall (slower than stall_speed for stall_ticks periods after min_s), at most
    max_s; then record the opening and which jaws touch the target.

    The drive's target (the opening) falls at `speed_m_s` (None: ExecutionConfig.close_speed_m_s), so the
    jaws close at that speed in the physics, as a 2F-85 does, and touch an object gently.  Once they stall
    (or at max_s) the target goes to the drive's lowest value, beyond closed, where the servo saturates: each
    jaw then presses with the grip force at any opening, through the lift and the hold."""

    max_s: float
    stall_speed_m_s: float
    name: str = "close"
    min_s: float = 0.1
    stall_ticks: int = 5
    monitors: tuple[Monitor, ...] = ()
    hook: str | None = "closed"
    speed_m_s: float | None = None

    def run(self, ctx: ExecutionContext) -> bool:
        d, h = ctx.scene.data, ctx.scene.handles
        ctx.scene.hold_friction(True)  # from the touch on, friction that does not creep (Scene.hold_friction)
        squeeze = float(ctx.scene.model.actuator_ctrlrange[h.jaw_actuator, 0])  # beyond closed: full force
        speed = ctx.cfg.close_speed_m_s if self.speed_m_s is None else self.speed_m_s
        start, still = ctx.scene.jaw_opening(), 0
        for k in range(int(np.ceil(self.max_s / ctx.dt_ctrl))):
            d.ctrl[h.jaw_actuator] = max(squeeze, start - speed * (k + 1) * ctx.dt_ctrl)
            if not ctx.step(self.monitors):
                return False
            jaw_speed = float(np.max(np.abs(d.qvel[h.jaw_dof_adr])))
            still = still + 1 if jaw_speed < self.stall_speed_m_s else 0
            if k * ctx.dt_ctrl > self.min_s and still >= self.stall_ticks:
                break
        d.ctrl[h.jaw_actuator] = squeeze
        ctx.trace.close_opening_m = ctx.scene.jaw_opening()
        ctx.trace.close_contacts = ctx.scene.jaw_contacts()
        return True


@dataclass(frozen=True)
class Hold:
    """Keep the lifted pose for duration_s, sampling every control period; at the end, record the target's
    final rise and every other object's, so scoring can tell a held target from a lifted neighbour."""

    duration_s: float
    name: str = "hold"
    monitors: tuple[Monitor, ...] = (measure_rise, sample_hold)
    hook: str | None = "end of hold"

    def run(self, ctx: ExecutionContext) -> bool:
        ctx.trace.hold_dt_s = ctx.dt_ctrl
        for _ in range(int(np.ceil(self.duration_s / ctx.dt_ctrl))):
            if not ctx.step(self.monitors):
                return False
        scene, trace = ctx.scene, ctx.trace
        trace.final_rise_m = ctx.target_rise()
        trace.others_rise_m = {
            scene.objects[k].id: float(scene.com(k)[2] - ctx.others_rest_z[k])
            for k in scene.active
            if k != scene.target_index
        }
        return True


def shake_offsets(amplitude_m: float, hz: float, duration_s: float, dt: float) -> np.ndarray:
    """The TCP's offset along the shake line at every control tick: amplitude x sin(2 pi hz t), faded in over
    the first half period and out over the last (min-jerk), so the swing starts and ends at rest."""
    t = np.arange(1, int(np.ceil(duration_s / dt)) + 1) * dt
    fade = 0.5 / hz
    envelope = min_jerk(np.clip(t / fade, 0.0, 1.0)) * min_jerk(np.clip((duration_s - t) / fade, 0.0, 1.0))
    return amplitude_m * envelope * np.sin(2 * np.pi * hz * t)


def along_line(line: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Joint targets at fractions (0..1) of a joint path, interpolated between its waypoints."""
    p = np.clip(fractions, 0.0, 1.0) * (len(line) - 1)
    i = np.minimum(p.astype(int), len(line) - 2)
    return line[i] + (p - i)[:, None] * (line[i + 1] - line[i])


@dataclass(frozen=True)
class Shake:
    """Transport-and-shake after the lift: the TCP swings +-amplitude_m along world x at hz for duration_s
    (the plan's "shake" path: IK waypoints along that line through the lifted pose), then settles.

    A swing that would drive a joint past the arm's own speed limit (RobotSpec.joint_speed_limits_rad_s) runs
    at the highest frequency that does not; the Trace records the frequency run and the plan's peak joint
    speed, and every shake sample (rise, jaw contacts) for scoring."""

    amplitude_m: float
    hz: float
    duration_s: float
    name: str = "shake"
    path: str = "shake"
    monitors: tuple[Monitor, ...] = (measure_rise, sample_shake)
    hook: str | None = "shaken"

    def targets(self, ctx: ExecutionContext) -> tuple[np.ndarray, float]:
        """Joint targets per control tick, and the frequency they swing at."""
        line, hz = ctx.paths[self.path], self.hz
        limits = ctx.scene.robot.joint_speed_limits_rad_s  # the arm's own: the shake is no planned move
        caps = ctx.cfg.joint_speed_rad_s if limits is None else np.asarray(limits, dtype=float)
        for _ in range(3):  # the speed scales with the frequency; the fades make it not quite linear
            offsets = shake_offsets(self.amplitude_m, hz, self.duration_s, ctx.dt_ctrl)
            q = along_line(line, 0.5 + offsets / (2 * self.amplitude_m))
            speeds = np.abs(np.diff(np.vstack([line[len(line) // 2], q]), axis=0)) / ctx.dt_ctrl
            excess = float(np.max(speeds / caps))
            if excess <= 1.0:
                break
            hz = hz / excess * 0.98
        ctx.trace.shake_peak_joint_speed_rad_s = float(speeds.max())
        return q, hz

    def run(self, ctx: ExecutionContext) -> bool:
        d, h = ctx.scene.data, ctx.scene.handles
        q, ctx.trace.shake_hz = self.targets(ctx)
        for target in q:
            d.ctrl[h.arm_actuators] = target
            if not ctx.step(self.monitors):
                return False
        return ctx.wait(ctx.cfg.settle_s, self.monitors)


def default_phases(config: AttemptConfig) -> list[Phase]:
    """Open, pre-grasp, descend, close (until stall), lift, [shake,] hold: DESIGN.md section 1's sequence;
    the shake only where ScoringConfig.shake is on, and the hold, judged for success, after it."""
    cfg, rules = config.execution, config.scoring
    phases: list[Phase] = [
        OpenJaws(),
        FollowPath("pregrasp", "pregrasp", None, (measure_pre_close,), hook="pre-grasp"),
        FollowPath("descend", "descend", cfg.descend_s, (measure_pre_close,)),
        CloseJaws(cfg.close_max_s, cfg.stall_speed_m_s),
        FollowPath("lift", "lift", cfg.lift_s, (measure_rise, note_lift_end), hook="lifted"),
        Hold(rules.hold_s),
    ]
    if rules.shake == "on":
        phases = insert_phase(phases, Shake(rules.shake_amplitude_m, rules.shake_hz, rules.shake_s), after="lift")
    return phases


def phase_names(phases: Sequence[Phase]) -> list[str]:
    return [p.name for p in phases]


def _position(phases: Sequence[Phase], name: str) -> int:
    names = phase_names(phases)
    if name not in names:
        raise KeyError(f"no phase named {name!r}; the phases are {', '.join(names)}")
    return names.index(name)


def insert_phase(
    phases: Sequence[Phase], phase: Phase, *, after: str | None = None, before: str | None = None
) -> list[Phase]:
    """A new list with `phase` inserted after (or before) the phase of that name."""
    if (after is None) == (before is None):
        raise ValueError("give exactly one of after= or before=")
    at = _position(phases, after) + 1 if after is not None else _position(phases, before or "")
    return [*phases[:at], phase, *phases[at:]]


def replace_phase(phases: Sequence[Phase], name: str, phase: Phase) -> list[Phase]:
    """A new list with the phase of that name replaced."""
    at = _position(phases, name)
    return [*phases[:at], phase, *phases[at + 1 :]]
