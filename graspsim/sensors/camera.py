"""Camera presets and RGB-D capture with mujoco.Renderer (headless through EGL)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from graspsim.sensors.observation import Light, Observation


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera: resolution, square-pixel focal length in pixels, working range."""

    name: str
    width: int
    height: int
    focal_px: float
    min_depth_m: float
    max_depth_m: float
    description: str = ""

    @property
    def fovy_deg(self) -> float:
        """MuJoCo's vertical field of view for this focal length: f = (H / 2) / tan(fovy / 2)."""
        return math.degrees(2.0 * math.atan(self.height / 2.0 / self.focal_px))

    @property
    def K(self) -> np.ndarray:
        """Intrinsics in pixel-index coordinates: MuJoCo puts the principal point at the image centre,
        which is (W - 1) / 2 when pixel i covers [i - 0.5, i + 0.5]."""
        return np.array(
            [
                [self.focal_px, 0.0, (self.width - 1) / 2.0],
                [0.0, self.focal_px, (self.height - 1) / 2.0],
                [0.0, 0.0, 1.0],
            ]
        )


CAMERAS: dict[str, CameraSpec] = {
    # Orbbec Femto W-like: its depth sensor is the Azure Kinect / Femto Bolt ToF family, whose 640 x 576
    # narrow mode has f about 504 px; colour is registered to depth, so one K serves both images.
    # At 0.70 m above the table it sees 0.89 x 0.80 m, the whole 0.6 x 0.5 m table.
    "femto_w": CameraSpec("femto_w", 640, 576, 504.0, 0.25, 2.5, "Orbbec Femto W-like RGB-D, depth-registered colour"),
}


def get_camera(name: str) -> CameraSpec:
    try:
        return CAMERAS[name]
    except KeyError:
        raise KeyError(f"unknown camera {name!r}; known: {', '.join(sorted(CAMERAS))}") from None


def camera_pose_opencv(model: mujoco.MjModel, data: mujoco.MjData, camera_id: int) -> np.ndarray:
    """T_world_cam with OpenCV axes; MuJoCo cameras look down their -z with +y up."""
    T = np.eye(4)
    R_mj = data.cam_xmat[camera_id].reshape(3, 3)
    T[:3, :3] = R_mj @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = data.cam_xpos[camera_id]
    return T


class RGBDCamera:
    """Renders aligned RGB and metric depth from one named MJCF camera."""

    def __init__(self, model: mujoco.MjModel, camera_name: str, spec: CameraSpec) -> None:
        self.model = model
        self.spec = spec
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if self.camera_id < 0:
            raise KeyError(f"the scene has no camera named {camera_name!r}")
        self._renderer = mujoco.Renderer(model, height=spec.height, width=spec.width)

    def render_rgb(self, data: mujoco.MjData) -> np.ndarray:
        self._renderer.update_scene(data, camera=self.camera_id)
        return self._renderer.render().copy()

    def render_depth(self, data: mujoco.MjData) -> np.ndarray:
        self._renderer.enable_depth_rendering()
        try:
            self._renderer.update_scene(data, camera=self.camera_id)
            depth = self._renderer.render().astype(np.float32)
        finally:
            self._renderer.disable_depth_rendering()
        depth[(depth < self.spec.min_depth_m) | (depth > self.spec.max_depth_m)] = 0.0
        return depth

    def render_segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """Per-pixel geom id (-1 for background)."""
        self._renderer.enable_segmentation_rendering()
        try:
            self._renderer.update_scene(data, camera=self.camera_id)
            seg = self._renderer.render()
        finally:
            self._renderer.disable_segmentation_rendering()
        ids = seg[..., 0].astype(np.int32)
        ids[seg[..., 1] != int(mujoco.mjtObj.mjOBJ_GEOM)] = -1
        return ids

    def capture(self, data: mujoco.MjData, light: Light, meta: dict | None = None) -> Observation:
        return Observation(
            rgb=self.render_rgb(data),
            depth=self.render_depth(data),
            K=self.spec.K,
            T_world_cam=camera_pose_opencv(self.model, data, self.camera_id),
            light=light,
            meta=dict(meta or {}),
        )

    def close(self) -> None:
        self._renderer.close()
