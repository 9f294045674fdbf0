"""The Policy protocol and the loader that turns `--policy` into a policy object.

A policy is any object with predict(obs) -> GraspPrediction | Sequence[GraspPrediction] (best first).
Optional attributes: `name`, `needs` (a set of what the observation must carry beyond RGB-D, such as
{"mask"} or {"ground_truth"}) and `input_size`.  `--policy` takes a registered name (graspsim.registry:
graspsim's built-ins and any installed package's, through the `graspsim.policies` entry points),
`module:factory`, `path/to/file.py:factory` (the factory is called with the `--policy-arg key=value` pairs), or
a map network file: TorchScript `model.pt`, a `torch.export` program `model.pt2` or ONNX `model.onnx`.

A network file says how it is fed (graspsim.feeding: input kind, side, channel order, angle convention, width unit,
depth kind, hole filling, normalisation, crop, training scale, or a `profile` bundling a reference pipeline's) in,
first to last: `--policy-arg` keys, a `graspsim.json` inside it (`torch.jit.save(..., _extra_files=...)`,
`torch.export.save(..., extra_files=...)`; an ONNX file's metadata_props `graspsim_feed`), a sidecar `model.pt2.json`,
a scripted module's `graspsim_*` attributes, the input shape of a `.pt2` program or ONNX graph: the first wins.
"""

from __future__ import annotations

import contextlib
import difflib
import importlib
import importlib.util
import inspect
import json
import re
import sys
import warnings
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, Protocol

from graspsim.errors import PolicyError, is_control_character
from graspsim.feeding import FEED_KEYS as FEEDING_KEYS
from graspsim.feeding import PROFILE_KEY, FeedError, feed_from
from graspsim.grasp import GraspPrediction
from graspsim.onnx_network import NO_FEED, embedded_feed_place, read_onnx
from graspsim.registry import registered_policies
from graspsim.sensors.observation import Observation


class Policy(Protocol):
    """What graspsim calls: predict(obs), best grasp first.  load_policy checks it on the loaded object."""

    def predict(self, obs: Observation) -> GraspPrediction | Sequence[GraspPrediction]: ...


@dataclass(frozen=True)
class PolicyRef:
    """What the user asked for: picklable, so every worker process loads its own copy.  `instance`: a policy
    object already built in this process (graspsim.api.run's), which load_policy returns as it is; it runs in
    this process only, and a run records `spec` for it, so equality and identity ignore it."""

    spec: str
    args: tuple[tuple[str, Any], ...] = ()
    instance: Any = field(default=None, compare=False, repr=False)

    @property
    def kwargs(self) -> dict[str, Any]:
        return dict(self.args)


def slug(text: str) -> str:
    """Text made safe as one file or folder name."""
    return re.sub(r"[^A-Za-z0-9._=+-]+", "_", text).strip("_") or "_"


def policy_slug(ref: PolicyRef) -> str:
    """A policy as a file name: a file's stem, a factory's name, or the registered name; then its arguments
    (run directories, sweep cells)."""
    where, _, factory = ref.spec.rpartition(":") if ":" in ref.spec else ("", "", ref.spec)
    if where.endswith(".py"):
        name = Path(where).stem
    elif where:
        name = factory
    else:
        name = Path(factory).stem if factory.endswith((".pt", ".pt2", ".pth", ".ts", ".onnx")) else factory
    return slug("+".join([name, *(f"{key}={value}" for key, value in ref.args)]))


# what a run records of the command line's policy (run.json, summary.json, every table's header): a path or a
# name, never a document, and no control characters (which would rewrite the terminal of whoever reads it)
MAX_POLICY_TEXT_CHARS = 4096  # the longest path Linux opens
MAX_POLICY_ARGS = 64
POLICY_TEXT_WHY = "the longest path Linux opens; run.json, summary.json and every table's header record it"


def check_policy_text(text: str, flag: str) -> None:
    """PolicyError unless `text` (a --policy or a --policy-arg as typed) is a size a record holds, without
    control characters."""
    if len(text) > MAX_POLICY_TEXT_CHARS:
        raise PolicyError(
            f"{flag} {text[:60]!r}... ({len(text):,} characters): at most {MAX_POLICY_TEXT_CHARS:,} ({POLICY_TEXT_WHY})"
        )
    control = next((c for c in text if is_control_character(c)), None)
    if control is not None:
        raise PolicyError(f"{flag} {text!r}: holds the control character {control!r}, which no policy or value needs")


