"""The built-in networks as policies (graspsim_policies.architectures.ARCHITECTURES): adapter and checkpoint.

A network policy without trained weights would only emit noise, so a built-in network refuses to run until
its checkpoint exists (graspsim/assets/weights/NAME.pt, where trained checkpoints will be shipped, or --policy-arg
checkpoint=PATH).  Checkpoints are torch.save({"arch", "input", "size", "state_dict"}) files; a target-class
network (drgnet) adds "segmenter_state_dict" and "classes", and a grid network may add "adapter_args".  A
checkpoint of another architecture or input kind than its policy's row is refused, since the row says what
the policy sees.

Three adapters turn a module into a policy: `map` (per-pixel maps, graspsim.map_adapter), `grid` (the
multimodal-fusion network's 7 x 7 grid of rectangles, graspsim_policies.mmfusion_policy) and `target` (the
segment-isolate-mask pipeline around DrGNet, graspsim_policies.target_selection).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from graspsim.errors import PolicyError
from graspsim.registry import policy_entry
from graspsim_policies.networks.build import build_network, build_segmenter

if TYPE_CHECKING:
    from graspsim_policies.architectures import Architecture


def runs_segmenter(arch: Architecture, oracle_mask: bool) -> bool:
    """Whether the policy runs a segmenter: a target-class network finds its class with one, unless it is given
    the renderer's instance mask (--oracle-mask)."""
    return arch.adapter == "target" and not oracle_mask


def wrap_network(
    arch: Architecture,
    input_kind: str,
    name: str,
    module: torch.nn.Module,
    top_k: int = 1,
    size: int | None = None,
    segmenter: torch.nn.Module | None = None,
    classes: tuple[str, ...] | None = None,
    oracle_mask: bool = False,
    adapter_args: dict[str, Any] | None = None,
    crop: str = "table",
    crop_source: str = "the default",
    feed: dict[str, tuple[Any, str]] | None = None,
) -> Any:
    """A module (trained or not) as a policy, through its architecture's adapter.  crop: the map adapter's
    crop mode (graspsim.map_adapter.CROP_MODES), "native" for weights trained at a dataset's own pixel scale.
    feed: {key: (value, where declared)} of graspsim.feeding's keys (a profile, the channel order, the angle
    convention...), for weights trained elsewhere; map networks only."""
    from graspsim.map_adapter import CROP_MODES

    size = int(size or arch.size)
    if feed and arch.adapter != "map":
        raise PolicyError(
            f"policy {name!r}: --policy-arg {next(iter(feed))} applies only to map networks; {arch.name} is fed by"
            f" its {arch.adapter} adapter (crop is the one feed key it takes)"
        )
    if oracle_mask and arch.adapter != "target":
        raise PolicyError(f"policy {name!r}: --oracle-mask applies only to target-class networks (drgnet)")
    if crop not in CROP_MODES:
        raise PolicyError(
            f"policy {name!r}: crop {crop!r} ({crop_source}) is not a crop mode; accepted: {', '.join(CROP_MODES)}"
        )
    if arch.adapter == "map":
        return _map_policy(arch, input_kind, name, module, top_k, size, crop, crop_source, feed or {})
    if arch.adapter == "grid":
        from graspsim_policies.mmfusion_policy import GridRegressionPolicy

        return GridRegressionPolicy(module, input_kind, size, name=name, top_k=top_k, crop=crop, **(adapter_args or {}))
    from graspsim_policies.target_selection import TargetGraspPolicy

    return TargetGraspPolicy(
        module,
        segmenter=None if oracle_mask else segmenter,
        classes=classes,
        oracle_mask=oracle_mask,
        input_size=size,
        name=name,
        top_k=top_k,
        crop=crop,
    )


