"""Reading the weights out of a checkpoint as a network's authors publish it, without running any of it.

Authors often publish a whole pickled model (`torch.save(model)`): a pickle of their own classes, which a plain
`torch.load` opens only by importing their code and which `torch.load(weights_only=True)` refuses.  A pickle can
run any code when it is loaded (a `__reduce__` naming `os.system` is enough), so graspsim never unpickles such a
file with a normal unpickler.  `read_published_state_dict` reads it with a restricted one instead:

- the few functions torch rebuilds tensors and plain containers with (ALLOWED_CALLS) are replaced by graspsim's
  own, which only record what to build; storage types (STORAGE_DTYPES) become inert markers of their dtype;
- every other global (the authors' classes, torch.nn's module classes) becomes an inert stand-in
  (`PublishedModule`): nothing is imported, and all it keeps is the state pickled with it (`_parameters`,
  `_buffers`, `_modules`), from which the usual flat state dict is rebuilt;
- a global that the pickle asks to *call* (through REDUCE or INST) and that is not in ALLOWED_CALLS is refused by
  name (RefusedGlobalError) at the point it would have been called: nothing in the file is ever run.

Both of torch.save's formats are read: the zip archive (`<name>/data.pkl` and `<name>/data/<key>`) and the legacy
stream (a magic-number pickle, the protocol version, system information, the object pickle, the list of storage
keys, then each storage as an 8-byte element count and its raw bytes).  torch is imported inside the functions:
importing graspsim must not import it.
"""

from __future__ import annotations

import io
import pickle
import zipfile
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from graspsim.checkpoint import CheckpointError
from graspsim.errors import shown_path

if TYPE_CHECKING:
    import torch

LEGACY_MAGIC = 0x1950A86A20F9469CFC6C  # the first pickle of torch.save's legacy (non-zip) format
LEGACY_PROTOCOL = 1001
WRAPPER_KEYS = ("state_dict", "model_state_dict", "model")  # a training script's dict around the weights

# The storage types a tensor's persistent id names, and the dtype each holds (torch.UntypedStorage: raw bytes).
STORAGE_DTYPES: dict[str, str] = {
    "torch.FloatStorage": "float32",
    "torch.DoubleStorage": "float64",
    "torch.HalfStorage": "float16",
    "torch.BFloat16Storage": "bfloat16",
    "torch.LongStorage": "int64",
    "torch.IntStorage": "int32",
    "torch.ShortStorage": "int16",
    "torch.CharStorage": "int8",
    "torch.ByteStorage": "uint8",
    "torch.BoolStorage": "bool",
    "torch.UntypedStorage": "uint8",
}

# Python 2 module names a protocol-2 pickle uses (the default unpickler maps them; find_class sees them raw).
_PY2_MODULES = {"__builtin__": "builtins", "copy_reg": "copyreg"}


class RefusedGlobalError(CheckpointError):
    """A pickle asked to call a Python object graspsim does not allow; `name` is its dotted name."""

    def __init__(self, message: str, name: str) -> None:
        super().__init__(message)
        self.name = name


class _RefusedCallError(Exception):
    """Raised inside the unpickler where a global would be called; turned into RefusedGlobalError naming the file."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.name = name


@dataclass(frozen=True)
class _Storage:
    """A storage named by a persistent id: its key, dtype, element count and offset into the root storage."""

    key: str
    dtype: str
    numel: int
    offset: int = 0


@dataclass(frozen=True)
class _Tensor:
    """A tensor to build once the storages' bytes are known: torch's (storage, offset, size, stride)."""

    storage: _Storage
    offset: int
    size: tuple[int, ...]
    stride: tuple[int, ...]


class _StorageType:
    """The inert marker a storage-type global becomes: a name and a dtype, refused if called."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.dtype = STORAGE_DTYPES[name]

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        raise _RefusedCallError(self.name)


class _StandInType(type):
    """The metaclass of stand-ins: creating one without arguments (NEWOBJ) is inert, calling one is refused."""

    global_name: str

    def __call__(cls, *args: Any, **kwargs: Any) -> Any:
        raise _RefusedCallError(cls.global_name)


class PublishedModule(metaclass=_StandInType):
    """The inert stand-in for an object of a class named in a published pickle (an nn.Module of the authors' or
    torch's): `global_name` is the class's dotted name, `state` the dict pickled with the object.  Nothing of the
    class is imported or run."""

    global_name = "?"

    def __new__(cls, *args: Any, **kwargs: Any) -> PublishedModule:
        self = object.__new__(cls)
        self.state = {}
        return self

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) == 2:  # (dict state, slot state)
            state = {**(state[0] or {}), **(state[1] or {})}
        self.state = dict(state) if isinstance(state, Mapping) else {}

    def __repr__(self) -> str:
        return f"<stand-in for {self.global_name}>"


