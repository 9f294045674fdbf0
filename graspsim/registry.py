"""The policy registry: the row a package writes for each policy it ships, and how graspsim finds the rows.

graspsim knows no policy by itself.  A package (graspsim's own `policies`, or a third party's) registers its
policies under the entry-point group `graspsim.policies` in its pyproject.toml:

    [project.entry-points."graspsim.policies"]
    my_networks = "my_package.graspsim_entries:entries"

The object an entry point names is a callable returning PolicyEntry rows (or the rows themselves, any
iterable).  `--policy NAME` and `graspsim policies` see every registered row the same way; the core never
imports a policy package, so a new network is one row in its own package and nothing in graspsim.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from graspsim.errors import PolicyError

if TYPE_CHECKING:
    from importlib.metadata import EntryPoint

    import numpy as np
    import torch

    from graspsim.map_adapter import Crop
    from graspsim.sensors.observation import Observation

ENTRY_POINT_GROUP = "graspsim.policies"
POLICY_INPUTS = ("depth", "rgb", "rgbd", "ground_truth", "none")
RESOURCE_KEYS = ("num_cpus", "num_gpus", "memory_mb")  # what an entry's `resources` may ask of a Ray node


@dataclass(frozen=True)
class Paper:
    """A publication, cited as its own text gives it: authors, title, venue and year (empty where the text
    does not say; never guessed)."""

    title: str
    authors: tuple[str, ...] = ()
    venue: str = ""
    year: int | None = None

    def citation(self) -> str:
        """`Authors: "Title", Venue Year`, leaving out what the paper's text does not give."""
        where = " ".join(part for part in (self.venue, str(self.year or "")) if part)
        text = f'"{self.title}"' + (f", {where}" if where else "")
        return f"{', '.join(self.authors)}: {text}" if self.authors else text


@dataclass
class TrainingRecipe:
    """How `graspsim train` trains a built-in network: its fresh module, loss, optimiser and what each batch
    must carry.  A policy package builds one per network (PolicyEntry.training_factory); the trainer in
    graspsim.training needs nothing else of the package, so graspsim never imports it.

    loss(batch) runs the module on batch["x"] and returns {"loss": scalar tensor, **named parts}; the batch
    carries "x", "light" and whatever `needs` names ("maps", "height", "rectangles", "mask", "reference").
    `trainable` holds further modules trained and saved beside `module` (checkpoint key -> module);
    checkpoint_extras() adds payload keys (classes, adapter_args, ...); input_fn(obs, crop, context) gives
    one sample's (C, S, S) float32 input where map_adapter.prepare_input's normalisation is not the
    network's; `stages` are recipes trained first, in order (a teacher to distil, for instance).
    """

    module: torch.nn.Module
    input_kind: str
    input_size: int
    loss: Callable[[dict], dict]
    optimiser: Callable[[list], torch.optim.Optimizer]
    batch_size: int = 8
    needs: frozenset[str] = frozenset({"maps"})
    trainable: dict[str, torch.nn.Module] = field(default_factory=dict)
    checkpoint_extras: Callable[[], dict] | None = None
    input_fn: Callable[[Observation, Crop, dict], np.ndarray] | None = None
    paper: str = ""
    stages: tuple[TrainingRecipe, ...] = ()


