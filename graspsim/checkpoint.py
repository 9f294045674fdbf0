"""The weight codec of shipped checkpoints: float32, float16, or int8 with one float16 scale per output channel.

A shipped checkpoint must stay under 10 MB; LAH-Net's 6.84 M parameters are 13.7 MB even in float16, so
the largest tensors are stored as int8 when float16 would not fit.  Codecs, named in the checkpoint's
"weights" key so a user (and `graspsim policies`) can tell what was shipped:

- "float32": the state_dict as trained;
- "float16": every floating parameter as float16; buffers (BN running statistics, counters) as they are;
- "int8-per-channel": as float16, and in addition every floating parameter of at least INT8_MIN_ELEMENTS
  elements becomes {"int8": q, "scale": s}: q = round(w / s) clamped to [-127, 127] (int8, w's shape) and s
  (float16, one per slice along dim 0, the output channel of a convolution or linear layer; the input
  channel of a transposed convolution, whose dim 0 it is) = max |w| over the slice / 127, symmetric.

Every encoded value is a tensor or a plain dict of tensors, so a checkpoint still loads with
torch.load(weights_only=True); `decode_state_dict` turns any of them back into float32 tensors for
load_state_dict.  torch is imported inside the functions: importing graspsim must not import it.

`read_checkpoint` is how graspsim opens a checkpoint it did not necessarily write: weights only (torch's
weights_only unpickler, which refuses to build any object but tensors and plain data, so a pickle that would
run code when loaded runs nothing), torch's warnings kept out of the progress bar, and a file that fails to load
refused in one sentence naming it and why (never torch's advice to load it with weights_only=False, which would
run whatever a hostile file holds).
"""

from __future__ import annotations

import io
import pickle
import re
import warnings
import zipfile
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from graspsim.errors import GraspsimError, shown_path

if TYPE_CHECKING:
    import torch

CODECS = ("float32", "float16", "int8-per-channel")
WEIGHTS_KEY = "weights"  # the checkpoint key naming the codec of its state_dicts
SHIP_LIMIT_BYTES = 10_000_000
INT8_MIN_ELEMENTS = 4096  # smaller tensors (biases, norms) cost little and are the most sensitive to rounding
INT8_LEVELS = 127  # symmetric: -127..127, so that +w and -w round alike


class CheckpointError(GraspsimError):
    """A checkpoint file that cannot be loaded as weights: the message names the file and why, in one sentence."""


def _why_unloadable(exc: BaseException, path: Path) -> str:
    """What is wrong with a file torch.load(weights_only=True) refused, in words (torch's own text advises an
    unsafe retry; this says what the file is)."""
    text = str(exc)
    found = re.search(r"GLOBAL ([\w.]+)", text) or re.search(r"[Uu]nsupported global: ([\w.]+)", text)
    if found:
        return (
            f"it asks to build the Python object {found.group(1)} while loading, and graspsim loads weights only"
            " (tensors and plain data), so nothing in it was run"
        )
    if isinstance(exc, EOFError) or path.stat().st_size == 0:
        return "it is empty"
    if zipfile.is_zipfile(path):
        return "it is a zip archive but not one torch.save wrote (or a damaged one)"
    if isinstance(exc, pickle.UnpicklingError):
        return "it is not a torch checkpoint: neither torch.save's zip archive nor a plain pickle of tensors"
    first = text.strip().splitlines()[0] if text.strip() else type(exc).__name__
    return f"torch could not read it ({type(exc).__name__}: {first[:200]})"


