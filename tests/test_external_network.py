"""A network trained elsewhere runs through graspsim as its authors fed it: the authors' Cornell GR-ConvNet
(../shared/external, never shipped in the repository) over a few household30 attempts by the documented route,
`profile=grconvnet-cornell`.  Every attempt must end in a physical outcome (a feed that breaks shows up as
policy_error, error or invalid_prediction, not as a low rate), each prediction must say which window of the image
the network saw and lie inside it, and the run's records must name the feed it was given."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from graspsim.config import AttemptConfig, SceneConfig
from graspsim.policy import PolicyRef
from graspsim.protocol.runner import RunRequest, run_protocol
from graspsim.records import read_journal

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py

AUTHORS_MODEL = (
    Path(__file__).resolve().parents[2] / "shared" / "external" / "grconvnet-cornell-rgbd-ch16" / "epoch_17_iou_0.96"
)
ARGS = {"checkpoint": str(AUTHORS_MODEL), "profile": "grconvnet-cornell"}
NOT_PHYSICAL = {"policy_error", "error"}  # the policy or the harness failed: no physics was judged


@pytest.mark.slow  # builds a rig and runs four attempts of a 224-px network, about 10 s
@pytest.mark.skipif(
    not AUTHORS_MODEL.is_file(),
    reason=f"the authors' GR-ConvNet is not at {AUTHORS_MODEL} (../shared is not in every checkout; "
    "the repository ships no third-party weights)",
)
def test_the_authors_grconvnet_runs_by_the_documented_route(tmp_path: Path) -> None:
    request = RunRequest(
        AttemptConfig(scene=SceneConfig(objects="household30")), PolicyRef("grconvnet", tuple(ARGS.items())), 4, 0
    )
    out = tmp_path / "run"
    summary = run_protocol(request, out, workers=1)

    records = [record for _, record in sorted(read_journal(out / "attempts.jsonl").items())]
    assert len(records) == 4
    for record in records:
        # a grasp aimed at a pixel without a depth reading is that attempt's invalid_prediction, as on a robot
        assert record["outcome"]["category"] not in NOT_PHYSICAL, (record["index"], record["outcome"])
        if record["outcome"]["category"] != "invalid_prediction":
            assert record["error"] is None, record["error"]
        prediction = record["prediction"]
        window = prediction["window"]
        assert len(window) == 4 and all(isinstance(x, float | int) for x in window), window
        left, top, right, bottom = window
        assert left <= prediction["u"] < right and top <= prediction["v"] < bottom, (prediction["u"], window)

    assert json.loads((out / "run.json").read_text())["policy"] == {"spec": "grconvnet", "args": ARGS}
    written = json.loads((out / "summary.json").read_text())
    assert written["config"]["policy"]["args"] == summary["config"]["policy"]["args"] == ARGS
