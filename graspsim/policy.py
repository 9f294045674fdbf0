"""The Policy protocol and the loader that turns `--policy` into a policy object.

A policy is any object with predict(obs) -> GraspPrediction | Sequence[GraspPrediction] (best first).
Optional attributes: `name`, `needs` (a set of what the observation must carry beyond RGB-D, such as
{"mask"} or {"ground_truth"}) and `input_size`.  `--policy` takes a built-in name, `module:factory` or
`path/to/file.py:factory`; the factory is called with the `--policy-arg key=value` pairs.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from graspsim.errors import PolicyError
from graspsim.grasp import GraspPrediction
from graspsim.sensors.observation import Observation


@runtime_checkable
class Policy(Protocol):
    def predict(self, obs: Observation) -> GraspPrediction | Sequence[GraspPrediction]: ...


@dataclass(frozen=True)
class BuiltinPolicy:
    name: str
    target: str  # "module:factory"
    inputs: str
    description: str
    paper: str = ""
    parameters: dict[str, Any] = field(default_factory=dict)


BUILTIN_POLICIES: dict[str, BuiltinPolicy] = {
    "oracle": BuiltinPolicy(
        "oracle",
        "policies.baselines:OraclePolicy",
        "ground_truth",
        "through the object's centroid, across its narrowest horizontal extent",
        "",
        {"margin_m": 0.02},
    ),
    "random": BuiltinPolicy(
        "random",
        "policies.baselines:RandomPolicy",
        "none",
        "uniform centre over the table in the image, uniform angle and width",
        "",
        {"max_opening_m": 0.085},
    ),
}


@dataclass(frozen=True)
class PolicyRef:
    """What the user asked for: picklable, so every worker process loads its own copy."""

    spec: str
    args: tuple[tuple[str, Any], ...] = ()

    @property
    def kwargs(self) -> dict[str, Any]:
        return dict(self.args)


def parse_policy_args(pairs: Sequence[str]) -> tuple[tuple[str, Any], ...]:
    """`key=value` strings; values that parse as int, float or bool become those."""
    out = []
    for pair in pairs:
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


def _resolve_factory(spec: str) -> Any:
    if spec in BUILTIN_POLICIES:
        spec = BUILTIN_POLICIES[spec].target
    if ":" not in spec:
        raise PolicyError(
            f"--policy {spec!r}: not a built-in ({', '.join(BUILTIN_POLICIES)}),"
            " nor module:factory, nor file.py:factory"
        )
    where, attr = spec.rsplit(":", 1)
    if where.endswith(".py"):
        path = Path(where).expanduser().resolve()
        if not path.is_file():
            raise PolicyError(f"--policy {spec!r}: no such file {path}")
        mod_name = f"graspsim_user_policy_{abs(hash(str(path)))}"
        module_spec = importlib.util.spec_from_file_location(mod_name, path)
        if module_spec is None or module_spec.loader is None:
            raise PolicyError(f"--policy {spec!r}: cannot import {path}")
        module = importlib.util.module_from_spec(module_spec)
        sys.modules[mod_name] = module
        try:
            module_spec.loader.exec_module(module)
        except Exception as exc:
            raise PolicyError(f"--policy {spec!r}: importing {path} failed: {exc!r}") from exc
    else:
        try:
            module = importlib.import_module(where)
        except Exception as exc:
            raise PolicyError(f"--policy {spec!r}: cannot import module {where!r}: {exc!r}") from exc
    try:
        return getattr(module, attr)
    except AttributeError:
        raise PolicyError(f"--policy {spec!r}: {where} has no attribute {attr!r}") from None


def load_policy(ref: PolicyRef) -> Policy:
    """Build the policy, or raise PolicyError naming what failed (before any attempt runs)."""
    factory = _resolve_factory(ref.spec)
    try:
        policy = factory(**ref.kwargs)
    except Exception as exc:
        raise PolicyError(f"--policy {ref.spec!r}: the factory raised {exc!r}") from exc
    if not callable(getattr(policy, "predict", None)):
        raise PolicyError(
            f"--policy {ref.spec!r}: the factory returned {type(policy).__name__}, which has no predict()"
        )
    return policy


def policy_name(policy: object, ref: PolicyRef) -> str:
    return str(getattr(policy, "name", ref.spec))


def policy_needs(policy: object) -> frozenset[str]:
    return frozenset(getattr(policy, "needs", ()) or ())
