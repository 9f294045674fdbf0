"""The physical regression check (`graspsim check`, the pytest plugin): run a protocol, or reuse a finished run
of it, and decide whether the policy still grasps as well as a committed baseline says it did.

A baseline (JSON, written by `update_baseline`) holds a run's rates, every attempt's outcome (index, seed,
success, category, object, and a hash of the whole outcome), the protocol's sha256 and resolved form, the run's
identity (so `graspsim replay` can re-run any attempt without the protocol file), the policy spec, and the
machine its attempts were made on (graspsim.provenance: the versions of the libraries that can change an outcome,
Python, the platform, the CPU's flags).

The decision, and why these tests:

- **Paired**, where the baseline ran the same protocol (equal sha256) and holds the candidate's attempt indices:
  attempt i of both saw the same scene (DESIGN.md section 5), so only the discordant attempts carry evidence.
  The one-sided exact McNemar test (McNemar, "Note on the sampling error of the difference between correlated
  proportions or percentages", Psychometrika, 1947; exact form): b attempts succeeded only in the baseline, c
  only in the candidate, p = P(X >= b) for X ~ Binomial(b + c, 1/2).  On the same machine an unchanged policy
  repeats every outcome bit for bit, so b = c = 0 and p = 1: a pass cannot turn into a fail by chance.
- **Unpaired** otherwise (another protocol, or indices the baseline lacks): the one-sided exact binomial test of
  the candidate's successes against the baseline's rate taken as known, p = P(X <= k), X ~ Binomial(n, rate).
- It passes iff the candidate's rate is at least `min_rate` and p >= alpha (not significantly below).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import datetime
import hashlib
import json
import shlex
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from graspsim.atomic import write_json
from graspsim.errors import SpecError
from graspsim.policy import PolicyRef
from graspsim.provenance import machine, machine_differences
from graspsim.report.summary import _rate

BASELINE_FORMAT = "graspsim-baseline/1"
DEFAULT_ALPHA = 0.05
PAIRED_TEST = "one-sided exact McNemar test (binomial test of the discordant attempts at p = 1/2)"
UNPAIRED_TEST = "one-sided exact binomial test against the baseline's rate"
MACHINE_CAVEAT = "(outcomes may flip across machines: a flip may be the machine's, not the policy's)"
# the share of attempts that end in another category when only the floating-point path changes: at most 1 of 200
# in every comparison measured (another CPU's kernels imitated for torch, numpy and OpenBLAS, libm, or all three;
# the Xeon that made tests/baselines against an EPYC; MuJoCo 4.2.0 against 4.0.1): experiments/results/fp-paths
CROSS_MACHINE_FLIP_RATE = 1 / 200
_SHOWN_FLIPS = 20  # flipped attempts listed in the explanation; the rest are counted
Record = dict[str, Any]


# ---- outcomes and the machine ---------------------------------------------------------------------------------------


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
    def policy(self) -> PolicyRef:
        policy = self.data["run"]["policy"]
        return PolicyRef(str(policy["spec"]), tuple(dict(policy.get("args") or {}).items()))

    def request(self, policy: PolicyRef | None = None) -> Any:
        """The baseline's run (its config, seed and attempts), with `policy` in place of its own when given."""
        from graspsim.protocol.request import RunRequest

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
            f"{protocol.get('sha256')} ({_differences_text(differences)}): refusing to overwrite it with another "
            "protocol's baseline (write a new file, or delete it)",
        )


def write_baseline(path: Path, data: dict[str, Any]) -> None:
    """Write through a temporary file, so an interrupted write leaves the old baseline whole."""
    write_json(path, data, indent=1, hint="the previous baseline is kept")  # graspsim.atomic


# ---- running (or reusing) the candidate ----------------------------------------------------------------------------


