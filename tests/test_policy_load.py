"""A broken policy is caught at load, before any attempt or run directory: the probe check, network files.

The command-line cases run `graspsim run` in this process (conftest's `cli`): each must exit non-zero with one
stderr line naming the problem, having done no work (conftest's `work`: no scene compiled, no attempt laid out),
and leave no run directory behind.  The cases about worker processes run the command in a fresh interpreter, as
a user would.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from graspsim.config import AttemptConfig, SceneConfig, SensorConfig
from graspsim.errors import PolicyError
from graspsim.map_adapter import MapNetworkPolicy
from graspsim.policy import PolicyRef, load_policy, policy_needs
from graspsim.policy_check import check_policy, probe_observation
from graspsim.sensors.camera import CAMERAS

REPO = Path(__file__).resolve().parents[1]
NAIVE_POLICY = REPO / "tests" / "naive_user_policy.py"


class TinyMapNet(torch.nn.Module):
    """A map network small enough to script, trace and export in milliseconds: one convolution."""

    def __init__(self, channels: int = 4) -> None:
        super().__init__()
        self.conv = torch.nn.Conv2d(channels, 4, 3, padding=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        y = self.conv(x)
        return y[:, 0:1], y[:, 1:2], y[:, 2:3], y[:, 3:4]


class ThreeOutputNet(torch.nn.Module):
    """The classic slip: the width head forgotten."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = torch.nn.Conv2d(1, 3, 3, padding=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        y = self.conv(x)
        return y[:, 0:1], y[:, 1:2], y[:, 2:3]


