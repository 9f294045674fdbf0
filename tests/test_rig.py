"""The Rig observes with no policy, exactly as an attempt does; the execution is a list of phases one can edit."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from graspsim.config import AttemptConfig
from graspsim.control.phases import (
    ExecutionContext,
    Hold,
    default_phases,
    insert_phase,
    phase_names,
    replace_phase,
)
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.rig import NEEDS, Rig

DEFAULT_PHASES = ["open", "pregrasp", "descend", "close", "lift", "hold"]


@pytest.fixture(scope="module")
def rig() -> Rig:
    return Rig(AttemptConfig())


def _same_observation(a, b) -> None:
    assert np.array_equal(a.rgb, b.rgb) and a.rgb.dtype == b.rgb.dtype
    assert np.array_equal(a.depth, b.depth) and a.depth.dtype == b.depth.dtype
    assert np.array_equal(a.mask, b.mask)
    assert np.array_equal(a.K, b.K) and np.array_equal(a.T_world_cam, b.T_world_cam)
    assert a.light == b.light
    assert a.meta == b.meta


def test_the_rig_has_no_policy_and_observes_what_the_attempt_gives_the_policy(rig, recorder):
    assert not hasattr(rig, "policy")
    recorder = recorder()  # the oracle, keeping every observation it is given and asking for every extra
    record = run_attempt(rig, recorder, 0, 2)
    assert record["outcome"]["category"] == "success", record["outcome"]
    (given,) = recorder.seen
    # after the attempt the scene is lifted and moved: observe lays the attempt out again
    _same_observation(rig.observe(0, 2, NEEDS), given)
    assert given.meta["ground_truth"]["object_id"] == record["scenario"]["target"]
    assert given.mask is not None and given.meta["instance_classes"]


def test_observations_depend_on_seed_and_index_only(rig):
    first = rig.observe(1, 4)
    rig.observe(1, 5)
    rig.scene.place("box_cube_45", 0.1, 0.1, 0.3)  # whatever a tool did to the scene in between
    again = rig.observe(1, 4)
    _same_observation(first, again)
    assert not np.array_equal(first.rgb, rig.observe(2, 4).rgb)
    assert first.mask is None and "ground_truth" not in first.meta  # extras only when asked for
    assert "ground_truth" in rig.observe(1, 4, frozenset({"ground_truth"})).meta


def test_a_capture_under_another_light_restores_the_rig_light(rig):
    from graspsim.sensors.observation import Light

    normal = rig.observe(0, 1)
    dark = rig.observe(0, 1, light=Light("C", 1.0))
    assert dark.light.level == "C" and dark.rgb.mean() < normal.rgb.mean()
    _same_observation(rig.observe(0, 1), normal)


def test_default_phases_are_listed_in_order(rig):
    assert phase_names(default_phases(AttemptConfig())) == DEFAULT_PHASES
    assert phase_names(rig.executor.phases) == DEFAULT_PHASES
    hooks = [p.hook for p in rig.executor.phases]
    assert hooks == [None, "pre-grasp", None, "closed", "lifted", "end of hold"]


@dataclass(frozen=True)
class Marker:
    """A phase that moves nothing and notes when it ran: where a re-prediction would go."""

    name: str = "re-predict"
    hook: str | None = "re-predicted"
    ran: list = field(default_factory=list)

    def run(self, ctx: ExecutionContext) -> bool:
        self.ran.append((ctx.trace.phase_reached, ctx.scene.data.time, sorted(ctx.paths)))
        return True


def test_an_inserted_phase_runs_in_place_and_changes_no_outcome(rig):
    hooks: list[str] = []
    plain = run_attempt(rig, load_policy(PolicyRef("oracle")), 0, 4, hook=hooks.append)
    marker = Marker()
    rig.executor.phases = insert_phase(rig.executor.phases, marker, after="descend")
    try:
        assert phase_names(rig.executor.phases) == [*DEFAULT_PHASES[:3], "re-predict", *DEFAULT_PHASES[3:]]
        marked_hooks: list[str] = []
        marked = run_attempt(rig, load_policy(PolicyRef("oracle")), 0, 4, hook=marked_hooks.append)
    finally:
        rig.executor.phases = default_phases(rig.config)
    assert len(marker.ran) == 1 and marker.ran[0][0] == "re-predict"
    assert marker.ran[0][2] == ["descend", "lift", "pregrasp"]  # the plan is there to re-plan from
    assert marked["outcome"] == plain["outcome"]
    assert marked["outcome"]["success"]
    assert marked_hooks == ["before", "pre-grasp", "re-predicted", "closed", "lifted", "end of hold"]
    assert hooks == ["before", "pre-grasp", "closed", "lifted", "end of hold"]
    assert "re-predict" in marked["timings"] and "re-predict" not in plain["timings"]


def test_scoring_not_the_hold_phase_decides_how_long_is_held(rig):
    """A hold phase shortened to 0.5 s still samples a held target; scoring refuses it against the 2.0 s rule."""
    oracle = load_policy(PolicyRef("oracle"))
    rig.executor.phases = replace_phase(rig.executor.phases, "hold", Hold(0.5))
    try:
        short = run_attempt(rig, oracle, 0, 4)
    finally:
        rig.executor.phases = default_phases(rig.config)
    full = run_attempt(rig, oracle, 0, 4)
    assert full["outcome"]["success"] and full["outcome"]["measurements"]["hold_s"] == pytest.approx(2.0)
    assert short["outcome"]["measurements"]["hold_s"] == pytest.approx(0.5)
    assert short["outcome"]["measurements"]["phase_reached"] == "done"
    assert not short["outcome"]["success"]


def test_phase_list_edits_name_a_phase_that_exists():
    phases = default_phases(AttemptConfig())
    with pytest.raises(KeyError, match="no phase named 'approach'"):
        insert_phase(phases, Marker(), after="approach")
    with pytest.raises(ValueError):
        insert_phase(phases, Marker())
    assert phase_names(insert_phase(phases, Marker(), before="open"))[0] == "re-predict"
    assert phase_names(phases) == DEFAULT_PHASES  # the caller's list is not changed


def test_show_frames_come_from_the_protocol_side_and_the_strip_composes_them(rig, tmp_path):
    import cv2

    from graspsim.report.strip import compose_strip
    from graspsim.studies.inspect import FRAME_H, FRAME_W, capture_attempt_frames

    oracle = load_policy(PolicyRef("oracle"))
    record, frames, policy_view = capture_attempt_frames(rig, oracle, 0, 2)
    assert [name for name, _ in frames] == ["before", "pre-grasp", "closed", "lifted", "end of hold"]
    assert all(img.shape == (FRAME_H, FRAME_W, 3) for _, img in frames)
    assert {k: v for k, v in record.items() if k != "timings"} == {
        k: v for k, v in run_attempt(rig, oracle, 0, 2).items() if k != "timings"
    }
    rig.observe(0, 2)
    assert np.array_equal(policy_view, rig.camera.render_rgb(rig.scene.data))  # the scene the policy saw
    sheet = compose_strip(record, frames, policy_view, tmp_path / "strip.png")
    view_w = int(policy_view.shape[1] * FRAME_H / policy_view.shape[0])
    banner_h = sheet.shape[0] - FRAME_H  # the banner: as many lines as its text needs
    assert banner_h > 0 and sheet.shape[1:] == (5 * FRAME_W + view_w, 3)
    assert np.array_equal(sheet[banner_h + 40 :, :FRAME_W], frames[0][1][40:])  # the first frame, below its label
    assert np.array_equal(cv2.imread(str(tmp_path / "strip.png"))[..., ::-1], sheet)


def test_the_objects_sheet_composes_the_images_it_is_given(tmp_path):
    from graspsim.report.objects_sheet import COLUMNS, compose_objects_sheet
    from graspsim.scene.objects import load_object_set

    objects = load_object_set("primitives")
    thumbnails = [np.full((100, 100, 3), 10 * k, np.uint8) for k in range(len(objects))]
    sheet = compose_objects_sheet(objects, thumbnails, tmp_path / "sheet.png", title="primitives")
    rows = -(-len(objects) // COLUMNS)
    assert sheet.shape == (36 + rows * 100, COLUMNS * 100, 3)
    assert (sheet[36 + 100 :, -100:] == 255).all()  # the last row's empty places stay white
    assert (sheet[36 + 90, 1 * 100 + 50] == 10).all()  # the second object's image, under its label
    with pytest.raises(ValueError):
        compose_objects_sheet(objects, thumbnails[:-1], tmp_path / "short.png")


def test_the_readme_documents_every_observation_field_and_meta_key(rig):
    """What a policy can read (every Observation field, every meta key with all extras asked for, every
    `needs` value) is named in the README's policy section, so the section cannot fall behind the Rig."""
    import dataclasses
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("## Plugging in your own network") : readme.index("## What is simulated")]
    obs = rig.observe(0, 3, needs=NEEDS)
    names = [f.name for f in dataclasses.fields(obs)] + ["obs.width", "obs.height", "obs.project", "obs.back_project"]
    names += list(obs.meta) + list(obs.meta["ground_truth"]) + [f'"{need}"' for need in NEEDS]
    assert {"rng_seed", "workspace_px", "gain", "target_class", "instance_classes", "ground_truth"} <= set(obs.meta)
    missing = [name for name in names if f"`{name}" not in section]
    assert not missing, f"README's policy section does not mention {missing}"
    u0, v0, u1, v1 = obs.meta["workspace_px"]
    assert 0 <= u0 < u1 <= obs.width - 1 and 0 <= v0 < v1 <= obs.height - 1  # the documented format
    assert "`[u_min, v_min, u_max, v_max]`" in section and 1.0 <= obs.meta["gain"] <= 16.0
