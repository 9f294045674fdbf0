"""ONNX map networks: a `.onnx` file run by ONNX Runtime behind the one map adapter, and a map network written as
one (`graspsim export`, `graspsim policies --bench`).

ONNX is what deployment pipelines and most grasp repositories' export scripts produce.  graspsim.policy loads a
`.onnx` file as it loads a `.pt2` program: read_onnx gives it a module (OnnxMapNetwork: the session as the
torch-callable forward(x) -> (q, cos 2θ, sin 2θ, width) that MapNetworkPolicy runs unchanged), the graph input's
shape (checked against the declared feed as a program's is) and the feed declared in the model's metadata_props
under FEED_METADATA_KEY (a JSON object of graspsim.policy's FEED_KEYS, as a `.pt2`'s embedded graspsim.json); a
sidecar `model.onnx.json` and `--policy-arg` keys are read by graspsim.policy as for every network file.  ONNX
Runtime is an optional dependency (`pip install 'graspsim[onnx]'`), imported only here and only when used.

One intra-op and one inter-op thread per session: a prediction runs on one thread, as torch's do
(graspsim.time_limit), so a time and an outcome do not depend on the machine's core count.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from graspsim.errors import PolicyError

FEED_METADATA_KEY = "graspsim_feed"  # the metadata_props entry that says how the network is fed
INSTALL = "pip install 'graspsim[onnx]'"
INPUT_NAME = "x"
OUTPUT_NAMES = ("q", "cos2t", "sin2t", "width", "height")  # graspsim's map outputs, the optional height last
NO_FEED = (
    f"an ONNX file carries no feed of its own: declare one in its metadata_props {FEED_METADATA_KEY!r}"
    " (`graspsim export` writes it), in a sidecar FILE.onnx.json, or with --policy-arg (profile=NAME or input=...)"
)


def onnxruntime_module(why: str) -> Any:
    """onnxruntime, or a PolicyError saying how to install it."""
    try:
        import onnxruntime
    except ImportError:
        raise PolicyError(f"{why} needs ONNX Runtime, which is not installed: {INSTALL}") from None
    return onnxruntime


def one_thread_session(model: bytes, why: str) -> Any:
    """An ONNX Runtime CPU session of the serialised model on one intra-op and one inter-op thread."""
    ort = onnxruntime_module(why)
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.log_severity_level = 3  # errors only: its warnings would be printed into the progress bar
    return ort.InferenceSession(model, sess_options=options, providers=["CPUExecutionProvider"])


class OnnxMapNetwork:
    """An ONNX Runtime session as the module a MapNetworkPolicy runs: called with x [1, C, S, S] (a torch
    tensor), it returns the graph's outputs as torch tensors.  eval() and state_dict() are the parts of a torch
    module the adapter and the load check use (the digest of the file stands for its weights); it pickles as
    the model's bytes, so a copy sent to a worker opens its own session."""

    def __init__(self, model: bytes, name: str = "network.onnx", spec: str | None = None) -> None:
        self.model = bytes(model)
        self.name = name
        where = f"--policy {spec!r}" if spec is not None else f"the ONNX network {name}"
        self.session = one_thread_session(self.model, where)
        inputs = self.session.get_inputs()
        if len(inputs) != 1:
            names = [i.name for i in inputs]
            raise PolicyError(f"{where}: forward must take one tensor x; the ONNX graph takes {names}")
        if inputs[0].type != "tensor(float)":
            raise PolicyError(f"{where}: the graph's input {inputs[0].name!r} is {inputs[0].type}, not tensor(float)")
        self.input_name = inputs[0].name
        self.input_shape = tuple(d if isinstance(d, int) else None for d in inputs[0].shape)
        self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)

    def __call__(self, x: Any) -> tuple[Any, ...]:
        import torch

        array = np.ascontiguousarray(x.detach().cpu().numpy(), dtype=np.float32)
        outputs = self.session.run(None, {self.input_name: array})
        return tuple(torch.from_numpy(np.asarray(o)) for o in outputs)

    def eval(self) -> OnnxMapNetwork:
        return self  # an ONNX graph was exported in one mode: nothing to switch

    def state_dict(self) -> dict[str, Any]:
        import torch

        digest = hashlib.sha256(self.model).digest()
        return {"onnx_sha256": torch.frombuffer(bytearray(digest), dtype=torch.uint8)}

    def __reduce__(self) -> tuple[Any, ...]:
        return OnnxMapNetwork, (self.model, self.name)


def embedded_feed_place(path: Path) -> str:
    """Where a network file's own feed declaration is, as a run's records and errors name it: an ONNX file's
    metadata_props entry, a torch archive's graspsim.json extra file."""
    return f"{FEED_METADATA_KEY if path.suffix.lower() == '.onnx' else 'graspsim.json'} inside {path.name}"


def read_onnx(path: Path, spec: str) -> tuple[OnnxMapNetwork, tuple[int | None, ...], str]:
    """(the network, its graph input's shape, None for a dynamic dimension, and the feed its metadata_props
    declares under FEED_METADATA_KEY, "" where none): what graspsim.policy reads of a .pt2 program."""
    network = OnnxMapNetwork(Path(path).read_bytes(), Path(path).name, spec)
    return network, network.input_shape, network.metadata.get(FEED_METADATA_KEY, "")


@contextlib.contextmanager
def quiet_export() -> Iterator[None]:
    """torch.export's and torch.onnx's notes kept off the terminal while they trace: their warnings (torchvision's
    missing ops, deprecations), their log lines and the partial graph torch.export prints to stderr before it
    raises (thousands of lines for a large network; the exception says what failed)."""
    disabled = logging.root.manager.disable
    logging.disable(logging.WARNING)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        logging.disable(disabled)


def to_onnx(network: Any, example: Any, feed_text: str | None = None, outputs: int = 4) -> bytes:
    """A torch map network (a module, or its torch.export program) as a serialised ONNX model: torch.onnx's
    dynamo exporter, a fixed [1, C, S, S] input named INPUT_NAME, the feed declaration in metadata_props where
    `feed_text` is given.  The exporter's own graph optimiser is left off: ONNX Runtime optimises the graph as it
    opens it, and that optimiser costs minutes on a large network (HMISR's).  A forward that branches on its
    input's values (LAH-Net's illumination gate) has no single graph: torch.export's error is raised."""
    import torch

    try:
        import onnxscript  # noqa: F401  (torch.onnx's dynamo exporter builds the graph with it)
    except ImportError:
        raise PolicyError(f"writing ONNX needs onnxscript (torch.onnx's exporter), not installed: {INSTALL}") from None
    names: Sequence[str] = OUTPUT_NAMES[:outputs]
    with quiet_export():
        program = torch.onnx.export(
            network if isinstance(network, torch.export.ExportedProgram) else network.eval(),
            (example,),
            dynamo=True,
            optimize=False,
            external_data=False,
            verbose=False,
            input_names=[INPUT_NAME],
            output_names=list(names),
        )
    if program is None:
        raise RuntimeError("torch.onnx.export returned no program")
    if feed_text is not None:
        program.model.metadata_props[FEED_METADATA_KEY] = feed_text
    return program.model_proto.SerializeToString()


__all__ = [
    "FEED_METADATA_KEY",
    "INSTALL",
    "NO_FEED",
    "OnnxMapNetwork",
    "embedded_feed_place",
    "quiet_export",
    "read_onnx",
    "to_onnx",
]