@contextlib.contextmanager
def _run_dir(out: str | Path | None) -> Iterator[Path]:
    """`out` (kept: a finished run there is reused), or a temporary folder removed afterwards."""
    if out is not None:
        yield Path(out)
        return
    with tempfile.TemporaryDirectory(prefix="graspsim-check-") as folder:
        yield Path(folder) / "run"


def run_candidate(
    request: Any,
    out: str | Path | None,
    workers: int = 1,
    on_record: Callable[[Record], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> tuple[dict[str, Any], list[Record]]:
    """The request's summary and records: run, or resumed and reused from `out` where it holds the same run
    (run_protocol's journal refuses another run's directory, naming what differs)."""
    from graspsim.protocol.journal import read_journal
    from graspsim.protocol.runner import run_protocol

    with _run_dir(out) as folder:
        summary = run_protocol(request, folder, workers=workers, on_record=on_record, on_start=on_start)
        journal = read_journal(folder / "attempts.jsonl")
    records = [journal[i] for i in sorted(journal) if i < request.attempts]
    return summary, records


# ---- the decision ---------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Flip:
    """An attempt that succeeded in the baseline and failed in the candidate."""

    index: int
    object: str
    category: str  # the candidate's failure
    replay: str  # the command that re-runs it


@dataclasses.dataclass(frozen=True)
class CheckResult:
    """The check's verdict and everything its explanation says."""

    passed: bool
    reasons: tuple[str, ...]  # why it failed (empty when it passed)
    candidate: dict[str, Any]  # label, attempts, successes, rate, ci95
    baseline: dict[str, Any]  # the same over the attempts compared, plus path
    test: str
    paired: bool
    p_value: float
    alpha: float
    min_rate: float
    discordant: tuple[int, int]  # (succeeded only in the baseline, only in the candidate); paired only
    flips: tuple[Flip, ...]
    notes: tuple[str, ...]  # what the reader should know (not paired and why, the machines differ)
    identical: int | None = None  # paired: attempts whose whole outcome equals the baseline's
    same_category: int | None = None  # paired: attempts that ended in the baseline's category
    records: tuple[Record, ...] = dataclasses.field(default=(), repr=False, compare=False)

    @property
    def exit_code(self) -> int:
        return 0 if self.passed else 1

    def explanation(self) -> str:
        return format_result(self)

    def to_json(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data.pop("records")
        return data


# resolved-protocol keys that name or describe a protocol but draw no scene and judge no attempt
_DESCRIPTIVE = ("name", "description", "paper", "paper_result", "file", "sha256", "overrides", "attempts")
# config fields that bound how an attempt may run but not what it is: a candidate given more time per prediction
# (`check --policy-timeout`) or another worker memory limit still pairs with the baseline's attempts
_LIMITS = ("execution.policy_timeout_s", "execution.worker_memory_mb")


def _at_default(key: str, value: Any) -> bool:
    """Whether a resolved field ("scene.FIELD") holds its config dataclass's default: a field added to graspsim
    after a baseline was made, at its default, is the behaviour the baseline ran under."""
    from graspsim.config import field_default
    from graspsim.protocol.protocol_file import SECTIONS

    section, _, name = key.partition(".")
    cls = SECTIONS.get(section)
    if cls is None or name not in {f.name for f in dataclasses.fields(cls)}:
        return False
    return json.loads(json.dumps(field_default(cls, name))) == value


def protocol_differences(made: dict[str, Any], here: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """(field, in the baseline, now) for the resolved fields that change what an attempt is: equal sha256s have
    none; a renamed or re-described protocol, or one whose graspsim has since grown a field (at its default),
    has none either, so its attempts still pair."""
    from graspsim.protocol.journal import flatten

    old, new = (flatten({k: v for k, v in side.items() if k not in _DESCRIPTIVE}) for side in (made, here))
    rows = []
    for key in sorted(set(old) | set(new)):
        if key in _LIMITS or (key not in old and _at_default(key, new[key])):
            continue
        if old.get(key, "<absent>") != new.get(key, "<absent>"):
            rows.append((key, old.get(key, "<absent>"), new.get(key, "<absent>")))
    return rows


def _differences_text(rows: list[tuple[str, Any, Any]]) -> str:
    shown = "; ".join(f"{key} {a!r} in the baseline, {b!r} here" for key, a, b in rows[:3])
    return shown + (f"; and {len(rows) - 3} more" if len(rows) > 3 else "")


def _paired_indices(
    baseline: Baseline, protocol: dict[str, Any], records: list[Record]
) -> tuple[list[int], str | None]:
    """The indices to pair on, or none and the reason the runs are not paired."""
    if protocol.get("sha256") != baseline.sha256:
        differences = protocol_differences(baseline.data["run"].get("protocol") or {}, protocol)
        if differences:
            made, here = baseline.sha256[:12], str(protocol.get("sha256"))[:12]
            return [], f"protocol sha256 {made}... in the baseline, {here}... here: {_differences_text(differences)}"
    rows = baseline.rows
    indices = [int(r["index"]) for r in records]
    lacking = [i for i in indices if i not in rows]
    if lacking:
        return [], f"the baseline lacks attempts {lacking[0]}-{lacking[-1]} of this run ({len(rows)} held)"
    return indices, None


def _p_one_sided(paired: bool, only_base: int, only_cand: int, successes: int, n: int, rate: float) -> float:
    from scipy import stats

    if paired:
        discordant = only_base + only_cand
        return 1.0 if discordant == 0 else float(stats.binomtest(only_base, discordant, 0.5, "greater").pvalue)
    if n == 0 or rate <= 0.0:
        return 1.0
    return float(stats.binomtest(successes, n, min(rate, 1.0), "less").pvalue)


def replay_command(baseline_path: Path, index: int, policy: PolicyRef, baseline_policy: PolicyRef) -> str:
    """`graspsim replay BASELINE --index I`, with the candidate's --policy where it is not the baseline's."""
    words = ["graspsim", "replay", str(baseline_path), "--index", str(index)]
    if policy != baseline_policy:
        words += ["--policy", policy.spec, *(f"--policy-arg={k}={v}" for k, v in policy.args)]
    return shlex.join(words)


def decide(
    baseline: Baseline,
    request: Any,
    records: list[Record],
    min_rate: float = 0.0,
    alpha: float = DEFAULT_ALPHA,
    here: dict[str, Any] | None = None,
) -> CheckResult:
    """The verdict on a candidate run's records against a baseline (see the module's docstring).  `here`: the
    machine the candidate's attempts were made on (its summary's `machine`; default this one), whose differences
    from the baseline's are one note."""
    protocol = request.protocol if isinstance(request.protocol, dict) else {}
    indices, unpaired_reason = _paired_indices(baseline, protocol, records)
    paired, rows = bool(indices), baseline.rows
    successes = sum(bool(r["outcome"]["success"]) for r in records)
    candidate = {"label": _label(request.policy), **_rate(successes, len(records))}
    if paired:
        by_index = {int(r["index"]): r for r in records}
        base_ok = {i: bool(rows[i]["success"]) for i in indices}
        only_base = [i for i in indices if base_ok[i] and not by_index[i]["outcome"]["success"]]
        only_cand = sum(1 for i in indices if not base_ok[i] and by_index[i]["outcome"]["success"])
        base_rate = _rate(sum(base_ok.values()), len(indices))
        identical = sum(attempt_row(by_index[i])["outcome_sha256"] == rows[i].get("outcome_sha256") for i in indices)
        same_category = sum(str(by_index[i]["outcome"]["category"]) == rows[i]["category"] for i in indices)
        flips = tuple(
            Flip(
                i,
                rows[i]["object"],
                str(by_index[i]["outcome"]["category"]),
                replay_command(baseline.path, i, request.policy, baseline.policy),
            )
            for i in only_base
        )
    else:
        only_base, only_cand, identical, same_category, flips = [], 0, None, None, ()
        base_rate = _rate(int(baseline.data["successes"]), len(rows))
    p = _p_one_sided(paired, len(only_base), only_cand, successes, len(records), base_rate["rate"] or 0.0)
    reasons = _reasons(candidate, min_rate, p, alpha)
    notes = [f"not paired: {unpaired_reason}"] if unpaired_reason else []
    differences = machine_differences(baseline.data["machine"], here or machine(), now="in the candidate")
    if differences:
        notes.append(f"machine: {'; '.join(differences)} {MACHINE_CAVEAT}")
        notes.append(_expected_flips(len(indices) if paired else len(records)))
    return CheckResult(
        passed=not reasons,
        reasons=tuple(reasons),
        candidate=candidate,
        baseline={"label": _label(baseline.policy), "path": str(baseline.path), **base_rate},
        test=PAIRED_TEST if paired else UNPAIRED_TEST,
        paired=paired,
        p_value=p,
        alpha=alpha,
        min_rate=min_rate,
        discordant=(len(only_base), only_cand),
        flips=flips,
        notes=tuple(notes),
        identical=identical,
        same_category=same_category,
        records=tuple(records),
    )


def _expected_flips(attempts: int) -> str:
    """What another machine alone does to this many attempts, so a flip or two is read as the machine's."""
    return (
        f"the machine alone: up to 1 attempt in {round(1 / CROSS_MACHINE_FLIP_RATE)} ends in another category "
        f"across CPUs and library builds (docs/ci.md), about {attempts * CROSS_MACHINE_FLIP_RATE:.1f} of these "
        f"{attempts}"
    )


def _label(policy: PolicyRef) -> str:
    args = " ".join(f"{k}={v}" for k, v in policy.args)
    return policy.spec + (f" ({args})" if args else "")


def _reasons(candidate: dict[str, Any], min_rate: float, p: float, alpha: float) -> list[str]:
    reasons = []
    rate = candidate["rate"] or 0.0
    if rate < min_rate:
        reasons.append(f"the success rate {_percent(rate)} is below --min-rate {_percent(min_rate)}")
    if p < alpha:
        reasons.append(f"significantly below the baseline: p = {p:.3g} < alpha {alpha:g}")
    return reasons


# ---- the explanation ------------------------------------------------------------------------------------------------


def _percent(value: float) -> str:
    return f"{value * 100:.1f} %"


def _rate_text(side: dict[str, Any]) -> str:
    lo, hi = side["ci95"]
    return (
        f"{side['successes']}/{side['attempts']} = {_percent(side['rate'] or 0.0)} "
        f"(95 % CI {lo * 100:.1f}-{hi * 100:.1f} %, Wilson)"
    )


def _test_line(result: CheckResult) -> str:
    base, cand = result.discordant
    verdict = "significantly worse" if result.p_value < result.alpha else "not significantly worse"
    if result.paired:
        same = (
            f"; {result.same_category} of {result.baseline['attempts']} in the baseline's category, "
            f"{result.identical} of {result.baseline['attempts']} outcomes bit-identical to the baseline's"
        )
        return (
            f"test: {result.test}: {base} attempts succeeded only in the baseline, {cand} only in the candidate; "
            f"p = {result.p_value:.3g} ({verdict} at alpha {result.alpha:g}){same}"
        )
    return f"test: {result.test}: p = {result.p_value:.3g} ({verdict} at alpha {result.alpha:g})"


def format_result(result: CheckResult) -> str:
    """What `graspsim check` prints and the pytest plugin fails a test with: the verdict and why, both rates
    with Wilson intervals, the test and its p-value, the flipped attempts with a replay command each."""
    head = "PASS" if result.passed else "FAIL: " + "; ".join(result.reasons)
    compared = "the same attempts" if result.paired else "its own attempts"
    lines = [
        f"graspsim check: {head}",
        f"  candidate {result.candidate['label']}: {_rate_text(result.candidate)}",
        f"  baseline  {result.baseline['label']} ({result.baseline['path']}, {compared}): "
        f"{_rate_text(result.baseline)}",
        f"  {_test_line(result)}",
    ]
    if result.min_rate > 0:
        lines.append(f"  min rate {_percent(result.min_rate)}")
    lines += [f"  {note}" for note in result.notes]
    if result.flips:
        lines.append(f"  attempts that flipped from success to failure: {len(result.flips)}")
        width = max(len(flip.object) for flip in result.flips)
        for flip in result.flips[:_SHOWN_FLIPS]:
            lines.append(f"    {flip.index:>4}  {flip.object:<{width}}  {flip.category:<18}  {flip.replay}")
        if len(result.flips) > _SHOWN_FLIPS:
            lines.append(f"    ... and {len(result.flips) - _SHOWN_FLIPS} more (--json lists them all)")
    return "\n".join(lines)


# ---- the whole check, as the command and the plugin call it -------------------------------------------------------


def check_request(protocol: Any, policy: PolicyRef, attempts: int | None) -> Any:
    """The candidate's run: the protocol (a path or a loaded Protocol) under the policy."""
    from graspsim.protocol.protocol_file import Protocol, load_protocol

    loaded = protocol if isinstance(protocol, Protocol) else load_protocol(protocol)
    return loaded.request(policy, attempts)


def run_check(
    protocol: Any,
    policy: PolicyRef,
    baseline: str | Path,
    min_rate: float = 0.0,
    alpha: float = DEFAULT_ALPHA,
    attempts: int | None = None,
    out: str | Path | None = None,
    workers: int = 1,
    on_record: Callable[[Record], None] | None = None,
    on_start: Callable[[], None] | None = None,
) -> CheckResult:
    """Run (or reuse `out`) and decide against the baseline file; the baseline is read before anything runs."""
    loaded = load_baseline(baseline)
    request = check_request(protocol, policy, attempts)
    summary, records = run_candidate(request, out, workers, on_record, on_start)
    return decide(loaded, request, records, min_rate, alpha, here=summary.get("machine"))


def update_command(request: Any, path: Path) -> str:
    """The command that makes this baseline again (recorded in it, so a reader knows how it was made)."""
    words = ["graspsim", "check", "--protocol", str(request.protocol.get("file")), "--policy", request.policy.spec]
    words += [f"--policy-arg={k}={v}" for k, v in request.policy.args]
    return shlex.join([*words, "--attempts", str(request.attempts), "--baseline", str(path), "--update-baseline"])


def update_baseline(
    protocol: Any,
    policy: PolicyRef,
    baseline: str | Path,
    attempts: int | None = None,
    out: str | Path | None = None,
    workers: int = 1,
    on_record: Callable[[Record], None] | None = None,
    on_start: Callable[[], None] | None = None,
    flag: str | None = None,
) -> dict[str, Any]:
    """Run (or reuse `out`) and write its baseline; one made from another protocol is refused before the run."""
    path = Path(baseline)
    request = check_request(protocol, policy, attempts)
    refuse_other_protocol(path, dict(request.protocol), flag)
    summary, records = run_candidate(request, out, workers, on_record, on_start)
    data = baseline_json(request, summary, records, update_command(request, path))
    write_baseline(path, data)
    return data


__all__ = [
    "BASELINE_FORMAT",
    "Baseline",
    "CheckResult",
    "Flip",
    "attempt_row",
    "baseline_json",
    "decide",
    "format_result",
    "load_baseline",
    "machine",
    "outcome_sha256",
    "protocol_differences",
    "refuse_other_protocol",
    "run_candidate",
    "run_check",
    "update_baseline",
    "update_command",
    "write_baseline",
]
