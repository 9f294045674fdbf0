"""A run directory: run.json (what the run is), attempts.jsonl (the journal) and summary.json.

The journal is appended and flushed one finished attempt at a time, so a killed run loses at most the line
being written; on resume that torn line is dropped and its attempt redone.  run.json holds the run's
identity: a directory holding a different run is refused rather than mixed, naming the fields that differ.
A run may grow: the same run with more attempts keeps the finished ones and runs the rest (attempt i depends
only on (seed, i)); fewer attempts than run.json's are refused, since the summary would silently drop some.
Beside the identity run.json records where the attempts were made (PROVENANCE_KEYS: the machine that started
the run, and any other that resumed it); that is never compared, so a run resumes on another machine.

One process holds a run directory at a time (RunDirectory.held: an OS lock, dropped when its process dies), so
two runs never append to one journal.  On resume every line is checked against the run (RecordCheck); a line
that is no record of it (another run's, garbage, a duplicate) is moved, as it was, to attempts.refused.jsonl
with one warning per kind naming file:line and why, and its attempt runs again: the run completes and nothing
that was in the journal is lost.  run.json and summary.json are replaced whole (graspsim.atomic).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Collection, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graspsim.atomic import hold, write_bytes, write_failed, write_text
from graspsim.errors import GraspsimError, SpecError
from graspsim.provenance import machine_differences

ATTEMPTS_FILE = "attempts.jsonl"
SUMMARY_FILE = "summary.json"
RUN_FILE = "run.json"
REFUSED_FILE = "attempts.refused.jsonl"  # journal lines that were no record of the run, kept as they were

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


# ---- reading the journal: every line checked, nothing refused dropped without a word ------------------------


@dataclass(frozen=True)
class RefusedLine:
    """A journal line that is not a record of this run: where it was, the line itself (bytes, as found), and
    why (`kind` groups the warning, `reason` says it in words)."""

    line: int  # 1-based
    raw: bytes
    kind: str
    reason: str


@dataclass
class JournalScan:
    """A journal read line by line: the records kept by index, the lines refused, whether the last line was
    torn (a run killed mid-write: dropped without a word, its attempt redone) and whether the file holds
    exactly the kept lines (else it is rewritten before anything is appended)."""

    records: dict[int, Record] = field(default_factory=dict)
    refused: list[RefusedLine] = field(default_factory=list)
    torn: bool = False
    clean: bool = True
    lines: dict[int, bytes] = field(default_factory=dict)  # each kept record's line as it was


class RecordCheck:
    """What a journal record of one run must be, beyond a JSON object with an int `index` >= 0 and an
    `outcome` of a known category: index < attempts, the run's seed, and a `scenario` (where the record has
    one) of the run's robot, camera, light, light scale, layout and interferences, its objects from the run's
    object set.  A record of the same config and seed but another policy cannot be told apart (a record does
    not name its policy), and would be the attempt this run makes but for the policy."""

    SCENARIO: tuple[tuple[str, str, str], ...] = (
        ("robot", "scene", "robot"),
        ("camera", "sensor", "camera"),
        ("light", "scene", "light"),
        ("light_scale", "scene", "light_scale"),
        ("layout", "scene", "layout"),
        ("perturbations", "sensor", "perturbations"),
    )

    def __init__(
        self, attempts: int | None = None, identity: dict[str, Any] | None = None, objects: Collection[str] = ()
    ) -> None:
        self.attempts = attempts
        self.seed = None if identity is None else identity.get("seed")
        config = (identity or {}).get("config") or {}
        self.scenario = {
            key: config[section][name]
            for key, section, name in self.SCENARIO
            if isinstance(config.get(section), dict) and name in config[section]
        }
        self.objects = frozenset(objects)

    def problem(self, rec: Any) -> tuple[str, str] | None:
        """(kind, reason) of what makes `rec` no record of this run, or None."""
        if not isinstance(rec, dict):
            return "type", f"a JSON {_json_type(rec)}, not a record (a JSON object)"
        return self._index(rec) or self._outcome(rec) or self._scenario(rec)

    def _index(self, rec: Record) -> tuple[str, str] | None:
        index = rec.get("index")
        if "index" not in rec:
            return "no-index", "no 'index': not a record"
        if not isinstance(index, int) or isinstance(index, bool):
            return "index", f"index {_shown(index)} is not an integer"
        if index < 0 or (self.attempts is not None and index >= self.attempts):
            top = "" if self.attempts is None else f"..{self.attempts - 1}"
            return "range", f"index {index} is outside this run's attempts 0{top}"
        if self.seed is not None and rec.get("seed") != self.seed:
            return "seed", f"seed {_shown(rec.get('seed'))}, this run's is {_shown(self.seed)}: another run's record"
        return None

    @staticmethod
    def _outcome(rec: Record) -> tuple[str, str] | None:
        outcome = rec.get("outcome")
        category = outcome.get("category") if isinstance(outcome, dict) else outcome
        if not isinstance(outcome, dict) or category not in _categories():
            return "outcome", f"outcome category {_shown(category)} is none of graspsim's"
        success = outcome.get("success")
        if not isinstance(success, bool) or success != (category == "success"):
            return "outcome", f"outcome success {_shown(success)} does not go with {_shown(category)}"
        for key in ("scenario", "timings", "push", "closed_loop"):  # what a summary reads as objects
            if rec.get(key) is not None and not isinstance(rec[key], dict):
                return "fields", f"{key} is a JSON {_json_type(rec[key])}, not an object"
        return None

    def _scenario(self, rec: Record) -> tuple[str, str] | None:
        scenario = rec.get("scenario") or {}
        for key, expected in self.scenario.items():
            if key in scenario and scenario[key] != expected:
                got, want = _shown(scenario[key]), _shown(expected)
                return "scenario", f"scenario {key} {got}, this run's is {want}: another run's record"
        objects = scenario.get("objects") or []
        if not isinstance(objects, list):
            return "fields", f"scenario objects is a JSON {_json_type(objects)}, not a list"
        placed = [scenario.get("target"), *objects] if self.objects else []
        foreign = [o for o in placed if o is not None and (not isinstance(o, str) or o not in self.objects)]
        if foreign:
            return "scenario", f"object {_shown(foreign[0])} is not in this run's object set: another run's record"
        return None


def _shown(value: Any, limit: int = 60) -> str:
    """A value from a line as a warning shows it: repr (control characters escaped), cut short."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _json_type(value: Any) -> str:
    kinds = {list: "list", str: "string", bool: "boolean", int: "number", float: "number", type(None): "null"}
    return kinds.get(type(value), type(value).__name__)


