"""A file policy's folder on the import path, without shadowing graspsim here or in a spawned worker.

`python file.py` puts the file's folder first on sys.path, so a policy file may import the modules beside it,
and graspsim does the same while the file runs.  Two things differ, both because a folder beside the policy
may be named like graspsim's own packages (a clone of the repository, an empty `graspsim` directory):

- while the file runs, graspsim's own packages (graspsim and the packages that register `graspsim.policies`
  entry points) come from where they were found before the folder went first, so the folder's copy is never
  imported in their place (a module already imported is safe anyway: sys.modules answers first);
- afterwards the folder leaves sys.path and a finder at the end of sys.meta_path searches it instead, so a
  neighbour imported lazily inside predict() is still found but never before anything installed.  Left on
  sys.path, the folder reached every spawned worker: multiprocessing hands a worker the parent's sys.path,
  and the worker imports graspsim (to unpickle its start-up function) before any graspsim code runs there,
  where the folder's `graspsim` came before an editable install's finder (it follows sys.path's) and every
  worker failed to start.  A worker puts the folder on its path itself, when it loads the policy.
"""

from __future__ import annotations

import contextlib
import importlib.machinery
import importlib.metadata
import importlib.util
import sys
from collections.abc import Iterator, Sequence
from importlib.machinery import ModuleSpec
from types import ModuleType

from graspsim.registry import ENTRY_POINT_GROUP


class _PinnedFinder:
    """First on sys.meta_path while a policy file runs: graspsim's own packages from their real places."""

    def __init__(self, pinned: dict[str, ModuleSpec]) -> None:
        self.pinned = pinned

    def find_spec(
        self, name: str, path: Sequence[str] | None = None, target: ModuleType | None = None
    ) -> ModuleSpec | None:
        return self.pinned.pop(name, None) if path is None else None  # a spec serves one import


class _NeighbourFinder:
    """Last on sys.meta_path: top-level modules of the policy folders, for names nothing else provides."""

    def __init__(self) -> None:
        self.folders: list[str] = []

    def find_spec(
        self, name: str, path: Sequence[str] | None = None, target: ModuleType | None = None
    ) -> ModuleSpec | None:
        if path is not None or not self.folders:  # a submodule: its package's own path finds it
            return None
        return importlib.machinery.PathFinder.find_spec(name, list(self.folders))


_NEIGHBOURS = _NeighbourFinder()


def own_packages() -> set[str]:
    """graspsim and the top-level packages its installed policy entry points live in (read, not imported)."""
    names = {__name__.split(".")[0]}
    for entry_point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        names.add(entry_point.value.split(":")[0].split(".")[0].strip())
    return names


@contextlib.contextmanager
def folder_first(folder: str) -> Iterator[None]:
    """The folder first on sys.path while the policy file runs, graspsim's own packages pinned; then last."""
    pinned = {}
    for name in sorted(own_packages() - set(sys.modules)):
        with contextlib.suppress(ImportError, ValueError):
            spec = importlib.util.find_spec(name)  # before the folder is on the path: where it really is
            if spec is not None:
                pinned[name] = spec
    guard = _PinnedFinder(pinned)
    sys.meta_path.insert(0, guard)
    sys.path.insert(0, folder)
    try:
        yield
    finally:
        sys.path.remove(folder)  # the entry inserted above (the first occurrence)
        sys.meta_path.remove(guard)
        if folder not in _NEIGHBOURS.folders:
            _NEIGHBOURS.folders.append(folder)
        if _NEIGHBOURS not in sys.meta_path:
            sys.meta_path.append(_NEIGHBOURS)