def parse_policy_args(pairs: Sequence[str]) -> tuple[tuple[str, Any], ...]:
    """`key=value` strings; values that parse as int, float or bool become those."""
    if len(pairs) > MAX_POLICY_ARGS:
        raise PolicyError(f"--policy-arg given {len(pairs)} times: at most {MAX_POLICY_ARGS} (no factory takes more)")
    out = []
    for pair in pairs:
        check_policy_text(pair, "--policy-arg")
        if "=" not in pair:
            raise PolicyError(f"--policy-arg {pair!r}: expected key=value")
        key, raw = pair.split("=", 1)
        value: Any = raw
        for cast in (int, float):
            try:
                value = cast(raw)
                break
            except ValueError:
                continue
        if raw.lower() in ("true", "false"):
            value = raw.lower() == "true"
        out.append((key.strip(), value))
    return tuple(out)


# ---- factories: module:factory, file.py:factory, registered names -------------------------------------------


def _import_factory(spec: str) -> Any:
    """The callable named by `module:factory` or `path/to/file.py:factory`."""
    where, attr = spec.rsplit(":", 1)
    if where.endswith(".py"):
        module = _import_file(spec, Path(where).expanduser().resolve())
    else:
        try:
            module = importlib.import_module(where)
        except Exception as exc:
            raise PolicyError(f"--policy {spec!r}: cannot import module {where!r}: {exc!r}") from exc
    try:
        return getattr(module, attr)
    except AttributeError:
        raise PolicyError(f"--policy {spec!r}: {where} has no attribute {attr!r}") from None


@contextlib.contextmanager
def _folder_on_import_path(folder: str) -> Iterator[None]:
    """The policy file's folder first on sys.path while it is imported, as `python file.py` has it, so the
    file imports the modules beside it, but never graspsim's own packages.  Afterwards the folder is searched
    last, off sys.path: a neighbour imported lazily inside predict() is still found, nothing installed is
    shadowed, and a spawned worker does not inherit it before it imports graspsim (graspsim.policy_folder)."""
    from graspsim.policy_folder import folder_first

    with folder_first(folder):
        yield


def _import_file(spec: str, path: Path) -> ModuleType:
    if not path.is_file():
        raise PolicyError(f"--policy {spec!r}: no such file {path}")
    mod_name = f"graspsim_user_policy_{abs(hash(str(path)))}"
    module_spec = importlib.util.spec_from_file_location(mod_name, path)
    if module_spec is None or module_spec.loader is None:
        raise PolicyError(f"--policy {spec!r}: cannot import {path}")
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[mod_name] = module
    try:
        with _folder_on_import_path(str(path.parent)):
            module_spec.loader.exec_module(module)
    except Exception as exc:
        raise PolicyError(f"--policy {spec!r}: importing {path} failed: {exc!r}") from exc
    return module


def _typed_as(key: str) -> str:
    """How the user passed a keyword: --oracle-mask is the CLI's own flag, everything else a --policy-arg."""
    return "--oracle-mask" if key == "oracle_mask" else f"--policy-arg {key!r}"


def _parameters_text(factory: Callable[..., Any], defaults: Mapping[str, Any]) -> str:
    """The factory's keyword parameters with their defaults (the entry's own where it overrides them)."""
    try:
        signature = inspect.signature(factory)
    except (TypeError, ValueError):
        return "not introspectable"
    parts = []
    for p in signature.parameters.values():
        if p.kind is p.VAR_KEYWORD:
            parts.append(f"**{p.name}")
        elif p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
            default = defaults.get(p.name, p.default)
            parts.append(p.name if default is p.empty else f"{p.name}={default!r}")
    return ", ".join(parts) or "no arguments"


