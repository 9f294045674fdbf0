"""What `graspsim bench` measures (BenchRequest) and its sections, apart so that every section's module reads it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from graspsim.config import AttemptConfig
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef

BENCH_SECTIONS = ("phases", "floor", "render", "workers", "machine")
Log = Callable[[str], None]


@dataclass(frozen=True)
class BenchRequest:
    """What to measure: the attempts' config and policy, how many attempts (the phases, the floor and a worker's
    memory), how many in each run of the throughput (more: a spawned worker's second of start-up must not be
    most of the run), which sections."""

    config: AttemptConfig
    policy: PolicyRef
    attempts: int = 20
    seed: int = 0
    workers_max: int = 2
    render_repeats: int = 10
    skip: frozenset[str] = frozenset()
    workers_attempts: int = 100
    ray: Any = None  # RaySettings: the workers section also times Ray actors, 1, 2, ... workers_max of them

    def wants(self, section: str) -> bool:
        return section not in self.skip


def parse_skip(text: str | None) -> frozenset[str]:
    """`render,workers` -> the sections to leave out; an unknown name is refused with the known ones."""
    names = frozenset(part.strip() for part in (text or "").split(",") if part.strip())
    unknown = sorted(names - set(BENCH_SECTIONS))
    if unknown:
        known = ", ".join(BENCH_SECTIONS)
        raise SpecError("command line", "--skip", text, f"unknown section {unknown[0]!r}; known: {known}")
    return names


__all__ = ["BenchRequest", "Log", "BENCH_SECTIONS", "parse_skip"]
