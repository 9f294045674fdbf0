"""ONNX networks through the one map adapter, with real ONNX Runtime: `graspsim export` writes the shipped GG-CNN
as ONNX (and as a .pt2 program) with its feed declared, the file loads through `--policy FILE` and grasps as the
built-in does (u, v, angle, width and quality within float tolerance) on probe and rendered observations, and a
20-attempt run of primitives has the built-in's outcomes attempt for attempt.  A file that is no ONNX model, one
that declares no feed, and a machine without ONNX Runtime are each refused in one sentence."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from graspsim.cli import main
from graspsim.config import AttemptConfig, SceneConfig
from graspsim.errors import PolicyError
from graspsim.onnx_network import FEED_METADATA_KEY, INSTALL, NO_FEED, OnnxMapNetwork, to_onnx
from graspsim.policy import PolicyRef, load_policy
from graspsim.policy_check import check_policy, probe_observation

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py

PIXELS = 1e-3  # u, v and width: ONNX Runtime's sums differ from torch's in the last bits (~1e-6 of a map value)
RADIANS = 1e-4
QUALITY = 1e-4


def _export(name: str, fmt: str, folder: Path) -> Path:
    out = folder / f"{name}.{fmt}"
    assert main(["export", "--policy", name, "--format", fmt, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def ggcnn_onnx(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped GG-CNN written by `graspsim export --format onnx` (about 5 s: torch.onnx's exporter)."""
    return _export("ggcnn", "onnx", tmp_path_factory.mktemp("onnx"))


def _same_grasps(ours: object, theirs: object) -> None:
    a, b = list(ours), list(theirs)  # type: ignore[call-overload]
    assert len(a) == len(b) >= 1
    for g, h in zip(a, b, strict=True):
        assert g.u == pytest.approx(h.u, abs=PIXELS) and g.v == pytest.approx(h.v, abs=PIXELS), (g, h)
        assert g.angle == pytest.approx(h.angle, abs=RADIANS), (g, h)
        assert g.width == pytest.approx(h.width, abs=PIXELS), (g, h)
        assert g.quality == pytest.approx(h.quality, abs=QUALITY), (g, h)
        assert g.window == h.window


def test_the_exported_ggcnn_is_fed_as_declared_and_passes_the_load_check(ggcnn_onnx: Path, capsys) -> None:
    builtin = load_policy(PolicyRef("ggcnn"))
    policy = load_policy(PolicyRef(str(ggcnn_onnx)))
    assert isinstance(policy.module, OnnxMapNetwork)
    options = policy.module.session.get_session_options()
    assert (options.intra_op_num_threads, options.inter_op_num_threads) == (1, 1)
    assert policy.feed == builtin.feed
    assert set(policy.feed_sources.values()) == {f"{FEED_METADATA_KEY} inside ggcnn.onnx"}
    declared = json.loads(policy.module.metadata[FEED_METADATA_KEY])
    assert declared == builtin.feed.declared()
    # the load check every policy gets (the probe box, the probe bars) finds it as it finds the built-in
    config = AttemptConfig()
    assert check_policy(policy, config, str(ggcnn_onnx)) == check_policy(builtin, config, "ggcnn")
    obs = probe_observation(config, policy.needs)
    _same_grasps(policy.predict(obs), builtin.predict(obs))


def test_export_to_pt2_round_trips(tmp_path: Path) -> None:
    out = _export("ggcnn", "pt2", tmp_path)
    builtin = load_policy(PolicyRef("ggcnn"))
    policy = load_policy(PolicyRef(str(out)))
    assert policy.feed == builtin.feed
    assert set(policy.feed_sources.values()) == {"graspsim.json inside ggcnn.pt2"}
    obs = probe_observation(AttemptConfig(), policy.needs)
    _same_grasps(policy.predict(obs), builtin.predict(obs))