def _quietly(make, *args, **kwargs):
    """torch.jit.script / trace / save without their own deprecation warnings in the test output."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return make(*args, **kwargs)


def _policy_file(folder: Path, body: str, name: str = "user_policy.py") -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(body))
    return path


def _run_cli(out: Path, *args: str) -> subprocess.CompletedProcess:
    """`graspsim run ... --out out` in a subprocess from the repository root; returns the finished process (the
    timeout only stops a hung run)."""
    command = [sys.executable, "-m", "graspsim.cli", "run", *args, "--attempts", "2", "--out", str(out), "--quiet"]
    return subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=300)


@pytest.fixture
def refused_at_load(cli, work):
    """refused_at_load(out, *args, expected=...): `graspsim run ARGS --attempts 2 --out OUT` in this process must
    be refused before any work (no scene compiled, no attempt laid out, no run directory), on one stderr line that
    holds every expected text; returns that line."""

    def run(out: Path, *args: str, expected: tuple[str, ...]) -> str:
        ran = cli("run", *args, "--attempts", "2", "--out", str(out), "--quiet")
        assert ran.code != 0, ran.err
        assert len(ran.lines) == 1, ran.err
        assert "Traceback" not in ran.err
        for text in expected:
            assert text in ran.lines[0], ran.lines[0]
        assert work.nothing, work
        assert not out.exists(), "a run directory was created for a policy refused at load"
        return ran.lines[0]

    return run


# ---- the command line: one sentence each, before a run directory exists ---------------------------------------


def test_a_network_with_three_outputs_is_refused_at_load(refused_at_load, tmp_path):
    path = tmp_path / "three.pt"
    _quietly(torch.jit.save, _quietly(torch.jit.script, ThreeOutputNet()), str(path))
    out = tmp_path / "run"
    line = refused_at_load(out, "--policy", str(path), expected=("(q, cos2θ, sin2θ, width)",))
    assert "returned 3 outputs" in line and "[1, 1, 224, 224]" in line


def test_a_traced_network_without_attributes_fed_the_wrong_channels_is_refused(refused_at_load, tmp_path):
    net = TinyMapNet(channels=4).eval()
    net.graspsim_input = "rgbd"  # lost by trace: only a scripted module keeps Python attributes
    path = tmp_path / "traced.pt"
    _quietly(torch.jit.save, _quietly(torch.jit.trace, net, torch.zeros(1, 4, 64, 64)), str(path))
    out = tmp_path / "run"
    line = refused_at_load(
        out, "--policy", str(path), expected=("the network expects 4 input channels; set graspsim_input",)
    )
    assert "trace" in line and "--policy-arg input=rgbd" in line


def test_a_policy_returning_a_tuple_is_told_to_wrap_it(refused_at_load, tmp_path):
    path = _policy_file(
        tmp_path,
        """
        class Centre:
            def predict(self, obs):
                return (obs.width / 2, obs.height / 2, 0.0, 30.0)


        def make():
            return Centre()
        """,
    )
    out = tmp_path / "run"
    line = refused_at_load(
        out, "--policy", f"{path}:make", expected=("must return a GraspPrediction or a list of them",)
    )
    assert "tuple (4 floats): wrap them as GraspPrediction(u, v, angle, width)" in line


def test_a_predict_that_raises_on_the_probe_is_named(refused_at_load, tmp_path):
    path = _policy_file(
        tmp_path,
        """
        class NeedsALabel:
            def predict(self, obs):
                return obs.meta["label"]


        def make():
            return NeedsALabel()
        """,
    )
    out = tmp_path / "run"
    refused_at_load(out, "--policy", f"{path}:make", expected=("predict() raised KeyError", "'label'"))


def test_an_unknown_policy_arg_on_a_network_file_lists_the_accepted_keys(refused_at_load, tmp_path):
    path = tmp_path / "net.pt"
    _quietly(torch.jit.save, _quietly(torch.jit.script, TinyMapNet(1)), str(path))
    out = tmp_path / "run"
    refused_at_load(
        out,
        *("--policy", str(path), "--policy-arg", "sz=160"),
        expected=("--policy-arg 'sz' is not accepted for a network file", "accepted: input, size, channels, angle"),
    )


def test_an_unknown_policy_arg_on_a_factory_lists_its_parameters(refused_at_load, tmp_path):
    path = _policy_file(
        tmp_path,
        """
        from graspsim import GraspPrediction


        class Centre:
            def predict(self, obs):
                return GraspPrediction(obs.width / 2, obs.height / 2, 0.0, 30.0)


        def make(width=30.0, *, margin=0.01):
            return Centre()
        """,
    )
    out = tmp_path / "run"
    refused_at_load(
        out,
        *("--policy", f"{path}:make", "--policy-arg", "size=160"),
        expected=("--policy-arg 'size' is not a parameter of its factory", "make accepts: width=30.0, margin=0.01"),
    )


# ---- the probe: every baseline passes it, on every camera -----------------------------------------------------


@pytest.mark.parametrize("camera", sorted(CAMERAS))
@pytest.mark.parametrize("spec", ["oracle", "random", "heuristic", f"{NAIVE_POLICY}:make_policy"])
def test_the_baselines_and_the_naive_user_policy_pass_the_probe_quickly(spec, camera, work, render_passes):
    """Quickly: the probe's observation is synthesised, so passing it compiles no scene and renders nothing."""
    config = AttemptConfig(sensor=SensorConfig(camera=camera))
    policy = load_policy(PolicyRef(spec))
    check_policy(policy, config, spec)
    assert work.nothing and render_passes == [], (work, len(render_passes))


def test_the_probe_box_is_where_its_ground_truth_says():
    """The oracle (from ground_truth) and the naive depth policy (from the depth image) find the same box."""
    config = AttemptConfig()
    oracle = load_policy(PolicyRef("oracle"))
    naive = load_policy(PolicyRef(f"{NAIVE_POLICY}:make_policy"))
    from_truth = oracle.predict(probe_observation(config, policy_needs(oracle)))
    from_depth = naive.predict(probe_observation(config, policy_needs(naive)))
    assert abs(from_truth.u - from_depth.u) < 2.0 and abs(from_truth.v - from_depth.v) < 2.0
    assert abs(from_truth.angle - from_depth.angle) < 0.05


def test_the_probe_sees_through_the_protocol_camera_as_the_rig_does(ec66_rig):
    """Same image size, K, pose and work-area box as a rendered observation; depth is the desk's."""
    real = ec66_rig.observe(0, 0)
    probe = probe_observation(ec66_rig.config)
    assert probe.rgb.shape == real.rgb.shape and probe.rgb.dtype == np.uint8
    assert probe.depth.shape == real.depth.shape and probe.depth.dtype == np.float32
    np.testing.assert_allclose(probe.K, real.K)
    np.testing.assert_allclose(probe.T_world_cam, real.T_world_cam, atol=1e-9)
    np.testing.assert_allclose(probe.meta["workspace_px"], real.meta["workspace_px"], atol=1e-6)
    assert float(np.median(probe.depth)) == pytest.approx(float(np.median(real.depth[real.depth > 0])), abs=0.005)
    assert set(real.meta) <= set(probe.meta)