def _argument_mismatch(factory: Callable[..., Any], kwargs: Mapping[str, Any], given: Mapping[str, Any]) -> str:
    """What the factory's signature refuses of the call: a keyword it has no parameter for, or a required
    parameter that nothing gives ("" when the call fits, takes **kwargs, or the signature cannot be read)."""
    try:
        params = list(inspect.signature(factory).parameters.values())
    except (TypeError, ValueError):
        return ""
    named = [p for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    if not any(p.kind is p.VAR_KEYWORD for p in params):
        unknown = [k for k in kwargs if k not in {p.name for p in named}]
        if unknown:
            return f"{_typed_as(unknown[0])} is not a parameter of its factory"
    missing = [p.name for p in named if p.default is p.empty and p.name not in given]
    return f"its factory needs --policy-arg {missing[0]}=VALUE" if missing else ""


def _call_factory(
    spec: str, factory: Callable[..., Any], kwargs: Mapping[str, Any], defaults: Mapping[str, Any]
) -> Any:
    """factory(**defaults, **kwargs), every failure one sentence naming the policy, the argument and the
    factory's parameters (the factory runs in the parent and in every worker: a traceback helps nobody)."""
    name = getattr(factory, "__qualname__", None) or type(factory).__name__
    parameters = _parameters_text(factory, defaults)
    opaque = parameters.startswith("**") or parameters == "not introspectable"  # a wrapper that forwards **kwargs
    accepted = "" if opaque else f"; {name} accepts: {parameters}"
    mismatch = _argument_mismatch(factory, kwargs, {**defaults, **kwargs})
    if mismatch:
        raise PolicyError(f"--policy {spec!r}: {mismatch}{accepted}")
    try:
        return factory(**{**defaults, **kwargs})
    except PolicyError:
        raise
    except TypeError as exc:
        found = re.search(r"unexpected keyword argument '(\w+)'", str(exc))
        if found and found.group(1) in kwargs:
            close = difflib.get_close_matches(found.group(1), [*FEED_KEYS, "checkpoint", "top_k"], n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise PolicyError(
                f"--policy {spec!r}: {_typed_as(found.group(1))} is not a parameter of its factory"
                f" ({exc}){hint}{accepted}"
            ) from None
        raise PolicyError(f"--policy {spec!r}: the factory raised {type(exc).__name__}: {exc}{accepted}") from exc
    except Exception as exc:
        args = ", ".join(f"{k}={v!r}" for k, v in kwargs.items()) or "no arguments"
        raise PolicyError(
            f"--policy {spec!r}: the factory raised {type(exc).__name__}: {exc} (called with {args}){accepted}"
        ) from exc


def load_policy(ref: PolicyRef) -> Policy:
    """Build the policy, or raise PolicyError naming what failed (before any attempt runs)."""
    if ref.instance is not None:
        return ref.instance
    name = Path(ref.spec).name
    if ref.spec.endswith(NETWORK_SUFFIXES) and ":" not in name:
        return load_network_file(ref.spec, **ref.kwargs)
    if ":" in ref.spec:
        policy = _call_factory(ref.spec, _import_factory(ref.spec), ref.kwargs, {})
    elif ref.spec in registered_policies():
        entry = registered_policies()[ref.spec]
        policy = _call_factory(ref.spec, entry.factory, ref.kwargs, entry.arguments)
    else:
        raise PolicyError(
            f"--policy {ref.spec!r}: not a registered policy ({', '.join(registered_policies()) or 'none'}),"
            " nor module:factory, nor file.py:factory, nor a network file (.pt TorchScript, .pt2 torch.export, .onnx)"
        )
    if not callable(getattr(policy, "predict", None)):
        raise PolicyError(
            f"--policy {ref.spec!r}: the factory returned {type(policy).__name__}, which has no predict()"
        )
    return policy


INPUT_IMAGES: dict[str, frozenset[str]] = {  # a policy's `inputs` -> the image names it adds to its needs
    "rgb": frozenset({"rgb"}),  # depth comes too: the harness reads it to place the grasp
    "depth": frozenset({"depth"}),
    "rgbd": frozenset({"rgb", "depth"}),
}
DEFAULT_INPUTS = "rgbd"  # a policy that declares no `inputs` gets both images, as every policy did before


def policy_inputs(policy: object) -> str:
    """The images a policy reads: its optional `inputs` attribute ("rgb", "depth" or "rgbd"), else "rgbd".

    A "depth" policy's observations have rgb None (no colour pass, no colour model); an "rgb" policy's carry
    depth as an "rgbd" one's do, noise included, since the harness places its grasp from that depth."""
    inputs = getattr(policy, "inputs", None) or DEFAULT_INPUTS
    if not isinstance(inputs, str) or inputs not in INPUT_IMAGES:
        name = getattr(policy, "name", type(policy).__name__)
        raise PolicyError(f"policy {name!r}: inputs must be one of {', '.join(INPUT_IMAGES)}, got {inputs!r}")
    return inputs


def policy_needs(policy: object) -> frozenset[str]:
    """What the policy's observations must carry: its declared `needs` and the images of its `inputs`, so the
    Rig renders and senses only those (a depth-only policy gets no RGB render and no colour model)."""
    return frozenset(getattr(policy, "needs", ()) or ()) | INPUT_IMAGES[policy_inputs(policy)]


# ---- network files: TorchScript (.pt) and torch.export programs (.pt2) ---------------------------------------

TORCHSCRIPT_SUFFIXES = (".pt", ".pth", ".ts", ".torchscript")
EXPORT_SUFFIXES = (".pt2",)
NETWORK_SUFFIXES = TORCHSCRIPT_SUFFIXES + EXPORT_SUFFIXES + (".onnx",)  # ONNX: graspsim.onnx_network
# what graspsim.json, a sidecar or the attributes may declare: every convention of the feed (graspsim.feeding)
# and a profile that supplies the ones not declared
FEED_KEYS = (*FEEDING_KEYS, PROFILE_KEY)
NETWORK_FILE_ARGS = (*FEED_KEYS, "top_k")  # the --policy-arg keys a network file takes
GRASPSIM_JSON = "graspsim.json"  # the extra file inside a network file that says how to feed it
DEFAULT_INPUT_KIND = "depth"
DEFAULT_INPUT_SIZE = 224
CHANNELS = {"depth": 1, "rgb": 3, "rgbd": 4}  # input channels per kind (DESIGN.md section 3)
KIND_OF_CHANNELS = {c: k for k, c in CHANNELS.items()}
NOT_DECLARED = "by default: nothing declares graspsim_input"


def _archive_format(path: Path) -> str:
    """What a torch zip archive holds, read from its member names without loading it: "export"
    (torch.export.save), "torchscript" (torch.jit.save), "traced" (a torch.jit.trace'd TorchScript module),
    "state_dict" (torch.save), or "unknown"."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = [n.split("/", 1)[-1] for n in archive.namelist()]
    except (zipfile.BadZipFile, OSError):
        return "unknown"
    if "archive_format" in names:
        return "export"
    if "constants.pkl" in names:
        return "traced" if "traced_inputs.pkl" in names else "torchscript"
    return "state_dict" if "data.pkl" in names else "unknown"


def _quiet_torchscript_load(path: Path, extra: dict[str, Any]) -> Any:
    """torch.jit.load without its deprecation warning, which would otherwise be printed into the progress bar
    by every process that loads the file; only that warning, only around this call."""
    import torch

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*torch\.jit\.load.* is deprecated", category=DeprecationWarning)
        warnings.filterwarnings("ignore", message=r".*torch\.jit\.load.* is deprecated", category=UserWarning)
        return torch.jit.load(str(path), map_location="cpu", _extra_files=extra)


def _program_input_shape(program: Any, spec: str) -> tuple[int | None, ...]:
    """The shape an exported program's one input was exported with (None for a dynamic dimension)."""
    names = list(program.graph_signature.user_inputs)
    if len(names) != 1:
        raise PolicyError(f"--policy {spec!r}: forward must take one tensor x; the exported program takes {names}")
    node = next(n for n in program.graph.nodes if n.op == "placeholder" and n.name == names[0])
    shape = getattr(node.meta.get("val"), "shape", None) or ()  # no recorded value: no shape to check
    return tuple(d if isinstance(d, int) else None for d in shape)


def _read_network_file(path: Path, spec: str) -> tuple[Any, str, str, tuple[int | None, ...]]:
    """(module, archive format, the embedded graspsim.json text, the exported input shape or ())."""
    import torch

    fmt = "onnx" if path.suffix.lower() == ".onnx" else _archive_format(path)
    extra: dict[str, Any] = {GRASPSIM_JSON: ""}
    try:
        if fmt == "onnx":  # its feed: the metadata_props graspsim_feed, in the place of graspsim.json
            module, shape, extra[GRASPSIM_JSON] = read_onnx(path, spec)
        elif fmt == "export":
            program = torch.export.load(str(path), extra_files=extra)
            module, shape = program.module(), _program_input_shape(program, spec)
        elif fmt in ("torchscript", "traced"):
            module, shape = _quiet_torchscript_load(path, extra), ()
        else:
            what = "a state_dict or checkpoint saved with torch.save" if fmt == "state_dict" else "not a torch archive"
            raise PolicyError(
                f"--policy {spec!r}: {path} is {what}, neither a TorchScript module (torch.jit.save) nor a"
                " torch.export program (torch.export.save); export the network itself (README: a map network file)"
            )
    except PolicyError:
        raise
    except Exception as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PolicyError(f"--policy {spec!r}: cannot load {path} ({fmt}): {first_line}") from exc
    text = extra[GRASPSIM_JSON]
    return module, fmt, text.decode() if isinstance(text, bytes) else str(text), shape


def _declared_feed(text: str, where: str, spec: str) -> dict[str, Any]:
    """The keys of a graspsim.json (embedded or sidecar): FEED_KEYS."""
    if not text.strip():
        return {}
    try:
        declared = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PolicyError(f"--policy {spec!r}: {where} is not JSON: {exc}") from None
    if not isinstance(declared, dict):
        raise PolicyError(f'--policy {spec!r}: {where} must be a JSON object such as {{"input": "rgbd"}}')
    unknown = [k for k in declared if k not in FEED_KEYS]
    if unknown:
        raise PolicyError(f"--policy {spec!r}: {where}: unknown key {unknown[0]!r}; accepted: {', '.join(FEED_KEYS)}")
    return declared


_EXPECTED = {
    "input": f"one of {', '.join(CHANNELS)}",
    "size": "an integer side in pixels, at least 8",
    "top_k": "a positive integer",
}


def _checked_value(key: str, value: Any, where: str, spec: str) -> Any:
    """The value of input, size or top_k, or a PolicyError naming where the bad value was declared (the other
    feed keys are checked by graspsim.feeding.Feed, which names them as well)."""
    integer = isinstance(value, int) and not isinstance(value, bool)
    if key == "input":
        ok = isinstance(value, str) and value in CHANNELS
    elif key in ("size", "top_k"):
        ok = integer and value >= (8 if key == "size" else 1)
    else:
        return value
    if not ok:
        raise PolicyError(f"--policy {spec!r}: {key} = {value!r} ({where}) must be {_EXPECTED[key]}")
    return value


def _feed_layers(path: Path, module: Any, embedded: str, kwargs: Mapping[str, Any], spec: str) -> list:
    """Where the feeding may be declared, first wins: --policy-arg, graspsim.json, sidecar, attributes."""
    sidecar = path.with_name(path.name + ".json")
    attributes = {k: getattr(module, f"graspsim_{k}") for k in FEED_KEYS if hasattr(module, f"graspsim_{k}")}
    return [
        ("--policy-arg", {k: v for k, v in kwargs.items() if k in FEED_KEYS}),
        (embedded_feed_place(path), _declared_feed(embedded, embedded_feed_place(path), spec)),
        (sidecar.name, _declared_feed(sidecar.read_text() if sidecar.is_file() else "", sidecar.name, spec)),
        ("the module's graspsim_* attributes", attributes),
    ]


def _apply_program_shape(
    values: dict[str, Any], sources: dict[str, str], shape: tuple[int | None, ...], spec: str
) -> None:
    """A .pt2 program fixes its input shape when exported: infer what is not declared, refuse what differs."""
    if len(shape) != 4:
        return
    batch, channels, height, width = shape
    exported = f"the program was exported for input [{', '.join('?' if d is None else str(d) for d in shape)}]"
    if batch not in (None, 1):
        raise PolicyError(f"--policy {spec!r}: {exported}; graspsim feeds one image: export with a [1, C, S, S] input")
    if channels is not None:
        if "input" in values and CHANNELS[values["input"]] != channels:
            raise PolicyError(
                f"--policy {spec!r}: the network expects {channels} input channels; set graspsim_input to match:"
                f" input {values['input']!r} ({sources['input']}) feeds {CHANNELS[values['input']]}"
            )
        if channels not in KIND_OF_CHANNELS:
            raise PolicyError(f"--policy {spec!r}: {exported}; graspsim feeds 1 (depth), 3 (rgb) or 4 (rgbd) channels")
        values.setdefault("input", KIND_OF_CHANNELS[channels])
        sources.setdefault("input", "the exported program's input shape")
    if height is not None and width is not None:
        if height != width:
            raise PolicyError(f"--policy {spec!r}: {exported}; the map adapter feeds a square S x S input")
        if values.get("size", height) != height:
            raise PolicyError(f"--policy {spec!r}: {exported}; size {values['size']} ({sources['size']}) differs")
        values.setdefault("size", height)
        sources.setdefault("size", "the exported program's input shape")


def load_network_file(path_text: str, **kwargs: Any) -> Policy:
    """A map network file (TorchScript .pt, torch.export .pt2, ONNX .onnx) as a MapNetworkPolicy.

    forward(x) -> (q, cos2θ, sin2θ, width), each [B, 1, S, S] (DESIGN.md section 3).  kwargs: the
    --policy-arg keys NETWORK_FILE_ARGS; how to feed the network is read as the module docstring says."""
    from graspsim.map_adapter import MapNetworkPolicy

    spec = path_text
    unknown = [k for k in kwargs if k not in NETWORK_FILE_ARGS]
    if unknown:
        raise PolicyError(
            f"--policy {spec!r}: {_typed_as(unknown[0])} is not accepted for a network file;"
            f" accepted: {', '.join(NETWORK_FILE_ARGS)}"
        )
    path = Path(path_text).expanduser()
    if not path.is_file():
        raise PolicyError(f"--policy {spec!r}: no such file")
    module, fmt, embedded, shape = _read_network_file(path, spec)
    values: dict[str, Any] = {}
    sources: dict[str, str] = {}
    for where, declared in _feed_layers(path, module, embedded, kwargs, spec):
        for key, value in declared.items():
            if key not in values:
                values[key], sources[key] = _checked_value(key, value, where, spec), where
    if fmt == "onnx" and not values:  # its shape says the channels and the side, never the conventions
        raise PolicyError(f"--policy {spec!r}: {path.name} declares no feed; {NO_FEED}")
    _apply_program_shape(values, sources, shape, spec)
    if "input" not in values and PROFILE_KEY not in values:
        traced = ", and a torch.jit.trace'd module keeps no Python attributes" if fmt == "traced" else ""
        values["input"], sources["input"] = DEFAULT_INPUT_KIND, NOT_DECLARED + traced
    if "size" not in values and PROFILE_KEY not in values:
        values["size"], sources["size"] = DEFAULT_INPUT_SIZE, "by default"
    top_k = _checked_value("top_k", kwargs.get("top_k", 1), "--policy-arg", spec)
    feed, feed_sources = declared_feed(values, sources, spec)
    if "crop" not in values and PROFILE_KEY not in values:
        feed_sources["crop"] = "by default: nothing declares graspsim_crop"
    return MapNetworkPolicy(module, name=path.stem, top_k=top_k, feed=feed, feed_sources=feed_sources)


def declared_feed(values: Mapping[str, Any], sources: Mapping[str, str], spec: str) -> tuple[Any, dict[str, str]]:
    """The graspsim.feeding.Feed that the declared values ask for (a profile's where they name one), and where
    each key came from; a bad value is one PolicyError naming the key, the value and where it was declared."""
    try:
        return feed_from({key: (values[key], sources[key]) for key in values})
    except FeedError as exc:
        raise PolicyError(f"--policy {spec!r}: {exc}") from None
