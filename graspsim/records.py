"""The attempt record and the journal's format: one leaf that writes a record's line and reads records back.

A run directory (graspsim.protocol.journal writes it) holds run.json (what the run is), attempts.jsonl (one
record a line, in the order attempts finished) and summary.json.  Everything that reads runs (report/, the
studies, the CLI) reads them through this module, so the format is written down once and nothing that reads
a run imports the protocol that makes one.

The record (README "What a run prints and writes"): `index`, `seed`, `prediction`, `pose`, `error`,
`scenario`, `physics` (steps per phase), `push` and `closed_loop` (only where they happened), `outcome`
(success, category, measurements) and `timings` (wall seconds).  AttemptRecord.to_dict gives the journal's keys
in the journal's order; journal_line is the one writer of a line.
"""

from __future__ import annotations

import json
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from graspsim.errors import SpecError

ATTEMPTS_FILE = "attempts.jsonl"
SUMMARY_FILE = "summary.json"
RUN_FILE = "run.json"
REFUSED_FILE = "attempts.refused.jsonl"  # journal lines that were no record of the run, kept as they were

# the outcome taxonomy (DESIGN.md section 3): a record's outcome category is one of these; graspsim.scoring
# judges an attempt into one, and a journal line whose category is none of them is no record
CATEGORIES = (
    "success",
    "missed",
    "slipped",
    "collision",
    "wrong_object",
    "unreachable",
    "invalid_prediction",
    "policy_error",
    "sim_unstable",
    "error",
)

Record = dict[str, Any]  # a record as the journal holds it (AttemptRecord.to_dict)
# run.json's keys beside the identity: the machine (graspsim.provenance.machine) that started the run, and the
# others that resumed it; what made the outcomes, not what the run is, so never compared on resume
PROVENANCE_KEYS: tuple[str, ...] = ("machine", "resumed_on")


@dataclass
class AttemptRecord:
    """One attempt's record, typed; to_dict is the journal's object, key for key and in the journal's order.

    physics_first: the attempt raised before its scenario was described, and its record names `physics` before
    `scenario` (as the journal has always written such a record)."""

    index: int
    seed: int
    prediction: dict[str, Any] | None = None
    pose: dict[str, Any] | None = None
    error: str | None = None
    scenario: dict[str, Any] | None = None
    physics: dict[str, int] = field(default_factory=dict)
    push: dict[str, Any] | None = None
    closed_loop: dict[str, Any] | None = None
    outcome: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, Any] = field(default_factory=dict)
    physics_first: bool = False

    def to_dict(self) -> Record:
        """The journal's object: push and closed_loop only where they happened (an open-loop record without a
        push keeps exactly its keys)."""
        rec: Record = {
            "index": self.index,
            "seed": self.seed,
            "prediction": self.prediction,
            "pose": self.pose,
            "error": self.error,
        }
        if self.physics_first:
            rec["physics"], rec["scenario"] = self.physics, self.scenario
        else:
            rec["scenario"], rec["physics"] = self.scenario, self.physics
        if self.push is not None:
            rec["push"] = self.push
        if self.closed_loop is not None:
            rec["closed_loop"] = self.closed_loop
        rec["outcome"], rec["timings"] = self.outcome, self.timings
        return rec

    def to_json(self) -> str:
        """The record's journal line, without its newline."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, rec: Record) -> AttemptRecord:
        """A journal object back as a record (to_dict gives it back key for key); a key the record does not
        have is refused (ValueError), so nothing read is silently dropped."""
        names = [f for f in cls.__dataclass_fields__ if f != "physics_first"]
        unknown = [key for key in rec if key not in names]
        if unknown or "index" not in rec or "seed" not in rec:
            raise ValueError(f"not an attempt record: keys {sorted(rec)}")
        keys = list(rec)
        first = "physics" in rec and "scenario" in rec and keys.index("physics") < keys.index("scenario")
        return cls(**{key: rec[key] for key in keys}, physics_first=first)


def journal_line(rec: Record | AttemptRecord) -> bytes:
    """A record as one journal line, newline included: the one writer of the journal's format."""
    obj = rec.to_dict() if isinstance(rec, AttemptRecord) else rec
    return json.dumps(obj).encode() + b"\n"


def flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts as {dotted.path: leaf}; lists are leaves (a perturbation list differs as a whole)."""
    if not isinstance(tree, dict):
        return {prefix: tree}
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        flat.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return flat


def identity_of(run_file: dict[str, Any]) -> dict[str, Any]:
    """run.json's contents less PROVENANCE_KEYS: what the run is."""
    return {key: value for key, value in run_file.items() if key not in PROVENANCE_KEYS}


class RunFiles:
    """Where one run directory's files are, and run.json read back (graspsim.protocol.journal's RunDirectory
    adds claiming, resuming and writing)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.journal = self.path / ATTEMPTS_FILE
        self.run_file = self.path / RUN_FILE
        self.summary_file = self.path / SUMMARY_FILE
        self.refused_file = self.path / REFUSED_FILE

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
        if not isinstance(outcome, dict) or category not in CATEGORIES:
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


__all__ = [
    "ATTEMPTS_FILE",
    "CATEGORIES",
    "PROVENANCE_KEYS",
    "REFUSED_FILE",
    "RUN_FILE",
    "SUMMARY_FILE",
    "AttemptRecord",
    "JournalScan",
    "Record",
    "RecordCheck",
    "RefusedLine",
    "RunFiles",
    "flatten",
    "identity_of",
    "journal_line",
    "read_journal",
    "scan_journal",
]
