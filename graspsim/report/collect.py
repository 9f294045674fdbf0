"""Run directories read back for reports and comparisons: every run below the given paths, what each cell of
a sweep is (policy, light level, interferences), and the success per cell.

Reads files only (run.json, attempts.jsonl, summary.json); the summaries are recomputed from the journal by
graspsim.report.summary, so a report reflects the attempts on disk even if summary.json is stale.
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graspsim.errors import SpecError
from graspsim.records import ATTEMPTS_FILE, RUN_FILE, SUMMARY_FILE, RunFiles, identity_of, read_journal
from graspsim.report.summary import config_differences, rate_with_interval, summarise

LEVEL_ORDER = ("normal", "A", "B", "C", "D")  # the order every table and plot puts light levels in
CELL_FIELDS = ("light", "light_scale", "perturbations")  # config fields that make a sweep's cells, not its setup


@dataclass(frozen=True)
class Run:
    """One run directory read back: its identity (run.json), its finished attempts, their summary."""

    path: Path
    identity: dict[str, Any]
    records: list[dict[str, Any]]
    summary: dict[str, Any]
    paper_result: Any = None  # the protocol's `paper_result` where the run names one
    group: str = ""  # what tells this run's series from another's of the same policy (load_runs sets it)
    machine: dict[str, Any] | None = None  # run.json's machine (graspsim.provenance), None in older runs

    @property
    def scene(self) -> dict[str, Any]:
        return self.identity["config"].get("scene", {})

    @property
    def policy(self) -> str:
        """The policy as a reader names it: its spec, and its arguments where it has any."""
        policy = self.identity.get("policy") or {}
        args = policy.get("args") or {}
        spec = str(policy.get("spec", "?"))
        return spec + (f" ({', '.join(f'{k}={v}' for k, v in args.items())})" if args else "")

    @property
    def level(self) -> str:
        """The light level, with its scale where it is not 1."""
        scale = float(self.scene.get("light_scale", 1.0))
        level = str(self.scene.get("light", "normal"))
        return level if scale == 1.0 else f"{level} x{scale:g}"

    @property
    def perturbations(self) -> str:
        """The interferences as given (name=amount, ...), or "" for none."""
        items = self.identity["config"].get("sensor", {}).get("perturbations") or []
        return ",".join(f"{name}={amount:g}" for name, amount in items)

    @property
    def series(self) -> str:
        """The curve this run belongs to in a light sweep: the policy, and its interferences if any."""
        series = self.policy + (f" + {self.perturbations}" if self.perturbations else "")
        return series + (f" [{self.group}]" if self.group else "")

    @property
    def label(self) -> str:
        """A short name for the run in tables and plots: series @ level."""
        return f"{self.series} @ {self.level}"

    @property
    def setup(self) -> str:
        """Robot, objects and every non-default config field but the cell's own (light, interferences): runs
        of one report with different setups are different experiments, and the tables say so."""
        rows = [
            (name, value)
            for name, value in config_differences(self.identity["config"])
            if name not in (*CELL_FIELDS, "robot", "objects")
        ]
        head = f"{self.scene.get('robot', '?')} {self.scene.get('objects', '?')}"  # the seed is not a setup
        return head + "".join(f" {name}={value}" for name, value in rows)


def level_key(level: str) -> tuple[int, str]:
    """Sort key that puts levels as normal, A, B, C, D, then anything else (a scaled level) by name."""
    base = level.split(" ")[0]
    return (LEVEL_ORDER.index(base) if base in LEVEL_ORDER else len(LEVEL_ORDER), level)


def is_run_dir(path: Path) -> bool:
    return (path / RUN_FILE).is_file() and (path / ATTEMPTS_FILE).is_file()


def find_run_dirs(paths: list[str | Path], source: str = "DIR") -> list[Path]:
    """Every run directory at or below the paths (a run directory, a sweep's folder, any folder of runs),
    each once, in path order; a path that does not exist, or holds no run, is refused naming it."""
    found: list[Path] = []
    for given in paths:
        path = Path(given)
        if not path.exists():
            raise SpecError("command line", source, str(given), "no such file or folder")
        below = [path] if is_run_dir(path) else sorted(p.parent for p in path.rglob(RUN_FILE) if is_run_dir(p.parent))
        if not below:
            raise SpecError("command line", source, str(given), "holds no run directory (run.json + attempts.jsonl)")
        found += [p for p in below if p.resolve() not in {q.resolve() for q in found}]
    return found


def _paper_result(identity: dict[str, Any], summary_file: Path) -> Any:
    """The protocol's paper_result from run.json, else summary.json's, else None."""
    protocol = identity.get("protocol")
    if isinstance(protocol, dict) and protocol.get("paper_result") is not None:
        return protocol["paper_result"]
    try:
        saved = json.loads(summary_file.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    protocol = saved.get("protocol") if isinstance(saved, dict) else None
    return protocol.get("paper_result") if isinstance(protocol, dict) else None


def load_run(path: str | Path) -> Run:
    """A run directory's identity and finished attempts (index < run.json's attempts), summarised."""
    run_dir = RunFiles(path)
    held = run_dir.read_run_file()
    identity = identity_of(held)
    if not isinstance(identity.get("config"), dict):
        raise SpecError(str(run_dir.run_file), "config", None, "missing: not a graspsim run.json")
    wanted = int(identity.get("attempts", 0))
    journal = read_journal(run_dir.journal)
    records = [journal[i] for i in sorted(journal) if i < wanted]
    summary = summarise(records, held)  # as the runner summarises: run.json whole, its machine included
    paper_result = _paper_result(identity, run_dir.path / SUMMARY_FILE)
    machine = held.get("machine") if isinstance(held.get("machine"), dict) else None
    return Run(run_dir.path, identity, records, summary, paper_result, machine=machine)


def load_runs(paths: list[str | Path], source: str = "DIR") -> list[Run]:
    """The runs below the paths, ordered for reading: by series (first found first), then light level.

    Runs of one policy at one level are pooled into one cell where they are different seeds of one setup; a
    run of another setup (robot, objects, any non-default field), or a second copy of the same seed's cell
    from another of the paths, gets a series of its own (its `group`), so no attempt is counted twice and no
    two experiments are mixed."""
    found = [(Path(given), run_dir) for given in paths for run_dir in find_run_dirs([given], source)]
    unique = list({run_dir.resolve(): (given, run_dir) for given, run_dir in reversed(found)}.values())[::-1]
    runs = [load_run(run_dir) for _, run_dir in unique]
    origins = [given for given, _ in unique]
    several = len({run.setup for run in runs}) > 1
    runs = [dataclasses.replace(run, group=run.setup if several else "") for run in runs]
    runs = _separate_copies(runs, origins)
    series = list(dict.fromkeys(run.series for run in runs))
    return sorted(runs, key=lambda run: (series.index(run.series), level_key(run.level)))


def _separate_copies(runs: list[Run], origins: list[Path]) -> list[Run]:
    """Where a (series, level, seed) repeats, every run found under a path that holds such a copy gets that
    path's name in its group (a whole sweep's series stay whole); copies under one path then get their
    folder below it."""

    def repeated(runs: list[Run]) -> list[bool]:
        counts = Counter((run.series, run.level, run.identity.get("seed")) for run in runs)
        return [counts[(run.series, run.level, run.identity.get("seed"))] > 1 for run in runs]

    def joined(run: Run, name: str) -> Run:
        return dataclasses.replace(run, group=" ".join(filter(None, (run.group, name))))

    copies = repeated(runs)
    if len(set(origins)) > 1:
        tagged = {origin for origin, copy in zip(origins, copies, strict=True) if copy}
        runs = [
            joined(run, origin.name or str(origin)) if origin in tagged else run
            for run, origin in zip(runs, origins, strict=True)
        ]
        copies = repeated(runs)
    return [
        joined(run, _below(run, origin)) if copy else run
        for run, origin, copy in zip(runs, origins, copies, strict=True)
    ]


def _below(run: Run, origin: Path) -> str:
    try:
        return str(run.path.resolve().relative_to(origin.resolve())) or run.path.name
    except ValueError:
        return str(run.path)


@dataclass
class Cell:
    """The attempts of one series at one light level, pooled over the runs that hold it."""

    series: str
    level: str
    runs: list[Run] = field(default_factory=list)

    @property
    def successes(self) -> int:
        return sum(r.summary["successes"] for r in self.runs)

    @property
    def attempts(self) -> int:
        return sum(r.summary["attempts"] for r in self.runs)

    @property
    def rate(self) -> dict[str, Any]:
        """attempts, successes, rate, ci95 (Wilson), as summary.json gives them."""
        return rate_with_interval(self.successes, self.attempts)


def cells(runs: list[Run]) -> dict[tuple[str, str], Cell]:
    """(series, level) -> Cell, series in first-seen order and levels in LEVEL_ORDER; runs of one cell (two
    seeds of it) are pooled."""
    grouped: dict[tuple[str, str], Cell] = {}
    for run in runs:
        key = (run.series, run.level)
        grouped.setdefault(key, Cell(*key)).runs.append(run)
    series = list(dict.fromkeys(s for s, _ in grouped))
    return dict(sorted(grouped.items(), key=lambda kv: (series.index(kv[0][0]), level_key(kv[0][1]))))


def levels_of(runs: list[Run]) -> list[str]:
    return sorted({run.level for run in runs}, key=level_key)


def run_labels(runs: list[Run]) -> list[str]:
    """Each run's label, made unique by its folder's name where two runs share one (two seeds of a cell)."""
    labels = [run.label for run in runs]
    counts: dict[str, int] = defaultdict(int)
    for label in labels:
        counts[label] += 1
    return [
        label + (f" [{run.path.name}]" if counts[label] > 1 else "") for run, label in zip(runs, labels, strict=True)
    ]


def per_object(runs: list[Run]) -> dict[str, dict[str, dict[str, Any]]]:
    """object -> run label (run_labels) -> its rate row (attempts, successes, rate, ci95)."""
    table: dict[str, dict[str, dict[str, Any]]] = defaultdict(dict)
    for run, label in zip(runs, run_labels(runs), strict=True):
        for name, row in run.summary["per_object"].items():
            table[name][label] = row
    return dict(sorted(table.items()))


__all__ = [
    "CELL_FIELDS",
    "LEVEL_ORDER",
    "Cell",
    "Run",
    "cells",
    "find_run_dirs",
    "is_run_dir",
    "level_key",
    "levels_of",
    "load_run",
    "load_runs",
    "per_object",
    "run_labels",
]
