"""Probes with a meaning: bars of known angle, place and width, fed to a map network as it is declared.

The load check (graspsim.policy_check) proves that a network keeps its contract; it cannot see a network fed
against its conventions, which runs silently and loses points (graspsim.feeding).  Here the network's whole
pipeline (crop, feed, decoding) grasps synthesised bars: a trained network grasps a bar across it, near its
middle, about as wide as it is.  Grasps that come back mirrored, turned by 90 degrees, far wider or narrower
than the bars, or beside them say which declaration is wrong, and measured against the same probes fed the
other way they say what to set.  A network that grasps too few bars under any declaration (untrained, or one
that needs real scenes to find objects) is not judged.

The bars stand on a flat desk seen through the protocol's camera from where it captures (looking straight
down), with the camera's K and mild noise, synthesised without compiling a scene (as policy_check's probe).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspsim.config import AttemptConfig
from graspsim.sensors.camera import CameraSpec, get_camera
from graspsim.sensors.observation import Light, Observation
from graspsim.world import DESK_TOP_Z, FIXED_CAMERA_POS, WRIST_OBSERVATION_CAMERA_POS, work_area_px

# (x, y, long-axis yaw in degrees, width m): closing directions at +-30 and +-60 degrees in the image (so a
# mirrored angle shows, and a turned one), two widths (so a scale error shows as a ratio), placed over the
# whole object area (0.4 x 0.3 m), corners included (so a crop that hides part of it shows)
PROBE_BARS: tuple[tuple[float, float, float, float], ...] = (
    (0.0, 0.0, 60.0, 0.040),
    (0.08, -0.05, -60.0, 0.040),
    (-0.09, 0.06, 30.0, 0.030),
    (0.05, 0.08, -30.0, 0.030),
    (-0.17, -0.12, 60.0, 0.050),
    (0.17, 0.12, -60.0, 0.050),
    (0.17, -0.12, 30.0, 0.040),
    (-0.17, 0.12, -30.0, 0.040),
)
BAR_LENGTH_M = 0.13
BAR_HEIGHT_M = 0.045
BAR_RGB = ((190, 58, 46), (46, 92, 170), (214, 170, 40), (60, 140, 80))
DESK_RGB = (212, 198, 150)
ON_BAR_MARGIN_PX = 3.0  # a grasp centre this far past the bar's side still counts as on it (noise, rounding)
JUDGE_MIN_ON_BAR = 5  # of 8: fewer grasps on the bars under every declaration tried, and nothing is judged
REFUSE_ANGLE_DEG = 25.0  # the declared angle convention's median error above this, another's below half of it
# median predicted opening / bar width beyond these: another scale.  Trained networks open wider than the object
# (labels carry a margin): graspsim's own 1.6x, the authors' Cornell GR-ConvNet 2.9x (Cornell's rectangles are
# drawn wide); its ratio moves only from 2.0 to 3.8 between 0.7 and 2.7 mm of desk per pixel, so only a gross
# scale error is refused on widths alone
SCALE_REFUSE_RATIOS = (0.4, 6.0)
NOTE_MORE_ON_BAR = 2  # another channel order puts at least this many more grasps on the bars: a header note
MIN_ON_BAR_FOR_ALTERNATIVES = 3  # fewer, and the network is taken as untrained: no alternative feeds are tried
# the probes cost up to 24 forwards at load: they run for networks up to this size (GG-CNN, GR-ConvNet, HMISR,
# LAH-Net: a few seconds on a CPU) and are skipped, and said so, above it (BCMFN's 40 M: a minute).  A count, not
# a timing, so whether a network is judged never depends on how busy the machine is
PROBE_MAX_PARAMETERS = 8_000_000


@dataclass(frozen=True)
class ProbeBar:
    """One probe scene and what a good grasp on it is, in the observation's pixels."""

    obs: Observation
    centre_px: tuple[float, float]
    closing_deg: float  # graspsim's convention: the direction across the bar, from image x towards image y
    px_per_m: float  # at the bar's top face
    width_m: float
    length_m: float


@dataclass(frozen=True)
class ProbeGrasp:
    """What came back for one bar."""

    on_bar: bool
    angle_error_deg: float  # graspsim's convention, wrapped into (-90, 90]
    angle_deg: float
    closing_deg: float
    width_ratio: float  # predicted opening / the bar's width


# a camera looking straight down (OpenCV axes: x right, y down, z forward): image x = world x, image y =
# -world y, as the fixed mount (and the wrist camera in its observation pose) looks
LOOKING_DOWN = np.diag([1.0, -1.0, -1.0])