def test_a_file_that_is_no_onnx_model_is_one_sentence(tmp_path: Path) -> None:
    bad = tmp_path / "broken.onnx"
    bad.write_bytes(b"this is not a protobuf" * 10)
    with pytest.raises(PolicyError) as caught:
        load_policy(PolicyRef(str(bad)))
    message = str(caught.value)
    assert message.startswith(f"--policy {str(bad)!r}: cannot load {bad} (onnx): ")
    assert len(message.splitlines()) == 1


class TinyMapNet:
    """A one-convolution map network: four maps of the input's side (built in the test that needs torch)."""

    @staticmethod
    def build(channels: int = 1) -> object:
        import torch

        class Net(torch.nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.conv = torch.nn.Conv2d(channels, 4, 3, padding=1)

            def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
                y = self.conv(x)
                return torch.sigmoid(y[:, :1]), torch.tanh(y[:, 1:2]), torch.tanh(y[:, 2:3]), torch.sigmoid(y[:, 3:])

        return Net().eval()


def test_an_onnx_file_that_declares_no_feed_is_refused_until_something_does(tmp_path: Path) -> None:
    import torch

    x = torch.zeros(1, 1, 64, 64)
    path = tmp_path / "tiny.onnx"
    path.write_bytes(to_onnx(TinyMapNet.build(), x))  # no feed_text: metadata_props holds no graspsim_feed
    with pytest.raises(PolicyError) as caught:
        load_policy(PolicyRef(str(path)))
    assert str(caught.value) == f"--policy {str(path)!r}: tiny.onnx declares no feed; {NO_FEED}"

    # a --policy-arg declares it; the graph's input shape then gives what is not declared
    policy = load_policy(PolicyRef(str(path), (("crop", "table"),)))
    assert (policy.feed.input, policy.feed.size, policy.feed.crop) == ("depth", 64, "table")
    assert policy.feed_sources["size"] == "the exported program's input shape"

    # a sidecar FILE.onnx.json, as for every network file; one that contradicts the graph's shape is refused
    sidecar = tmp_path / "tiny.onnx.json"
    sidecar.write_text(json.dumps({"profile": "graspsim", "size": 64}))
    assert load_policy(PolicyRef(str(path))).feed_sources["size"] == "tiny.onnx.json"
    sidecar.write_text(json.dumps({"input": "rgbd"}))
    with pytest.raises(PolicyError, match="expects 1 input channels"):
        load_policy(PolicyRef(str(path)))


def test_a_bad_key_in_the_metadata_is_named_with_where_it_is(tmp_path: Path) -> None:
    import torch

    path = tmp_path / "tiny.onnx"
    path.write_bytes(to_onnx(TinyMapNet.build(), torch.zeros(1, 1, 64, 64), json.dumps({"inputs": "depth"})))
    with pytest.raises(PolicyError, match=rf"{FEED_METADATA_KEY} inside tiny.onnx: unknown key 'inputs'"):
        load_policy(PolicyRef(str(path)))


def test_without_onnx_runtime_the_sentence_says_how_to_install(ggcnn_onnx: Path, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # `import onnxruntime` raises ImportError
    with pytest.raises(PolicyError) as caught:
        load_policy(PolicyRef(str(ggcnn_onnx)))
    assert str(caught.value) == (f"--policy {str(ggcnn_onnx)!r} needs ONNX Runtime, which is not installed: {INSTALL}")


def test_an_onnx_network_pickles_as_its_bytes(ggcnn_onnx: Path) -> None:
    import pickle

    import torch

    network = load_policy(PolicyRef(str(ggcnn_onnx))).module
    copy = pickle.loads(pickle.dumps(network))
    x = torch.rand(1, 1, 300, 300)
    assert all(torch.equal(a, b) for a, b in zip(network(x), copy(x), strict=True))
    assert torch.equal(network.state_dict()["onnx_sha256"], copy.state_dict()["onnx_sha256"])


@pytest.mark.parametrize(
    ("policy", "says"),
    [
        ("oracle", "--policy 'oracle': not a map network"),
        ("ggcnn.onnx", "--policy 'ggcnn.onnx': its network is not a torch module"),
    ],
)
def test_export_refuses_what_it_cannot_write(policy, says, ggcnn_onnx, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(ggcnn_onnx.parent)
    out = tmp_path / "out.onnx"
    assert main(["export", "--policy", policy, "--format", "onnx", "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], lines
    assert not out.exists()


@pytest.mark.slow  # torch.export traces LAH-Net (some seconds) before it finds the branch
def test_a_network_without_one_graph_is_refused_naming_why(tmp_path, capsys) -> None:
    out = tmp_path / "lahnet.onnx"
    assert main(["export", "--policy", "lahnet", "--format", "onnx", "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "branches on its input's values" in lines[0], lines
    assert not out.exists()


@pytest.mark.slow  # renders observations
def test_the_exported_ggcnn_grasps_as_the_builtin_on_rendered_scenes(ggcnn_onnx: Path, ec66_rig) -> None:
    builtin = load_policy(PolicyRef("ggcnn"))
    policy = load_policy(PolicyRef(str(ggcnn_onnx)))
    for index in range(4):
        obs = ec66_rig.observe(0, index, needs=policy.needs)
        _same_grasps(policy.predict(obs), builtin.predict(obs))


def _records(policy: str, out: Path) -> list[dict]:
    from graspsim.protocol.backends import SerialBackend
    from graspsim.protocol.runner import RunRequest, run_protocol
    from graspsim.records import read_journal

    request = RunRequest(AttemptConfig(scene=SceneConfig(objects="primitives")), PolicyRef(policy), 20, 0)
    run_protocol(request, out, backend=SerialBackend())
    return [record for _, record in sorted(read_journal(out / "attempts.jsonl").items())]


@pytest.mark.slow  # two 20-attempt runs, about 15 s
def test_a_20_attempt_run_has_the_builtins_outcomes(ggcnn_onnx: Path, tmp_path: Path) -> None:
    ours, theirs = _records(str(ggcnn_onnx), tmp_path / "onnx"), _records("ggcnn", tmp_path / "torch")
    assert [r["index"] for r in ours] == [r["index"] for r in theirs] == list(range(20))
    for a, b in zip(ours, theirs, strict=True):
        assert a["outcome"]["category"] == b["outcome"]["category"], a["index"]
        assert a["outcome"]["success"] == b["outcome"]["success"], a["index"]
        p, q = a["prediction"], b["prediction"]
        for key, tolerance in (("u", PIXELS), ("v", PIXELS), ("angle", RADIANS), ("width", PIXELS)):
            assert p[key] == pytest.approx(q[key], abs=tolerance), (a["index"], key)
        assert p["quality"] == pytest.approx(q["quality"], abs=QUALITY), a["index"]


@pytest.mark.slow  # exports GR-ConvNet (about 5 s) and runs it on three renders (300 ms a prediction)
def test_the_exported_grconvnet_grasps_as_the_builtin(tmp_path: Path, ec66_rig) -> None:
    out = _export("grconvnet", "onnx", tmp_path)
    builtin = load_policy(PolicyRef("grconvnet"))
    policy = load_policy(PolicyRef(str(out)))
    assert policy.feed == builtin.feed
    for index in range(3):
        obs = ec66_rig.observe(0, index, needs=policy.needs)
        _same_grasps(policy.predict(obs), builtin.predict(obs))


@pytest.mark.slow  # renders the bench observation and exports GG-CNN
def test_the_bench_times_onnx_runtime_beside_torch() -> None:
    from graspsim.commands.policies import policy_rows
    from graspsim.studies.policy_bench import bench_policies

    rows = [row for row in policy_rows() if row["name"] in ("ggcnn", "heuristic")]
    bench_policies(rows, repeats=3)
    timed = {row["name"]: row for row in rows}
    assert timed["ggcnn"]["cpu_ms"] > 0 and timed["ggcnn"]["onnx_ms"] > 0, timed["ggcnn"]
    assert timed["heuristic"]["onnx_ms"] is None and timed["heuristic"]["onnx_note"] == "not a torch map network"
