"""`graspsim export`: a shipped map network written as an ONNX model or a torch.export program, its feed declared
inside the file (ONNX: metadata_props graspsim_feed; .pt2: its graspsim.json extra file), so `graspsim run
--policy FILE` feeds it exactly as the built-in and a deployment pipeline gets the network it scored.

The file is read back through graspsim's own loader before the command says it is written: the feed it declares
must be the built-in's, and its maps the built-in's on a probe input, within MAP_TOLERANCE."""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path
from typing import Any

from graspsim import atomic
from graspsim.commands.common import writable_file
from graspsim.errors import GraspsimError, SpecError, shown_path
from graspsim.policy import CHANNELS, GRASPSIM_JSON, PolicyRef, check_policy_text, load_policy
from graspsim.registry import registered_policies

COMMANDS = (("export", "write a shipped map network as ONNX or a torch.export program, its feed declared"),)
FORMATS = {"onnx": ".onnx", "pt2": ".pt2"}  # --format -> the suffix its file must have
MAP_TOLERANCE = 1e-4  # largest difference of any map value between the file and the built-in on the probe input
DATA_DEPENDENT = (
    "its forward branches on its input's values (an `if` on a tensor, as LAH-Net's illumination gate), so no"
    " single graph holds it"
)


def register(sub: Any) -> None:
    """The `export` subcommand."""
    p = sub.add_parser("export", description=COMMANDS[0][1])
    p.add_argument(
        "--policy", required=True, metavar="NAME", help="a registered map network (ggcnn, grconvnet, ...) to write"
    )
    p.add_argument(
        "--format",
        required=True,
        choices=tuple(FORMATS),
        help="onnx: an ONNX model (ONNX Runtime runs it; needs graspsim[onnx]); pt2: a torch.export program",
    )
    p.add_argument("--out", required=True, metavar="FILE", help="the file to write: FILE.onnx or FILE.pt2")
    p.set_defaults(func=cmd_export)


def out_path(text: str, fmt: str) -> Path:
    """--out, refused before any work unless it ends in the format's suffix and can be written."""
    suffix = FORMATS[fmt]
    if Path(text).suffix.lower() != suffix:
        raise SpecError("command line", "--out", text, f"a --format {fmt} file ends in {suffix}: give FILE{suffix}")
    return writable_file(text, "--out")


def map_networks() -> list[str]:
    """The registered map networks with their trained weights present: what `export` writes."""
    return [n for n, e in registered_policies().items() if e.adapter == "map" and e.checkpoint_present()]


def exportable_policy(spec: str) -> Any:
    """The policy --policy names, refused unless it is a map network run by torch."""
    import torch

    from graspsim.map_adapter import MapNetworkPolicy

    check_policy_text(spec, "--policy")
    policy = load_policy(PolicyRef(spec))
    known = ", ".join(map_networks()) or "none"
    if not isinstance(policy, MapNetworkPolicy):
        raise GraspsimError(
            f"--policy {spec!r}: not a map network ({type(policy).__name__}); export writes those fed through the"
            f" map adapter: {known}"
        )
    if not isinstance(policy.module, torch.nn.Module):
        raise GraspsimError(f"--policy {spec!r}: its network is not a torch module (an ONNX file is written already)")
    return policy


def example_input(policy: Any) -> Any:
    """The [1, C, S, S] input the network is exported for, filled with a fixed pattern in [-1, 1] (the adapter's
    normalised range) so the read-back compares maps of a varied input."""
    import torch

    generator = torch.Generator().manual_seed(0)
    shape = (1, CHANNELS[policy.feed.input], policy.feed.size, policy.feed.size)
    return torch.rand(shape, generator=generator) * 2.0 - 1.0


def exported_program(policy: Any, example: Any, spec: str) -> Any:
    """torch.export's program of the network, or a sentence on why it has none."""
    import torch

    from graspsim.onnx_network import quiet_export

    try:
        with quiet_export():
            return torch.export.export(policy.module.eval(), (example,))
    except Exception as exc:
        name = type(exc).__name__
        if "DataDependent" in name:
            reason = DATA_DEPENDENT
        else:
            lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
            reason = f"{name}: {lines[0][:200] if lines else ''}"
        raise GraspsimError(
            f"--policy {spec!r}: torch.export cannot write the network as one graph: {reason}"
        ) from None


def file_bytes(policy: Any, fmt: str, spec: str) -> bytes:
    """The network as the format's file, the policy's feed declared in it."""
    import torch

    example = example_input(policy)
    program = exported_program(policy, example, spec)
    feed_text = json.dumps(policy.feed.declared())
    if fmt == "pt2":
        buffer = io.BytesIO()
        torch.export.save(program, buffer, extra_files={GRASPSIM_JSON: feed_text})
        return buffer.getvalue()
    from graspsim.onnx_network import onnxruntime_module, to_onnx

    onnxruntime_module("--format onnx")  # refused before minutes of export where it could not be run
    with torch.no_grad():
        outputs = len(policy.module(example))
    return to_onnx(program, example, feed_text, outputs)


def read_back(out: Path, policy: Any, spec: str) -> float:
    """The file loaded as `graspsim run` loads it: the largest map difference from the built-in's on the example
    input; GraspsimError (the file removed) where its feed or its maps differ."""
    import torch

    loaded = load_policy(PolicyRef(str(out)))
    example = example_input(policy)
    with torch.no_grad():
        pairs = zip(policy.module(example), loaded.module(example), strict=False)
        difference = max(float((a - b).abs().max()) for a, b in pairs)
    problem = ""
    if loaded.feed != policy.feed:
        problem = f"it declares the feed {loaded.feed.summary()}, not the built-in's {policy.feed.summary()}"
    elif not difference <= MAP_TOLERANCE:
        problem = f"its maps differ from the built-in's by {difference:.3g} (more than {MAP_TOLERANCE:g})"
    if problem:
        out.unlink(missing_ok=True)
        raise GraspsimError(f"--policy {spec!r}: the written {shown_path(out)} does not match: {problem}; removed")
    return difference


def cmd_export(args: argparse.Namespace) -> int:
    out = out_path(args.out, args.format)
    policy = exportable_policy(args.policy)
    atomic.write_bytes(out, file_bytes(policy, args.format, args.policy))
    difference = read_back(out, policy, args.policy)
    size_kb = out.stat().st_size / 1024
    print(
        f"wrote {shown_path(out)} ({args.format}, {size_kb:,.0f} KB): {args.policy} fed {policy.feed.summary()};"
        f" its maps are the built-in's within {difference:.2g} on a probe input; run it: graspsim run --policy {out}"
    )
    return 0