def test_a_class_protocol_probe_carries_the_class_and_a_consistent_mask():
    config = AttemptConfig(scene=SceneConfig(layout="clutter", target_rule="class:cylinder"))
    obs = probe_observation(config, frozenset({"mask", "target_class"}))
    assert obs.meta["target_class"] == "cylinder"
    assert obs.meta["instance_classes"] == {1: "cylinder"}
    box = obs.mask == 1
    assert box.any() and np.all(obs.depth[box] < obs.depth[~box].min())


def test_needs_given_as_a_string_is_refused():
    class Careless:
        needs = "mask"

        def predict(self, obs):
            raise AssertionError("never called")

    with pytest.raises(PolicyError, match="needs must be a set of names"):
        check_policy(Careless(), AttemptConfig(), "careless")


def test_a_prediction_whose_fields_are_tensors_is_refused():
    from graspsim import GraspPrediction

    class TensorFields:
        def predict(self, obs):
            return [GraspPrediction(torch.tensor(10.0), 20.0, 0.0, 30.0)]

    with pytest.raises(PolicyError, match=r"GraspPrediction\.u must be a number.*item 0 of the list"):
        check_policy(TensorFields(), AttemptConfig(), "tensors")


# ---- network files ----------------------------------------------------------------------------------------------


def test_a_torch_export_program_and_a_torchscript_module_predict_the_same(tmp_path, ec66_rig):
    from graspsim_policies.networks import GGCNN2

    torch.manual_seed(0)
    net = GGCNN2(1).eval()
    scripted = tmp_path / "ggcnn2.pt"
    feed = {"graspsim.json": json.dumps({"input": "depth", "size": 300})}
    _quietly(torch.jit.save, _quietly(torch.jit.script, net), str(scripted), _extra_files=feed)
    exported = tmp_path / "ggcnn2.pt2"
    torch.export.save(torch.export.export(net, (torch.zeros(1, 1, 300, 300),)), str(exported))
    a = load_policy(PolicyRef(str(scripted), (("top_k", 3),)))
    b = load_policy(PolicyRef(str(exported), (("top_k", 3),)))
    assert (a.input_kind, a.input_size) == (b.input_kind, b.input_size) == ("depth", 300)
    obs = ec66_rig.observe(0, 0)
    assert a.predict(obs) == b.predict(obs)
    check_policy(b, ec66_rig.config, str(exported))


def test_a_pt2_takes_its_feeding_from_a_sidecar_or_its_extra_file(tmp_path):
    program = torch.export.export(TinyMapNet(3).eval(), (torch.zeros(1, 3, 96, 96),))
    inferred = tmp_path / "inferred.pt2"
    torch.export.save(program, str(inferred))
    policy = load_policy(PolicyRef(str(inferred)))
    assert (policy.input_kind, policy.input_size, policy.centre_rgb) == ("rgb", 96, True)
    (tmp_path / "inferred.pt2.json").write_text(json.dumps({"rgb_centred": False}))
    assert load_policy(PolicyRef(str(inferred))).centre_rgb is False
    embedded = tmp_path / "embedded.pt2"
    torch.export.save(program, str(embedded), extra_files={"graspsim.json": json.dumps({"input": "rgbd"})})
    with pytest.raises(PolicyError, match="expects 3 input channels.*graspsim.json inside embedded.pt2"):
        load_policy(PolicyRef(str(embedded)))
    with pytest.raises(PolicyError, match=r"exported for input \[1, 3, 96, 96\]; size 128"):
        load_policy(PolicyRef(str(inferred), (("size", 128),)))


def test_a_traced_module_is_fed_as_its_extra_file_says(tmp_path):
    path = tmp_path / "traced.pt"
    traced = _quietly(torch.jit.trace, TinyMapNet(4).eval(), torch.zeros(1, 4, 64, 64))
    feed = {"graspsim.json": json.dumps({"input": "rgbd", "size": 128})}
    _quietly(torch.jit.save, traced, str(path), _extra_files=feed)
    policy = load_policy(PolicyRef(str(path)))
    assert isinstance(policy, MapNetworkPolicy)
    assert (policy.input_kind, policy.input_size) == ("rgbd", 128)
    check_policy(policy, AttemptConfig(), str(path))


