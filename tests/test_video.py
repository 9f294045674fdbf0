"""Videos of attempts: `graspsim run --video K`, `graspsim show --video FILE.mp4`.

Filming re-runs an attempt with a frame rendered every N physics steps; the record must be the run's own (the
renderer only reads MjData), the MP4 must read back with the frames the simulated time asks for, and the
choice of attempts must follow its rule (half failures, spread over categories, evenly over the run).
"""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v2 as imageio
import pytest
import torch

from graspsim.cli import main
from graspsim.config import AttemptConfig, SceneConfig, SensorConfig
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.rig import Rig
from graspsim.report.video import END_CARD_S, VIDEO_FPS, choose_attempts, evenly
from graspsim.studies.video_capture import VideoSettings, _Camera, film_attempt

TIMESTEP = 0.002  # the tabletop's physics step


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


def _without_timings(record: dict) -> dict:
    return json.loads(json.dumps({k: v for k, v in record.items() if k != "timings"}))


def _expected_frames(record: dict, speed: float) -> int:
    """The settled scene, a frame every speed/fps seconds of the attempt's physics after it, the outcome card."""
    every = max(1, round(speed / (VIDEO_FPS * TIMESTEP)))
    steps = sum(n for phase, n in record["physics"].items() if phase != "reset")
    return 1 + steps // every + round(END_CARD_S * VIDEO_FPS)


def _read(path: Path) -> tuple[int, tuple[int, int]]:
    reader = imageio.get_reader(str(path))
    try:
        return reader.count_frames(), tuple(reader.get_meta_data()["size"])
    finally:
        reader.close()


@pytest.mark.slow  # two attempts per mount, filmed and not
@pytest.mark.parametrize("mount", ["fixed", "wrist"])
def test_filming_changes_no_physics(mount, tmp_path):
    """The same attempt with and without video capture: the same record (outcome, every measurement, the
    physics steps per phase), and the same state after it; a wrist camera's observation move is filmed too."""
    sensor = SensorConfig(camera="d435i", mount="wrist") if mount == "wrist" else SensorConfig()
    rig = Rig(AttemptConfig(scene=SceneConfig(objects="primitives"), sensor=sensor))
    policy = load_policy(PolicyRef("oracle"))
    plain = run_attempt(rig, policy, 0, 1)
    state, velocity = rig.scene.data.qpos.copy(), rig.scene.data.qvel.copy()
    filmed = film_attempt(rig, policy, 0, 1, tmp_path / "a.mp4", VideoSettings(speed=8.0))
    assert _without_timings(filmed.record) == _without_timings(plain)
    assert (rig.scene.data.qpos == state).all() and (rig.scene.data.qvel == velocity).all()
    assert not hasattr(rig.executor, "step_hook")  # the hook is an argument of the video's attempt alone
    assert filmed.stats.frames == _read(tmp_path / "a.mp4")[0]
    if mount == "fixed":
        assert filmed.stats.frames == _expected_frames(plain, 8.0)
    else:  # the arm's move to the observation pose, before the policy looks, is not in the record's physics
        assert filmed.stats.frames > _expected_frames(plain, 8.0)
    assert [name for name, _ in filmed.strip_frames][0] == "before" and filmed.policy_view is not None


@pytest.mark.slow  # a run, its films, and show's
def test_run_films_chosen_attempts_and_show_films_one(tmp_path, capsys):
    """`run --video 1` writes RUN_DIR/videos/attempt-SEED-INDEX-CATEGORY.mp4 readable with the expected frame
    count and size; running again keeps it; `show RUN_DIR --video` films the same attempt, as in the journal."""
    out = tmp_path / "run"
    argv = ["run", "--policy", "oracle", "--objects", "primitives", "--attempts", "2", "--out", str(out)]
    assert main([*argv, "--quiet", "--video", "1"]) == 0
    journal = {r["index"]: r for r in map(json.loads, (out / "attempts.jsonl").read_text().splitlines())}
    (video,) = sorted((out / "videos").iterdir())
    index = choose_attempts(list(journal.values()), 1)[0]
    record = journal[index]
    assert video.name == f"attempt-0-{index}-{record['outcome']['category']}.mp4"
    frames, size = _read(video)
    assert frames == _expected_frames(record, 1.0) and size == (848, 432)
    written = video.stat().st_mtime_ns
    capsys.readouterr()
    assert main([*argv, "--video", "1"]) == 0
    assert f"video: {video} (kept)" in capsys.readouterr().out and video.stat().st_mtime_ns == written

    one = tmp_path / "one.mp4"
    assert main(["show", str(out), "--index", str(index), "--video", str(one), "--video-speed", "4"]) == 0
    said = capsys.readouterr().out
    assert said.startswith(f"{one}: attempt {index}") and "(as in the journal)" in said
    assert _read(one)[0] == _expected_frames(record, 4.0)
    assert not list(out.glob("*.png"))  # with --video, no strip unless --out asks for one


