"""The gripper alone, in the physics: each jaw squeezes with the grip force at every opening, the jaws close
at the configured speed, and a heavy object held far from its centre of mass turns in the grasp.

A stand-in scene holds nothing but the real gripper (graspsim.robots.gripper.build_gripper) hanging from a
fixed mount and one box, so graspsim.control.phases.CloseJaws runs exactly as in an attempt.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest
from dm_control import mjcf

from graspsim.config import ExecutionConfig
from graspsim.control.phases import CloseJaws, ExecutionContext
from graspsim.control.trace import Trace
from graspsim.paths import ASSETS_DIR
from graspsim.robots.gripper import build_gripper
from graspsim.scene.scene import HOLD_IMPRATIO

GRIP_N = 40.0
TABLETOP_XML = ASSETS_DIR / "scenes" / "tabletop.xml"
TCP_Z = 0.30  # the mount points the jaws straight down; the TCP hangs this high above the world origin
PAD_PREFIX = ("left_pad", "right_pad")


@dataclass
class _Handles:
    jaw_actuator: int
    jaw_dof_adr: np.ndarray


class GripperScene:
    """The gripper upside down on a fixed mount with one box between its jaws (the scene's physics options)."""

    def __init__(
        self,
        half_size: tuple[float, float, float],
        grip_n: float = GRIP_N,
        free: bool = False,
        mass: float = 0.1,
        box_pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
        friction: float = 0.5,
    ) -> None:
        root = mjcf.RootElement(model="gripper_test")
        root.compiler.angle = "radian"
        for key, value in ET.parse(TABLETOP_XML).getroot().find("option").attrib.items():
            setattr(root.option, key, value)  # the scene's own timestep, integrator, cones, impratio
        mount = root.worldbody.add("site", name="mount", pos=[0, 0, TCP_Z + 0.14], euler=[math.pi, 0, 0])
        mount.attach(build_gripper(grip_n))
        body = root.worldbody.add("body", name="box", pos=[box_pos[0], box_pos[1], TCP_Z + box_pos[2]])
        if free:
            body.add("freejoint")
        body.add("geom", name="box", type="box", size=list(half_size), mass=mass, friction=[friction, 0.005, 0.0001])
        self.model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
        self._impratio = float(self.model.opt.impratio)
        if not free:
            self.model.opt.gravity[:] = 0  # nothing but the jaws acts on a fixed box
        self.data = mujoco.MjData(self.model)
        m = self.model
        jaws = [m.joint(f"parallel_gripper/{n}_jaw").id for n in ("left", "right")]
        self.handles = _Handles(m.actuator("parallel_gripper/jaw").id, np.array([m.jnt_dofadr[j] for j in jaws]))
        self._jaw_qpos = np.array([m.jnt_qposadr[j] for j in jaws])
        self.box_geom = m.geom("box").id
        body_of = [m.body(m.geom_bodyid[g]).name for g in range(m.ngeom)]
        self.is_jaw = {side: np.array([b.endswith(f"{side}_jaw") for b in body_of]) for side in ("left", "right")}

    def open_to(self, opening_m: float) -> None:
        """Start with the jaws at that opening (not inside the box) and let them settle there."""
        self.data.qpos[self._jaw_qpos] = opening_m / 2
        self.data.ctrl[self.handles.jaw_actuator] = opening_m
        mujoco.mj_step(self.model, self.data, nstep=300)

    def hold_friction(self, on: bool) -> None:
        """As Scene.hold_friction: the close switches friction to the held object's impratio."""
        self.model.opt.impratio = HOLD_IMPRATIO if on else self._impratio

    def jaw_opening(self) -> float:
        return float(self.data.qpos[self._jaw_qpos].sum())

    def unstable_reason(self) -> str | None:
        return None if np.isfinite(self.data.qacc).all() else "non-finite state"

    def jaw_contacts(self) -> tuple[bool, bool]:
        return self.jaw_normal_force("left") > 0, self.jaw_normal_force("right") > 0

    def jaw_normal_force(self, side: str) -> float:
        """The sum of the normal forces of every contact between that jaw and the box."""
        total, force = 0.0, np.zeros(6)
        for i in range(self.data.ncon):
            g1, g2 = self.data.contact.geom1[i], self.data.contact.geom2[i]
            if self.box_geom in (g1, g2) and (self.is_jaw[side][g1] or self.is_jaw[side][g2]):
                mujoco.mj_contactForce(self.model, self.data, i, force)
                total += float(force[0])
        return total


def _close(scene: GripperScene, cfg: ExecutionConfig) -> ExecutionContext:
    ctx = ExecutionContext(scene, cfg, Trace())  # type: ignore[arg-type]  # a stand-in for Scene
    assert CloseJaws(cfg.close_max_s, cfg.stall_speed_m_s).run(ctx)
    return ctx


@pytest.mark.parametrize("width_mm", [10, 20, 40, 60, 80])
def test_each_jaw_squeezes_with_the_grip_force_at_every_opening(width_mm):
    scene = GripperScene((width_mm / 2000, 0.01, 0.01))
    scene.open_to(0.085)
    _close(scene, ExecutionConfig(grip_force_n=GRIP_N))
    mujoco.mj_step(scene.model, scene.data, nstep=100)  # 0.2 s squeezing after the stall
    for side in ("left", "right"):
        assert scene.jaw_normal_force(side) == pytest.approx(GRIP_N, rel=0.10), (side, width_mm)


@pytest.mark.parametrize("speed", [0.02, 0.1, 0.15])
def test_the_jaws_close_at_the_configured_speed(speed):
    """Free jaws (nothing between them): the opening shrinks at close_speed_m_s, in the physics."""
    scene = GripperScene((0.001, 0.001, 0.001), box_pos=(0.0, 0.2, 0.0))  # the box out of the way
    scene.open_to(0.085)
    samples: list[tuple[float, float]] = []
    cfg = ExecutionConfig(close_speed_m_s=speed)
    ctx = ExecutionContext(scene, cfg, Trace())  # type: ignore[arg-type]
    record = (lambda c: samples.append((c.scene.data.time, c.scene.jaw_opening())),)
    assert CloseJaws(cfg.close_max_s, cfg.stall_speed_m_s, monitors=record).run(ctx)
    t, opening = np.array(samples).T
    middle = (opening < 0.07) & (opening > 0.015)  # past the start-up, before the jaws meet
    measured = -np.polyfit(t[middle], opening[middle], 1)[0]
    assert measured == pytest.approx(speed, rel=0.15)
    assert scene.jaw_opening() < 0.002  # closed all the way and stopped there


def test_close_max_s_must_cover_a_full_close_at_the_set_speed():
    from graspsim.errors import SpecError

    with pytest.raises(SpecError, match="close_max_s"):
        ExecutionConfig(close_speed_m_s=0.02, close_max_s=2.0)
    with pytest.raises(SpecError, match="close_speed_m_s"):
        ExecutionConfig(close_speed_m_s=1.3)


def _rod_turn_deg(grip_n: float) -> float:
    """A 300 g, 400 mm rod held 15 cm from its centre of mass: how far it turns about the jaw axis in 2 s."""
    scene = GripperScene((0.01, 0.2, 0.01), grip_n=grip_n, free=True, mass=0.3, box_pos=(0.0, 0.15, 0.0))
    gravity = scene.model.opt.gravity.copy()
    scene.model.opt.gravity[:] = 0  # the rod waits weightless while the jaws close on it
    scene.open_to(0.03)
    _close(scene, ExecutionConfig(grip_force_n=grip_n))
    scene.model.opt.gravity[:] = gravity
    start = scene.data.xquat[scene.model.body("box").id].copy()
    mujoco.mj_step(scene.model, scene.data, nstep=1000)  # the 2 s hold
    end = scene.data.xquat[scene.model.body("box").id]
    return math.degrees(2 * math.acos(min(1.0, abs(float(np.dot(start, end))))))


def test_a_heavy_rod_held_far_from_its_centre_turns_in_the_grasp():
    """Pad friction 0.7 and torsional friction 0.005 (the real 2F-85's pads) at the 2F-85's lowest grip force,
    20 N per jaw, cannot hold the rod's 0.44 N m: it swings down between the pads (the old pads, 1.2 with
    priority and 0.02 torsional, held it to 0.2 degrees).  Twice the squeeze holds it: friction scales with it."""
    assert _rod_turn_deg(20.0) > 10.0
    assert _rod_turn_deg(2 * GRIP_N) < 1.0


@pytest.mark.parametrize(("object_friction", "expected"), [(0.5, 0.7), (0.9, 0.9)])
def test_the_object_friction_draw_reaches_the_pad_contacts(object_friction, expected):
    """No pad priority: a pad contact takes the larger of the pad's 0.7 and the object's drawn friction."""
    scene = GripperScene((0.02, 0.01, 0.01), friction=object_friction)
    scene.open_to(0.06)
    _close(scene, ExecutionConfig())
    pads = [i for i in range(scene.data.ncon) if scene.box_geom in scene.data.contact.geom[i]]
    assert pads
    assert {round(float(scene.data.contact.friction[i][0]), 6) for i in pads} == {expected}
    assert {round(float(scene.data.contact.friction[i][2]), 6) for i in pads} == {0.005}  # torsional