def camera_pose(config: AttemptConfig, spec: CameraSpec) -> np.ndarray:
    """T_world_cam of the protocol's camera where it captures: above the work area, looking straight down (the
    probe bars here and policy_check's probe box are both seen from it)."""
    mount = config.sensor.mount or spec.mount
    T = np.eye(4)
    T[:3, :3] = LOOKING_DOWN
    T[:3, 3] = FIXED_CAMERA_POS if mount == "fixed" else WRIST_OBSERVATION_CAMERA_POS
    return T


def _wrap_deg(angle: float) -> float:
    wrapped = (angle + 90.0) % 180.0 - 90.0
    return 90.0 if wrapped == -90.0 else wrapped


def bar_probes(config: AttemptConfig, needs: frozenset[str] = frozenset({"rgb", "depth"})) -> list[ProbeBar]:
    """The probe scenes of PROBE_BARS through the protocol's camera."""
    spec = get_camera(config.sensor.camera)
    T = camera_pose(config, spec)
    K = spec.K
    camera_height = float(T[2, 3]) - DESK_TOP_Z
    top_depth = camera_height - BAR_HEIGHT_M
    u, v = np.meshgrid(np.arange(spec.width, dtype=np.float64), np.arange(spec.height, dtype=np.float64))
    # looking straight down: image x is world x, image y is -world y, depth the height above the surface
    x_top = T[0, 3] + (u - K[0, 2]) / K[0, 0] * top_depth
    y_top = T[1, 3] - (v - K[1, 2]) / K[1, 1] * top_depth
    shade = 1.0 - 0.12 * np.linspace(0.0, 1.0, spec.height)[:, None, None]
    light = Light(config.scene.light, config.scene.light_scale)
    probes = []
    for k, (cx, cy, yaw_deg, width_m) in enumerate(PROBE_BARS):
        yaw = math.radians(yaw_deg)
        dx, dy = x_top - cx, y_top - cy
        along = dx * math.cos(yaw) + dy * math.sin(yaw)
        across = -dx * math.sin(yaw) + dy * math.cos(yaw)
        bar = (np.abs(along) <= BAR_LENGTH_M / 2) & (np.abs(across) <= width_m / 2)
        rng = np.random.default_rng(k)
        depth = np.full(bar.shape, camera_height, dtype=np.float32)
        depth[bar] = top_depth
        depth += rng.normal(0.0, 0.0008, depth.shape).astype(np.float32)
        colour = np.where(bar[..., None], BAR_RGB[k % len(BAR_RGB)], DESK_RGB) * shade
        rgb = np.clip(colour + rng.normal(0.0, 2.0, colour.shape), 0, 255).astype(np.uint8)
        meta: dict[str, Any] = {"rng_seed": 0, "gain": 1.0}
        obs = Observation(rgb=rgb if "rgb" in needs else None, depth=depth, K=K, T_world_cam=T, light=light, meta=meta)
        obs.meta["workspace_px"] = work_area_px(obs)
        if "rgb" not in needs:
            del obs.meta["gain"]
        centre_u = K[0, 2] + (cx - T[0, 3]) / top_depth * K[0, 0]
        centre_v = K[1, 2] - (cy - T[1, 3]) / top_depth * K[1, 1]
        # the closing direction is the bar's yaw + 90 degrees in the world; image y is world -y
        closing = _wrap_deg(-(yaw_deg + 90.0))
        probes.append(ProbeBar(obs, (centre_u, centre_v), closing, K[0, 0] / top_depth, width_m, BAR_LENGTH_M))
    return probes


def grasp_on(probe: ProbeBar, prediction: Any) -> ProbeGrasp:
    """How a prediction (a GraspPrediction) sits on its probe bar."""
    du, dv = prediction.u - probe.centre_px[0], prediction.v - probe.centre_px[1]
    closing = math.radians(probe.closing_deg)
    across = du * math.cos(closing) + dv * math.sin(closing)  # along the closing direction: the bar's width
    along = -du * math.sin(closing) + dv * math.cos(closing)
    half_w, half_l = 0.5 * probe.width_m * probe.px_per_m, 0.5 * probe.length_m * probe.px_per_m
    on_bar = bool(abs(across) <= half_w + ON_BAR_MARGIN_PX and abs(along) <= half_l)
    angle_deg = _wrap_deg(math.degrees(prediction.angle))
    ratio = float(prediction.width) / (probe.width_m * probe.px_per_m)
    return ProbeGrasp(on_bar, _wrap_deg(angle_deg - probe.closing_deg), angle_deg, probe.closing_deg, ratio)


def grasp_probes(policy: Any, probes: Sequence[ProbeBar]) -> list[ProbeGrasp]:
    """The policy's best grasp on each probe."""
    out = []
    for probe in probes:
        predictions = policy.predict(probe.obs)
        out.append(grasp_on(probe, predictions[0]))
    return out