def _categories() -> tuple[str, ...]:
    from graspsim.scoring import CATEGORIES  # here: readers of a journal need not import scoring's deps first

    return CATEGORIES


def scan_journal(path: str | Path, check: RecordCheck | None = None) -> JournalScan:
    """Read the journal as bytes, one line at a time, each decoded and checked (`check`: RecordCheck() by
    default, only the shape).  The first record of an index is kept and a later one refused: attempt i is a
    pure function of (seed, i), so two honest records of it agree, and a line pasted or appended later (by
    another process, or by hand) never displaces the one this run wrote.  A last line cut short (no newline,
    not a whole record) is torn: dropped without a word, as a run killed mid-write leaves it."""
    path, check = Path(path), check or RecordCheck()
    scan = JournalScan()
    if not path.exists():
        return scan
    first_line: dict[int, int] = {}
    try:
        with path.open("rb") as fh:
            for number, raw in enumerate(fh, start=1):
                ended = raw.endswith(b"\n")
                body = raw.rstrip(b"\r\n")
                if not ended:
                    scan.clean = False  # appending after it would join two lines
                if not body.strip():
                    scan.clean = False
                    continue
                try:
                    rec = json.loads(body.decode("utf-8"))
                except (ValueError, RecursionError) as exc:  # RecursionError: nested deeper than json goes
                    if not ended:
                        scan.torn = True
                    elif isinstance(exc, UnicodeDecodeError):
                        scan.refused.append(RefusedLine(number, body, "text", "not UTF-8 text"))
                    else:
                        why = exc.msg if isinstance(exc, json.JSONDecodeError) else str(exc)[:80]
                        scan.refused.append(RefusedLine(number, body, "json", f"not valid JSON ({why})"))
                    continue
                problem = check.problem(rec)
                if problem is None and rec["index"] in scan.records:
                    problem = (
                        "duplicate",
                        f"attempt {rec['index']} is already recorded on line {first_line[rec['index']]}",
                    )
                if problem is not None:
                    scan.refused.append(RefusedLine(number, body, *problem))
                    continue
                scan.records[rec["index"]] = rec
                scan.lines[rec["index"]] = body
                first_line[rec["index"]] = number
    except OSError as exc:
        raise SpecError(str(path), ATTEMPTS_FILE, None, f"cannot be read: {exc.strerror or exc}") from None
    scan.clean = scan.clean and not scan.refused and not scan.torn
    return scan


def read_journal(path: str | Path) -> dict[int, Record]:
    """Finished attempts by index: the records of scan_journal (a torn line or a line that is no record is
    skipped; resume, RunDirectory.finished, is where such a line is set aside and named)."""
    return scan_journal(path).records


def rewrite_journal(path: str | Path, records: Iterable[Record]) -> None:
    """Replace the journal atomically (written whole beside it, then renamed)."""
    write_bytes(path, b"".join(json.dumps(rec).encode() + b"\n" for rec in records))