def _map_policy(
    arch: Architecture,
    input_kind: str,
    name: str,
    module: torch.nn.Module,
    top_k: int,
    size: int,
    crop: str,
    crop_source: str,
    feed: dict[str, tuple[Any, str]],
) -> Any:
    """A map network behind graspsim's adapter, fed as declared: the row's input kind at the checkpoint's size and
    crop, overridden by a profile and any feed key given; a profile for other images than the row's is refused."""
    from graspsim.feeding import Feed, FeedError, feed_from
    from graspsim.map_adapter import MapNetworkPolicy

    default = Feed(input=input_kind, size=size, crop=crop, rgb_centred=dict(arch.options).get("rgb_centred", True))
    declared = {"crop": (crop, crop_source), **feed} if "profile" not in feed or crop_source.startswith("--") else feed
    try:
        chosen, sources = feed_from(declared, default)
    except FeedError as exc:
        raise PolicyError(f"policy {name!r}: {exc}") from None
    if chosen.input != input_kind:
        raise PolicyError(
            f"policy {name!r}: it sees {input_kind} input, and {sources['input']} feeds {chosen.input}; choose the"
            f" policy of that input, or declare --policy-arg input={input_kind}"
        )
    sources.setdefault("crop", crop_source)
    return MapNetworkPolicy(module, name=name, top_k=top_k, feed=chosen, feed_sources=sources)


def untrained_network_policy(
    arch: Architecture,
    input_kind: str,
    name: str,
    seed: int = 0,
    oracle_mask: bool = False,
    top_k: int = 1,
    crop: str = "table",
) -> Any:
    """The network's pipeline on freshly initialised weights (torch seed `seed`).

    For timing (the time does not depend on the weights) and for testing the pipeline around a network; its
    grasps are noise.  Never what `--policy NAME` runs.
    """
    torch.manual_seed(seed)
    return wrap_network(
        arch,
        input_kind,
        name,
        build_network(arch, input_kind),  # the grasp network first, then the segmenter: the seed's draws in order
        top_k,
        segmenter=build_segmenter() if runs_segmenter(arch, oracle_mask) else None,
        oracle_mask=oracle_mask,
        crop=crop,
        crop_source="the crop argument",
    )


def untrained_policy(name: str, seed: int = 0, oracle_mask: bool = False, top_k: int = 1) -> Any:
    """The registered network `name` on initial weights, as a `--policy module:factory` (`name=...`)."""
    return policy_entry(name).untrained(seed=seed, oracle_mask=oracle_mask, top_k=top_k)


def _checked_payload(arch: Architecture, input_kind: str, name: str, path: Path) -> dict[str, Any]:
    """The checkpoint, its state_dicts decoded to float32 from the codec its "weights" key names
    (graspsim.checkpoint: float32, float16 or int8 per channel), refused if it is another network's.

    A file that is not graspsim's checkpoint, for a network with a published layout (GG-CNN, GG-CNN2, GR-ConvNet),
    is read as its authors publish it (published_layouts: a whole pickled model read without running it, or a
    state dict), its names mapped onto graspsim's, with the "module_options" its weights need."""
    from graspsim.checkpoint import CheckpointError, decode_payload_state_dicts, read_checkpoint
    from graspsim_policies.networks import published_layouts as published

    try:
        payload = read_checkpoint(path)  # weights only; a file that fails is one sentence naming it and why
    except CheckpointError as exc:
        if not published.published_file(arch, path):
            raise PolicyError(f"policy {name!r}: {exc}") from None
        return published.published_payload(arch, input_kind, name, path)  # e.g. a whole pickled model
    if published.reads_as_published(arch, payload):
        return published.published_payload(arch, input_kind, name, path, payload)
    if not isinstance(payload, dict) or "state_dict" not in payload:
        raise PolicyError(f"policy {name!r}: checkpoint {path} is not a dict with a 'state_dict'")
    try:
        payload = decode_payload_state_dicts(payload)
    except ValueError as exc:
        raise PolicyError(f"policy {name!r}: checkpoint {path}: {exc}") from exc
    found = (payload.get("arch", arch.name), payload.get("input", input_kind))
    if found != (arch.name, input_kind):
        raise PolicyError(
            f"policy {name!r}: checkpoint {path} holds a {found[0]} network for {found[1]} input;"
            f" the policy is {arch.name} on {input_kind}"
        )
    return payload


