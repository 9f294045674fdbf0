"""The floating-gripper grasp trial: the real gripper on a Cartesian carriage over the real desk, no arm.

Labelling tens of thousands of candidate grasps by physics needs a trial far cheaper than an arm attempt (no IK,
no render, no arm links in the step) whose verdict is the arm's.  So everything that touches the object is the
scene's own: the tabletop MJCF with its <option> (implicit integrator, elliptic cones, impratio, sleeping), the
desk, the objects from `tabletop.add_objects`, the gripper from `build_gripper` with the config's grip force
(pads, jaw joints, coupling, drive).  Only what carries the gripper differs.

Driving the gripper: four joints (slide x, y, z and a hinge about z) on a carriage body, each with a stiff
position servo, the gripper welded rigidly below it pointing down.  The arm too moves the gripper through
position servos on joints, so the arm's control code runs unchanged on the carriage (`ExecutionContext.follow`
interpolates servo targets on the same min-jerk clock, the protective stop halts the servos at their present
positions), the gripper stays part of a kinematic tree (MuJoCo's sleeping and the implicit integrator's servo
damping treat it as they treat the arm), and the jaws, their contacts and their drive are the same elements in
the same tree position under the flange.  A mocap body with a weld would add a soft equality constraint
(its solref spring) in series with the grip and make the carriage's own reaction to contact depend on it.

The trial reuses the scene's code rather than copying it: `FloatingScene` is a `Scene` over the floating model
(placement, settling, `hold_friction`, jaw contacts, desk and target press forces, instability checks), the
phases are `graspsim.control.phases`' (the descent and the lift as `ExecutionContext.follow` moves, `CloseJaws`,
`Hold`, the same monitors), and the verdict is `graspsim.scoring.judge` on the Trace they fill.

Measured (2 shared cores, ec66, default config): on 600 grasps of the shipped dataset (`graspsim dataset
agreement`, half labelled success, half failure) the arm's verdict equals the floating label for 297 of 300
positives and 286 of 300 negatives (97.2 % overall); what differs is mostly a fingertip on an object's edge,
where one stop trips and the other finger slides off, and grasps the arm cannot reach.  A trial takes about
0.1 s, 2,400 steps, against about 0.2 s for a whole arm attempt (render, IK, 3,500 steps).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from dm_control import mjcf

from graspsim.config import AttemptConfig
from graspsim.control.phases import (
    CloseJaws,
    ExecutionContext,
    Hold,
    Monitor,
    measure_pre_close,
    measure_rise,
    note_lift_end,
)
from graspsim.control.trace import Trace
from graspsim.grasp import GraspPose
from graspsim.robots import gripper as gripper_names
from graspsim.robots.gripper import build_gripper
from graspsim.scene.objects import ObjectSpec
from graspsim.scene.scene import DROP_CLEARANCE_M, Scene, scene_objects
from graspsim.scene.tabletop import (
    ROBOT_FORCE_SENSOR,
    RobotHandles,
    add_objects,
    compile_mjcf,
    load_tabletop,
)
from graspsim.scoring import judge
from graspsim.world import DESK_TOP_Z

CARRIAGE = "carriage"
CARRIAGE_JOINTS = ("carriage_x", "carriage_y", "carriage_z", "carriage_yaw")
GRIPPER_PREFIX = "parallel_gripper/"  # dm_control's attachment prefix: the gripper model's name
# the servos that carry the gripper behave at the TCP as the arm's joint servos do (measured on the EC-66 at
# grasp poses: translational stiffness (J Kp^-1 J^T)^-1 of about 9,000 / 11,000 / 7,000 N/m along x / y / z, and
# operational-space mass (J M^-1 J^T)^-1 of 2.3 / 3.2 / 5 kg, most of it the joints' reflected rotor inertia):
# the armature of each slide adds the arm's mass to the gripper's, kv damps it near critically, and the gripper
# is not gravity-compensated (the arm compensates its links, not the gripper), so it sags 1.3 mm as the arm's
# does.  On 100 labelled grasps the arm's verdict then matches 94 (a stiff light carriage: 92; the misses were
# thin pens that the 1.3 mm lower arm still caught, and fingertips on an edge)
_SLIDE_KP, _SLIDE_KV, _SLIDE_ARMATURE = (9000.0, 11000.0, 7000.0), (290.0, 380.0, 370.0), (1.35, 2.2, 4.0)
_YAW_KP, _YAW_KV, _YAW_ARMATURE = 300.0, 6.0, 0.02
_CARRIAGE_MASS_KG = 0.05
_GRIPPER_GRAVCOMP = 0


def build_floating_mjcf(objects: Sequence[ObjectSpec], grip_force_n: float) -> mjcf.RootElement:
    """The tabletop (desk, <option>) with the objects and the gripper on a four-joint servo carriage.

    The side camera is removed: a trial renders nothing.  The contact sensor is tabletop's protective-stop
    reading, over the carriage's subtree (everything the carriage carries)."""
    root = load_tabletop((64, 64))
    root.model = "graspsim_floating"
    for camera in root.find_all("camera"):
        camera.remove()
    carriage = root.worldbody.add("body", name=CARRIAGE, gravcomp=1)
    carriage.add("inertial", pos=[0, 0, 0], mass=_CARRIAGE_MASS_KG, diaginertia=[1e-5, 1e-5, 1e-5])
    for k, (name, axis) in enumerate(zip(CARRIAGE_JOINTS[:3], ([1, 0, 0], [0, 1, 0], [0, 0, 1]), strict=True)):
        carriage.add("joint", name=name, type="slide", axis=axis, limited=False, armature=_SLIDE_ARMATURE[k])
        root.actuator.add("position", name=name, joint=name, kp=_SLIDE_KP[k], kv=_SLIDE_KV[k])
    yaw = CARRIAGE_JOINTS[3]
    carriage.add("joint", name=yaw, type="hinge", axis=[0, 0, 1], limited=False, armature=_YAW_ARMATURE)
    root.actuator.add("position", name=yaw, joint=yaw, kp=_YAW_KP, kv=_YAW_KV)
    # the gripper's +z (towards the fingertips) points down: turned pi about x, so yaw 0 closes along world x
    flange = carriage.add("site", name="flange", quat=[0.0, 1.0, 0.0, 0.0])
    gripper = build_gripper(grip_force_n)
    for body in gripper.find_all("body"):
        body.gravcomp = _GRIPPER_GRAVCOMP
    flange.attach(gripper)
    add_objects(root, tuple(objects))
    root.sensor.add("contact", name=ROBOT_FORCE_SENSOR, subtree1=carriage, data="force", reduce="netforce")
    return root


