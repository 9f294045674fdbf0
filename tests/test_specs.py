"""Specs that validate themselves: bad input fails fast, on one line naming the flag or field and the value.

The command-line cases run `graspsim run` in this process (conftest's `cli`; tests/test_cli_mistakes.py runs a
few in a fresh interpreter, as a user types them): each must exit non-zero with exactly one line on stderr, having
done no work (conftest's `work`: no scene compiled, no attempt laid out) and left no run directory behind.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from graspsim.cli import build_parser
from graspsim.commands.flags import CONFIG_FLAGS, FLAG_OF, config_from_flags
from graspsim.config import (
    AttemptConfig,
    ExecutionConfig,
    SceneConfig,
    ScoringConfig,
    SensorConfig,
    check_against_objects,
    field_default,
    validate_scene,
)
from graspsim.errors import SpecError
from graspsim.scene.objects import load_object_set
from graspsim.scene.target_rule import TargetRule, parse_target_rule, target_class

MISSPELLED_SET = 'name = "typo"\n[[objects]]\nid = "a"\nfamilly = "box"\nparams = { x = 0.02, y = 0.02, z = 0.02 }\n'


def run_cli(cli, args: list[str], out: Path) -> tuple[int, list[str]]:
    """`graspsim run --policy oracle ARGS --out OUT`: exit code, stderr lines."""
    ran = cli("run", "--policy", "oracle", *args, "--out", str(out), "--quiet")
    return ran.code, ran.lines


@pytest.mark.parametrize(
    "args, flag, value, reason",
    [
        (["--target", "bogus"], "--target", "bogus", "unknown target rule"),
        (["--layout", "clutter", "--target", "bogus"], "--target", "bogus", "unknown target rule"),
        (["--target", "class:cone"], "--target", "class:cone", "--layout clutter"),
        (["--layout", "clutter", "--clutter-count", "3-6", "--target", "class:cone"], "--target", "class:cone", "box"),
        (["--layout", "single", "--target", "class:box"], "--target", "class:box", "--layout clutter"),
        (["--attempts", "0"], "--attempts", "0", "at least 1"),
        (["--grip-force", "-5"], "--grip-force", "-5", "positive"),
        (["--camera", "nope"], "--camera", "nope", "femto_w"),
        (["--light-scale", "-1"], "--light-scale", "-1", "zero or more"),
        (["--layout", "clutter", "--clutter-count", "5-12"], "--clutter-count", "12", "only 9 objects"),
    ],
)
def test_bad_flag_fails_fast_on_one_line(cli, work, tmp_path, args, flag, value, reason):
    out = tmp_path / "run"
    code, lines = run_cli(cli, args, out)
    assert code != 0
    assert len(lines) == 1, lines
    assert flag in lines[0] and value in lines[0] and reason in lines[0], lines[0]
    assert work.nothing, work  # refused before any work: no scene compiled, no attempt laid out
    assert not out.exists()


def test_misspelled_object_set_key_fails_fast_naming_the_file_and_the_key(cli, work, tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text(MISSPELLED_SET)
    out = tmp_path / "run"
    code, lines = run_cli(cli, ["--objects", str(path)], out)
    assert code != 0
    assert len(lines) == 1, lines
    assert str(path) in lines[0] and "familly" in lines[0] and "'box'" in lines[0] and "family" in lines[0]
    assert work.nothing, work
    assert not out.exists()


@pytest.mark.parametrize(
    "build, field, value",
    [
        (lambda: SceneConfig(robot="ur5"), "robot", "ur5"),
        (lambda: SceneConfig(layout="pile"), "layout", "pile"),
        (lambda: SceneConfig(light="E"), "light", "E"),
        (lambda: SceneConfig(light_scale=-0.5), "light_scale", "-0.5"),
        (lambda: SceneConfig(objects=""), "objects", "''"),
        (lambda: SceneConfig(clutter_count=0), "clutter_count", "0"),
        (lambda: SceneConfig(layout="clutter", clutter_count=6, clutter_max=5), "clutter_count", "6"),
        (lambda: SceneConfig(layout="clutter", target_rule="bogus"), "target_rule", "bogus"),
        (lambda: SceneConfig(layout="clutter", target_rule="class:"), "target_rule", "class:"),
        (lambda: SceneConfig(target_rule="topmost"), "target_rule", "topmost"),
        (lambda: SceneConfig(target_rule="class:box"), "target_rule", "class:box"),
        (lambda: SensorConfig(camera="nope"), "camera", "nope"),
        (lambda: SensorConfig(mount="ceiling"), "mount", "ceiling"),
        (lambda: SensorConfig(depth_noise="maybe"), "depth_noise", "maybe"),
        (lambda: SensorConfig(sensor_model="yes"), "sensor_model", "yes"),
        (lambda: SensorConfig(perturbations=(("fog", 0.1),)), "perturbations", "fog"),
        (lambda: SensorConfig(perturbations=(("gaussian_noise", 7.0),)), "perturbations", "7.0"),
        (lambda: ExecutionConfig(grip_force_n=-5.0), "grip_force_n", "-5.0"),
        (lambda: ExecutionConfig(grip_force_n=float("nan")), "grip_force_n", "nan"),
        (lambda: ExecutionConfig(lift_s="1"), "lift_s", "'1'"),
        (lambda: ExecutionConfig(ik_max_iters=0), "ik_max_iters", "0"),
        (lambda: ExecutionConfig(descend_waypoints=2.5), "descend_waypoints", "2.5"),
        (lambda: ExecutionConfig(min_opening_m=0.5), "min_opening_m", "0.5"),
        (lambda: ScoringConfig(hold_s=0.0), "hold_s", "0.0"),
        (lambda: ScoringConfig(lifted_min_m=0.2), "lifted_min_m", "0.2"),
        (lambda: AttemptConfig(scoring=ScoringConfig(lift_height_m=0.2)), "lift_height_m", "0.2"),
        (lambda: AttemptConfig(scene="primitives"), "scene", "primitives"),
        (lambda: dataclasses.replace(SceneConfig(), robot="ur5"), "robot", "ur5"),
    ],
)
def test_a_bad_config_from_python_names_the_field_and_the_value(build, field, value):
    with pytest.raises(SpecError) as info:
        build()
    assert info.value.field == field
    assert value in str(info.value) and f"'{field}'" in str(info.value)


def test_the_defaults_are_valid_and_round_trip_through_json():
    config = AttemptConfig(
        scene=SceneConfig(layout="clutter", target_rule="class:box", clutter_count=5, clutter_max=8),
        sensor=SensorConfig(camera="d435i", mount="wrist", perturbations=(("gaussian_noise", 0.05),)),
        execution=ExecutionConfig(grip_force_n=30.0),
    )
    for original in (AttemptConfig(), config):
        back = AttemptConfig.from_dict(json.loads(json.dumps(original.to_dict())))
        assert back == original and back.to_dict() == original.to_dict()
    assert config.scene.target == TargetRule("class", "box")


def test_from_dict_refuses_unknown_keys():
    data = AttemptConfig().to_dict()
    data["execution"]["grip_force"] = 30.0
    with pytest.raises(SpecError, match="grip_force"):
        AttemptConfig.from_dict(data)
    with pytest.raises(SpecError, match="physics"):
        AttemptConfig.from_dict({"physics": {}})


def test_target_rules_parse_once_into_a_typed_value():
    assert parse_target_rule("nearest_centre") == TargetRule("nearest_centre")
    assert parse_target_rule("topmost") == TargetRule("topmost")
    assert parse_target_rule("class:tape_roll") == TargetRule("class", "tape_roll")
    for text in ("nearest_centre", "topmost", "class:box"):
        assert str(parse_target_rule(text)) == text
    assert target_class("class:box") == "box" and target_class(TargetRule("topmost")) is None
    for bad in ("bogus", "class", "class:", "class:Box", "topmost:x", ""):
        with pytest.raises(SpecError, match="target_rule"):
            parse_target_rule(bad)


def test_a_class_target_is_checked_against_the_object_set():
    primitives = load_object_set("primitives")
    fine = AttemptConfig(scene=SceneConfig(layout="clutter", target_rule="class:box", clutter_max=8))
    check_against_objects(fine, primitives)
    cones = AttemptConfig(scene=SceneConfig(layout="clutter", target_rule="class:cone", clutter_max=8))
    with pytest.raises(SpecError) as info:
        validate_scene(cones)
    assert info.value.field == "target_rule" and info.value.value == "class:cone"
    assert "box, cylinder, sphere" in info.value.reason  # the families the set does have
    too_many = AttemptConfig(scene=SceneConfig(layout="clutter", clutter_max=len(primitives) + 1))
    with pytest.raises(SpecError, match="clutter_max"):
        check_against_objects(too_many, primitives)


def test_the_flags_come_from_the_config_fields():
    """No default typed twice: the flags' defaults give exactly the config's defaults."""
    args = build_parser().parse_args(["run", "--policy", "oracle"])
    assert config_from_flags(args) == AttemptConfig()
    for row in CONFIG_FLAGS:
        for name in row.fields:
            assert FLAG_OF[(row.config_class.__name__, name)] == row.flag
            field_default(row.config_class, name)  # every row names a real field
    args = build_parser().parse_args(["run", "--policy", "oracle", "--grip-force", "30", "--no-sensor-model"])
    config = config_from_flags(args)
    assert config.execution.grip_force_n == 30.0 and config.sensor.sensor_model is False
    args = build_parser().parse_args(["run", "--policy", "x", "--layout", "clutter", "--clutter-count", "4-7"])
    assert (config_from_flags(args).scene.clutter_count, config_from_flags(args).scene.clutter_max) == (4, 7)