def _tuple_of_ints(value: Any, what: str) -> tuple[int, ...]:
    if not isinstance(value, tuple) or not all(type(v) is int for v in value):
        raise ValueError(f"a tensor's {what} is not a tuple of integers")
    return value


def _rebuild_tensor(storage: Any, offset: Any, size: Any, stride: Any, *ignored: Any) -> _Tensor:
    """graspsim's torch._utils._rebuild_tensor / _rebuild_tensor_v2: records the tensor; requires_grad, backward
    hooks and metadata (the rest of v2's arguments) do not change its values."""
    if not isinstance(storage, _Storage) or type(offset) is not int:
        raise ValueError("a tensor is rebuilt from something other than a storage and an offset")
    size, stride = _tuple_of_ints(size, "size"), _tuple_of_ints(stride, "stride")
    if len(size) != len(stride):
        raise ValueError("a tensor's size and stride differ in length")
    return _Tensor(storage, offset, size, stride)


def _rebuild_parameter(data: Any, *ignored: Any) -> _Tensor:
    """graspsim's torch._utils._rebuild_parameter(_with_state): a parameter's values are its data's."""
    if not isinstance(data, _Tensor):
        raise ValueError("a parameter is rebuilt from something other than a tensor")
    return data


# The only globals a published pickle may call, by exact name, each replaced by a function of graspsim's own.
ALLOWED_CALLS: dict[str, Any] = {
    "collections.OrderedDict": OrderedDict,  # module dicts, hooks, state dicts
    "builtins.set": set,  # _non_persistent_buffers_set, in protocol 2
    "torch._utils._rebuild_tensor": _rebuild_tensor,
    "torch._utils._rebuild_tensor_v2": _rebuild_tensor,
    "torch._utils._rebuild_parameter": _rebuild_parameter,
    "torch._utils._rebuild_parameter_with_state": _rebuild_parameter,
}


class _RestrictedUnpickler(pickle.Unpickler):
    """Unpickles with ALLOWED_CALLS, storage markers and inert stand-ins only; `storages` collects every storage a
    persistent id names (key -> _Storage)."""

    def __init__(self, file: io.BytesIO, legacy: bool) -> None:
        super().__init__(file)
        self.legacy = legacy
        self.storages: dict[str, _Storage] = {}
        self._stand_ins: dict[str, type] = {}

    def find_class(self, module: str, name: str) -> Any:
        full = f"{_PY2_MODULES.get(module, module)}.{name}"
        if full in ALLOWED_CALLS:
            return ALLOWED_CALLS[full]
        if full in STORAGE_DTYPES:
            return _StorageType(full)
        if full not in self._stand_ins:
            self._stand_ins[full] = _StandInType("PublishedModule", (PublishedModule,), {"global_name": full})
        return self._stand_ins[full]

    def persistent_load(self, pid: Any) -> Any:
        if not isinstance(pid, tuple) or not pid:
            raise pickle.UnpicklingError("a persistent id is not a tuple")
        if pid[0] == "module" and self.legacy:  # ("module", class, source file, source): the class itself
            if not (isinstance(pid[1], type) and issubclass(pid[1], PublishedModule)):
                raise pickle.UnpicklingError("a legacy module id does not name a class")
            return pid[1]
        if pid[0] != "storage" or len(pid) not in (5, 6) or not isinstance(pid[1], _StorageType):
            raise pickle.UnpicklingError(f"a persistent id of kind {str(pid[0])[:40]!r} is not a storage")
        _, storage_type, key, _location, numel, *view = pid
        if not isinstance(key, str) or type(numel) is not int or numel < 0:
            raise pickle.UnpicklingError("a storage id has no key or element count")
        root = self.storages.setdefault(key, _Storage(key, storage_type.dtype, numel))
        if root.dtype != storage_type.dtype or root.numel != numel:
            raise pickle.UnpicklingError(f"storage {key} is named with two types or sizes")
        if view and view[0] is not None:  # legacy (view key, offset, size): a slice of the root storage
            _view_key, offset, size = view[0]
            if type(offset) is not int or type(size) is not int or offset < 0 or offset + size > numel:
                raise pickle.UnpicklingError(f"a view of storage {key} lies outside it")
            return _Storage(key, root.dtype, size, offset)
        return root


def _refusal(path: Path, name: str) -> RefusedGlobalError:
    shown = f"{name.split('.', 1)[1]} ({name})" if name.startswith("builtins.") else name
    return RefusedGlobalError(
        f"checkpoint {shown_path(path)} does not load: it asks to call the Python object {shown} while loading,"
        " which graspsim never does (it reads tensors and the module tree only), so nothing in it was run",
        name,
    )


def _unpickle(data: io.BytesIO, legacy: bool) -> tuple[Any, dict[str, _Storage]]:
    unpickler = _RestrictedUnpickler(data, legacy)
    return unpickler.load(), unpickler.storages


