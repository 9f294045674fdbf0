"""Protocol files: the papers' experiments load, every mistake names file, field and value, flags override, the
attempt schedule (round robin as before, blocks of N per object), and run.json's protocol identity."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest

from graspsim.cli import build_parser, main, parse_args
from graspsim.commands.run import run_request
from graspsim.config import AttemptConfig, ExecutionConfig, SceneConfig, ScoringConfig, SensorConfig, validate_scene
from graspsim.errors import SpecError
from graspsim.paths import OBJECT_SETS_DIR, PROTOCOLS_DIR
from graspsim.policy import PolicyRef
from graspsim.protocol.protocol_file import ProtocolFileError, load_protocol, protocol_files
from graspsim.protocol.request import RunRequest
from graspsim.scene.scene import Scene

REPO = Path(__file__).resolve().parents[1]

TINY = """
name = "tiny"
seed = 3
attempts = 4
[scene]
objects = "primitives"
light = "B"
[execution]
grip_force_n = 30
"""
SECTIONS = {"scene": SceneConfig, "sensor": SensorConfig, "execution": ExecutionConfig, "scoring": ScoringConfig}


def _write(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _refusal(path: Path) -> SpecError:
    with pytest.raises(SpecError) as caught:
        load_protocol(path)
    return caught.value


# ---- the papers' experiments -----------------------------------------------------------------------------------


def test_every_shipped_protocol_loads_and_builds_every_cell():
    files = protocol_files()
    papers = {"bcmfn-ec66", "lahnet-lowlight", "hmisr-interference", "drgnet-target-class"}
    assert {f.stem for f in files} >= papers | {"ci-gate"}  # ci-gate: this repository's own physical gate
    for path in files:
        protocol = load_protocol(path)
        assert path.stem not in papers or (protocol.paper is not None and protocol.paper.title), path
        for light in protocol.lights:
            for perturbations in protocol.perturbation_sets:
                config = protocol.config(light=light, perturbations=perturbations)
                assert config.scene.light == light and config.sensor.perturbations == perturbations
                validate_scene(config)


def _shipped(name: str):
    return load_protocol(PROTOCOLS_DIR / f"{name}.toml")


def test_the_papers_protocols_say_what_the_papers_did():
    bcmfn = _shipped("bcmfn-ec66")
    assert (bcmfn.attempts, bcmfn.base.scene.robot, bcmfn.base.sensor.camera) == (200, "ec66", "femto_w")
    figure = bcmfn.paper_result
    assert (figure["successes"], figure["attempts"], figure["rate"]) == (189, 200, 0.945)
    lahnet = _shipped("lahnet-lowlight")
    scene = lahnet.base.scene
    assert (scene.schedule, scene.attempts_per_object, len(scene.object_ids), lahnet.attempts) == (
        "blocks",
        10,
        20,
        200,
    )
    assert lahnet.lights == ("normal", "A", "B", "C", "D") and lahnet.base.sensor.mount == "wrist"
    assert lahnet.paper_result["lahnet"]["rate"] == 0.955 and lahnet.paper_result["ggcnn"]["rate"] == 0.845
    hmisr = _shipped("hmisr-interference")
    alone = {s[0] for s in hmisr.perturbation_sets if s}
    assert alone == {
        ("gaussian_blur", 10),
        ("gaussian_noise", 0.02),
        ("brightness", 0.2),
        ("salt_pepper", 0.04),
        ("gridmask", 3),
    }
    drgnet = _shipped("drgnet-target-class")
    assert (drgnet.base.scene.robot, drgnet.base.sensor.camera, drgnet.base.scene.target_rule) == (
        "kinova",
        "kinect_v2",
        "class:bottle",
    )


# ---- the loader's refusals: each names the file, the dotted field and the value -------------------------------


@pytest.mark.parametrize(
    "body, field, value",
    [
        ('name = "x"\nseed = 0\nattempts = 1\nattempt = 3\n', "attempt", "3"),  # an unknown top-level key
        ('name = "x"\nseed = 0\nattempts = 1\n[scene]\nlihgt = "A"\n', "scene.lihgt", "'A'"),  # an unknown field
        ('name = "x"\nseed = 0\nattempts = 1\n[scene]\nlight = "Z"\n', "scene.light", "'Z'"),  # a bad value
        ('name = "x"\nseed = 0\nattempts = 1\n[execution]\ngrip_force_n = -4\n', "execution.grip_force_n", "-4"),
        ('name = "x"\nseed = 0\nattempts = 1\n[scoring]\nlift_height_m = 0.2\n', "scoring.lift_height_m", "0.2"),
        ('name = "x"\nseed = 0\nattempts = 1\n[scene]\nobject_ids = ["nope"]\n', "scene.object_ids", "'nope'"),
        ('name = "x"\nseed = 0\nattempts = 1\n[scene]\nobjects = "no_such_set"\n', "scene.objects", "no_such_set"),
        ('name = "x"\nseed = 0\nattempts = 0\n', "attempts", "0"),
        ('name = "x"\nseed = 0\nattempts = 1\nlights = ["A", "E"]\n', "lights.1", "'E'"),
        ('name = "x"\nseed = 0\nattempts = 1\nperturbation_sets = [["fog=1"]]\n', "perturbation_sets.0.0", "fog=1"),
        ('name = "x"\nseed = 0\nattempts = 1\n[paper_result]\nsuccesses = 9\nattempts = 5\n', "paper_result", "9"),
        ('name = "x"\nseed = 0\n', "attempts", "None"),  # a required key left out
    ],
)
def test_a_mistake_names_the_file_the_field_and_the_value(tmp_path, body, field, value):
    path = _write(tmp_path, body)
    error = _refusal(path)
    assert error.source == str(path) and field in error.field, error
    assert str(path) in str(error) and field in str(error) and value in str(error), error


def test_a_misspelt_field_says_which_it_meant(tmp_path):
    error = _refusal(_write(tmp_path, 'name = "x"\nseed = 0\nattempts = 1\n[scene]\nlihgt = "A"\n'))
    assert "did you mean 'light'" in error.reason


def test_a_bare_name_is_a_shipped_protocol_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    by_name = load_protocol("ci-gate")
    assert by_name.sha256 == load_protocol(PROTOCOLS_DIR / "ci-gate.toml").sha256
    assert by_name.identity()["file"] == "graspsim/assets/protocols/ci-gate.toml"  # the same in a wheel
    assert load_protocol("ci-gate.toml").sha256 == by_name.sha256
    (tmp_path / "ci-gate.toml").write_text(TINY)  # a file of that name here is the user's, not the shipped one
    assert load_protocol("ci-gate.toml").name == "tiny"
    with pytest.raises(ProtocolFileError) as caught:
        load_protocol("ci-gat", flag="--protocol")
    assert "did you mean 'ci-gate'?" in str(caught.value) and "bcmfn-ec66" in str(caught.value)


def test_a_missing_or_unreadable_file_is_named(tmp_path):
    missing = tmp_path / "nowhere.toml"
    with pytest.raises(ProtocolFileError) as caught:
        load_protocol(missing)
    assert str(missing) in str(caught.value) and "no such protocol file" in str(caught.value)
    with pytest.raises(ProtocolFileError, match="cannot be read"):
        load_protocol(tmp_path)  # a folder
    with pytest.raises(SpecError, match="not valid TOML"):
        load_protocol(_write(tmp_path, "name = \n"))
    with pytest.raises(ProtocolFileError) as caught:
        load_protocol(missing, flag="--protocol")
    assert caught.value.field == "--protocol" and caught.value.value == str(missing)


def test_an_object_set_path_is_read_beside_the_protocol(tmp_path, monkeypatch):
    (tmp_path / "sets").mkdir()
    shutil.copy(OBJECT_SETS_DIR / "primitives.toml", tmp_path / "sets" / "mine.toml")
    path = _write(tmp_path, 'name = "x"\nseed = 0\nattempts = 1\n[scene]\nobjects = "sets/mine.toml"\n')
    monkeypatch.chdir(OBJECT_SETS_DIR)  # anywhere but the protocol's folder
    protocol = load_protocol(path)
    assert Path(protocol.base.scene.objects) == (tmp_path / "sets" / "mine.toml").resolve()
    assert load_protocol(_write(tmp_path, TINY)).base.scene.objects == "primitives"  # a name: a set in scenes/


# ---- what a protocol resolves to -------------------------------------------------------------------------------


def test_resolved_holds_every_field_and_the_hash_follows_it(tmp_path):
    protocol = load_protocol(_write(tmp_path, TINY))
    resolved = protocol.resolved()
    for section, cls in SECTIONS.items():
        assert set(resolved[section]) == {f for f in cls.__dataclass_fields__}, section
    assert resolved["execution"]["grip_force_n"] == 30.0 and resolved["scene"]["light"] == "B"
    assert (resolved["seed"], resolved["attempts"], resolved["lights"]) == (3, 4, ["B"])
    same = load_protocol(_write(tmp_path, TINY.replace("grip_force_n = 30", "grip_force_n = 30.0"), "q.toml"))
    assert same.sha256 == protocol.sha256  # 30 and 30.0 are one value
    other = load_protocol(_write(tmp_path, TINY.replace("30", "31"), "r.toml"))
    assert other.sha256 != protocol.sha256
    identity = protocol.identity()
    assert identity["name"] == "tiny" and identity["sha256"] == protocol.sha256 and identity["overrides"] == {}
    assert identity["file"] == str(tmp_path / "p.toml")


def test_the_first_light_is_the_run_s_light_unless_the_scene_names_one(tmp_path):
    body = 'name = "x"\nseed = 0\nattempts = 1\nlights = ["C", "D"]\n'
    assert load_protocol(_write(tmp_path, body)).config().scene.light == "C"
    named = load_protocol(_write(tmp_path, body + '[scene]\nlight = "A"\n', "q.toml"))
    assert named.config().scene.light == "A" and named.lights == ("C", "D")
    cell = named.config(light="D", perturbations=["gaussian_noise=0.01", ("brightness", 0.1)])
    assert cell.scene.light == "D" and cell.sensor.perturbations == (("gaussian_noise", 0.01), ("brightness", 0.1))
    with pytest.raises(SpecError, match="scene.light"):
        named.config(light="E")


def test_overrides_replace_fields_and_are_checked(tmp_path):
    protocol = load_protocol(_write(tmp_path, TINY))
    changed = protocol.with_overrides({"scene.light": "normal", "seed": 7, "execution.grip_force_n": 50})
    assert changed.config().scene.light == "normal" and changed.seed == 7
    assert changed.config().execution.grip_force_n == 50.0 and changed.config().scene.objects == "primitives"
    assert protocol.config().scene.light == "B" and protocol.seed == 3  # the original is untouched
    assert changed.sha256 != protocol.sha256
    assert changed.identity()["overrides"] == {"seed": 7, "scene.light": "normal", "execution.grip_force_n": 50}
    with pytest.raises(SpecError) as caught:
        protocol.with_overrides({"scene.light": "Z"}, source="command line")
    assert (caught.value.source, caught.value.field, caught.value.value) == ("command line", "scene.light", "Z")
    with pytest.raises(SpecError, match="not a protocol field"):
        protocol.with_overrides({"light": "A"})
    blocks = load_protocol(
        _write(
            tmp_path, TINY.replace("[execution]", "schedule = 'blocks'\nattempts_per_object = 2\n[execution]"), "b.toml"
        )
    )
    with pytest.raises(SpecError) as caught:  # the refusal is about the file's field, which names the file
        blocks.with_overrides({"scene.schedule": "round_robin"}, source="command line")
    assert caught.value.source == str(tmp_path / "b.toml") and caught.value.field == "scene.attempts_per_object"


def test_typed_flags_override_the_file_and_untyped_ones_do_not(tmp_path):
    path = _write(tmp_path, TINY)

    def request(*flags: str) -> RunRequest:
        return run_request(parse_args(build_parser(), ["run", "--policy", "oracle", *flags]))

    from_file = request("--protocol", str(path))
    assert (from_file.config.scene.light, from_file.seed, from_file.attempts) == ("B", 3, 4)
    assert from_file.config.execution.grip_force_n == 30.0 and from_file.protocol_name == "tiny"
    typed = request("--protocol", str(path), "--light", "normal", "--seed", "0", "--attempts", "9")
    assert (typed.config.scene.light, typed.seed, typed.attempts) == ("normal", 0, 9)  # typed at their defaults
    assert typed.protocol["attempts"] == 4  # a run's count is not a protocol override: it may grow on resume
    assert typed.config.execution.grip_force_n == 30.0
    plain = request()
    assert plain == RunRequest(AttemptConfig(), PolicyRef("oracle"), 200, 0)  # no protocol: as ever
    with pytest.raises(SpecError) as caught:
        request("--protocol", str(path), "--lift-height", "0.5")
    assert caught.value.field == "--lift-height" and caught.value.source == "command line"


@pytest.mark.slow  # a run, then its resume
def test_run_writes_the_resolved_protocol_and_resumes(tmp_path, capsys):
    path = _write(tmp_path, TINY.replace('light = "B"', 'light = "normal"'))
    out = tmp_path / "run"
    argv = ["run", "--protocol", str(path), "--policy", "oracle", "--attempts", "2", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    identity = json.loads((out / "run.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert identity["protocol"]["name"] == "tiny" and identity["protocol"]["sha256"] == load_protocol(path).sha256
    assert identity["protocol"]["execution"]["grip_force_n"] == 30.0 and identity["seed"] == 3
    assert summary["protocol"] == identity["protocol"] and summary["attempts"] == 2
    argv[argv.index("2")] = "3"
    assert main(argv) == 0  # the same protocol, grown
    assert len((out / "attempts.jsonl").read_text().splitlines()) == 3
    assert main(["show", str(out), "--index", "2", "--out", str(tmp_path / "a.png")]) == 0
    assert "(as in the journal)" in capsys.readouterr().out


# ---- the attempt schedule --------------------------------------------------------------------------------------


def _object_for(scene_config: SceneConfig, n: int, index: int) -> int:
    fake = SimpleNamespace(config=SimpleNamespace(scene=scene_config), objects=[None] * n)
    return Scene.object_for_index(fake, index)  # type: ignore[arg-type]


def test_blocks_give_runs_of_n_and_round_robin_is_unchanged(ec66_rig):
    blocks = SceneConfig(schedule="blocks", attempts_per_object=10)
    order = [_object_for(blocks, 20, i) for i in range(210)]
    assert order[:200] == [k for k in range(20) for _ in range(10)] and order[200:] == [0] * 10
    n = len(ec66_rig.scene.objects)
    assert [ec66_rig.scene.object_for_index(i) for i in range(2 * n + 1)] == [i % n for i in range(2 * n + 1)]


def test_a_chosen_subset_in_blocks_on_a_real_scene():
    from graspsim.protocol.rig import Rig

    ids = ("box_long_120x40x50", "box_cube_45")
    config = AttemptConfig(scene=SceneConfig(object_ids=ids, schedule="blocks", attempts_per_object=2))
    rig = Rig(config)
    assert [o.id for o in rig.scene.objects] == list(ids)  # only these, in this order
    assert [rig.reset(0, i).target.object_id for i in range(5)] == [ids[0], ids[0], ids[1], ids[1], ids[0]]


@pytest.mark.parametrize(
    "fields, field",
    [
        ({"schedule": "blocks"}, "attempts_per_object"),
        ({"attempts_per_object": 10}, "attempts_per_object"),
        ({"schedule": "blocks", "attempts_per_object": 2, "layout": "clutter"}, "schedule"),
        ({"object_ids": ("a", "a")}, "object_ids"),
        ({"attempts_per_object": 0, "schedule": "blocks"}, "attempts_per_object"),
    ],
)
def test_a_schedule_that_cannot_work_is_refused(fields, field):
    with pytest.raises(SpecError) as caught:
        SceneConfig(**fields)
    assert caught.value.field == field


def test_an_id_the_set_lacks_or_a_pile_too_big_for_the_subset_is_refused():
    with pytest.raises(SpecError, match="box_cube_4"):
        validate_scene(AttemptConfig(scene=SceneConfig(object_ids=("box_cube_4",))))
    pile = SceneConfig(
        object_ids=("box_cube_45", "box_flat_80x50x25"), layout="clutter", clutter_count=2, clutter_max=3
    )
    with pytest.raises(SpecError, match="clutter_max"):
        validate_scene(AttemptConfig(scene=pile))


# ---- run.json ---------------------------------------------------------------------------------------------------


def test_run_json_of_older_runs_still_matches_and_reads_back(tmp_path):
    request = RunRequest(AttemptConfig(), PolicyRef("oracle"), 5, 0)
    identity = request.identity_json()
    assert "schedule" not in identity["config"]["scene"] and "policy_timeout_s" not in identity["config"]["execution"]
    assert identity["protocol"] == "adhoc" and RunRequest.from_identity(identity) == request
    blocks = RunRequest(
        AttemptConfig(scene=SceneConfig(schedule="blocks", attempts_per_object=3)), PolicyRef("oracle"), 5, 0
    )
    assert blocks.identity_json()["config"]["scene"]["attempts_per_object"] == 3  # off its default: recorded
    assert RunRequest.from_identity(blocks.identity_json()) == blocks
    protocol = load_protocol(_write(tmp_path, TINY)).request(PolicyRef("oracle"), attempts=2)
    assert RunRequest.from_identity(protocol.identity_json()) == protocol


def test_the_docs_name_every_field_and_their_example_loads(tmp_path):
    text = (REPO / "docs" / "protocols.md").read_text()
    for section, cls in SECTIONS.items():
        for name in cls.__dataclass_fields__:
            assert f"| `{name}` |" in text, f"docs/protocols.md: [{section}] {name} is not described"
    example = text.split("```toml\n")[-1].split("```")[0]
    protocol = load_protocol(_write(tmp_path, example))
    assert protocol.base.scoring.hold_s == 3.0 and len(protocol.perturbation_sets) == 3
