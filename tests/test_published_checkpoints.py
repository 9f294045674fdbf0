"""Checkpoints as networks' authors publish them (graspsim.published, graspsim_policies.networks.published_layouts):
a whole pickled model of the authors' classes reads, without importing or running anything of theirs, to exactly
the state dict module.state_dict() gives; a plain state dict loads too; the authors' layer names map onto
graspsim's modules; a pickle that would run code runs nothing and is refused naming what it asked to call; a
file of another layout or input kind is refused naming the layers or kinds that differ."""

from __future__ import annotations

import os
import sys
import types
import warnings
from pathlib import Path
from typing import Any

import pytest
import torch

from graspsim.checkpoint import CheckpointError
from graspsim.errors import PolicyError
from graspsim.policy import PolicyRef, load_policy
from graspsim.published import RefusedGlobalError, is_torch_save_file, read_published_state_dict
from graspsim_policies.networks import GGCNN, GGCNN2, GRConvNet
from graspsim_policies.networks.published_layouts import LAYOUTS, map_state_dict

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py

EXTERNAL = Path(__file__).resolve().parents[2] / "shared" / "external" / "grconvnet-cornell-rgbd-ch16"
AUTHORS_MODEL = EXTERNAL / "epoch_17_iou_0.96"  # their pickled GenerativeResnet, torch's legacy format
AUTHORS_STATE_DICT = EXTERNAL / "state_dict-epoch17.pt"
needs_external = pytest.mark.skipif(
    not AUTHORS_MODEL.is_file() or not AUTHORS_STATE_DICT.is_file(),
    reason=f"the authors' GR-ConvNet files are not at {EXTERNAL} (../shared is not in every checkout)",
)
FORMATS = {"zip": True, "legacy": False}  # torch.save's _use_new_zipfile_serialization


def _save(obj: object, path: Path, fmt: str) -> Path:
    with warnings.catch_warnings():  # the legacy format warns that an exec'd class has no source file
        warnings.filterwarnings("ignore", message="Couldn't retrieve source code")
        torch.save(obj, path, _use_new_zipfile_serialization=FORMATS[fmt])
    return path


def _policy(name: str, path: Path) -> Any:  # a MapNetworkPolicy
    return load_policy(PolicyRef(name, (("checkpoint", str(path)),)))


def _same_state_dicts(got: dict[str, torch.Tensor], want: dict[str, torch.Tensor]) -> None:
    assert list(got) == list(want)
    for key, tensor in want.items():
        assert got[key].dtype == tensor.dtype and got[key].shape == tensor.shape, key
        assert torch.equal(got[key], tensor), key


# ---- the authors' GR-ConvNet (skipped where ../shared is absent) ---------------------------------------------


@needs_external
def test_the_authors_pickled_model_reads_to_exactly_their_state_dict() -> None:
    assert is_torch_save_file(AUTHORS_MODEL)
    _same_state_dicts(read_published_state_dict(AUTHORS_MODEL), torch.load(AUTHORS_STATE_DICT, weights_only=True))


@needs_external
@pytest.mark.parametrize("file", [AUTHORS_MODEL, AUTHORS_STATE_DICT], ids=["pickled-model", "state-dict"])
def test_the_grconvnet_policy_runs_the_authors_weights(file: Path) -> None:
    policy = _policy("grconvnet", file)
    reference = GRConvNet(4, channel_size=16)
    reference.load_state_dict(map_state_dict(LAYOUTS["grconvnet"], torch.load(AUTHORS_STATE_DICT, weights_only=True)))
    assert policy.module.conv1.out_channels == 16
    x = torch.rand(1, 4, 64, 64)
    with torch.no_grad():
        for got, want in zip(policy.module.eval()(x), reference.eval()(x), strict=True):
            assert torch.equal(got, want)


@needs_external
def test_the_authors_rgbd_file_is_refused_for_a_depth_policy_naming_both_kinds() -> None:
    with pytest.raises(PolicyError, match=r"holds a network for rgbd input .*the policy is grconvnet on depth"):
        _policy("grconvnet-depth", AUTHORS_MODEL)


