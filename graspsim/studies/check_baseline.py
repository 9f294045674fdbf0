"""The baseline file of `graspsim check`: what it holds, reading it, writing it, and whether the protocol it was
made from is the one a candidate runs.

A baseline (JSON, written by graspsim.studies.check.update_baseline) holds a run's rates, every attempt's
outcome (index, seed, success, category, object, and a hash of the whole outcome), the protocol's sha256 and
resolved form, the run's identity (so `graspsim replay` can re-run any attempt without the protocol file), the
policy spec, and the machine its attempts were made on (graspsim.provenance: the versions of the libraries that
can change an outcome, Python, the platform, the CPU's flags).
"""

from __future__ import annotations

import copy
import dataclasses
import datetime
import hashlib
import json
from pathlib import Path
from typing import Any

from graspsim.atomic import write_json
from graspsim.config import SECTIONS, field_default
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef
from graspsim.protocol.request import RunRequest
from graspsim.provenance import machine
from graspsim.records import flatten
from graspsim.report.pairing import AttemptOutcome

BASELINE_FORMAT = "graspsim-baseline/1"
Record = dict[str, Any]


# ---- outcomes -------------------------------------------------------------------------------------------------------


def outcome_sha256(outcome: dict[str, Any]) -> str:
    """The hash of an outcome (category and every measurement) as JSON holds it: equal hashes, equal outcomes."""
    text = json.dumps(json.loads(json.dumps(outcome)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def attempt_row(record: Record) -> dict[str, Any]:
    """One attempt as a baseline keeps it."""
    outcome = record["outcome"]
    return {
        "index": int(record["index"]),
        "seed": int(record["seed"]),
        "success": bool(outcome["success"]),
        "category": str(outcome["category"]),
        "object": str((record.get("scenario") or {}).get("target", "?")),
        "outcome_sha256": outcome_sha256(outcome),
    }


# ---- baselines: read and written ------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Baseline:
    """A loaded baseline file: its path and its JSON."""

    path: Path
    data: dict[str, Any]

    @property
    def sha256(self) -> str:
        return str(self.data["protocol"]["sha256"])

    @property
    def rows(self) -> dict[int, dict[str, Any]]:
        return {int(row["index"]): row for row in self.data["attempts"]}

    @property
    def outcomes(self) -> dict[int, AttemptOutcome]:
        """Each attempt's success, category and object, by index, as graspsim.report.pairing pairs them."""
        rows = self.rows.items()
        return {i: AttemptOutcome(bool(r["success"]), str(r["category"]), str(r["object"])) for i, r in rows}

    @property
    def policy(self) -> PolicyRef:
        policy = self.data["run"]["policy"]
        return PolicyRef(str(policy["spec"]), tuple(dict(policy.get("args") or {}).items()))

    def request(self, policy: PolicyRef | None = None) -> RunRequest:
        """The baseline's run (its config, seed and attempts), with `policy` in place of its own when given."""
        request = RunRequest.from_identity(self.data["run"], str(self.path))
        return request if policy is None else dataclasses.replace(request, policy=policy)


_REQUIRED = ("format", "protocol", "run", "attempts", "success_rate", "machine")


def load_baseline(path: str | Path, flag: str | None = None) -> Baseline:
    """Read a baseline; a missing or malformed file is a SpecError naming the file (or `flag`, the command line's
    flag that gave it) and what is wrong."""
    path = Path(path)

    def refused(field: str, value: Any, reason: str) -> SpecError:
        if flag:
            return SpecError("command line", flag, str(path), reason)
        return SpecError(str(path), field, value, reason)

    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise refused("file", str(path), "no such baseline file (make one with --update-baseline)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise refused("file", str(path), f"cannot be read: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise refused("file", str(path), f"not JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != BASELINE_FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise refused("format", found, f"not a graspsim baseline (format {BASELINE_FORMAT!r} expected)")
    missing = [key for key in _REQUIRED if key not in data]
    if missing:
        raise refused(missing[0], None, f"missing from the baseline ({', '.join(missing)})")
    return Baseline(path, data)


def baseline_json(request: Any, summary: dict[str, Any], records: list[Record], command: str) -> dict[str, Any]:
    """A finished run as a baseline: rates, per-attempt outcomes, the protocol, the policy, the machine."""
    protocol = request.protocol if isinstance(request.protocol, dict) else {"name": str(request.protocol)}
    return {
        "format": BASELINE_FORMAT,
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": command,
        "protocol": {"name": protocol.get("name"), "file": protocol.get("file"), "sha256": protocol.get("sha256")},
        "policy": request.identity_json()["policy"],
        "seed": request.seed,
        "successes": summary["successes"],
        "success_rate": summary["success_rate"],
        "ci95": summary["ci95"],
        "outcomes": summary["outcomes"],
        "per_object": summary["per_object"],
        "machine": copy.deepcopy(summary.get("machine")) or machine(),  # who made the attempts: a reused run's starter
        "attempts": [attempt_row(record) for record in records],
        "run": request.identity_json(),  # everything `graspsim replay` needs: config, policy, seed, protocol
    }


def refuse_other_protocol(path: Path, protocol: dict[str, Any], flag: str | None = None) -> None:
    """An existing baseline made from another protocol (another scene, camera, rule or seed: not merely renamed,
    nor older than a config field at its default) is never overwritten: the two sha256s and what differs are named."""
    if not path.exists():
        return
    made = load_baseline(path, flag)
    if made.sha256 == protocol.get("sha256"):
        return
    differences = protocol_differences(made.data["run"].get("protocol") or {}, protocol)
    if differences:
        raise SpecError(
            "command line" if flag else str(path),
            flag or "protocol.sha256",
            str(path),
            f"was made from protocol {made.data['protocol'].get('name')!r} sha256 {made.sha256}, this run's is "
            f"{protocol.get('sha256')} ({differences_text(differences)}): refusing to overwrite it with another "
            "protocol's baseline (write a new file, or delete it)",
        )


def write_baseline(path: Path, data: dict[str, Any]) -> None:
    """Write through a temporary file, so an interrupted write leaves the old baseline whole."""
    write_json(path, data, indent=1, hint="the previous baseline is kept")  # graspsim.atomic


# ---- the same protocol? ---------------------------------------------------------------------------------------------

# resolved-protocol keys that name or describe a protocol but draw no scene and judge no attempt
_DESCRIPTIVE = ("name", "description", "paper", "paper_result", "file", "sha256", "overrides", "attempts")
# config fields that bound how an attempt may run but not what it is: a candidate given more time per prediction
# (`check --policy-timeout`) or another worker memory limit still pairs with the baseline's attempts
_LIMITS = ("execution.policy_timeout_s", "execution.worker_memory_mb")


def _at_default(key: str, value: Any) -> bool:
    """Whether a resolved field ("scene.FIELD") holds its config dataclass's default: a field added to graspsim
    after a baseline was made, at its default, is the behaviour the baseline ran under."""
    section, _, name = key.partition(".")
    cls = SECTIONS.get(section)
    if cls is None or name not in {f.name for f in dataclasses.fields(cls)}:
        return False
    return json.loads(json.dumps(field_default(cls, name))) == value


def protocol_differences(made: dict[str, Any], here: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """(field, in the baseline, now) for the resolved fields that change what an attempt is: equal sha256s have
    none; a renamed or re-described protocol, or one whose graspsim has since grown a field (at its default),
    has none either, so its attempts still pair."""
    old, new = (flatten({k: v for k, v in side.items() if k not in _DESCRIPTIVE}) for side in (made, here))
    rows = []
    for key in sorted(set(old) | set(new)):
        if key in _LIMITS or (key not in old and _at_default(key, new[key])):
            continue
        if old.get(key, "<absent>") != new.get(key, "<absent>"):
            rows.append((key, old.get(key, "<absent>"), new.get(key, "<absent>")))
    return rows


def differences_text(rows: list[tuple[str, Any, Any]]) -> str:
    """The first three protocol differences in words, and how many more."""
    shown = "; ".join(f"{key} {a!r} in the baseline, {b!r} here" for key, a, b in rows[:3])
    return shown + (f"; and {len(rows) - 3} more" if len(rows) > 3 else "")


__all__ = [
    "BASELINE_FORMAT",
    "Baseline",
    "Record",
    "attempt_row",
    "baseline_json",
    "differences_text",
    "load_baseline",
    "outcome_sha256",
    "protocol_differences",
    "refuse_other_protocol",
    "write_baseline",
]
