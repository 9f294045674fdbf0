"""The command line: listing, bad input with clear errors, a user's policy file, the attempt strip."""

import json
import re
import textwrap

import cv2
import pytest

from graspsim.cli import main
from graspsim.config import ExecutionConfig, SceneConfig, ScoringConfig, SensorConfig
from graspsim.errors import SpecError
from graspsim.scene.objects import load_object_set
from graspsim.scoring import CATEGORIES

PHYSICAL_OUTCOMES = set(CATEGORIES) - {"error", "policy_error", "invalid_prediction"}


def test_policies_json(capsys):
    assert main(["policies", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    names = {r["name"] for r in rows}
    assert {"oracle", "random"} <= names
    for r in rows:
        assert set(r) >= {"name", "inputs", "parameters", "checkpoint", "paper"}


def test_unknown_object_set_is_a_clear_error(capsys, tmp_path):
    assert main(["run", "--policy", "oracle", "--objects", "nope", "--attempts", "1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "objects" in err


def test_unloadable_policy_fails_before_any_attempt(capsys, tmp_path):
    assert main(["run", "--policy", "no_such_module:make", "--attempts", "1", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "no_such_module" in err
    assert "attempt" not in err.split("graspsim: error")[0]  # no progress bar drawn for a run that never starts
    assert not (tmp_path / "r" / "attempts.jsonl").exists()


@pytest.mark.parametrize(
    "body, field, value",
    [
        ('[[objects]]\nid = "a"\nfamily = "box"\nparams = { x = 0.02, y = -0.01, z = 0.02 }\n', "params.y", "-0.01"),
        ('[[objects]]\nid = "a"\nfamily = "cone"\nparams = { r = 0.02 }\n', "family", "cone"),
        (
            '[[objects]]\nid = "a"\nfamily = "box"\nparams = { x = 0.02, y = 0.02, z = 0.02 }\ncolour = 1\n',
            "objects.0.colour",
            "1",
        ),
        (
            '[[objects]]\nid = "a"\nfamilly = "box"\nparams = { x = 0.02, y = 0.02, z = 0.02 }\n',
            "objects.0.familly",
            "box",
        ),
        (
            '[[objects]]\nid = "a"\nfamily = "box"\nparams = { x = 0.02, y = 0.02, z = 0.02 }\ndensity = [900, 300]\n',
            "objects.0.density",
            "900",
        ),
        (
            '[[objects]]\nid = "a"\nfamily = "mug"\nparams = { radius = 0.04, height = 0.09, wall = 0.005, h = 1 }\n',
            "params.h",
            "1",
        ),
    ],
)
def test_bad_object_set_names_file_field_and_value(tmp_path, body, field, value):
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\n' + body)
    with pytest.raises(SpecError) as info:
        load_object_set(str(path))
    message = str(info.value)
    assert str(path) in message and field in message and value in message


def test_user_policy_file_runs(tmp_path, capsys):
    """A minimal policy file written outside the repository runs through `graspsim run` (the README's own example
    is run by tests/test_readme_policy.py)."""
    policy = tmp_path / "my_policy.py"
    policy.write_text(
        textwrap.dedent(
            """
        import numpy as np
        from graspsim import GraspPrediction, Observation

        class CentreOfNearestBlob:
            name = "nearest-blob"

            def predict(self, obs: Observation) -> GraspPrediction:
                depth = obs.depth
                table = np.median(depth[depth > 0])
                v, u = np.nonzero((depth > 0) & (depth < table - 0.01))
                if len(u) == 0:
                    return GraspPrediction(obs.width / 2, obs.height / 2, 0.0, 30.0)
                return GraspPrediction(float(u.mean()), float(v.mean()), 0.0, 60.0, quality=1.0)

        def make_policy():
            return CentreOfNearestBlob()
        """
        )
    )
    out = tmp_path / "run"
    code = main(["run", "--policy", f"{policy}:make_policy", "--attempts", "2", "--out", str(out), "--quiet"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["attempts"] == 2
    assert sum(summary["outcomes"].values()) == 2
    # the policy ran and its grasps were executed and judged: no attempt crashed or was refused
    for line in (out / "attempts.jsonl").read_text().splitlines():
        record = json.loads(line)
        assert record["outcome"]["category"] in PHYSICAL_OUTCOMES, record["error"]


def test_oracle_run_succeeds(tmp_path):
    """A run whose attempts all end in `error` must not pass: the oracle grasps both objects."""
    out = tmp_path / "oracle"
    assert main(["run", "--policy", "oracle", "--attempts", "2", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcomes"]["success"] == 2, summary["outcomes"]


def test_help_shows_the_config_defaults(capsys):
    """The flags' defaults are the dataclass fields' own (one place), and `--help` says them."""
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"force each jaw presses the object with, N (default: {ExecutionConfig().grip_force_n})" in text
    assert f"success hold time, s (default: {ScoringConfig().hold_s})" in text
    assert f"(default: {SceneConfig().clutter_count}-{SceneConfig().clutter_max})" in text
    assert f"(default: {SceneConfig().target_rule})" in text and f"(default: {SensorConfig().camera})" in text


@pytest.mark.slow  # an attempt rendered into a strip
def test_show_writes_a_strip(tmp_path):
    out = tmp_path / "strip.png"
    assert main(["show", "--robot", "ec66", "--seed", "0", "--index", "1", "--out", str(out)]) == 0
    image = cv2.imread(str(out))
    assert image is not None and image.shape[1] >= 5 * 400  # five frames side by side


def test_run_takes_light_and_perturbations(tmp_path):
    out = tmp_path / "dark"
    args = [
        "run",
        "--policy",
        "oracle",
        "--attempts",
        "1",
        "--light",
        "C",
        "--perturb",
        "gaussian_noise=0.05",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(args) == 0
    record = json.loads((out / "attempts.jsonl").read_text().splitlines()[0])
    assert record["scenario"]["light"] == "C"
    assert record["scenario"]["perturbations"] == [["gaussian_noise", 0.05]]
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["per_light"]) == ["C"]


def test_render_command(tmp_path, capsys):
    assert main(["render", "--robot", "ec66", "--seed", "0", "--lights", "normal,D", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "sheet.png").exists() and (tmp_path / "depth_D.npy").exists()
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:  # argparse refuses it, naming the flag and the level
        main(["render", "--lights", "normal,Z", "--out", str(tmp_path)])
    assert info.value.code == 2 and "--lights" in capsys.readouterr().err


@pytest.mark.slow  # a clutter run
def test_oracle_mask_flag_reaches_a_target_class_run(tmp_path):
    """`--oracle-mask` becomes the policy's oracle_mask argument; the class protocol records its class."""
    out = tmp_path / "boxes"
    args = [
        "run",
        "--policy",
        "graspsim_policies.networks.factories:untrained_policy",
        "--policy-arg",
        "name=drgnet",
        "--oracle-mask",
        "--objects",
        "primitives",
        "--layout",
        "clutter",
        "--clutter-count",
        "5-8",
        "--target",
        "class:box",
        "--attempts",
        "1",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(args) == 0
    record = json.loads((out / "attempts.jsonl").read_text().splitlines()[0])
    assert record["outcome"]["category"] not in ("error", "policy_error", "invalid_prediction"), record["error"]
    assert record["scenario"]["target"].startswith("box_")


def test_oracle_mask_on_a_map_network_is_refused(capsys):
    args = ["run", "--policy", "graspsim_policies.networks.factories:untrained_policy", "--policy-arg", "name=hmisr"]
    assert main([*args, "--oracle-mask", "--attempts", "1", "--quiet"]) != 0
    assert "oracle-mask" in capsys.readouterr().err


def _subparsers():
    from graspsim.cli import build_parser

    parser = build_parser()
    return parser, parser._subparsers._group_actions[0].choices


def test_every_flag_of_every_command_has_a_help_sentence_and_a_default():
    import argparse

    parser, commands = _subparsers()
    nested = [
        (f"{name} {sub}", parser_)
        for name, command in commands.items()
        for action in command._actions
        if isinstance(action, argparse._SubParsersAction)
        for sub, parser_ in action.choices.items()
    ]
    assert {"dataset generate", "dataset agreement"} <= {name for name, _ in nested}
    for name, command in [("graspsim", parser), *commands.items(), *nested]:
        formatter = command._get_formatter()
        for action in command._actions:
            assert action.help and action.help.strip(), f"{name} {action.option_strings or action.dest}: no help"
            if action.option_strings and not isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
                text = formatter._get_help_string(action)
                said = "default" in text.lower() or (action.required and "(required)" in text)
                assert said, f"{name} {action.option_strings[0]}: no default in {text!r}"


def test_help_text_a_user_needs(capsys):
    from graspsim.cli import COMMANDS

    _, commands = _subparsers()
    assert {name for name, _ in COMMANDS} == set(commands)
    with pytest.raises(SystemExit):
        main(["--help"])
    top = capsys.readouterr().out
    for name in commands:
        assert f"\n  {name} " in top, name  # the description lists every command
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "TorchScript .pt" in text and "torch.export .pt2" in text
    for flag, default in (("--attempts", 200), ("--seed", 0), ("--workers", 1)):
        assert re.search(rf"{flag} \S+ [^-]+\(default: {default}\)", text), flag
    with pytest.raises(SystemExit):
        main(["render", "--help"])
    render = capsys.readouterr().out
    assert "--lights" in render and "--light " not in render and "--grip-force" not in render