def _zip_record_prefix(archive: zipfile.ZipFile) -> str | None:
    """The folder of a torch.save archive ("archive/" for "archive/data.pkl"), or None if it has no data.pkl."""
    found = [n for n in archive.namelist() if n.endswith("/data.pkl") and n.count("/") == 1]
    return found[0][: -len("data.pkl")] if len(found) == 1 else None


def is_legacy_torch_file(path: str | Path) -> bool:
    """Whether the file begins as torch.save's legacy format does (its magic-number pickle)."""
    try:
        with open(path, "rb") as f:
            head = f.read(64)
        return head[:1] == b"\x80" and _unpickle(io.BytesIO(head), legacy=True)[0] == LEGACY_MAGIC
    except Exception:  # the restricted unpickler on a file's first bytes: anything else is simply not the magic
        return False


def is_torch_save_file(path: str | Path) -> bool:
    """Whether the file is one torch.save wrote, in either format (read from its first bytes or its zip index)."""
    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as archive:
                return _zip_record_prefix(archive) is not None
    except (OSError, zipfile.BadZipFile):
        return False
    return is_legacy_torch_file(path)


def _read_zip(path: Path) -> tuple[Any, dict[str, _Storage], dict[str, bytes]]:
    with zipfile.ZipFile(path) as archive:
        prefix = _zip_record_prefix(archive)
        names = set(archive.namelist())
        if prefix is None:
            raise ValueError("it is a zip archive without torch.save's data.pkl")
        if f"{prefix}constants.pkl" in names or any(n.startswith(f"{prefix}code/") for n in names):
            raise ValueError("it is a TorchScript module (torch.jit.save), not a checkpoint: give it as --policy FILE")
        if f"{prefix}byteorder" in names and archive.read(f"{prefix}byteorder").strip() != b"little":
            raise ValueError("its tensors are stored big-endian")
        tree, storages = _unpickle(io.BytesIO(archive.read(f"{prefix}data.pkl")), legacy=False)
        raw: dict[str, bytes] = {}
        for key in storages:
            record = f"{prefix}data/{key}"
            if record not in names:
                raise ValueError(f"storage {key} is missing from the archive")
            raw[key] = archive.read(record)
    return tree, storages, raw


def _read_legacy(path: Path) -> tuple[Any, dict[str, _Storage], dict[str, bytes]]:
    stream = io.BytesIO(path.read_bytes())
    if _unpickle(stream, legacy=True)[0] != LEGACY_MAGIC:
        raise ValueError("it is not a torch.save file")
    if _unpickle(stream, legacy=True)[0] != LEGACY_PROTOCOL:
        raise ValueError("it is written in a torch.save protocol other than 1001")
    sys_info = _unpickle(stream, legacy=True)[0]
    if isinstance(sys_info, Mapping) and sys_info.get("little_endian") is False:
        raise ValueError("its tensors are stored big-endian")
    tree, storages = _unpickle(stream, legacy=True)
    keys = _unpickle(stream, legacy=True)[0]
    if not isinstance(keys, list) or set(keys) != set(storages):
        raise ValueError("its list of storages does not match the storages its tensors name")
    import torch

    raw: dict[str, bytes] = {}
    for key in keys:
        count = int.from_bytes(stream.read(8), "little")
        size = count * getattr(torch, storages[key].dtype).itemsize
        if count != storages[key].numel or len(chunk := stream.read(size)) != size:
            raise ValueError(f"storage {key} holds another number of elements than its tensors say, or is cut short")
        raw[key] = chunk
    return tree, storages, raw


def _part(state: Mapping[str, Any], key: str, prefix: str) -> Mapping[str, Any]:
    """A module's _parameters, _buffers or _modules: a dict of names (empty where the state has none)."""
    part = state.get(key) or {}
    if not isinstance(part, Mapping) or not all(isinstance(k, str) for k in part):
        raise ValueError(f"the {key} of its module {prefix or '(root)'} are not a dict of names")
    return part


def _module_tensors(module: PublishedModule, prefix: str, out: dict[str, Any], depth: int = 0) -> None:
    """module.state_dict()'s entries, from the stand-in's pickled state: its parameters, its persistent buffers,
    then each child's under "name."; a None parameter, buffer or child is left out, as torch does."""
    if depth > 100:
        raise ValueError("its module tree is nested more than 100 deep")
    state = module.state
    skipped = state.get("_non_persistent_buffers_set") or set()
    if not isinstance(skipped, (set, frozenset)):
        raise ValueError(f"the non-persistent buffers of its module {prefix or '(root)'} are not a set")
    entries = [*_part(state, "_parameters", prefix).items()]
    entries += [(k, v) for k, v in _part(state, "_buffers", prefix).items() if k not in skipped]
    for name, value in entries:
        if value is not None:
            out[f"{prefix}{name}"] = value
    for name, child in _part(state, "_modules", prefix).items():
        if isinstance(child, PublishedModule):
            _module_tensors(child, f"{prefix}{name}.", out, depth + 1)
        elif child is not None:
            raise ValueError(f"its module {prefix}{name} is a {type(child).__name__}, not a module")