# ---- a whole pickled model of classes graspsim never imports ------------------------------------------------


def _authors_module(name: str) -> types.ModuleType:
    """A stand-in for the authors' package: a module of nn.Module classes, registered in sys.modules only while
    the model is saved (so pickle can name its classes), and gone before it is read."""
    source = (
        "from torch import nn\n"
        "import torch\n"
        "class Block(nn.Module):\n"
        "    def __init__(self):\n"
        "        super().__init__()\n"
        "        self.conv1 = nn.Conv2d(2, 2, 3, bias=False)\n"
        "        self.bn1 = nn.BatchNorm2d(2)\n"
        "class Net(nn.Module):\n"
        "    def __init__(self):\n"
        "        super().__init__()\n"
        "        self.res1 = Block()\n"
        "        self.seq = nn.Sequential(nn.Conv2d(2, 2, 1), nn.ReLU(), nn.Conv2d(2, 1, 1))\n"
        "        self.register_buffer('scratch', torch.zeros(3), persistent=False)\n"
        "        self.register_buffer('scale', torch.ones(2))\n"
    )
    module = types.ModuleType(name)
    exec(compile(source, f"<{name}>", "exec"), module.__dict__)
    return module


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_a_pickled_model_of_classes_that_cannot_be_imported_reads_as_its_state_dict(tmp_path: Path, fmt: str) -> None:
    name = f"authors_models_{fmt}"
    authors = _authors_module(name)
    sys.modules[name] = authors
    try:
        model = authors.Net()
        with torch.no_grad():
            model.res1.bn1.running_mean.uniform_()
        path = _save(model, tmp_path / "model.pt", fmt)
        want = model.state_dict()
    finally:
        del sys.modules[name]  # reading the file can no longer import the authors' code, nor needs to
    got = read_published_state_dict(path)
    _same_state_dicts(got, want)  # no bias, no non-persistent buffer, num_batches_tracked kept
    assert "scratch" not in got and "res1.conv1.bias" not in got


@pytest.mark.parametrize("fmt", list(FORMATS))
@pytest.mark.parametrize("wrapper", [None, "state_dict", "model_state_dict", "model"])
def test_a_state_dict_reads_bare_or_wrapped(tmp_path: Path, fmt: str, wrapper: str | None) -> None:
    state = GGCNN(1).state_dict()
    path = _save(state if wrapper is None else {wrapper: state, "epoch": 3}, tmp_path / "sd.pt", fmt)
    _same_state_dicts(read_published_state_dict(path), state)


# ---- hostile pickles -----------------------------------------------------------------------------------------