@dataclass(frozen=True)
class PolicyEntry:
    """One registered policy: how to build it and what `graspsim policies` says about it.

    factory(**kwargs) builds the policy (`--policy-arg` pairs and `arguments` as keywords).  A network sets
    `checkpoint` (its factory must refuse to run without trained weights there, raising PolicyError naming the
    path), `parameters` (a callable giving its learned parameters per sub-network, counted without allocating
    them, e.g. on torch's meta device) and `untrained_factory(seed=..., **kwargs)` (the same pipeline on freshly
    initialised weights, for timing and pipeline tests; never what `--policy NAME` runs) and, to be trained by
    `graspsim train`, `training_factory(**kwargs)` (a TrainingRecipe).  `resources` is what one copy of the
    policy asks of a Ray node (num_cpus, num_gpus, memory_mb: --backend ray's actors, unless its flags say).
    Every entry cites its `paper` unless it is a `baseline`.
    """

    name: str
    factory: Callable[..., Any]
    inputs: str
    description: str
    paper: Paper | None = None
    baseline: bool = False
    arguments: Mapping[str, Any] = field(default_factory=dict)
    checkpoint: Path | None = None
    architecture: str | None = None
    adapter: str | None = None
    parameters: Callable[[], Mapping[str, int]] | None = None
    untrained_factory: Callable[..., Any] | None = None
    training_factory: Callable[..., TrainingRecipe] | None = None
    resources: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name or any(c in self.name for c in ":/\\ ") or self.name.endswith(".py"):
            raise PolicyError(f"policy entry {self.name!r}: a name is one word without ':', '/' or spaces")
        if self.inputs not in POLICY_INPUTS:
            raise PolicyError(f"policy entry {self.name!r}: inputs {self.inputs!r} is not one of {POLICY_INPUTS}")
        if self.paper is None and not self.baseline:
            raise PolicyError(f"policy entry {self.name!r}: cite its paper, or mark it baseline=True")
        if not callable(self.factory):
            raise PolicyError(f"policy entry {self.name!r}: factory {self.factory!r} is not callable")
        for key, value in self.resources.items():
            if key not in RESOURCE_KEYS or isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
                raise PolicyError(
                    f"policy entry {self.name!r}: resources {key!r} = {value!r}: each of {', '.join(RESOURCE_KEYS)} "
                    "is a number of 0 or more"
                )

    @property
    def needs_checkpoint(self) -> bool:
        return self.checkpoint is not None

    def checkpoint_present(self) -> bool:
        return self.checkpoint is not None and Path(self.checkpoint).is_file()

    def make(self, **kwargs: Any) -> Any:
        """The policy, with the entry's default arguments overridden by `kwargs`."""
        return self.factory(**{**self.arguments, **kwargs})

    def parameter_parts(self) -> dict[str, int]:
        """Learned parameters per network the policy runs ({} for a policy that learns nothing)."""
        return {} if self.parameters is None else {k: int(v) for k, v in self.parameters().items()}

    def parameter_count(self) -> int:
        return sum(self.parameter_parts().values())

    def untrained(self, seed: int = 0, **kwargs: Any) -> Any:
        """The network's pipeline on initial weights (torch seed `seed`); a policy without weights as it is."""
        if self.untrained_factory is None:
            if self.needs_checkpoint:
                raise PolicyError(f"policy {self.name!r} registers no untrained_factory")
            return self.make(**kwargs)
        return self.untrained_factory(seed=seed, **kwargs)

    def training_recipe(self, **kwargs: Any) -> TrainingRecipe:
        """How `graspsim train` trains this policy's network (a fresh module, its loss and optimiser)."""
        if self.training_factory is None:
            raise PolicyError(f"policy {self.name!r} registers no training recipe: graspsim train cannot train it")
        return self.training_factory(**kwargs)


_REGISTRY: dict[str, PolicyEntry] | None = None


def _rows_of(entry_point: EntryPoint) -> list[PolicyEntry]:
    where = f"entry point {entry_point.name!r} = {entry_point.value!r} (group {ENTRY_POINT_GROUP})"
    try:
        loaded = entry_point.load()
        rows = list(loaded() if callable(loaded) else loaded)
    except PolicyError as exc:
        raise PolicyError(f"{where}: {exc}") from exc
    except Exception as exc:
        raise PolicyError(f"{where} failed to load: {exc!r}") from exc
    for row in rows:
        if not isinstance(row, PolicyEntry):
            raise PolicyError(f"{where} gave {type(row).__name__}, not a graspsim.registry.PolicyEntry")
    return rows


def registered_policies(refresh: bool = False) -> dict[str, PolicyEntry]:
    """Every policy of every installed package, by name (read once per process; `refresh` reads again)."""
    import importlib.metadata  # here, not at the top: `import graspsim` stays light

    global _REGISTRY
    if refresh:
        _REGISTRY = None  # a failed read is not cached: the next call reads (and reports) again
    if _REGISTRY is None:
        found: dict[str, tuple[str, PolicyEntry]] = {}
        for entry_point in sorted(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            for row in _rows_of(entry_point):
                if row.name in found:
                    raise PolicyError(
                        f"policy {row.name!r} is registered twice: by entry points {found[row.name][0]!r}"
                        f" and {entry_point.name!r} (group {ENTRY_POINT_GROUP})"
                    )
                found[row.name] = (entry_point.name, row)
        _REGISTRY = {name: row for name, (_, row) in found.items()}
    return _REGISTRY


def policy_entry(name: str) -> PolicyEntry:
    """The registered policy `name`, or a PolicyError listing the names there are."""
    registry = registered_policies()
    if name not in registry:
        known = ", ".join(registry) or "none: no package registers any (is graspsim installed, `pip install -e .`?)"
        raise PolicyError(f"no registered policy {name!r}; registered: {known}")
    return registry[name]