def _load_segmenter(payload: dict[str, Any], name: str, path: Path) -> torch.nn.Module:
    if "segmenter_state_dict" not in payload:
        raise PolicyError(f"policy {name!r}: checkpoint {path} has no segmenter; train one or pass --oracle-mask")
    from graspsim.checkpoint import decode_state_dict

    segmenter = build_segmenter(payload.get("classes"))
    segmenter.load_state_dict(decode_state_dict(payload["segmenter_state_dict"]))  # float32 from any codec
    return segmenter


def load_network_policy(
    arch: Architecture,
    input_kind: str,
    name: str,
    default_checkpoint: Path,
    checkpoint: str | None = None,
    top_k: int = 1,
    oracle_mask: bool = False,
    crop: str | None = None,
    profile: str | None = None,
    channels: str | None = None,
    angle: str | None = None,
    angle_of: str | None = None,
    width_unit: float | None = None,
    depth: str | None = None,
    holes: str | None = None,
    depth_norm: str | None = None,
    scale: float | str | None = None,
) -> Any:
    """The built-in network policy `name`, loaded from its checkpoint (refused, naming the path, without one): a
    graspsim checkpoint, or a file as its authors publish it (graspsim_policies.networks.published_layouts).

    crop: the map adapter's crop mode; None takes the checkpoint's "crop" key (how its network was trained),
    else "table".  profile and the other feed keys (graspsim.feeding): how weights trained elsewhere are fed,
    e.g. profile="grconvnet-cornell" for the authors' Cornell GR-ConvNet."""
    given = {
        "profile": profile,
        "channels": channels,
        "angle": angle,
        "angle_of": angle_of,
        "width_unit": width_unit,
        "depth": depth,
        "holes": holes,
        "depth_norm": depth_norm,
        "scale": scale,
    }
    feed = {key: (value, f"--policy-arg {key}") for key, value in given.items() if value is not None}
    path = Path(checkpoint) if checkpoint else Path(default_checkpoint)
    if not path.is_file():
        raise PolicyError(
            f"policy {name!r} needs a trained checkpoint and there is none at {path}: train one"
            f" (graspsim train --policy {name} --data DIR --epochs E, README 'Training') or pass one with"
            " --policy-arg checkpoint=PATH"
        )
    try:
        payload = _checked_payload(arch, input_kind, name, path)
        module = build_network(arch, input_kind, payload.get("module_options"))  # a published file's channels
        module.load_state_dict(payload["state_dict"])  # decoded to float32 by _checked_payload
        segmenter = _load_segmenter(payload, name, path) if runs_segmenter(arch, oracle_mask) else None
    except PolicyError:
        raise
    except Exception as exc:
        raise PolicyError(f"policy {name!r}: cannot load checkpoint {path}: {exc!r}") from exc
    classes = payload.get("classes")
    return wrap_network(
        arch,
        input_kind,
        name,
        module,
        top_k,
        size=payload.get("size"),
        segmenter=segmenter,
        classes=tuple(classes) if classes else None,
        oracle_mask=oracle_mask,
        adapter_args=payload.get("adapter_args"),
        feed=feed,
        **_crop_choice(crop, payload, path),
    )


def _crop_choice(crop: str | None, payload: dict[str, Any], path: Path) -> dict[str, str]:
    """The crop mode and where it came from: --policy-arg crop, else the checkpoint's "crop", else "table"."""
    if crop is not None:
        return {"crop": crop, "crop_source": "--policy-arg crop"}
    if "crop" in payload:
        return {"crop": payload["crop"], "crop_source": f"the 'crop' key of checkpoint {path}"}
    return {"crop": "table", "crop_source": "the default"}


def training_recipe(arch: Architecture, input_kind: str, name: str, **kwargs: Any) -> Any:
    """How `graspsim train` trains the policy `name`'s network: a graspsim.registry.TrainingRecipe from
    graspsim_policies/networks/recipes.py, chosen by the architecture's name."""
    from graspsim_policies.networks.recipes import recipe_for

    return recipe_for(arch, input_kind, name, **kwargs)