def refusal_warnings(journal: Path, refused: list[RefusedLine], side_file: Path) -> list[str]:
    """One stderr line per kind of refused line: where (file:line, the first of the kind and how many more),
    why, and where the lines went."""
    kinds: dict[str, list[RefusedLine]] = {}
    for line in refused:
        kinds.setdefault(line.kind, []).append(line)
    warnings = []
    for lines in kinds.values():
        more = f" (and {len(lines) - 1} more such line{'s' * (len(lines) > 2)}: {_line_list(lines[1:])})"
        warnings.append(
            f"graspsim: warning: {journal}:{lines[0].line}: {lines[0].reason}{more if len(lines) > 1 else ''}; "
            f"not counted, moved to {side_file.name} beside it; attempts not in the journal run again"
        )
    return warnings


def _line_list(lines: list[RefusedLine], shown: int = 5) -> str:
    text = ", ".join(str(line.line) for line in lines[:shown])
    return text + (", ..." if len(lines) > shown else "")


class RunDirectory:
    """The files of one run in one directory."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.journal = self.path / ATTEMPTS_FILE
        self.run_file = self.path / RUN_FILE
        self.summary_file = self.path / SUMMARY_FILE
        self.refused_file = self.path / REFUSED_FILE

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
        """Atomically (graspsim.atomic): a full disk or a kill leaves the previous run.json, never an empty one."""
        write_text(self.run_file, json.dumps(data, indent=2), hint=f"{self.run_file.name} is as it was")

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
            identity = json.loads(self.run_file.read_bytes().decode("utf-8"))
        except FileNotFoundError:
            reason = "no such file: not a graspsim run directory"
            raise SpecError(str(self.path), "run.json", str(self.run_file), reason) from None
        except ValueError as exc:  # not UTF-8, or not JSON
            raise SpecError(str(self.run_file), "run.json", None, f"not valid JSON: {exc}") from None
        except OSError as exc:
            reason = f"cannot be read: {exc.strerror or exc}"
            raise SpecError(str(self.run_file), "run.json", None, reason) from None
        if not isinstance(identity, dict):
            raise SpecError(str(self.run_file), "run.json", type(identity).__name__, "expected a JSON object")
        return identity

    def held(self) -> contextlib.AbstractContextManager[Path]:
        """This directory held by this process (graspsim.atomic.hold: a lock the OS drops when the process
        dies), so two runs never append to one journal; another live holder is refused, naming it."""
        return hold(self.path, "run directory", "--out")

    def finished(self, identity: dict[str, Any], objects: Collection[str] = ()) -> JournalScan:
        """The attempts already done, every line checked against this run (RecordCheck: `identity` is
        run.json's, `objects` the object set's ids).  Lines that are no record of this run are appended, as they
        were, to attempts.refused.jsonl (made durable first) and named by refusal_warnings; the journal is then
        rewritten to exactly the kept records, so a torn tail or a refused line never meets the appends."""
        check = RecordCheck(int(identity["attempts"]), identity, objects)
        scan = scan_journal(self.journal, check)
        if scan.refused:
            self._set_aside(scan.refused)
        if not scan.clean:
            kept = b"".join(scan.lines[i] + b"\n" for i in sorted(scan.lines))
            write_bytes(self.journal, kept, hint=f"{self.journal.name} is as it was")
        return scan

    def _set_aside(self, refused: list[RefusedLine]) -> None:
        try:
            with self.refused_file.open("ab") as fh:
                fh.write(b"".join(line.raw + b"\n" for line in refused))
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise write_failed(self.refused_file, exc, f"{self.journal.name} is as it was", "append to") from None

    def refusal_warnings(self, scan: JournalScan) -> list[str]:
        return refusal_warnings(self.journal, scan.refused, self.refused_file)

    @contextmanager
    def appender(self) -> Iterator[Callable[[Record], None]]:
        """A function that appends one record to the journal, written through to the file (no buffer: a record
        appended is in the file, and a failed write leaves at most a torn last line, redone on resume)."""
        hint = "the attempts recorded before are kept: run the same command again to resume"
        try:
            fd = os.open(self.journal, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as exc:
            raise write_failed(self.journal, exc, hint, "append to") from None

        def append(rec: Record) -> None:
            data = memoryview((json.dumps(rec) + "\n").encode())
            try:
                while data:
                    data = data[os.write(fd, data) :]
            except OSError as exc:
                raise write_failed(self.journal, exc, hint, "append to") from None

        try:
            yield append
        finally:
            os.close(fd)

    def write_summary(self, summary: dict[str, Any]) -> None:
        write_text(
            self.summary_file,
            json.dumps(summary, indent=2),
            hint="the journal is kept: run the same command again to write it",
        )


__all__ = [
    "ATTEMPTS_FILE",
    "GROWABLE_KEYS",
    "PROVENANCE_KEYS",
    "REFUSED_FILE",
    "RUN_FILE",
    "SUMMARY_FILE",
    "DifferentRunError",
    "JournalScan",
    "RecordCheck",
    "RefusedLine",
    "RunDirectory",
    "flatten",
    "identity_differences",
    "identity_of",
    "read_journal",
    "refusal_warnings",
    "rewrite_journal",
    "scan_journal",
]