@pytest.mark.parametrize(
    "argv, flag, value",
    [
        (["show", "--video", "out.gif"], "--video", "out.gif"),
        (["show", "--out", "OUT/a.png", "--video", "clip"], "--video", "clip"),
        (["show", "--video", "a_file/clip.mp4"], "--video", "a_file/clip.mp4"),
        (["run", "--policy", "oracle", "--out", "OUT", "--video", "-1"], "--video", "-1"),
        (["run", "--policy", "oracle", "--out", "OUT", "--video", "2.5"], "--video", "2.5"),
        (["show", "--video", "x.mp4", "--video-speed", "0"], "--video-speed", "0"),
        (["run", "--policy", "oracle", "--out", "OUT", "--video", "1", "--video-speed", "nan"], "--video-speed", "nan"),
    ],
)
def test_bad_video_values_are_one_line(argv, flag, value, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("not a folder")
    argv = [a.replace("OUT", str(tmp_path / "OUT")) for a in argv]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own refusals
        code = int(exc.code or 0)
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    assert flag in lines[0] and value in lines[0] and "Traceback" not in lines[0]
    assert not (tmp_path / "OUT").exists() and not list(tmp_path.rglob("*.mp4"))


def test_the_viewer_lamp_lights_only_the_side_view():
    """In a dark room (level D) the side view is lit for the viewer; the policy's image is what it was."""
    rig = Rig(AttemptConfig(scene=SceneConfig(objects="primitives", light="D")))
    before = rig.observe(0, 1, frozenset({"rgb"}))
    camera = _Camera(rig, VideoSettings())
    lit = camera.render()
    camera.lamp = False
    dark = camera.render()
    camera.renderer.close()
    after = rig.observe(0, 1, frozenset({"rgb"}))
    assert (before.rgb == after.rgb).all() and (before.depth == after.depth).all()
    desk = slice(lit.shape[0] // 2, None)  # the lower half: the desk and what stands on it (the backdrop is unlit)
    assert lit[desk].mean() > 3 * dark[desk].mean()  # the lamp is what makes the side view readable


def _records(categories: list[str]) -> list[dict]:
    return [{"index": i, "outcome": {"success": c == "success", "category": c}} for i, c in enumerate(categories)]


def test_choice_takes_half_failures_spread_over_categories():
    runs = ["success"] * 12 + ["missed"] * 5 + ["collision"] * 2 + ["slipped"] + ["success"] * 4
    chosen = choose_attempts(_records(runs), 6)
    assert [runs[i] for i in chosen].count("success") == 3
    assert {runs[i] for i in chosen} == {"success", "missed", "collision", "slipped"}  # each category seen once
    assert chosen == sorted(chosen) and len(set(chosen)) == 6
    successes = [i for i, c in enumerate(runs) if c == "success"]
    assert [i for i in chosen if runs[i] == "success"] == evenly(successes, 3) == [2, 8, 21]


def test_choice_tops_up_and_never_repeats():
    assert choose_attempts(_records(["success"] * 10), 2) == [2, 7]  # evenly over an all-success run
    assert choose_attempts(_records(["missed"] * 3 + ["success"]), 3) == [0, 2, 3]  # one success, two failures
    assert choose_attempts(_records(["success", "missed", "success"]), 3) == [0, 1, 2]  # failures short: successes
    assert choose_attempts(_records(["success", "missed"]), 9) == [0, 1]  # K beyond the run: all of it
    assert choose_attempts(_records(["missed", "success"]), 1) == [0]  # one video: the failure
    assert choose_attempts(_records(["success"]), 0) == []