@dataclass(frozen=True)
class ProbeReport:
    """What the probes measured under one feed."""

    grasps: tuple[ProbeGrasp, ...]

    @property
    def on_bar(self) -> int:
        return int(sum(bool(g.on_bar) for g in self.grasps))

    def _on(self) -> list[ProbeGrasp]:
        return [g for g in self.grasps if g.on_bar]

    def angle_error(self, turn: str = "declared") -> float:
        """Median |angle error| in degrees of the grasps on the bars, read as declared, mirrored ("reversed"),
        turned by 90 degrees ("turned") or both."""
        errors = []
        for g in self._on():
            angle = -g.angle_deg if turn in ("reversed", "both") else g.angle_deg
            angle += 90.0 if turn in ("turned", "both") else 0.0
            errors.append(abs(_wrap_deg(angle - g.closing_deg)))
        return float(np.median(errors)) if errors else math.inf

    @property
    def width_ratio(self) -> float:
        ratios = [g.width_ratio for g in self._on()]
        return float(np.median(ratios)) if ratios else math.nan

    def describe(self) -> str:
        return (
            f"{self.on_bar} of {len(self.grasps)} grasps on the bars, median angle error"
            f" {self.angle_error():.0f} deg, widths {self.width_ratio:.2f}x the bars'"
        )


def measure(policy: Any, probes: Sequence[ProbeBar], **changes: Any) -> ProbeReport:
    """The probes grasped by the policy fed with `changes` to its feed (the policy itself is left as it was)."""
    feed = policy.feed
    try:
        if changes:
            policy.feed = dataclasses.replace(feed, **changes)
        return ProbeReport(tuple(grasp_probes(policy, probes)))
    finally:
        policy.feed = feed


@dataclass(frozen=True)
class Verdict:
    """refusal: one sentence to refuse the network with (empty: none); note: one for the run's header."""

    refusal: str = ""
    note: str = ""
    report: ProbeReport | None = None
    spec_text: str = ""  # how the refusal names the policy (a cached verdict renames it)


def _mirrored_text(report: ProbeReport) -> str:
    """'grasps on the +30 deg bars came back at -31 deg' from the grasps on the bars closing at +-30 or 60."""
    by_closing: dict[float, list[float]] = {}
    for g in report.grasps:
        if g.on_bar:
            by_closing.setdefault(g.closing_deg, []).append(g.angle_deg)
    if not by_closing:
        return ""
    closing = max(by_closing, key=lambda c: (len(by_closing[c]), c))
    return f"grasps on the bars closing at {closing:+.0f} deg came back at {np.median(by_closing[closing]):+.0f} deg"


def judge(policy: Any, config: AttemptConfig, spec: str) -> Verdict:
    """The probes' verdict on a map network as declared (module docstring)."""
    needs = frozenset(policy.needs) | {"depth"}
    probes = bar_probes(config, needs)
    parameters = sum(int(p.numel()) for p in getattr(policy.module, "parameters", list)())
    if parameters > PROBE_MAX_PARAMETERS:
        return Verdict(
            note=f"probe bars skipped: {parameters / 1e6:.0f} M parameters (they run up to"
            f" {PROBE_MAX_PARAMETERS / 1e6:.0f} M: 24 forwards at load)"
        )
    declared = measure(policy, probes)
    feed, sources = policy.feed, getattr(policy, "feed_sources", {})
    alternatives: dict[str, ProbeReport] = {}
    if declared.on_bar < JUDGE_MIN_ON_BAR and feed.crop != "object":  # a crop that hides the bars?
        alternatives["crop=object"] = measure(policy, probes, crop="object")
    if max([declared.on_bar, *(r.on_bar for r in alternatives.values())]) < MIN_ON_BAR_FOR_ALTERNATIVES:
        return Verdict(report=declared)  # untrained, or blind to synthesised bars: not judged
    if feed.input == "rgbd":
        other = "rgb-first" if feed.channels == "depth-first" else "depth-first"
        alternatives[f"channels={other}"] = measure(policy, probes, channels=other)
    seeing = {name: report for name, report in alternatives.items() if _sees_bars(report)}
    if not _sees_bars(declared) and not seeing:
        return Verdict(report=declared)  # untrained, or blind to synthesised bars: not judged
    named = f"--policy {spec!r}"
    where = f"{named}: on the probe bars (bars of known angle and width, graspsim.feed_check)"
    if declared.on_bar < JUDGE_MIN_ON_BAR:
        best_name, best = max(seeing.items(), key=lambda kv: kv[1].on_bar)
        return Verdict(
            refusal=f"{where}: {declared.on_bar} of {len(probes)} grasps landed on the bars as declared against"
            f" {best.on_bar} with {best_name}; set {best_name}",
            report=declared,
            spec_text=named,
        )
    refusal = _angle_refusal(declared, feed, sources) or _scale_refusal(declared, feed, sources)
    if refusal:
        return Verdict(refusal=f"{where}: {refusal}", report=declared, spec_text=named)
    notes = [_crop_note(feed, sources, probes[0].obs)]
    for name, report in alternatives.items():
        if name.startswith("channels=") and _better(report, declared):
            notes.append(
                f"the probe bars: {name} grasps them better than channels={feed.channels} as declared"
                f" ({report.describe()}, against {declared.describe()}): check the channel order"
            )
    return Verdict(note="; ".join(n for n in notes if n), report=declared)