class _RunsShell:
    """An object whose pickle calls os.system when loaded: touching the marker file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return os.system, (f"touch {self.marker}",)


class _RunsEval:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return eval, (f"open({str(self.marker)!r}, 'w')",)


@pytest.mark.parametrize("fmt", list(FORMATS))
@pytest.mark.parametrize("payload", ["shell", "eval"])
def test_a_hostile_pickle_runs_nothing_and_names_the_refused_global(tmp_path: Path, fmt: str, payload: str) -> None:
    marker = tmp_path / "MARKER"
    hostile = _RunsShell(marker) if payload == "shell" else _RunsEval(marker)
    refused = f"{os.system.__module__}.system" if payload == "shell" else "builtins.eval"
    path = _save({"conv1.weight": torch.zeros(1), "conv2.weight": hostile}, tmp_path / "hostile.pt", fmt)
    with pytest.raises(RefusedGlobalError, match="nothing in it was run") as caught:
        read_published_state_dict(path)
    assert caught.value.name == refused and refused in str(caught.value) and str(path) in str(caught.value)
    with pytest.raises(PolicyError, match=f"{refused}.*nothing in it was run"):
        _policy("ggcnn", path)  # the policy loader: torch's weights_only refuses it, then graspsim's reader does
    assert not marker.exists()


def test_a_file_that_is_not_torch_save_is_refused_in_one_sentence(tmp_path: Path) -> None:
    path = tmp_path / "junk.pt"
    path.write_bytes(b"\x80\x02" + bytes(range(200)))
    assert not is_torch_save_file(path)
    with pytest.raises(CheckpointError, match=r"junk\.pt does not load as a published model: it is neither"):
        read_published_state_dict(path)


# ---- layouts ---------------------------------------------------------------------------------------------------


def test_a_reference_named_ggcnn_state_dict_loads_into_graspsims_ggcnn(tmp_path: Path) -> None:
    """dougsm/ggcnn's names are graspsim's (the identity), here saved from inside nn.DataParallel ("module.")."""
    authors = GGCNN(1)
    path = _save({f"module.{k}": v for k, v in authors.state_dict().items()}, tmp_path / "ggcnn_weights", "zip")
    policy = _policy("ggcnn", path)
    x = torch.rand(1, 1, 48, 48)
    with torch.no_grad():
        for got, want in zip(policy.module.eval()(x), authors.eval()(x), strict=True):
            assert torch.equal(got, want)


def test_a_depth_ggcnn_file_given_to_grconvnet_is_refused_naming_both_kinds(tmp_path: Path) -> None:
    path = _save(GGCNN(1).state_dict(), tmp_path / "ggcnn.pt", "zip")
    with pytest.raises(PolicyError, match=r"depth input .*those of ggcnn\); the policy is grconvnet on rgbd"):
        _policy("grconvnet", path)


def test_a_grconvnet_of_another_layout_names_the_differing_layers(tmp_path: Path) -> None:
    state = {k.replace("residuals.4.", "res5."): v for k, v in GRConvNet(4, channel_size=16).state_dict().items()}
    del state["conv6.weight"], state["conv6.bias"]
    state["extra_head.weight"] = torch.zeros(1, 16, 1, 1)
    state["pos_output.weight"] = torch.zeros(1, 16, 3, 3)
    path = _save(state, tmp_path / "odd.pt", "legacy")
    with pytest.raises(PolicyError) as caught:
        _policy("grconvnet", path)
    text = str(caught.value)
    assert str(path) in text and "channel_size 16" in text
    assert "1 layers missing (conv6)" in text and "1 unexpected (extra_head)" in text
    assert "pos_output.weight is [1, 16, 3, 3] in the file, [1, 16, 2, 2] in graspsim's" in text


def test_the_authors_ggcnn2_decoder_is_refused_naming_its_transposed_convolutions(tmp_path: Path) -> None:
    """dougsm/ggcnn's GG-CNN2 decodes with ConvTranspose2d at features.14 and .16; graspsim's GGCNN2 upsamples and
    convolves at features.15 and .18: the names match elsewhere, the weights cannot carry over."""
    state = GGCNN2(1).state_dict()
    for index in (15, 18):
        del state[f"features.{index}.weight"], state[f"features.{index}.bias"]
    state |= {"features.14.weight": torch.zeros(32, 16, 3, 3), "features.14.bias": torch.zeros(16)}
    state |= {"features.16.weight": torch.zeros(16, 16, 3, 3), "features.16.bias": torch.zeros(16)}
    path = _save(state, tmp_path / "ggcnn2.pt", "zip")
    with pytest.raises(PolicyError, match=r"2 layers missing \(features\.15, features\.18\), 2 unexpected"):
        _policy("ggcnn2", path)


def test_graspsims_own_checkpoint_loads_as_before(tmp_path: Path) -> None:
    module = GRConvNet(4)
    path = tmp_path / "own.pt"
    torch.save({"arch": "grconvnet", "input": "rgbd", "size": 224, "state_dict": module.state_dict()}, path)
    policy = _policy("grconvnet", path)
    assert policy.module.conv1.out_channels == 32
    _same_state_dicts(policy.module.state_dict(), module.state_dict())
