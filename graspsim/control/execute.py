"""Executing a GraspPose in the physics: plan with IK, then run the phases (graspsim.control.phases).

The default sequence (DESIGN.md section 1): open the jaws to the pre-shape, move to the pre-grasp above the
object, descend along a straight line, close until the jaws stall, lift along a straight line, hold.  The
arm and the object are never teleported: the only inputs are actuator targets.  The phases measure what the
scorer needs (forces, contacts, heights, hold samples) into a Trace; graspsim.scoring judges it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspsim.config import AttemptConfig
from graspsim.control.closed_loop import Push, PushDriver, with_closed_loop
from graspsim.control.ik import IKSolver, top_down_rotation
from graspsim.control.phases import ExecutionContext, Phase, Shake, default_phases, move_duration
from graspsim.control.trace import PhaseTimer, Trace
from graspsim.grasp import GraspPose
from graspsim.robots.gripper import gripper_facts
from graspsim.scene.scene import Scene
from graspsim.world import WRIST_CAMERA_POS, WRIST_OBSERVATION_CAMERA_POS

PhaseHook = Callable[[str], None]
StepHook = Callable[[ExecutionContext], None]


@dataclass(frozen=True)
class ClosedLoopCalls:
    """What a closed-loop approach calls (graspsim.control.closed_loop): observe(k), the k-th re-render, and
    predict_world(obs), the policy's grasps of an observation in the world, best first (run_attempt makes both)."""

    observe: Callable[[int], Any]
    predict_world: Callable[[Any], Any]


