"""Camera presets, their MJCF intrinsics, and RGB-D capture from one MuJoCo render context (headless, EGL).

A preset gives resolution and pinhole intrinsics (fx, fy, cx, cy in pixel-index coordinates, where pixel i
covers [i - 0.5, i + 0.5]).  The MJCF camera is set from them with `resolution`, `focalpixel`,
`principalpixel` and `sensorsize`, so the rendered image and the Observation's K agree exactly.  Colour is
registered to depth: one K serves both images, as the aligned streams of these sensors do.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np
from mujoco.gl_context import GLContext

from graspsim.sensors.observation import Light, Observation
from graspsim.world import capture_height_m

MOUNTS = ("fixed", "wrist")


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole RGB-D camera: resolution, intrinsics, working range, depth-noise model, default mount."""

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    min_depth_m: float
    max_depth_m: float
    depth_model: str  # "tof", "stereo" or "structured_light": see sensors/depth_noise.py
    mount: str  # default mount: "fixed" overhead or "wrist" (eye in hand)
    description: str = ""
    baseline_m: float = 0.0  # stereo or projector-camera baseline, for the disparity depth-noise models
    # the depth camera's own focal length, where its disparity is counted in pixels other than the registered
    # image's (0: fx); a resized image keeps it, the sensor's disparity steps do not change with the image
    depth_focal_px: float = 0.0

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def mjcf_attributes(self) -> dict[str, object]:
        """MJCF camera attributes that reproduce K.

        MuJoCo places the principal point at (W/2 - 0.5 - px, H/2 - 0.5 - py) in pixel-index coordinates for
        principalpixel = (px, py) (checked by rendering, tests/test_sensors.py); sensorsize only sets the
        physical pixel pitch (10 um here) and does not change the image.
        """
        return {
            "resolution": [self.width, self.height],
            "focalpixel": [self.fx, self.fy],
            "principalpixel": [self.width / 2 - 0.5 - self.cx, self.height / 2 - 0.5 - self.cy],
            "sensorsize": [self.width * 1e-5, self.height * 1e-5],
        }

    def resized(self, width: int, height: int) -> CameraSpec:
        """The same lens at another resolution (intrinsics scaled), e.g. 224 x 224 for a network."""
        sx, sy = width / self.width, height / self.height
        # fmt: off
        return CameraSpec(
            f"{self.name}@{width}x{height}", width, height, self.fx * sx, self.fy * sy,
            (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5, self.min_depth_m, self.max_depth_m,
            self.depth_model, self.mount, self.description, self.baseline_m, self.depth_focal_px,
        )
        # fmt: on


# fmt: off
CAMERAS: dict[str, CameraSpec] = {
    c.name: c
    for c in (
        # Orbbec Femto W (the camera of "Bilateral Cross-Modal Fusion Network for Robot Grasp Detection"),
        # placed like the Cornell camera above the desk.  Its ToF depth is the Azure Kinect / Femto Bolt
        # family; in the 640 x 576 narrow mode that family's f is about 504 px [the Femto W's own
        # calibration is unconfirmed].  At 0.70 m it sees 0.89 x 0.80 m of desk.
        CameraSpec("femto_w", 640, 576, 504.0, 504.0, 319.5, 287.5, 0.25, 2.5, "tof", "fixed",
                   "Orbbec Femto W-like ToF RGB-D, overhead"),
        # Intel RealSense D435i (the camera of "LAH-Net: A Low-Light Aware Hybrid Network for Robotic
        # Manipulation"), eye in hand.  Colour-aligned depth at 640 x 480: the colour camera's 69 x 42 deg
        # field of view gives f = 240 / tan(21.25 deg) = 615 px; 50 mm stereo baseline.
        CameraSpec("d435i", 640, 480, 615.0, 615.0, 319.5, 239.5, 0.2, 3.0, "stereo", "wrist",
                   "Intel RealSense D435i-like active stereo RGB-D, on the wrist", baseline_m=0.05),
        # Microsoft Kinect v2 (the camera of "A Grasping CNN with Image Segmentation for Mobile Manipulating
        # Robot"): the depth camera's libfreenect2 default intrinsics, 512 x 424, fx = fy = 365.5, cx 257,
        # cy 210; colour registered to depth.  At 0.70 m it sees 0.98 x 0.81 m of desk.
        CameraSpec("kinect_v2", 512, 424, 365.5, 365.5, 257.0, 210.0, 0.5, 4.5, "tof", "fixed",
                   "Microsoft Kinect v2-like ToF RGB-D, overhead"),
        # Microsoft Kinect v1 (the camera of the Cornell grasping dataset), overhead.  640 x 480 with the RGB
        # default intrinsics of ROS/OpenNI and the TUM RGB-D benchmark, fx = fy = 525, cx 319.5, cy 239.5 [a
        # default, not a calibration: single units differ by a few per cent], depth registered to colour.
        # Structured light: the IR projector 7.5 cm beside the IR camera, whose focal length is about 580 px
        # (Khoshelham & Elberink 2012), counts disparity in 1/8 px.  Range 0.5-4 m: the readings OpenNI
        # returns [Microsoft's SDK quotes 0.8-4 m in default mode, 0.4-3 m in near mode].  At 0.70 m it sees
        # 0.85 x 0.64 m of desk.
        CameraSpec("kinect_v1", 640, 480, 525.0, 525.0, 319.5, 239.5, 0.5, 4.0, "structured_light", "fixed",
                   "Microsoft Kinect v1-like structured-light RGB-D, overhead", baseline_m=0.075,
                   depth_focal_px=580.0),
    )
}
# fmt: on


def get_camera(name: str) -> CameraSpec:
    try:
        return CAMERAS[name]
    except KeyError:
        raise KeyError(f"unknown camera {name!r}; known: {', '.join(sorted(CAMERAS))}") from None


def desk_metres_per_pixel(camera: str | CameraSpec, mount: str | None = None) -> float:
    """Metres of desk one pixel spans where the camera captures (its height above the desk / f, looking
    straight down; mount None: the preset's own).  A network trained on another dataset expects objects at
    that dataset's scale, so this is the number to compare (fx: every preset has square pixels)."""
    spec = get_camera(camera) if isinstance(camera, str) else camera
    return capture_height_m(mount or spec.mount) / spec.fx


def desk_scale_text(camera: str | CameraSpec, mount: str | None = None, windows: tuple[int, ...] = (224, 300)) -> str:
    """One line for people: "femto_w fixed: 1.39 mm/px at the desk, 224 px = 0.31 m, 300 px = 0.42 m"."""
    spec = get_camera(camera) if isinstance(camera, str) else camera
    per_px = desk_metres_per_pixel(spec, mount)
    spans = ", ".join(f"{n} px = {n * per_px:.2f} m" for n in windows)
    return f"{spec.name} {mount or spec.mount}: {1000 * per_px:.2f} mm/px at the desk, {spans}"


def camera_pose_opencv(model: mujoco.MjModel, data: mujoco.MjData, camera_id: int) -> np.ndarray:
    """T_world_cam with OpenCV axes; MuJoCo cameras look down their -z with +y up."""
    T = np.eye(4)
    R_mj = data.cam_xmat[camera_id].reshape(3, 3)
    T[:3, :3] = R_mj @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = data.cam_xpos[camera_id]
    return T


class Frames(NamedTuple):
    """One render's ideal images, each None where it was not asked for.

    rgb: uint8 (H, W, 3).  depth: float32 (H, W) metres along the optical axis, 0 outside the camera's working
    range.  segmentation: int32 (H, W) geom id per pixel, -1 where no geom is seen."""

    rgb: np.ndarray | None
    depth: np.ndarray | None
    segmentation: np.ndarray | None


class RGBDCamera:
    """Renders aligned RGB, metric depth and segmentation from one named MJCF camera (ideal images).

    It owns its GL context and MuJoCo render context (no mujoco.Renderer, which reads one buffer per render), and
    draws at most two passes per capture:

    - the colour pass (lit, textured, shadowed; multisampled when the model's offsamples > 0) gives RGB, and,
      when the model does not multisample, the depth buffer of the same draw;
    - the segment pass (flat id colours, no lighting, never multisampled: the pass mujoco.Renderer draws for
      both its depth and its segmentation images) gives depth and segmentation together.

    A single-sample depth buffer holds each pixel centre's depth, which is what the segment pass holds, so RGB-D
    is one colour pass (when offsamples = 0), depth alone one segment pass, and a mask adds the segment pass.
    With multisampling the depth buffer holds one sample's depth, not the pixel centre's, so depth then comes
    from the segment pass: images are the same either way, only the pass count differs.  Depth is linearised
    exactly as mujoco.Renderer does (reversed Z, near and far planes from the model's extent, float64).
    """

    def __init__(self, model: mujoco.MjModel, camera_name: str, spec: CameraSpec, max_geom: int = 10000) -> None:
        self.model = model
        self.spec = spec
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if self.camera_id < 0:
            raise KeyError(f"the scene has no camera named {camera_name!r}")
        if spec.width > model.vis.global_.offwidth or spec.height > model.vis.global_.offheight:
            raise ValueError(
                f"camera {spec.name} is {spec.width}x{spec.height}, larger than the model's offscreen buffer"
                f" {model.vis.global_.offwidth}x{model.vis.global_.offheight} (<visual><global offwidth offheight>)"
            )
        self._context: mujoco.MjrContext | None = None
        self._gl = GLContext(spec.width, spec.height)
        self._gl.make_current()
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR  # reversed Z, as mujoco.Renderer reads it
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self._option = mujoco.MjvOption()
        self._view = mujoco.MjvCamera()
        self._view.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._view.fixedcamid = self.camera_id
        self._rect = mujoco.MjrRect(0, 0, spec.width, spec.height)
        # what mjr_readPixels writes into (bottom row first): allocated once, flipped into each image
        self._colour_buffer = np.empty((spec.height, spec.width, 3), dtype=np.uint8)
        self._depth_buffer = np.empty((spec.height, spec.width), dtype=np.float32)

    @property
    def depth_from_colour_pass(self) -> bool:
        """Whether the colour pass's depth buffer is the pixel-centre depth: its buffer is not multisampled (the
        render context's samples, fixed when it was made from the model's offsamples)."""
        return self._context is not None and int(self._context.offSamples) == 0

    def render(self, data: mujoco.MjData, rgb: bool = True, depth: bool = True, segmentation: bool = False) -> Frames:
        """The images asked for, from as few passes as give them exactly (see the class docstring)."""
        if self._context is None:
            raise RuntimeError("the camera is closed")
        mujoco.mjv_updateScene(
            self.model, data, self._option, None, self._view, mujoco.mjtCatBit.mjCAT_ALL.value, self._scene
        )
        self._gl.make_current()
        colour = metric = ids = None
        if rgb:
            with_depth = depth and self.depth_from_colour_pass
            self._draw(segment=False)
            self._read(colour=True, depth=with_depth)
            colour = self._colour_buffer[::-1].copy()
            if with_depth:
                metric, depth = self._metric_depth(), False
        if depth or segmentation:
            self._draw(segment=True)
            self._read(colour=segmentation, depth=depth)
            if depth:
                metric = self._metric_depth()
            if segmentation:
                ids = self._segment_ids()
        return Frames(colour, metric, ids)

    def _draw(self, segment: bool) -> None:
        """One pass of the updated scene; the segment pass draws each geom in its id colour, unlit."""
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segment
        self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segment
        mujoco.mjr_render(self._rect, self._scene, self._context)

    def _read(self, colour: bool, depth: bool) -> None:
        """Read the drawn pass's colour and/or depth buffer into the preallocated buffers, in one call."""
        colour_buffer = self._colour_buffer if colour else None
        mujoco.mjr_readPixels(colour_buffer, self._depth_buffer if depth else None, self._rect, self._context)

    def _metric_depth(self) -> np.ndarray:
        """The depth buffer as metres, mujoco.Renderer's arithmetic to the bit, 0 outside the working range."""
        extent = self.model.stat.extent
        znear = np.float32(self.model.vis.map.znear * extent)
        zfar = np.float32(self.model.vis.map.zfar * extent)
        z = self._depth_buffer[::-1]
        if self._scene.camera[0].orthographic:
            metres = zfar - z.astype(np.float64) * (zfar - znear)
        else:
            # glFrustum's coefficients in float32, turned by reversed Z, then undone in float64
            c_coef = np.float32(-0.5) * (-(zfar + znear) / (zfar - znear)) - np.float32(0.5)
            d_coef = np.float32(-0.5) * (-(np.float32(2) * zfar * znear) / (zfar - znear))
            metres = np.add(z, c_coef, dtype=np.float64)
            np.divide(d_coef, metres, out=metres)
        depth = metres.astype(np.float32)
        depth[(depth < self.spec.min_depth_m) | (depth > self.spec.max_depth_m)] = 0.0
        return depth

    def _segment_ids(self) -> np.ndarray:
        """Per-pixel geom id from the segment pass's id colours (-1: background, or a non-geom object)."""
        colour = self._colour_buffer[::-1].astype(np.int32)
        segment = colour[..., 0] | (colour[..., 1] << 8) | (colour[..., 2] << 16)  # segid + 1; 0 = background
        lookup = np.full(self._scene.ngeom + 1, -1, dtype=np.int32)
        geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)
        for geom in self._scene.geoms[: self._scene.ngeom]:
            if geom.segid != -1 and geom.objtype == geom_type:
                lookup[geom.segid + 1] = geom.objid
        return lookup[segment]

    def render_rgb(self, data: mujoco.MjData) -> np.ndarray:
        return self.render(data, rgb=True, depth=False).rgb

    def render_depth(self, data: mujoco.MjData) -> np.ndarray:
        return self.render(data, rgb=False, depth=True).depth

    def render_segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """Per-pixel geom id (-1 for background)."""
        return self.render(data, rgb=False, depth=False, segmentation=True).segmentation

    def capture(self, data: mujoco.MjData, light: Light, meta: dict | None = None, rgb: bool = True) -> Observation:
        """Ideal RGB-D (rgb=False: depth only, Observation.rgb None) as an Observation."""
        frames = self.render(data, rgb=rgb, depth=True)
        return Observation(
            rgb=frames.rgb,
            depth=frames.depth,
            K=self.spec.K,
            T_world_cam=camera_pose_opencv(self.model, data, self.camera_id),
            light=light,
            meta=dict(meta or {}),
        )

    def close(self) -> None:
        """Free the render context (with its GL context current), then the GL context; safe to call twice."""
        if self._context is not None:
            with self._gl.as_current():  # a no-op once the display is gone (interpreter exit)
                self._context.free()
            self._context = None
            self._gl.free()

    def __del__(self) -> None:
        if getattr(self, "_context", None) is None:
            return
        try:
            self.close()
        except (AttributeError, TypeError):  # at interpreter exit the GL bindings' globals are already gone
            self._context = None