class FloatingScene(Scene):
    """A Scene over the floating model: Scene's placement, settling, friction switch and measurements run on it.

    Scene's constructor builds the arm's model, so this one does not call it: it compiles the floating model and
    indexes it as Scene does (Scene._index_model), with the carriage's joints and servos where the arm's are
    (`handles.arm_*`, `home_qpos`: the carriage pose the gripper waits at while the object settles)."""

    def __init__(self, config: AttemptConfig, object_ids: Sequence[str] | None = None) -> None:
        self.config = config
        self.robot = None  # no arm
        self.objects = scene_objects(config, object_ids)
        self.model = compile_mjcf(build_floating_mjcf(self.objects, config.execution.grip_force_n))
        self.data = mujoco.MjData(self.model)
        self.handles = _carriage_handles(self.model)
        self.home_qpos = np.zeros(len(CARRIAGE_JOINTS))
        self._index_model()
        zero = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, zero)
        self._tcp0 = zero.site_xpos[self.handles.tcp_site].copy()  # on the yaw axis: yaw does not move it

    def carriage_qpos(self, tcp: Sequence[float], yaw: float) -> np.ndarray:
        """Carriage joint values that put the TCP at `tcp` with the jaws closing along (cos yaw, sin yaw)."""
        return np.array([*(np.asarray(tcp, float) - self._tcp0), yaw])


