"""Records before and after a change that must not move them: a fixed set of attempts (one object, a clutter pile,
the closed loop with a push, a sweep cell, a check against the CI gate's baseline) run through the `graspsim`
command, their attempts.jsonl lines written with timings removed, and one SHA-256 per set.

    python experiments/record_identity.py OUT_DIR            # run the set, write OUT_DIR/records/*.jsonl
    python experiments/record_identity.py OUT_DIR --against OTHER_OUT_DIR   # and compare byte for byte

What repeats: on one machine with one set of installed libraries the records are byte-identical; on another CPU
or with newer libraries physics may differ in the last bits, so compare runs made on the same machine.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

# fields that measure time or this machine, not the attempt
TIMING_KEYS = ("timings", "wall_s", "replan_wall_s")

CASES: dict[str, list[str]] = {
    "single": ["run", "--policy", "heuristic", "--objects", "household30", "--attempts", "6", "--seed", "3"],
    "clutter": [
        "run", "--policy", "heuristic", "--objects", "household30", "--layout", "clutter", "--clutter-count", "4",
        "--attempts", "4", "--seed", "5",
    ],
    "closed-loop-push": [
        "run", "--policy", "ggcnn", "--protocol", "ggcnn-moving", "--push", "0.05",
        "--attempts", "4", "--seed", "7",
    ],
    "sweep-cell": [
        "sweep", "--policy", "heuristic", "--objects", "primitives", "--lights", "normal,D", "--attempts", "3",
        "--seed", "2",
    ],
    "check": [
        "check", "--protocol", "ci-gate", "--policy", "ggcnn", "--baseline", "tests/baselines/ci-gate-ggcnn.json",
    ],  # the CI gate's 40 attempts
}


def untimed(record: dict) -> dict:
    """The record without what measures time: every key that names seconds, at any depth."""
    if isinstance(record, dict):
        return {k: untimed(v) for k, v in record.items() if not (k in TIMING_KEYS or k.endswith("_wall_s"))}
    if isinstance(record, list):
        return [untimed(v) for v in record]
    return record


def run_case(name: str, args: list[str], out: Path) -> None:
    run_dir = out / "runs" / name
    command = [sys.executable, "-m", "graspsim", *args, "--out", str(run_dir), "--quiet"]
    command += ["--workers", "2"]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    if done.returncode not in (0, 1):
        raise SystemExit(f"{name}: {' '.join(command)} exited {done.returncode}\n{done.stderr[-2000:]}")


def write_records(out: Path) -> dict[str, str]:
    hashes = {}
    (out / "records").mkdir(parents=True, exist_ok=True)
    for name in CASES:
        lines = []
        for journal in sorted((out / "runs" / name).rglob("attempts.jsonl")):
            cell = journal.parent.relative_to(out / "runs" / name).as_posix()
            for line in journal.read_text().splitlines():
                record = untimed(json.loads(line))  # key order kept: the journal's own
                lines.append(f"{cell}\t{record['index']:06d}\t{json.dumps(record)}")
        lines.sort()
        text = "\n".join(lines) + "\n"
        (out / "records" / f"{name}.jsonl").write_text(text)
        hashes[name] = hashlib.sha256(text.encode()).hexdigest()
        print(f"{name:18s} {len(lines):3d} records  sha256 {hashes[name][:16]}")
    return hashes


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--against", type=Path, help="a folder this script wrote earlier: compare its records")
    parser.add_argument("--rehash", action="store_true", help="only re-read OUT_DIR's runs")
    args = parser.parse_args()
    for name, case in CASES.items():
        if not args.rehash:
            run_case(name, case, args.out)
    write_records(args.out)
    if args.against is None:
        return 0
    differ = 0
    for name in CASES:
        before = (args.against / "records" / f"{name}.jsonl").read_text()
        after = (args.out / "records" / f"{name}.jsonl").read_text()
        same = before == after
        differ += not same
        print(f"{name:18s} {'identical' if same else 'DIFFERENT'}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