def test_loading_torchscript_prints_no_deprecation_warning(tmp_path):
    path = tmp_path / "net.pt"
    _quietly(torch.jit.save, _quietly(torch.jit.script, TinyMapNet(1)), str(path))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load_policy(PolicyRef(str(path)))
    assert not [w for w in caught if "deprecated" in str(w.message)], [str(w.message) for w in caught]


def test_a_state_dict_is_not_taken_for_a_network(tmp_path):
    path = tmp_path / "weights.pt"
    torch.save(TinyMapNet(1).state_dict(), str(path))
    with pytest.raises(PolicyError, match="state_dict .* neither a TorchScript module"):
        load_policy(PolicyRef(str(path)))


# ---- file policies import their neighbours, in every worker ---------------------------------------------------


@pytest.mark.slow
def test_a_policy_file_imports_the_module_beside_it_in_every_worker(tmp_path):
    folder = tmp_path / "my_project"
    folder.mkdir()
    _policy_file(
        folder,
        """
        from graspsim import GraspPrediction


        def centre_grasp(obs):
            return GraspPrediction(obs.width / 2, obs.height / 2, 0.0, 30.0)
        """,
        name="grasp_helpers_beside_the_policy.py",
    )
    path = _policy_file(
        folder,
        """
        from grasp_helpers_beside_the_policy import centre_grasp


        class Centre:
            def predict(self, obs):
                return centre_grasp(obs)


        def make_policy():
            return Centre()
        """,
    )
    out = tmp_path / "run"
    done = _run_cli(out, "--policy", f"{path}:make_policy", "--workers", "2")
    assert done.returncode == 0, done.stderr
    records = [json.loads(line) for line in (out / "attempts.jsonl").read_text().splitlines()]
    assert len(records) == 2
    assert all(r["outcome"]["category"] != "policy_error" and r["prediction"] is not None for r in records), records


def test_the_probe_knows_every_extra_an_observation_can_carry():
    from graspsim.policy_check import KNOWN_NEEDS
    from graspsim.protocol.rig import NEEDS

    assert NEEDS | {"rgb", "depth"} == KNOWN_NEEDS


def test_a_network_file_takes_the_documented_policy_args(tmp_path):
    """`--policy model.pt --policy-arg size=160` once raised a TypeError; the keys now reach the adapter, and
    `input=rgbd` is what a traced module without its graspsim.json needs."""
    path = tmp_path / "traced.pt"
    _quietly(torch.jit.save, _quietly(torch.jit.trace, TinyMapNet(4).eval(), torch.zeros(1, 4, 64, 64)), str(path))
    args = (("input", "rgbd"), ("size", 160), ("top_k", 2), ("rgb_centred", False))
    policy = load_policy(PolicyRef(str(path), args))
    assert (policy.input_kind, policy.input_size, policy.top_k, policy.centre_rgb) == ("rgbd", 160, 2, False)
    check_policy(policy, AttemptConfig(), str(path))
    with pytest.raises(PolicyError, match=r"size = 0 \(--policy-arg\) must be an integer side"):
        load_policy(PolicyRef(str(path), (("size", 0),)))


@pytest.mark.slow
def test_a_factory_that_fails_only_in_a_spawned_worker_stops_the_run_resumably(tmp_path):
    """The main process checks the policy and runs attempts too; a factory that cannot work in a spawned worker
    (here: it refuses any child process) stops the run with one sentence saying so, and the same command with
    --workers 1 finishes it."""
    path = _policy_file(
        tmp_path,
        """
        import multiprocessing

        from graspsim import GraspPrediction


        class Centre:
            def predict(self, obs):
                return GraspPrediction(obs.width / 2, obs.height / 2, 0.0, 30.0)


        def make_policy():
            if multiprocessing.parent_process() is not None:
                raise RuntimeError("no licence server in this process")
            return Centre()
        """,
    )
    out = tmp_path / "run"
    done = _run_cli(out, "--policy", f"{path}:make_policy", "--workers", "2")
    assert done.returncode == 2, done.stderr
    assert "a worker process could not set up the run" in done.stderr and "no licence server" in done.stderr
    assert "Traceback" not in done.stderr
    again = _run_cli(out, "--policy", f"{path}:make_policy", "--workers", "1")
    assert again.returncode == 0, again.stderr
    assert len((out / "attempts.jsonl").read_text().splitlines()) == 2