def _carriage_handles(m: mujoco.MjModel) -> RobotHandles:
    """RobotHandles with the carriage's joints and servos in the arm's places (the jaws are the gripper's)."""
    joints = [m.joint(n).id for n in CARRIAGE_JOINTS]
    jaws = [m.joint(GRIPPER_PREFIX + n).id for n in gripper_names.JAW_JOINTS]

    def geoms_under(body_name: str) -> frozenset[int]:
        root = m.body(body_name).id
        bodies = {b for b in range(m.nbody) if _descends(m, b, root)}
        return frozenset(g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in bodies)

    return RobotHandles(
        arm_qpos_adr=np.array([m.jnt_qposadr[j] for j in joints]),
        arm_dof_adr=np.array([m.jnt_dofadr[j] for j in joints]),
        arm_actuators=np.array([m.actuator(n).id for n in CARRIAGE_JOINTS]),
        jaw_actuator=m.actuator(GRIPPER_PREFIX + gripper_names.JAW_ACTUATOR).id,
        jaw_qpos_adr=np.array([m.jnt_qposadr[j] for j in jaws]),
        jaw_dof_adr=np.array([m.jnt_dofadr[j] for j in jaws]),
        tcp_site=m.site(GRIPPER_PREFIX + gripper_names.TCP_SITE).id,
        left_geoms=geoms_under(GRIPPER_PREFIX + gripper_names.LEFT_BODY),
        right_geoms=geoms_under(GRIPPER_PREFIX + gripper_names.RIGHT_BODY),
        robot_geoms=geoms_under(CARRIAGE),
    )


