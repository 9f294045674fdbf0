"""The weight codec of shipped checkpoints (graspsim.checkpoint): float16 and int8-per-channel round trips
within their rounding bounds, buffers kept, the smallest codec chosen only when the larger ones would pass
the limit, files that still load with torch.load(weights_only=True), and the policy loader decoding them."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from graspsim import checkpoint as codec
from graspsim.errors import PolicyError
from graspsim.registry import policy_entry
from graspsim_policies.networks.factories import build_network
from graspsim_policies.registry import ARCHITECTURES

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py


class Small(torch.nn.Module):
    """A conv of 8 x 4 x 16 x 16 = 8192 weights (quantised), its bias, a BN (buffers), a transposed conv."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = torch.nn.Conv2d(4, 8, 16)
        self.norm = torch.nn.BatchNorm2d(8)
        self.up = torch.nn.ConvTranspose2d(8, 64, 3)  # 8 x 64 x 3 x 3 = 4608 weights, dim 0 = input channels
        self.tiny = torch.nn.Linear(4, 3)


def _small() -> Small:
    module = Small()
    module.norm.running_mean.uniform_(-1, 1)
    module.norm.running_var.uniform_(0.5, 2)
    module.norm.num_batches_tracked += 7
    with torch.no_grad():
        module.conv.weight[3] = 0.0  # an all-zero output channel
    return module


def test_float16_halves_parameters_and_keeps_buffers() -> None:
    module = _small()
    encoded = codec.encode_module(module, "float16")
    assert encoded["conv.weight"].dtype == torch.float16 and encoded["tiny.bias"].dtype == torch.float16
    assert encoded["norm.running_var"].dtype == torch.float32
    assert torch.equal(encoded["norm.running_var"], module.norm.running_var)
    assert encoded["norm.num_batches_tracked"].dtype == torch.int64
    decoded = codec.decode_state_dict(encoded)
    assert decoded["conv.weight"].dtype == torch.float32
    assert torch.equal(decoded["conv.weight"], module.conv.weight.detach().half().float())


def test_int8_quantises_large_tensors_per_output_channel_within_half_a_step() -> None:
    module = _small()
    encoded = codec.encode_module(module, "int8-per-channel")
    for key in ("conv.weight", "up.weight"):
        value = encoded[key]
        assert codec.is_quantised(value)
        assert value["int8"].dtype == torch.int8 and value["int8"].shape == module.state_dict()[key].shape
        assert value["scale"].dtype == torch.float16 and value["scale"].shape == (value["int8"].shape[0],)
        assert int(value["int8"].abs().max()) == 127  # symmetric, each channel's peak at the top level
    for key in ("conv.bias", "tiny.weight", "norm.weight"):  # under 4096 elements: float16
        assert encoded[key].dtype == torch.float16
    assert encoded["norm.running_mean"].dtype == torch.float32
    decoded = codec.decode_state_dict(encoded)
    for key in ("conv.weight", "up.weight"):
        original = module.state_dict()[key]
        scale = encoded[key]["scale"].float().view(-1, *([1] * (original.ndim - 1)))
        assert ((decoded[key] - original).abs() <= 0.5 * scale + 1e-7).all()  # round to nearest
    assert torch.equal(decoded["conv.weight"][3], torch.zeros_like(decoded["conv.weight"][3]))
    fresh = Small()
    fresh.load_state_dict(decoded)
    assert torch.equal(fresh.norm.num_batches_tracked, torch.tensor(7))


def test_a_float32_state_dict_decodes_unchanged_and_a_foreign_value_is_refused() -> None:
    state = _small().state_dict()
    decoded = codec.decode_state_dict(codec.encode_state_dict(state, "float32"))
    assert all(torch.equal(decoded[k], v) for k, v in state.items())
    with pytest.raises(ValueError, match="conv.weight"):
        codec.decode_state_dict({"conv.weight": [1.0, 2.0]})
    with pytest.raises(ValueError, match="codec"):
        codec.encode_state_dict(state, "int4")


def test_the_first_codec_that_fits_is_chosen_and_named() -> None:
    module = _small()
    settings = {"arch": "test", "size": 32}
    fits = codec.encode_payload(settings, {"state_dict": module})
    assert fits[codec.WEIGHTS_KEY] == "float32" and fits["state_dict"]["conv.weight"].dtype == torch.float32
    float32_bytes = codec.payload_bytes(fits)
    half = codec.encode_payload(settings, {"state_dict": module}, limit_bytes=float32_bytes - 1)
    assert half[codec.WEIGHTS_KEY] == "float16"
    half_bytes = codec.payload_bytes(half)
    assert half_bytes < 0.6 * float32_bytes
    small = codec.encode_payload(settings, {"state_dict": module}, limit_bytes=half_bytes - 1)
    assert small[codec.WEIGHTS_KEY] == "int8-per-channel" and codec.payload_bytes(small) < half_bytes
    forced = codec.encode_payload(settings, {"state_dict": module}, codec="float16", limit_bytes=1)
    assert forced[codec.WEIGHTS_KEY] == "float16"


def test_an_int8_checkpoint_loads_with_weights_only(tmp_path: Path) -> None:
    module = _small()
    path = tmp_path / "small.pt"
    torch.save(codec.encode_payload({"arch": "test"}, {"state_dict": module}, "int8-per-channel"), path)
    payload = torch.load(path, weights_only=True)
    assert payload["weights"] == "int8-per-channel"
    decoded = codec.decode_payload_state_dicts(payload)
    Small().load_state_dict(decoded["state_dict"])
    with pytest.raises(ValueError, match="'weights' is 'bf8'"):
        codec.decode_payload_state_dicts({**payload, "weights": "bf8"})


@pytest.fixture(scope="module")
def lahnet() -> torch.nn.Module:
    torch.manual_seed(0)
    return build_network(ARCHITECTURES["lahnet"], "rgbd").eval()


def test_lahnet_ships_under_10_mb_as_int8_and_the_policy_loader_decodes_it(
    tmp_path: Path, lahnet: torch.nn.Module
) -> None:
    settings = {"arch": "lahnet", "input": "rgbd", "size": 224, "crop": "table"}
    payload = codec.encode_payload(settings, {"state_dict": lahnet})
    assert payload["weights"] == "int8-per-channel"  # float16 is 13.7 MB
    path = tmp_path / "lahnet.pt"
    torch.save(payload, path)
    assert path.stat().st_size < codec.SHIP_LIMIT_BYTES
    policy = policy_entry("lahnet").make(checkpoint=str(path))
    expected = codec.decode_state_dict(payload["state_dict"])
    loaded = policy.module.state_dict()
    assert all(torch.equal(loaded[k].float(), v) for k, v in expected.items() if v.is_floating_point())
    x = torch.rand(1, 4, 224, 224)
    with torch.no_grad():
        reference, decoded = lahnet(x), policy.module.eval()(x)
    for ref, out in zip(reference[:4], decoded[:4], strict=True):
        assert (out - ref).abs().max() <= 0.05 * ref.abs().max() + 1e-3  # int8 weights: maps within a few %


def test_the_policy_loader_refuses_an_unknown_codec(tmp_path: Path) -> None:
    module = build_network(ARCHITECTURES["ggcnn"], "depth")
    path = tmp_path / "ggcnn.pt"
    torch.save(
        {"arch": "ggcnn", "input": "depth", "size": 300, "state_dict": module.state_dict(), "weights": "x"}, path
    )
    with pytest.raises(PolicyError, match="'weights' is 'x'"):
        policy_entry("ggcnn").make(checkpoint=str(path))
