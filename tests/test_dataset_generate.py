"""`graspsim dataset generate`: scenes are attempts (s, i), labelled by floating trials, written whole or not at
all, resumable, and split by object and by image as the manifest says."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from graspsim.atomic import FolderHeldError
from graspsim.cli import main
from graspsim.config import AttemptConfig, SceneConfig
from graspsim.dataset.generate import GenerateRequest, SceneLabeller, generate, image_split, object_split
from graspsim.dataset.store import Dataset, decode_depth, encode_depth, held, rectangles, scene_dir
from graspsim.errors import SpecError
from graspsim.protocol.rig import Rig

CONFIG = AttemptConfig(scene=SceneConfig(objects="primitives"))


def _request(scenes: int = 2, **kw: object) -> GenerateRequest:
    kw.setdefault("lights", ("normal", "D"))
    return GenerateRequest(CONFIG, scenes=scenes, candidates=3, negatives=2, **kw)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ds")
    generate(_request(), out)
    return out


@pytest.mark.slow  # generated: a dataset generated
def test_a_scene_holds_its_images_and_labelled_grasps(generated: Path) -> None:
    ds = Dataset.open(generated)
    assert ds.scenes() == [0, 1] and ds.lights == ("normal", "D")
    labels = ds.labels(0)
    assert labels["target"] == labels["objects"][0]["object_id"]
    kinds = {g["kind"] for g in labels["grasps"]}
    assert "antipodal" in kinds and kinds & {"turned", "shifted", "narrow"}
    assert any(g["success"] for g in labels["grasps"]) and rectangles(labels)
    normal, dark = ds.rgb(0, "normal"), ds.rgb(0, "D")
    assert normal.shape == (labels["camera"]["height"], labels["camera"]["width"], 3)
    assert dark.mean() < 0.5 * normal.mean()  # the flashlight-only level at 12 %
    mask = ds.mask(0)
    assert (mask == labels["objects"][0]["instance"]).sum() > 100  # the object is in view, under its id
    for g in labels["grasps"]:  # every rectangle's centre lies on the object or right beside it
        r = g["rectangle"]
        if g["kind"] == "antipodal":
            window = mask[int(r["v"]) - 3 : int(r["v"]) + 4, int(r["u"]) - 3 : int(r["u"]) + 4]
            assert (window == labels["objects"][0]["instance"]).any(), g


@pytest.mark.slow  # generated
def test_scenes_are_the_rigs_attempts_and_depth_survives_the_png(generated: Path) -> None:
    """Scene i is attempt (seed, i): the stored depth is what the Rig observes (to the 0.1 mm unit)."""
    ds = Dataset.open(generated)
    obs = Rig(CONFIG).observe(0, 1, frozenset({"depth"}))
    assert np.abs(ds.depth(1) - obs.depth).max() <= 0.5e-4 + 1e-7
    assert np.array_equal(decode_depth(encode_depth(obs.depth)), ds.depth(1))
    assert ds.labels(1)["target"] == Rig(CONFIG).reset(0, 1).target.object_id


@pytest.mark.slow  # generated, and scenes generated again
def test_labels_depend_on_the_scene_only(generated: Path) -> None:
    again = SceneLabeller(_request(scenes=2)).label(0, 1)[2]
    stored = Dataset.open(generated).labels(1)
    assert {**again, "timing": None} == {**stored, "timing": None}


@pytest.mark.slow  # a dataset generated again
def test_an_interrupted_run_resumes_and_a_different_one_is_refused(generated: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    out.mkdir()
    for name in ("manifest.json",):
        (out / name).write_text((generated / name).read_text())
    first = scene_dir(generated, 0)
    target = scene_dir(out, 0)
    target.mkdir(parents=True)
    for f in first.iterdir():
        target.joinpath(f.name).write_bytes(f.read_bytes())
    (scene_dir(out, 1)).mkdir()
    (scene_dir(out, 1) / "rgb_normal.png").write_bytes(b"half a file")  # killed mid-scene: no labels.json
    report = generate(_request(), out)
    assert (report.skipped, report.written) == (1, 1)
    resumed, whole = (Dataset.open(root).labels(1) for root in (out, generated))
    assert {**resumed, "timing": None} == {**whole, "timing": None}
    with pytest.raises(SpecError, match="lights"):
        generate(_request(lights=("normal",)), out)


def test_splits_hold_out_every_larger_family_and_stay_put_when_extended() -> None:
    objects = [(f"mug_{i}", "mug") for i in range(5)] + [("ball", "sphere"), ("box_a", "box"), ("box_b", "box")]
    split = object_split(objects, 0, 0.2)
    assert len([i for i in split["test"] if i.startswith("mug")]) == 1
    assert "ball" in split["train"] and set(split["train"]).isdisjoint(split["test"])
    small, large = image_split(50, 0, 0.2), image_split(80, 0, 0.2)
    assert set(small["test"]) == {i for i in large["test"] if i < 50}
    assert 5 <= len(large["test"]) <= 28


def test_the_command_writes_a_dataset_and_refuses_a_bad_flag(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "cli"
    args = ["dataset", "generate", "--objects", "primitives", "--scenes", "1", "--candidates", "2"]
    assert main([*args, "--negatives", "1", "--workers", "1", "--quiet", "--out", str(out)]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["settings"]["scenes"] == 1 and manifest["lights"] == ["normal"]
    assert manifest["command"].startswith("graspsim ")
    assert main([*args, "--test-fraction", "1.5", "--out", str(tmp_path / "c")]) == 2
    assert "--test-fraction" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # a run's single light level means nothing here: --lights
        main([*args, "--light", "D", "--out", str(tmp_path / "c")])


@pytest.mark.slow  # a clutter dataset generated
def test_a_clutter_scene_labels_every_object_on_the_desk_in_the_whole_pile(tmp_path: Path) -> None:
    config = AttemptConfig(scene=SceneConfig(objects="primitives", layout="clutter", clutter_count=3, clutter_max=3))
    request = GenerateRequest(config, scenes=1, candidates=2, negatives=1)
    generate(request, tmp_path)
    labels = Dataset.open(tmp_path).labels(0)
    assert len(labels["objects"]) == 3
    labelled = {g["object_id"] for g in labels["grasps"]}
    assert len(labelled) >= 2 and labelled <= {o["object_id"] for o in labels["objects"]}
    assert any(g["success"] for g in labels["grasps"])
    assert all(g["category"] != "sim_unstable" for g in labels["grasps"])


def test_a_dataset_folder_held_by_another_generator_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    with held(out), pytest.raises(FolderHeldError, match="dataset directory"):  # one lock per folder, per holder
        generate(_request(scenes=1), out)
    assert not (out / "manifest.json").exists()
