"""A run directory: run.json (what the run is), attempts.jsonl (the journal) and summary.json.

The journal is appended and flushed one finished attempt at a time, so a killed run loses at most the line
being written; on resume that torn line is dropped and its attempt redone.  run.json holds the run's
identity: a directory holding a different run is refused rather than mixed, naming the fields that differ.
A run may grow: the same run with more attempts keeps the finished ones and runs the rest (attempt i depends
only on (seed, i)); fewer attempts than run.json's are refused, since the summary would silently drop some.
Beside the identity run.json records where the attempts were made (PROVENANCE_KEYS: the machine that started
the run, and any other that resumed it); that is never compared, so a run resumes on another machine.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from graspsim.errors import GraspsimError, SpecError
from graspsim.provenance import machine_differences

ATTEMPTS_FILE = "attempts.jsonl"
SUMMARY_FILE = "summary.json"
RUN_FILE = "run.json"

Record = dict[str, Any]
GROWABLE_KEYS: tuple[str, ...] = ("attempts",)  # RunRequest's: the identity keys a resumed run may change
# run.json's keys beside the identity: the machine (graspsim.provenance.machine) that started the run, and the
# others that resumed it; what made the outcomes, not what the run is, so never compared on resume
PROVENANCE_KEYS: tuple[str, ...] = ("machine", "resumed_on")
_SHOWN_DIFFERENCES = 3
_ABSENT = "<absent>"


def flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts as {dotted.path: leaf}; lists are leaves (a perturbation list differs as a whole)."""
    if not isinstance(tree, dict):
        return {prefix: tree}
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        flat.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return flat