def _descends(m: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(m.body_parentid[body])
    return False


@dataclass(frozen=True)
class PosedObject:
    """An object as a scene's physics left it: body position and quaternion (w, x, y, z), drawn mass and
    friction (Scene.object_pose, Scene.drawn_properties)."""

    object_id: str
    position: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    mass_kg: float
    friction: float


@dataclass(frozen=True)
class TrialResult:
    """One trial's label: the scoring verdict and what explains it; wall time is left out of equality."""

    success: bool
    category: str  # graspsim.scoring's category (success, missed, slipped, collision, sim_unstable, ...)
    reason: str  # the category; a collision refined: collision-desk, collision-stop, collision-target, pushed
    close_opening_m: float  # the jaws' opening when they stalled (NaN: the close was not reached)
    sim_time_s: float  # simulated seconds: settling and execution
    steps: int  # MuJoCo steps: settling and execution
    measurements: dict = field(default_factory=dict, compare=False, hash=False)  # scoring's, for inspection
    wall_s: float = field(default=0.0, compare=False)


@dataclass(frozen=True)
class _Move:
    """A straight carriage move on the arm's min-jerk clock for `seconds`, then the servos' settle (follow)."""

    name: str
    path: str
    seconds: float
    monitors: tuple[Monitor, ...] = ()
    hook: str | None = None

    def run(self, ctx: ExecutionContext) -> bool:
        return ctx.follow(ctx.paths[self.path], self.seconds, self.monitors)


class FloatingGripperRig:
    """Compiled once per (config, objects); `trial` labels one grasp of one placed object, deterministically."""

    def __init__(self, config: AttemptConfig, object_ids: Sequence[str] | None = None) -> None:
        self.config = config
        self.scene = FloatingScene(config, object_ids)
        cfg, rules = config.execution, config.scoring
        self.phases = [
            _Move("descend", "descend", cfg.descend_s, (measure_pre_close,)),
            CloseJaws(cfg.close_max_s, cfg.stall_speed_m_s),
            _Move("lift", "lift", cfg.lift_s, (measure_rise, note_lift_end)),
            Hold(rules.hold_s),
        ]

    def trial(
        self,
        object_id: str,
        placement: tuple[float, float, float],
        pose: GraspPose,
        properties: tuple[float, float] | None = None,
    ) -> TrialResult:
        """Place and settle the object at (x, y, yaw), then descend from the approach height, close, lift, hold,
        and judge the Trace with graspsim.scoring.

        properties: the object's (mass kg, friction) as an attempt drew them (Scene.drawn_properties); default
        the set's nominal values."""
        t0 = time.perf_counter()
        x, y, yaw = placement

        def place() -> None:
            self.scene.place_many([(object_id, x, y, DESK_TOP_Z + DROP_CLEARANCE_M, yaw)])
            if properties is not None:
                self.scene.set_properties(self.scene.object_index(object_id), *properties)

        return self._run(self._prepare(pose, place), t0)

    def trial_in_pile(self, target_id: str, objects: Sequence[PosedObject], pose: GraspPose) -> TrialResult:
        """The same trial with every object of a pile put back where a scene's physics left it (position and
        orientation, drawn mass and friction): the neighbours a grasp in clutter must not strike or drag."""
        t0 = time.perf_counter()
        ordered = sorted(objects, key=lambda o: o.object_id != target_id)  # the first placed is the target
        if not ordered or ordered[0].object_id != target_id:
            raise KeyError(f"target {target_id!r} is not one of the pile's objects")

        def place() -> None:
            scene = self.scene
            scene.place_many([(o.object_id, *o.position, 0.0) for o in ordered], [o.quat for o in ordered])
            for o in ordered:
                scene.set_properties(scene.object_index(o.object_id), o.mass_kg, o.friction)

        return self._run(self._prepare(pose, place), t0)

    def _run(self, ctx: ExecutionContext, t0: float) -> TrialResult:
        for phase in self.phases:
            ctx.trace.phase_reached = phase.name
            if not phase.run(ctx):
                break
        else:
            ctx.trace.phase_reached = "done"
        trace = ctx.trace
        trace.sim_time_s = ctx.sim_time_s
        trace.final_rise_m = ctx.target_rise() if trace.unstable is None else 0.0
        outcome = judge(trace, self.config.scoring)
        settle_steps = self.scene.settle_physics[0]
        steps = settle_steps + ctx.physics_steps
        return TrialResult(
            success=outcome.success,
            category=outcome.category,
            reason=self._reason(trace, outcome.category),
            close_opening_m=float(trace.close_opening_m),
            sim_time_s=round(steps * float(self.scene.model.opt.timestep), 6),
            steps=steps,
            measurements=outcome.measurements,
            wall_s=time.perf_counter() - t0,
        )

    def _prepare(self, pose: GraspPose, place: Callable[[], None]) -> ExecutionContext:
        """The objects placed by `place` and settled as Scene.place does, the gripper waiting open at the
        approach height."""
        scene, cfg = self.scene, self.config.execution
        grasp = np.asarray(pose.position, dtype=float)
        above = scene.carriage_qpos(grasp + [0.0, 0.0, pose.approach_height_m], pose.yaw)
        scene.home_qpos = above
        place()
        opening = float(np.clip(pose.opening_m + cfg.opening_margin_m, cfg.min_opening_m, cfg.max_opening_m))
        d, h = scene.data, scene.handles
        d.qpos[h.jaw_qpos_adr] = opening / 2  # pre-shaped: the arm opens the jaws on its way to the pre-grasp
        d.ctrl[h.jaw_actuator] = opening
        mujoco.mj_forward(scene.model, d)
        scene.settle()
        ctx = ExecutionContext(scene, cfg, Trace(), stop_n=self.config.scoring.protective_stop_n)
        ctx.rest_com = scene.target_com()
        ctx.trace.rest_z = float(ctx.rest_com[2])
        ctx.others_rest_z = {k: float(scene.com(k)[2]) for k in scene.active}
        ctx.opening_m = ctx.trace.preshape_opening_m = opening
        at_grasp = scene.carriage_qpos(grasp, pose.yaw)
        lifted = scene.carriage_qpos(grasp + [0.0, 0.0, cfg.lift_m], pose.yaw)
        ctx.paths = {"descend": np.array([above, at_grasp]), "lift": np.array([at_grasp, lifted])}
        return ctx

    def _reason(self, trace: Trace, category: str) -> str:
        """A collision's cause, in scoring's order of the touch rules; any other category as it is."""
        if category != "collision":
            return category
        rules = self.config.scoring
        if trace.stop_touched == "desk" or trace.table_force_n > rules.table_force_limit_n:
            return "collision-desk"
        if trace.stopped:
            return "collision-stop"
        if trace.target_force_n > rules.strike_force_limit_n:
            return "collision-target"
        return "pushed"


__all__ = [
    "CARRIAGE_JOINTS",
    "FloatingGripperRig",
    "PosedObject",
    "FloatingScene",
    "TrialResult",
    "build_floating_mjcf",
]
