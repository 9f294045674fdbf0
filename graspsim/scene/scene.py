"""A compiled tabletop scene, reset and populated per attempt without recompiling."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from graspsim.config import AttemptConfig
from graspsim.robots import get_robot
from graspsim.scene.layout import sample_single_pose
from graspsim.scene.lights import LightRig
from graspsim.scene.objects import ObjectSpec, load_object_set
from graspsim.scene.tabletop import (
    CAMERA_NAME,
    FLASHLIGHT_NAME,
    RobotHandles,
    build_scene_mjcf,
    compile_mjcf,
    compiled_name,
    object_name,
    park_position,
)
from graspsim.sensors.camera import get_camera
from graspsim.sensors.observation import Light

TABLE_Z = 0.0


@dataclass(frozen=True)
class PlacedObject:
    """The object an attempt is about, as placed (before settling)."""

    object_id: str
    x: float
    y: float
    yaw: float


class Scene:
    """MjModel + MjData for one (robot, object set, camera), with handles and per-attempt reset."""

    def __init__(self, config: AttemptConfig) -> None:
        self.config = config
        self.robot = get_robot(config.scene.robot)
        self.camera_spec = get_camera(config.sensor.camera)
        self.mount = config.sensor.mount or self.camera_spec.mount
        self.objects: tuple[ObjectSpec, ...] = load_object_set(config.scene.objects)
        root = build_scene_mjcf(
            self.robot, self.objects, self.camera_spec, self.mount, config.execution.grip_force_n
        )
        self.model = compile_mjcf(root)
        self.camera_name = compiled_name(CAMERA_NAME, self.robot, self.mount)
        self.lights = LightRig(self.model, compiled_name(FLASHLIGHT_NAME, self.robot, self.mount))
        self.light = Light(config.scene.light, config.scene.light_scale)
        self.lights.apply(self.light)
        self.data = mujoco.MjData(self.model)
        self.handles = RobotHandles.find(self.model, self.robot)
        m = self.model
        self._obj_body = np.array([m.body(object_name(o.id)).id for o in self.objects])
        self._obj_qadr = np.array([m.jnt_qposadr[m.joint(object_name(o.id)).id] for o in self.objects])
        self._obj_geom = np.array([m.geom(object_name(o.id)).id for o in self.objects])
        self.table_geom = m.geom("table").id
        self.home_qpos = np.array(self.robot.home_qpos)
        self.target_index = 0
        ng = m.ngeom
        self.is_left = np.zeros(ng, bool)
        self.is_left[list(self.handles.left_geoms)] = True
        self.is_right = np.zeros(ng, bool)
        self.is_right[list(self.handles.right_geoms)] = True
        self.is_robot = np.zeros(ng, bool)
        self.is_robot[list(self.handles.robot_geoms)] = True

    # ---- per-attempt set-up -------------------------------------------------------------------------

    def object_for_index(self, index: int) -> int:
        """Attempts cycle through the set, so every object gets a near-equal share of a protocol."""
        return index % len(self.objects)

    def reset(self, rng: np.random.Generator, index: int) -> PlacedObject:
        """Reset physics and place this attempt's object (chosen by index, posed by rng), settled."""
        x, y, yaw = sample_single_pose(rng)
        return self.place(self.objects[self.object_for_index(index)].id, x, y, yaw)

    def place(self, object_id: str, x: float, y: float, yaw: float) -> PlacedObject:
        """Reset physics, park every object, put one on the table at (x, y, yaw) and let it settle."""
        m, d = self.model, self.data
        ids = [o.id for o in self.objects]
        if object_id not in ids:
            raise KeyError(f"object {object_id!r} is not in set {self.config.scene.objects!r}")
        mujoco.mj_resetData(m, d)
        for k, adr in enumerate(self._obj_qadr):
            self._activate(k, False)
            d.qpos[adr : adr + 3] = park_position(k)
            d.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
        self.target_index = ids.index(object_id)
        obj = self.objects[self.target_index]
        self._activate(self.target_index, True)
        adr = self._obj_qadr[self.target_index]
        d.qpos[adr : adr + 3] = (x, y, TABLE_Z + obj.rest_height + 0.001)
        d.qpos[adr + 3 : adr + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        h = self.handles
        d.qpos[h.arm_qpos_adr] = self.home_qpos
        d.ctrl[h.arm_actuators] = self.home_qpos
        d.qpos[h.jaw_qpos_adr] = 0.0
        d.ctrl[h.jaw_actuator] = 0.0
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=int(round(self.config.scene.settle_s / m.opt.timestep)))
        return PlacedObject(obj.id, float(x), float(y), float(yaw))

    def _activate(self, k: int, active: bool) -> None:
        """A parked object floats (gravcomp) and collides with nothing; an active one is a normal body."""
        body, geom, flag = self._obj_body[k], self._obj_geom[k], 1 if active else 0
        self.model.body_gravcomp[body] = 1.0 - flag
        # the broad phase filters on the body's collision bits (compiled as the OR of its geoms'): set both
        self.model.geom_contype[geom] = self.model.geom_conaffinity[geom] = flag
        self.model.body_contype[body] = self.model.body_conaffinity[body] = flag

    # ---- state queries ------------------------------------------------------------------------------

    @property
    def target(self) -> ObjectSpec:
        return self.objects[self.target_index]

    @property
    def target_geom(self) -> int:
        return int(self._obj_geom[self.target_index])

    def target_com(self) -> np.ndarray:
        return self.data.xipos[self._obj_body[self.target_index]].copy()

    def target_footprint_world(self) -> np.ndarray:
        """The target's outline seen from above, in world xy (N x 2), for the oracle."""
        body = self._obj_body[self.target_index]
        R = self.data.xmat[body].reshape(3, 3)
        pts = self.target.footprint_xy()
        local = np.column_stack([pts, np.zeros(len(pts))])
        return (local @ R.T + self.data.xpos[body])[:, :2]

    def target_top_z(self) -> float:
        """Highest point of the target (upright primitives: centre height + half height)."""
        return float(self.data.xpos[self._obj_body[self.target_index]][2] + self.target.extents[2] / 2)

    def jaw_contacts(self) -> tuple[bool, bool]:
        """Whether each jaw (finger or pad) touches the target."""
        d = self.data
        if d.ncon == 0:
            return False, False
        g = d.contact.geom[: d.ncon]
        target = self.target_geom
        with_target = (g[:, 0] == target) | (g[:, 1] == target)
        other = np.where(g[:, 0] == target, g[:, 1], g[:, 0])[with_target]
        return bool(self.is_left[other].any()), bool(self.is_right[other].any())

    def robot_contact_force(self, geom: int) -> float:
        """Largest normal force between any robot geom and `geom` (the table, the target) now."""
        d = self.data
        if d.ncon == 0:
            return 0.0
        g = d.contact.geom[: d.ncon]
        pairs = ((g[:, 0] == geom) & self.is_robot[g[:, 1]]) | ((g[:, 1] == geom) & self.is_robot[g[:, 0]])
        hits = np.nonzero(pairs)[0]
        force = np.zeros(6)
        worst = 0.0
        for i in hits:
            mujoco.mj_contactForce(self.model, d, int(i), force)
            worst = max(worst, abs(float(force[0])))
        return worst

    def jaw_opening(self) -> float:
        """Distance between the pads (both jaws' travel)."""
        return float(self.data.qpos[self.handles.jaw_qpos_adr].sum())

    def unstable_reason(self) -> str | None:
        d = self.data
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return "non-finite state"
        for warning in (
            mujoco.mjtWarning.mjWARN_BADQACC,
            mujoco.mjtWarning.mjWARN_BADQVEL,
            mujoco.mjtWarning.mjWARN_BADQPOS,
            mujoco.mjtWarning.mjWARN_CONTACTFULL,
            mujoco.mjtWarning.mjWARN_CNSTRFULL,
        ):
            if d.warning[int(warning)].number > 0:
                return f"MuJoCo warning {warning.name}"
        return None