def identity_differences(there: dict[str, Any], here: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """(dotted path, value in the directory, value now) for every differing leaf; `config.` is left off the path
    because every config field lives under it."""
    old, new = flatten(there), flatten(here)
    rows = []
    for path in sorted(set(old) | set(new)):
        if old.get(path, _ABSENT) != new.get(path, _ABSENT):
            rows.append((path.removeprefix("config."), old.get(path, _ABSENT), new.get(path, _ABSENT)))
    return rows


class DifferentRunError(SpecError):
    """A run directory holds another run: the message names the fields that differ, never the whole config.
    `held` names what the directory holds (a sweep's error says "sweep")."""

    held = "run"

    def __init__(self, path: Path, differences: list[tuple[str, Any, Any]]) -> None:
        self.differences = differences
        first = differences[:_SHOWN_DIFFERENCES]
        shown = "; ".join(f"{name} {there!r} there, {here!r} here" for name, there, here in first)
        if len(differences) > _SHOWN_DIFFERENCES:
            shown += f"; and {len(differences) - _SHOWN_DIFFERENCES} more"
        self.source, self.field, self.value = str(path), "--out", str(path)
        self.reason = f"holds a different {self.held}: {shown}; use another --out"
        GraspsimError.__init__(self, f"{path} {self.reason}")


def _comparable(identity: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in identity.items() if key not in GROWABLE_KEYS}


def identity_of(run_file: dict[str, Any]) -> dict[str, Any]:
    """run.json's contents less PROVENANCE_KEYS: what the run is."""
    return {key: value for key, value in run_file.items() if key not in PROVENANCE_KEYS}


def read_journal(path: str | Path) -> dict[int, Record]:
    """Finished attempts by index; a torn line (a run killed mid-write) is skipped, so it is redone."""
    path = Path(path)
    done: dict[int, Record] = {}
    if not path.exists():
        return done
    with path.open() as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            done[int(rec["index"])] = rec
    return done


def rewrite_journal(path: str | Path, records: Iterable[Record]) -> None:
    """Replace the journal atomically (write a temporary file, then rename)."""
    path = Path(path)
    tmp = path.with_suffix(".tmp")
    with tmp.open("w") as fh:
        for rec in records:
            fh.write(json.dumps(rec) + "\n")
    tmp.replace(path)


class RunDirectory:
    """The files of one run in one directory."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.journal = self.path / ATTEMPTS_FILE
        self.run_file = self.path / RUN_FILE
        self.summary_file = self.path / SUMMARY_FILE

    def claim(self, identity: dict[str, Any]) -> int:
        """Create the directory for this run, or accept it if it holds this same run (with as many attempts or
        fewer); refuse another's.  run.json then records this request.  Returns the attempts run.json held (0 for
        a new directory).  The provenance run.json held is kept (record_machine writes it)."""
        held = self.read_run_file() if self.run_file.exists() else None
        previous = None if held is None else identity_of(held)
        if previous is not None:
            differences = identity_differences(_comparable(previous), _comparable(identity))
            if differences:
                raise DifferentRunError(self.path, differences)
            before, now = int(previous.get("attempts", 0)), int(identity["attempts"])
            if now < before:
                raise SpecError(
                    str(self.path),
                    "attempts",
                    now,
                    f"holds a run of {before} attempts; a run may grow, not shrink: ask for {before} or more "
                    "(--attempts), or use another --out",
                )
        self.path.mkdir(parents=True, exist_ok=True)
        kept = {key: held[key] for key in PROVENANCE_KEYS if key in held} if held is not None else {}
        self._write_run_file({**identity, **kept})
        return 0 if previous is None else int(previous.get("attempts", 0))

    def _write_run_file(self, data: dict[str, Any]) -> None:
        self.run_file.write_text(json.dumps(data, indent=2))

    def record_machine(self, machine: dict[str, Any], kept: bool, pending: bool) -> dict[str, Any] | None:
        """Record in run.json who makes this run's attempts, after claim(): where none is finished (`kept`
        false), this machine takes the run as its own; else the machine that started it stays, and one that
        differs from it and runs attempts now (`pending`) is added to `resumed_on` (once).  Returns the machine
        that started the run where it differs from this one and attempts run now (a resume's note), else None;
        an older run.json without a machine says nothing."""
        held = self.read_run_file()
        started = held.get("machine") if isinstance(held.get("machine"), dict) else None
        if not kept:
            if started != machine or "resumed_on" in held:
                held.pop("resumed_on", None)
                self._write_run_file({**held, "machine": machine})
            return None
        if started is None or not pending or not machine_differences(started, machine):
            return None
        resumed = [other for other in held.get("resumed_on") or [] if isinstance(other, dict)]
        if all(machine_differences(other, machine) for other in resumed):
            self._write_run_file({**held, "resumed_on": [*resumed, machine]})
        return started

    def read_identity(self) -> dict[str, Any]:
        """run.json's identity (PROVENANCE_KEYS left out), or a SpecError saying this is not a run directory."""
        return identity_of(self.read_run_file())

    def read_run_file(self) -> dict[str, Any]:
        """run.json whole (identity and provenance), or a SpecError saying this is not a run directory."""
        try:
            identity = json.loads(self.run_file.read_text())
        except FileNotFoundError:
            reason = "no such file: not a graspsim run directory"
            raise SpecError(str(self.path), "run.json", str(self.run_file), reason) from None
        except json.JSONDecodeError as exc:
            raise SpecError(str(self.run_file), "run.json", None, f"not valid JSON: {exc}") from None
        if not isinstance(identity, dict):
            raise SpecError(str(self.run_file), "run.json", type(identity).__name__, "expected a JSON object")
        return identity

    def finished(self, attempts: int) -> dict[int, Record]:
        """The attempts already done (index < attempts), with the journal rewritten to exactly those."""
        done = {i: r for i, r in read_journal(self.journal).items() if i < attempts}
        rewrite_journal(self.journal, (done[i] for i in sorted(done)))  # drops a torn tail before appending
        return done

    @contextmanager
    def appender(self) -> Iterator[Callable[[Record], None]]:
        """A function that appends one record to the journal and flushes it."""
        with self.journal.open("a") as fh:

            def append(rec: Record) -> None:
                fh.write(json.dumps(rec) + "\n")
                fh.flush()

            yield append

    def write_summary(self, summary: dict[str, Any]) -> None:
        self.summary_file.write_text(json.dumps(summary, indent=2))


__all__ = [
    "ATTEMPTS_FILE",
    "GROWABLE_KEYS",
    "PROVENANCE_KEYS",
    "RUN_FILE",
    "SUMMARY_FILE",
    "DifferentRunError",
    "RunDirectory",
    "flatten",
    "identity_differences",
    "identity_of",
    "read_journal",
    "rewrite_journal",
]