class Executor:
    """Plans a grasp and runs a list of phases on one scene; `phases` is the caller's to edit.  What one
    execution calls (the step hook, the push, the closed loop's calls) comes as execute()'s arguments."""

    def __init__(
        self, scene: Scene, ik: IKSolver, config: AttemptConfig, phases: Sequence[Phase] | None = None
    ) -> None:
        self.scene = scene
        self.ik = ik
        self.cfg = config.execution
        self.rules = config.scoring
        self.phases: list[Phase] = (
            list(phases) if phases is not None else with_closed_loop(default_phases(config), config)
        )
        self.dt_ctrl = scene.model.opt.timestep * self.cfg.control_period_steps
        self._observation_q: np.ndarray | None = None

    # ---- planning -----------------------------------------------------------------------------------

    def plan(self, pose: GraspPose, start_q: np.ndarray) -> tuple[dict[str, np.ndarray], str | None]:
        """IK for pre-grasp, the descent, the lift (and the shake, where a Shake phase is in the list); the jaw
        yaw or its turn by pi, whichever moves less.

        Returns the joint paths, or a failure naming the waypoint and what the IK refused there (the position
        left, the orientation, a joint limit, an arm link below the floor); s is the fraction of the line."""
        grasp = np.asarray(pose.position, dtype=float)
        pre = grasp + np.array([0.0, 0.0, pose.approach_height_m])
        best: tuple[float, np.ndarray, float] | None = None
        failure = None
        for yaw in (pose.yaw, pose.yaw + np.pi):
            res = self.ik.solve_robust(pre, top_down_rotation(yaw), start_q)
            if not res.converged:
                failure = f"pre-grasp: {res.refusal}"
                continue
            cost = float(np.max(np.abs(res.qpos - start_q)))
            if best is None or cost < best[0]:
                best = (cost, res.qpos, yaw)
        if best is None:
            return {}, failure
        _, q_pre, yaw = best
        R = top_down_rotation(yaw)
        descend, failure = self._line(pre, grasp, R, q_pre, "descend")
        if descend is None:
            return {}, failure
        lift_top = grasp + np.array([0.0, 0.0, self.cfg.lift_m])
        lift, failure = self._line(grasp, lift_top, R, descend[-1], "lift")
        if lift is None:
            return {}, failure
        paths = {"pregrasp": np.array([start_q, q_pre]), "descend": descend, "lift": lift}
        for shake in (p for p in self.phases if isinstance(p, Shake)):
            swing, failure = self._shake_line(lift_top, R, lift[-1], shake.amplitude_m)
            if swing is None:
                return {}, failure
            paths[shake.path] = swing
        return paths, None

    def _line(
        self, a: np.ndarray, b: np.ndarray, R: np.ndarray, seed: np.ndarray, label: str
    ) -> tuple[np.ndarray | None, str | None]:
        """Joint waypoints along the straight TCP line a -> b at orientation R (seed first), or the refusal."""
        qs = [seed]
        for s in np.linspace(0.0, 1.0, self.cfg.descend_waypoints + 1)[1:]:
            res = self.ik.solve(a + s * (b - a), R, qs[-1])
            if not res.converged:
                return None, f"{label}: at s={s:.2f} of the line, {res.refusal}"
            qs.append(res.qpos)
        return np.array(qs), None

    def _shake_line(
        self, centre: np.ndarray, R: np.ndarray, q_centre: np.ndarray, amplitude_m: float
    ) -> tuple[np.ndarray | None, str | None]:
        """Joint waypoints along world x from centre - amplitude to centre + amplitude, through q_centre at
        the middle (the Shake phase swings along them)."""
        half = np.array([amplitude_m, 0.0, 0.0])
        back, failure = self._line(centre, centre - half, R, q_centre, "shake")
        if back is None:
            return None, failure
        forth, failure = self._line(centre, centre + half, R, q_centre, "shake")
        if forth is None:
            return None, failure
        return np.vstack([back[::-1], forth[1:]]), None

    # ---- execution ----------------------------------------------------------------------------------

    def execute(
        self,
        pose: GraspPose,
        timer: PhaseTimer,
        hook: PhaseHook | None = None,
        *,
        step_hook: StepHook | None = None,
        push: Push | None = None,
        closed_loop: ClosedLoopCalls | None = None,
    ) -> Trace:
        """Plan, then run the phases in order; the Trace holds what they measured (unjudged).

        hook(name) after each phase that names a hook; step_hook(ctx) after every physics step (a video's
        frames: it must only read); push: this attempt's moving-object push (Rig.reset draws it, Rig.push);
        closed_loop: the re-render and re-prediction a closed-loop approach calls.  The protective stop is armed
        throughout (ScoringConfig.protective_stop_n): a phase that trips it ends the execution there, as an
        unstable state does."""
        scene, cfg = self.scene, self.cfg
        d, h = scene.data, scene.handles
        ctx = ExecutionContext(scene, cfg, Trace(), stop_n=self.rules.protective_stop_n, on_step=step_hook)
        if closed_loop is not None:
            ctx.observe, ctx.predict_world = closed_loop.observe, closed_loop.predict_world
        ctx.planner, ctx.pose = self, pose
        if push is not None:
            ctx.before_step = PushDriver(push, scene)
        ctx.rest_com = scene.target_com()
        ctx.trace.rest_z = float(ctx.rest_com[2])
        ctx.others_rest_z = {k: float(scene.com(k)[2]) for k in scene.active}
        timer.start("plan")
        paths, failure = self.plan(pose, d.qpos[h.arm_qpos_adr].copy())
        if failure is not None:
            ctx.trace.reached, ctx.trace.ik_failure = False, failure
            return ctx.trace
        ctx.paths = paths
        ctx.opening_m = float(np.clip(pose.opening_m + cfg.opening_margin_m, cfg.min_opening_m, cfg.max_opening_m))
        ctx.trace.preshape_opening_m = ctx.opening_m
        for phase in self.phases:
            timer.start(phase.name)
            ctx.trace.phase_reached = phase.name
            if not phase.run(ctx):
                return self._finish(ctx)
            if hook and phase.hook:
                hook(phase.hook)
        ctx.trace.phase_reached = "done"
        return self._finish(ctx)

    def move_duration(self, start: np.ndarray, goal: np.ndarray) -> float:
        return move_duration(self.cfg, start, goal, self.scene.robot.joint_speed_limits_rad_s)

    def observation_qpos(self) -> np.ndarray | None:
        """Joint angles that put the wrist camera above the table centre looking down (computed once)."""
        if self._observation_q is None:
            R = top_down_rotation(0.0)
            camera_from_tcp = np.asarray(WRIST_CAMERA_POS) - gripper_facts().tcp_offset
            tcp = np.asarray(WRIST_OBSERVATION_CAMERA_POS) - R @ camera_from_tcp
            result = self.ik.solve_robust(tcp, R, self.scene.home_qpos)
            self._observation_q = result.qpos if result.converged else np.array([])
        return self._observation_q if self._observation_q.size else None

    def move_to_observation_pose(self, step_hook: StepHook | None = None) -> bool:
        """Eye in hand: move the arm (in the physics) so the wrist camera can capture the table; step_hook as
        execute()'s."""
        goal = self.observation_qpos()
        if goal is None:
            return False
        start = self.scene.data.qpos[self.scene.handles.arm_qpos_adr].copy()
        ctx = ExecutionContext(self.scene, self.cfg, Trace(), on_step=step_hook)
        return ctx.follow(np.array([start, goal]), self.move_duration(start, goal))

    def _finish(self, ctx: ExecutionContext) -> Trace:
        trace = ctx.trace
        trace.sim_time_s = ctx.sim_time_s
        trace.final_rise_m = float(self.scene.target_com()[2] - trace.rest_z) if trace.unstable is None else 0.0
        return trace


__all__ = ["ClosedLoopCalls", "Executor", "PhaseHook", "PhaseTimer", "StepHook", "Trace"]