def _flat_tensors(tree: Any) -> dict[str, Any]:
    """The flat state dict in what was unpickled: a module tree, a state dict, or a dict wrapping either."""
    if isinstance(tree, PublishedModule):
        out: dict[str, Any] = {}
        _module_tensors(tree, "", out)
        return out
    if isinstance(tree, Mapping):
        if tree and all(isinstance(k, str) and isinstance(v, _Tensor) for k, v in tree.items()):
            return dict(tree)
        for key in WRAPPER_KEYS:
            if isinstance(tree.get(key), (Mapping, PublishedModule)):
                return _flat_tensors(tree[key])
        raise ValueError(
            f"it holds a dict ({', '.join(map(str, list(tree)[:5]))}) that is neither a state dict nor one under"
            f" {', '.join(WRAPPER_KEYS)}"
        )
    raise ValueError(f"it holds a {type(tree).__name__}, neither a module nor a state dict")


def _build(tensor: _Tensor, raw: Mapping[str, bytes], cache: dict[str, torch.Tensor]) -> torch.Tensor:
    import torch

    storage = tensor.storage
    if storage.key not in cache:
        dtype = getattr(torch, storage.dtype)
        data = raw[storage.key]
        if len(data) != storage.numel * dtype.itemsize:
            raise ValueError(f"storage {storage.key} holds {len(data)} bytes, not {storage.numel} {storage.dtype}")
        cache[storage.key] = torch.frombuffer(bytearray(data), dtype=dtype) if data else torch.empty(0, dtype=dtype)
    flat = cache[storage.key][storage.offset : storage.offset + storage.numel]
    if any(s < 0 for s in tensor.size) or any(st < 0 for st in tensor.stride) or tensor.offset < 0:
        raise ValueError("a tensor has a negative size, stride or offset")
    if 0 not in tensor.size:
        last = tensor.offset + sum((s - 1) * st for s, st in zip(tensor.size, tensor.stride, strict=True))
        if last >= flat.numel():
            raise ValueError(f"a tensor of size {list(tensor.size)} reaches past its storage {storage.key}")
    return torch.as_strided(flat, tensor.size, tensor.stride, tensor.offset).clone()


def read_published_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """The flat state dict (dotted names, as module.state_dict() gives) of a torch.save file of either format: a
    whole pickled model, a plain state dict, or a dict holding one under state_dict / model_state_dict / model.

    Nothing in the file is imported or run: a global it asks to call beyond ALLOWED_CALLS raises
    RefusedGlobalError naming it; any other fault is CheckpointError, one sentence naming the file and why."""
    path = Path(path)
    where = f"checkpoint {shown_path(path)}"
    if not path.is_file():
        raise CheckpointError(f"{where}: no such file" if not path.exists() else f"{where}: is not a file")
    try:
        if zipfile.is_zipfile(path):
            tree, _storages, raw = _read_zip(path)
        elif is_legacy_torch_file(path):
            tree, _storages, raw = _read_legacy(path)
        else:
            raise ValueError("it is neither torch.save's zip archive nor its legacy format")
        flat = _flat_tensors(tree)
        if not flat:
            raise ValueError("it holds no tensors")
        cache: dict[str, torch.Tensor] = {}
        out: dict[str, torch.Tensor] = {}
        for key, value in flat.items():
            if not isinstance(value, _Tensor):
                raise ValueError(f"its entry {key} is a {type(value).__name__}, not a tensor")
            out[key] = _build(value, raw, cache)
        return out
    except _RefusedCallError as exc:
        raise _refusal(path, exc.name) from None
    except OSError as exc:
        raise CheckpointError(f"{where}: cannot be read ({exc.strerror or type(exc).__name__})") from None
    except (ValueError, pickle.UnpicklingError) as exc:
        raise CheckpointError(f"{where} does not load as a published model: {exc}") from None
    except Exception as exc:  # a malformed pickle: whatever the unpickler tripped on, in one line
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
        why = f"its pickle is malformed ({first})"
        raise CheckpointError(f"{where} does not load as a published model: {why}") from None


__all__ = [
    "ALLOWED_CALLS",
    "LEGACY_MAGIC",
    "STORAGE_DTYPES",
    "WRAPPER_KEYS",
    "PublishedModule",
    "RefusedGlobalError",
    "is_legacy_torch_file",
    "is_torch_save_file",
    "read_published_state_dict",
]
