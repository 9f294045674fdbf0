"""The fault trial of issue 27, re-run: each finding of the first trial done again through the command line.

Every case runs `graspsim` in a fresh interpreter, as a user would, on the oracle over `primitives` (cheap
attempts), and reports what it ended in: the exit code and the one sentence a refusal prints, the attempts run,
the attempts lost (recorded once, missing after) and whether the run could be completed.  The full disk is a real
one: a 64 kB tmpfs (root only; skipped elsewhere).

    python experiments/fault_trial.py --out experiments/results/fault-trial
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
FAULTS = f"{REPO / 'tests' / 'fault_policies' / 'faults.py'}:make_policy"
BASE = ["--policy", "oracle", "--objects", "primitives", "--quiet"]
Case = dict[str, Any]


def graspsim(*args: str, wait: bool = True, **kw: Any) -> subprocess.CompletedProcess | subprocess.Popen:
    command = [sys.executable, "-m", "graspsim.cli", *args]
    if not wait:
        return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
    return subprocess.run(command, capture_output=True, text=True, timeout=600, **kw)


def journal(out: Path) -> dict[int, dict[str, Any]]:
    path = out / "attempts.jsonl"
    if not path.exists():
        return {}
    rows = {}
    for line in path.read_bytes().splitlines():
        try:
            row = json.loads(line)
            rows[int(row["index"])] = row
        except (ValueError, KeyError, TypeError):
            pass
    return rows


def last_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip() and "%|" not in line]
    return lines[-1] if lines else ""


def summary_attempts(out: Path) -> int | None:
    path = out / "summary.json"
    return json.loads(path.read_text())["attempts"] if path.exists() else None


def outcome(kind: str, finding: int, out: Path, attempts: int, before: dict, said: str, **extra: Any) -> Case:
    after = journal(out)
    lost = sorted(set(before) - set(after))
    return {
        "finding": finding,
        "fault": kind,
        "attempts_run": len(after),
        "attempts_lost": len(lost),
        "completed": sorted(after) == list(range(attempts)) and summary_attempts(out) == attempts,
        "said": said,
        **extra,
    }


# ---- the cases --------------------------------------------------------------------------------------------------


def _oracle_that(tmp: Path, name: str, body: str) -> str:
    """A policy file: the oracle, with `body` run before every prediction."""
    path = tmp / f"{name}.py"
    path.write_text(
        "import time\nfrom graspsim.policy import PolicyRef, load_policy\n\n\nclass Policy:\n"
        "    def __init__(self):\n        self.inner = load_policy(PolicyRef('oracle'))\n"
        "        self.needs, self.inputs = self.inner.needs, self.inner.inputs\n\n"
        f"    def predict(self, obs):\n        {body}\n        return self.inner.predict(obs)\n\n\n"
        "def make_policy():\n    return Policy()\n"
    )
    return f"{path}:make_policy"


def two_runs_in_one_out(tmp: Path) -> Case:
    out = tmp / "two"
    slow = ["--policy", _oracle_that(tmp, "slow", "time.sleep(0.4)")]
    first = graspsim("run", *BASE[2:], *slow, "--attempts", "12", "--out", str(out), wait=False)
    deadline = time.monotonic() + 120
    while not (out / "attempts.jsonl").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    second = graspsim("run", *BASE, "--attempts", "12", "--out", str(out))
    first.wait(timeout=300)
    said = f"second run: exit {second.returncode}: {last_line(second.stderr)}; first run: exit {first.returncode}"
    return outcome("two runs in one --out", 1, out, 12, {}, said)


def foreign_records(tmp: Path) -> Case:
    out, other = tmp / "foreign", tmp / "other"
    graspsim("run", *BASE, "--attempts", "6", "--out", str(out))
    graspsim("run", *BASE, "--attempts", "6", "--seed", "5", "--out", str(other))
    before = journal(out)
    lines = (out / "attempts.jsonl").read_text().splitlines()
    stranger = json.loads((other / "attempts.jsonl").read_text().splitlines()[5])
    minus = {**json.loads(lines[0]), "index": -1}
    (out / "attempts.jsonl").write_text("\n".join([*lines[:5], json.dumps(stranger), json.dumps(minus)]) + "\n")
    done = graspsim("run", *BASE, "--attempts", "6", "--out", str(out))
    warnings = [line for line in done.stderr.splitlines() if "warning" in line]
    said = f"exit {done.returncode}; {len(warnings)} warnings, e.g. {warnings[0] if warnings else '-'}"
    summary = json.loads((out / "summary.json").read_text())
    return outcome("another run's record, index -1", 2, out, 6, before, said, summary_attempts=summary["attempts"])


def worker_deaths(tmp: Path) -> list[Case]:
    seeds_file = tmp / "seeds.txt"
    record = ["--policy", FAULTS, "--policy-arg", "fault=record", "--policy-arg", f"path={seeds_file}"]
    graspsim("run", *BASE[2:], *record, "--attempts", "6", "--out", str(tmp / "record"))
    seeds = seeds_file.read_text().split()
    cases = []
    faults: list[tuple[str, list[str]]] = [
        ("a policy calls os._exit in its worker (attempt 3)", ["fault=exit", f"rng_seed={seeds[3]}"]),
        ("a policy segfaults in its worker (attempt 3)", ["fault=segv", f"rng_seed={seeds[3]}"]),
        ("a policy kills every spawned worker it runs in", ["fault=exit"]),
        ("a policy allocates without bound (attempt 3)", ["fault=hog", f"rng_seed={seeds[3]}"]),
    ]
    for kind, args in faults:
        out = tmp / f"death-{len(cases)}"
        # the limit runs every attempt in spawned workers, so the chosen attempt is sure to land in one
        extra = [] if len(args) == 1 else ["--worker-memory-mb", "3000"]
        policy = ["--policy", FAULTS, *(x for arg in args for x in ("--policy-arg", arg))]
        done = graspsim("run", *BASE[2:], *policy, *extra, "--attempts", "6", "--workers", "2", "--out", str(out))
        errors = sorted({str(r.get("error", "")).splitlines()[0][:90] for r in journal(out).values() if r.get("error")})
        said = f"exit {done.returncode}; {errors[0] if errors else 'no error recorded'} {last_line(done.stderr)[:80]}"
        cases.append(outcome(kind, 3, out, 6, {}, said))
    cases.append(outside_kill(tmp))
    return cases


def outside_kill(tmp: Path) -> Case:
    out, pid_file = tmp / "killed", tmp / "worker.pid"
    policy = ["--policy", FAULTS, "--policy-arg", "fault=pause", "--policy-arg", f"path={pid_file}"]
    run = graspsim("run", *BASE[2:], *policy, "--attempts", "6", "--workers", "2", "--out", str(out), wait=False)
    deadline = time.monotonic() + 120
    while not pid_file.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(0.3)
    os.kill(int(pid_file.read_text()), signal.SIGKILL)
    _, stderr = run.communicate(timeout=300)
    return outcome("kill -9 of a spawned worker", 3, out, 6, {}, f"exit {run.returncode} {last_line(stderr)[:100]}")


def huge_attempts(tmp: Path) -> Case:
    out = tmp / "huge"
    refused = graspsim("run", *BASE, "--attempts", str(10**9), "--out", str(out))
    existed = out.exists()
    done = graspsim("run", *BASE, "--attempts", "2", "--out", str(out))
    said = (
        f"exit {refused.returncode}: {last_line(refused.stderr)[:110]}; directory made: {existed}; "
        f"a 2-attempt run then: exit {done.returncode}"
    )
    return outcome("--attempts 10^9", 4, out, 2, {}, said)


def full_disk(tmp: Path) -> Case:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return {"finding": 5, "fault": "full disk", "said": "skipped: mounting a tmpfs needs root"}
    disk = tmp / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)]).returncode != 0:
        return {"finding": 5, "fault": "full disk", "said": "skipped: tmpfs could not be mounted"}
    try:
        out = disk / "run"
        full = graspsim("run", *BASE, "--attempts", "200", "--out", str(out))
        before = journal(out)
        valid = json.loads((out / "run.json").read_text()) is not None
        subprocess.run(["mount", "-o", "remount,size=8m", str(disk)], check=True)
        again = graspsim("run", *BASE, "--attempts", "200", "--out", str(out))
        said = (
            f"full: exit {full.returncode}: {last_line(full.stderr)[:120]}; {len(before)} attempts kept, run.json "
            f"valid: {valid}; with space again: exit {again.returncode}"
        )
        return outcome("full disk (64 kB tmpfs) mid-run", 5, out, 200, before, said)
    finally:
        subprocess.run(["umount", str(disk)])


def slow_probe(tmp: Path) -> Case:
    policy = _oracle_that(tmp, "sleepy", "time.sleep(100)")
    started = time.monotonic()
    done = graspsim(
        "run",
        "--policy",
        policy,
        "--objects",
        "primitives",
        "--policy-timeout",
        "2",
        "--attempts",
        "2",
        "--out",
        str(tmp / "sleepy"),
        "--quiet",
    )
    said = f"exit {done.returncode} after {time.monotonic() - started:.1f} s: {last_line(done.stderr)[:120]}"
    return {"finding": 6, "fault": "predict sleeps 100 s at load, --policy-timeout 2", "said": said}


def refused(finding: int, kind: str, *args: str) -> Callable[[Path], Case]:
    def case(tmp: Path) -> Case:
        out = tmp / f"refused-{finding}-{abs(hash(kind)) % 1000}"
        done = graspsim(*args, "--out", str(out)) if "--out" not in args else graspsim(*args)
        made = out.exists()
        return {
            "finding": finding,
            "fault": kind,
            "said": f"exit {done.returncode}, directory made: {made}: {last_line(done.stderr)[:150]}",
        }

    return case


def broken_lines(tmp: Path) -> Case:
    out = tmp / "broken"
    graspsim("run", *BASE, "--attempts", "6", "--out", str(out))
    before = journal(out)
    lines = (out / "attempts.jsonl").read_bytes().splitlines()
    garbage = [b"[1, 2]", b"{}", b"\xff\xfe not text", b"garbage {"]
    (out / "attempts.jsonl").write_bytes(b"\n".join([*lines[:3], *garbage, *lines[3:]]) + b"\n")
    done = graspsim("run", *BASE, "--attempts", "6", "--out", str(out))
    warnings = [line for line in done.stderr.splitlines() if "warning" in line]
    return outcome(
        "a JSON list, {}, invalid UTF-8, garbage mid-file",
        8,
        out,
        6,
        before,
        f"exit {done.returncode}; {len(warnings)} warnings, e.g. {warnings[0][:140] if warnings else '-'}",
    )


def big_description(tmp: Path) -> Case:
    protocol = tmp / "big.toml"
    protocol.write_text(
        f'name = "big"\ndescription = "{"x" * 50_000_000}"\nseed = 0\nattempts = 2\n[scene]\nobjects = "primitives"\n'
    )
    done = graspsim("run", "--protocol", str(protocol), "--policy", "oracle", "--out", str(tmp / "big"), "--quiet")
    return {
        "finding": 9,
        "fault": "a 50 MB description",
        "said": f"exit {done.returncode}: {last_line(done.stderr)[:150]}",
    }


def hostile_checkpoint(tmp: Path) -> Case:
    marker = tmp / "ran"
    maker = (
        f"import torch, os\nclass Evil:\n    def __reduce__(self):\n        return (os.system, ('touch {marker}',))\n"
        f"torch.save({{'state': Evil()}}, '{tmp / 'evil.pt'}')\n"
    )
    subprocess.run([sys.executable, "-c", maker], check=True, capture_output=True)
    done = graspsim(
        "run",
        *BASE[2:],
        "--policy",
        "ggcnn",
        "--policy-arg",
        f"checkpoint={tmp / 'evil.pt'}",
        "--attempts",
        "1",
        "--out",
        str(tmp / "evil"),
        "--quiet",
    )
    said = (
        f"exit {done.returncode}, code ran: {marker.exists()}, 'weights_only=False' said: "
        f"{'weights_only=False' in done.stderr}: {last_line(done.stderr)[:130]}"
    )
    return {"finding": 10, "fault": "a checkpoint whose pickle would run code", "said": said}


CASES: list[Callable[[Path], Case | list[Case]]] = [
    two_runs_in_one_out,
    foreign_records,
    worker_deaths,
    huge_attempts,
    full_disk,
    slow_probe,
    refused(7, "--workers 500 --attempts 4", "run", *BASE, "--attempts", "4", "--workers", "500"),
    broken_lines,
    refused(9, "light_scale 1e300", "run", *BASE, "--attempts", "1", "--light-scale", "1e300"),
    big_description,
    hostile_checkpoint,
    refused(10, "--out ''", "run", *BASE, "--attempts", "1", "--out", ""),
    refused(10, "control characters in --out", "run", *BASE, "--attempts", "1", "--out", "/proc/\x1b[2Jx"),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    rows: list[Case] = []
    with tempfile.TemporaryDirectory() as folder:
        for case in CASES:
            found = case(Path(folder))
            for row in found if isinstance(found, list) else [found]:
                row["said"] = str(row["said"]).replace(folder, "TMP")  # the trial's temporary folder
                rows.append(row)
                print(json.dumps(row), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fault_trial.json").write_text(json.dumps(rows, indent=1) + "\n")
    lines = ["| finding | fault | attempts run | lost | completed | what it ended in |", "|---|---|---|---|---|---|"]
    for row in rows:
        said = str(row["said"]).replace("|", "\\|")
        lines.append(
            f"| {row['finding']} | {row['fault']} | {row.get('attempts_run', '-')} | "
            f"{row.get('attempts_lost', '-')} | {row.get('completed', '-')} | {said} |"
        )
    (out / "fault_trial.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