def read_checkpoint(path: str | Path) -> Any:
    """torch.load(path, weights_only=True) on the CPU, torch's warnings silenced, or CheckpointError: one
    sentence naming the file and why it does not load (a missing file, a folder, not a checkpoint, a pickle
    that asks for Python objects beyond tensors, which is never run)."""
    import torch

    path = Path(path)
    where = f"checkpoint {shown_path(path)}"
    if not path.exists():
        raise CheckpointError(f"{where}: no such file")
    if not path.is_file():
        raise CheckpointError(f"{where}: is not a file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. "Detected pickle protocol 4": the sentence below says it all
            return torch.load(path, map_location="cpu", weights_only=True)
    except OSError as exc:
        raise CheckpointError(f"{where}: cannot be read ({exc.strerror or type(exc).__name__})") from None
    except Exception as exc:
        raise CheckpointError(f"{where} does not load: {_why_unloadable(exc, path)}") from None


def _check_codec(codec: str) -> None:
    if codec not in CODECS:
        raise ValueError(f"weight codec {codec!r} is not one of {', '.join(CODECS)}")


def quantise_per_channel(weight: torch.Tensor) -> dict[str, torch.Tensor]:
    """{"int8": q, "scale": s}: symmetric int8 with one float16 scale per slice along dim 0, round to nearest."""
    import torch

    w = weight.detach().to("cpu", torch.float32)
    peak = w.reshape(w.shape[0], -1).abs().amax(dim=1)
    scale = (peak / INT8_LEVELS).to(torch.float16)
    scale = torch.where(scale > 0, scale, torch.ones_like(scale))  # an all-zero slice: any scale decodes to 0
    shape = (-1,) + (1,) * (w.ndim - 1)
    q = torch.round(w / scale.to(torch.float32).reshape(shape)).clamp(-INT8_LEVELS, INT8_LEVELS)
    return {"int8": q.to(torch.int8).contiguous(), "scale": scale.contiguous()}


def dequantise(value: Mapping[str, torch.Tensor]) -> torch.Tensor:
    """The float32 tensor of a quantise_per_channel dict."""
    import torch

    q, scale = value["int8"], value["scale"]
    shape = (-1,) + (1,) * (q.ndim - 1)
    return q.to(torch.float32) * scale.to(torch.float32).reshape(shape)


def is_quantised(value: Any) -> bool:
    return isinstance(value, Mapping) and "int8" in value and "scale" in value


def encode_state_dict(state_dict: Mapping[str, torch.Tensor], codec: str, keep: Collection[str] = ()) -> dict[str, Any]:
    """A contiguous CPU copy of `state_dict` in `codec`; the keys in `keep` (the module's buffers) as they are."""
    _check_codec(codec)
    out: dict[str, Any] = {}
    for key, tensor in state_dict.items():
        value = tensor.detach().to("cpu").contiguous().clone()
        if codec == "float32" or key in keep or not value.is_floating_point():
            out[key] = value
        elif codec == "int8-per-channel" and value.ndim >= 1 and value.numel() >= INT8_MIN_ELEMENTS:
            out[key] = quantise_per_channel(value)
        else:
            out[key] = value.half()
    return out


def encode_module(module: torch.nn.Module, codec: str) -> dict[str, Any]:
    """The module's state_dict in `codec`, its buffers (BN running statistics, counters) left as they are."""
    buffers = {name for name, _ in module.named_buffers()}
    return encode_state_dict(module.state_dict(), codec, keep=buffers)


def decode_state_dict(state_dict: Mapping[str, Any]) -> dict[str, torch.Tensor]:
    """float32 tensors for load_state_dict from any codec's state_dict (a float32 one comes back unchanged);
    non-floating tensors (counters) as stored."""
    import torch

    out: dict[str, torch.Tensor] = {}
    for key, value in state_dict.items():
        if is_quantised(value):
            out[key] = dequantise(value)
        elif isinstance(value, torch.Tensor):
            out[key] = value.float() if value.is_floating_point() else value
        else:
            raise ValueError(f"state_dict entry {key!r} is a {type(value).__name__}, neither a tensor nor int8 codec")
    return out


def _tensor_bytes(value: Any) -> int:
    """The bytes of every tensor in a nest of dicts, lists and tuples."""
    import torch

    if isinstance(value, torch.Tensor):
        return value.numel() * value.element_size()
    if isinstance(value, Mapping):
        return sum(_tensor_bytes(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return sum(_tensor_bytes(v) for v in value)
    return 0


def payload_bytes(payload: Mapping[str, Any]) -> int:
    """The size torch.save gives `payload`, written to memory."""
    import torch

    buffer = io.BytesIO()
    torch.save(dict(payload), buffer)
    return buffer.tell()


def encode_payload(
    payload: Mapping[str, Any],
    modules: Mapping[str, torch.nn.Module],
    codec: str | None = None,
    limit_bytes: int = SHIP_LIMIT_BYTES,
) -> dict[str, Any]:
    """`payload` with each modules[key]'s state_dict under key, in `codec`, and "weights" naming it.

    codec None: the first of float32, float16, int8-per-channel whose file fits `limit_bytes` (int8 when none
    does: it is the smallest)."""
    candidates = (codec,) if codec is not None else CODECS
    for name in candidates:
        encoded = {**payload, **{key: encode_module(m, name) for key, m in modules.items()}, WEIGHTS_KEY: name}
        if codec is not None or name == CODECS[-1]:
            return encoded
        # the tensors alone are a lower bound of the file: only a candidate under it is worth serialising
        if _tensor_bytes(encoded) <= limit_bytes and payload_bytes(encoded) <= limit_bytes:
            return encoded
    raise AssertionError("unreachable: the last codec is always returned")


def decode_payload_state_dicts(payload: Mapping[str, Any]) -> dict[str, Any]:
    """The checkpoint with every *state_dict key decoded to float32 (a codec it does not know is refused)."""
    codec = payload.get(WEIGHTS_KEY, "float32")
    if codec not in CODECS:
        raise ValueError(
            f"the checkpoint's {WEIGHTS_KEY!r} is {codec!r}, not a codec graspsim knows ({', '.join(CODECS)})"
        )
    out = dict(payload)
    for key, value in payload.items():
        if key.endswith("state_dict") and isinstance(value, Mapping):
            out[key] = decode_state_dict(value)
    return out


__all__ = [
    "CODECS",
    "CheckpointError",
    "INT8_MIN_ELEMENTS",
    "SHIP_LIMIT_BYTES",
    "WEIGHTS_KEY",
    "decode_payload_state_dicts",
    "decode_state_dict",
    "dequantise",
    "encode_module",
    "encode_payload",
    "encode_state_dict",
    "is_quantised",
    "payload_bytes",
    "quantise_per_channel",
    "read_checkpoint",
]