def _angle_refusal(declared: ProbeReport, feed: Any, sources: dict[str, str]) -> str:
    """Why the angle looks mis-declared ("" if it does not): the declared reading misses the bars' closing
    directions, and the mirrored, turned or mirrored-and-turned reading finds them."""
    errors = {turn: declared.angle_error(turn) for turn in ("declared", "reversed", "turned", "both")}
    best_turn = min(errors, key=lambda k: errors[k])
    if errors["declared"] <= REFUSE_ANGLE_DEG or errors[best_turn] >= REFUSE_ANGLE_DEG / 2:
        return ""
    key = "angle_of" if best_turn == "turned" else "angle"
    looks = {
        "reversed": "the angle direction looks reversed",
        "turned": "the angle looks to measure the jaws' axis, not their closing direction",
        "both": "the angle looks reversed and turned by 90 deg",
    }[best_turn]
    return (
        f"{_mirrored_text(declared)}: {looks} (declared angle={feed.angle} angle_of={feed.angle_of}; {key} from"
        f" {sources.get(key, 'the default')}); set {_angle_fix(feed, best_turn)}"
    )


def _scale_refusal(declared: ProbeReport, feed: Any, sources: dict[str, str]) -> str:
    """Why the scale looks wrong ("" if it does not): openings far outside what trained networks give."""
    ratio = declared.width_ratio
    low, high = SCALE_REFUSE_RATIOS
    if not math.isfinite(ratio) or low <= ratio <= high:
        return ""
    return (
        f"its grasps came back {ratio:.1f}x as wide as the bars: the network looks fed at another scale than it"
        f" was trained at (crop {feed.crop} from {sources.get('crop', 'the default')}, scale {feed.scale_mm},"
        f" width_unit {feed.width_unit:g}); set the crop, scale or width unit it was trained with (README: a network"
        " trained elsewhere)"
    )


def _sees_bars(report: ProbeReport) -> bool:
    """Whether a network finds the bars and aims along them under some reading of its angle: a trained one does;
    an untrained one (or a map that peaks in the same place whatever it is shown) does not."""
    if report.on_bar < JUDGE_MIN_ON_BAR:
        return False
    return min(report.angle_error(turn) for turn in ("declared", "reversed", "turned", "both")) < REFUSE_ANGLE_DEG / 2


def _better(other: ProbeReport, declared: ProbeReport) -> bool:
    """Whether another feed grasps the bars clearly better: more of them, or as many twice as well aimed."""
    if other.on_bar >= declared.on_bar + NOTE_MORE_ON_BAR:
        return True
    a, b = other.angle_error(), declared.angle_error()
    return other.on_bar >= declared.on_bar and a <= 0.5 * b and b - a >= 3.0


def _crop_note(feed: Any, sources: dict[str, str], obs: Observation) -> str:
    """A crop declared against its profile's: the table square's scale against the one the profile was trained at."""
    from graspsim.feeding import PROFILES
    from graspsim.map_adapter import crops_for, desk_mm_per_px

    profile_source = next((s for s in sources.values() if s.startswith("profile ")), "")
    name = profile_source.split(" ")[1] if profile_source else ""
    if name not in PROFILES or PROFILES[name].feed.crop == feed.crop or sources.get("crop") == profile_source:
        return ""
    trained = PROFILES[name].feed
    crop = crops_for(obs, feed)[0]
    seen = crop.scale * desk_mm_per_px(obs, crop.u0 + crop.side / 2, crop.v0 + crop.side / 2)
    at = "the camera's own pixels" if trained.scale_mm is None else f"{trained.scale_mm:g} mm/px"
    return (
        f"crop={feed.crop} ({sources.get('crop')}) overrides profile {name}'s crop={trained.crop}: the network sees"
        f" {seen:.2f} mm of desk per pixel here, and was trained at {at}"
    )


def _angle_fix(feed: Any, turn: str) -> str:
    """The declaration that undoes a mirrored or turned angle."""
    parts = []
    if turn in ("reversed", "both"):
        parts.append(f"angle={'y-up' if feed.angle == 'y-down' else 'y-down'}")
    if turn in ("turned", "both"):
        parts.append(f"angle_of={'jaw-axis' if feed.angle_of == 'closing' else 'closing'}")
    return " ".join(parts)


__all__ = ["PROBE_BARS", "ProbeBar", "ProbeGrasp", "ProbeReport", "Verdict", "bar_probes", "judge", "measure"]
