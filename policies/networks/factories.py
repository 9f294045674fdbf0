"""Built-in network policies: an architecture, its input variant, and the checkpoint it must load.

A network policy without trained weights would only emit noise, so a built-in network refuses to run until
its checkpoint exists (assets/weights/NAME.pt, shipped by the training issue, or --policy-arg
checkpoint=PATH).  Checkpoints are torch.save({"arch", "input", "size", "state_dict"}) files.
"""

from __future__ import annotations

from pathlib import Path

import torch

from graspsim.errors import PolicyError
from graspsim.map_adapter import MapNetworkPolicy
from graspsim.paths import ASSETS_DIR
from policies.networks import GGCNN, GGCNN2, INPUT_CHANNELS, GRConvNet

ARCHITECTURES = {"ggcnn": GGCNN, "ggcnn2": GGCNN2, "grconvnet": GRConvNet}
# the input side each network was designed for (GG-CNN: 300 px crops; GG-CNN2 and GR-ConvNet: 224 px)
INPUT_SIZE = {"ggcnn": 300, "ggcnn2": 300, "grconvnet": 224}
WEIGHTS_DIR = ASSETS_DIR / "weights"


def build_network(arch: str, input_kind: str) -> torch.nn.Module:
    try:
        return ARCHITECTURES[arch](INPUT_CHANNELS[input_kind])
    except KeyError:
        raise PolicyError(f"unknown network {arch!r} or input {input_kind!r}") from None


def default_checkpoint(name: str) -> Path:
    return WEIGHTS_DIR / f"{name}.pt"


def make_network_policy(
    arch: str, input_kind: str, name: str, checkpoint: str | None = None, top_k: int = 1
) -> MapNetworkPolicy:
    path = Path(checkpoint) if checkpoint else default_checkpoint(name)
    if not path.is_file():
        raise PolicyError(
            f"policy {name!r} needs a trained checkpoint and there is none at {path}; "
            "train one (the training issue ships them in assets/weights/) or pass --policy-arg checkpoint=PATH"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        module = build_network(payload.get("arch", arch), payload.get("input", input_kind))
        module.load_state_dict(payload["state_dict"])
    except PolicyError:
        raise
    except Exception as exc:
        raise PolicyError(f"policy {name!r}: cannot load checkpoint {path}: {exc!r}") from exc
    size = int(payload.get("size", INPUT_SIZE[arch]))
    return MapNetworkPolicy(module, payload.get("input", input_kind), size, name=name, top_k=top_k)


def ggcnn(checkpoint: str | None = None) -> MapNetworkPolicy:
    return make_network_policy("ggcnn", "depth", "ggcnn", checkpoint)


def ggcnn2(checkpoint: str | None = None) -> MapNetworkPolicy:
    return make_network_policy("ggcnn2", "depth", "ggcnn2", checkpoint)


def grconvnet(checkpoint: str | None = None) -> MapNetworkPolicy:
    return make_network_policy("grconvnet", "rgbd", "grconvnet", checkpoint)


def grconvnet_depth(checkpoint: str | None = None) -> MapNetworkPolicy:
    return make_network_policy("grconvnet", "depth", "grconvnet-depth", checkpoint)


def grconvnet_rgb(checkpoint: str | None = None) -> MapNetworkPolicy:
    return make_network_policy("grconvnet", "rgb", "grconvnet-rgb", checkpoint)
