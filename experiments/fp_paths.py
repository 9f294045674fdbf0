"""What repeats across machines: one protocol run on this machine's usual floating-point path and on others.

A run is bit-identical on one machine with one set of library versions, whatever the worker count.  Another CPU
takes other kernels (torch's oneDNN and ATen dispatch on the CPU's vector width, numpy's SIMD loops, OpenBLAS's
core type, glibc's libm picks FMA or plain versions of sin, cos, exp), and a grasp near a decision boundary can
then end differently.  This script imitates other CPUs on this one by forcing those dispatchers down, runs the same
protocol under each setting in a fresh interpreter, and counts per attempt: outcomes bit-identical, categories
flipped, successes flipped, and the largest measurement difference where the category held.  Against a committed
baseline (`--baseline`) it also counts the same for the machine that made it.

    python experiments/fp_paths.py --protocol ci-gate --policy ggcnn --baseline tests/baselines/ci-gate-ggcnn.json \\
        --out experiments/results/fp-paths/ci-gate
    python experiments/fp_paths.py --protocol make-run --attempts 200 --policy ggcnn \\
        --out experiments/results/fp-paths/make-run
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

# Each setting names the dispatchers it forces down; every one leaves the physics and the network untouched.
# "here" is the machine as it is.  The glibc tunable turns off the FMA and AVX2 variants of libm's functions
# (MuJoCo's sin, cos, exp, pow go through them).
SETTINGS: dict[str, dict[str, str]] = {
    "here": {},
    "torch-default-isa": {"ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41"},
    "numpy-openblas-sse": {
        "NPY_DISABLE_CPU_FEATURES": "AVX2 FMA3 AVX512F AVX512CD AVX512_SKX",
        "OPENBLAS_CORETYPE": "Prescott",
    },
    "libm-no-fma": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2_Usable,-FMA_Usable,-AVX2,-FMA"},
    "torch-1-thread": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
}
SETTINGS["all-of-them"] = {
    k: v for name in ("torch-default-isa", "numpy-openblas-sse", "libm-no-fma") for k, v in SETTINGS[name].items()
}

MAKE_RUN = ["--robot", "ec66", "--objects", "household30", "--seed", "0"]  # `make run`'s protocol, less its policy


def run(setting: str, args: argparse.Namespace) -> Path:
    """One `graspsim run` of the protocol under `setting`, in a fresh interpreter (another venv's, for a
    --python setting); its run directory."""
    out = (Path(args.out) / "runs" / setting).resolve()
    env = {**os.environ, **SETTINGS.get(setting, {})}
    python = args.pythons.get(setting, sys.executable)
    if "NPY_DISABLE_CPU_FEATURES" in SETTINGS.get(setting, {}):
        env.pop("OPENBLAS_L2_SIZE", None)
    what = MAKE_RUN if args.protocol == "make-run" else ["--protocol", args.protocol]
    command = [
        python,
        "-m",
        "graspsim.cli",
        "run",
        *what,
        "--policy",
        args.policy,
        "--attempts",
        str(args.attempts),
        "--workers",
        str(args.workers),
        "--out",
        str(out),
        "--quiet",
    ]
    # from the run's own folder, so `-m graspsim.cli` imports the interpreter's graspsim, not this checkout's
    out.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(command, env=env, capture_output=True, text=True, cwd=out.parent)
    if done.returncode != 0:
        raise SystemExit(f"{setting}: {' '.join(command)} failed:\n{done.stderr}")
    return out


def _versions(run_dir: Path) -> dict[str, Any]:
    """The library versions the run's summary records (the interpreter that made it)."""
    return json.loads((run_dir / "summary.json").read_text())["machine"]["versions"]


def records(run_dir: Path) -> dict[int, dict[str, Any]]:
    rows = [json.loads(line) for line in (run_dir / "attempts.jsonl").read_text().splitlines() if line.strip()]
    return {int(row["index"]): row for row in rows}


def _numbers(tree: Any, prefix: str = "") -> dict[str, float]:
    """Every number of a measurement tree by dotted path (lists by position)."""
    if isinstance(tree, bool) or tree is None or isinstance(tree, str):
        return {}
    if isinstance(tree, int | float):
        return {prefix: float(tree)}
    items = tree.items() if isinstance(tree, dict) else enumerate(tree)
    found: dict[str, float] = {}
    for key, value in items:
        found.update(_numbers(value, f"{prefix}.{key}" if prefix else str(key)))
    return found


def compare(reference: dict[int, dict[str, Any]], other: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """Per-attempt agreement of two runs' outcomes (reference first)."""
    from graspsim.studies.check import outcome_sha256

    indices = sorted(set(reference) & set(other))
    identical = category_flips = success_flips = gained = 0
    largest: list[tuple[float, int, str]] = []
    flipped = []
    for i in indices:
        a, b = reference[i]["outcome"], other[i]["outcome"]
        identical += outcome_sha256(a) == outcome_sha256(b)
        if a["category"] != b["category"]:
            category_flips += 1
            flipped.append(
                {
                    "index": i,
                    "object": reference[i]["scenario"].get("target"),
                    "reference": a["category"],
                    "other": b["category"],
                }
            )
        if a["success"] != b["success"]:
            success_flips += 1
            gained += bool(b["success"])
        elif a["category"] == b["category"]:
            na, nb = _numbers(a.get("measurements")), _numbers(b.get("measurements"))
            diffs = [(abs(na[k] - nb[k]), k) for k in na.keys() & nb.keys() if na[k] != nb[k]]
            if diffs:
                size, key = max(diffs)
                largest.append((size, i, key))
    largest.sort(reverse=True)
    return {
        "attempts": len(indices),
        "identical": identical,
        "category_flips": category_flips,
        "success_flips": success_flips,
        "successes_gained": gained,
        "successes_lost": success_flips - gained,
        "flipped": flipped,
        "largest_measurement_differences": [{"size": s, "index": i, "measurement": k} for s, i, k in largest[:5]],
    }


def against_baseline(baseline_path: Path, run: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """A run's agreement with a committed baseline's rows (hashes and categories only: baselines keep no
    measurements)."""
    from graspsim.studies.check import attempt_row, load_baseline

    rows = load_baseline(baseline_path).rows
    indices = sorted(set(rows) & set(run))
    mine = {i: attempt_row(run[i]) for i in indices}
    return {
        "attempts": len(indices),
        "identical": sum(mine[i]["outcome_sha256"] == rows[i]["outcome_sha256"] for i in indices),
        "category_flips": sum(mine[i]["category"] != rows[i]["category"] for i in indices),
        "success_flips": sum(mine[i]["success"] != rows[i]["success"] for i in indices),
        "flipped": [
            {"index": i, "object": rows[i]["object"], "baseline": rows[i]["category"], "here": mine[i]["category"]}
            for i in indices
            if mine[i]["category"] != rows[i]["category"]
        ],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="ci-gate")
    parser.add_argument("--policy", default="ggcnn")
    parser.add_argument("--attempts", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--baseline", default=None, help="a committed baseline of the same protocol to count against")
    parser.add_argument("--settings", default=",".join(SETTINGS), help="comma-separated names of SETTINGS")
    parser.add_argument(
        "--python",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="one more setting: graspsim run by another venv's interpreter (other library versions)",
    )
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    args.pythons = dict(item.split("=", 1) for item in args.python)
    from graspsim.studies.check import machine

    names = [*args.settings.split(","), *args.pythons]
    runs = {name: records(run(name, args)) for name in names}
    reference = runs[names[0]]
    result: dict[str, Any] = {
        "command": " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]]),
        "machine": machine(),
        "protocol": args.protocol,
        "policy": args.policy,
        "attempts": args.attempts,
        "settings": {name: SETTINGS.get(name, {"python": args.pythons.get(name)}) for name in names},
        "versions": {name: _versions(Path(args.out) / "runs" / name) for name in names},
        "successes": {name: sum(r["outcome"]["success"] for r in rows.values()) for name, rows in runs.items()},
        "against_here": {name: compare(reference, rows) for name, rows in runs.items() if name != names[0]},
    }
    if args.baseline:
        result["against_baseline"] = {name: against_baseline(Path(args.baseline), rows) for name, rows in runs.items()}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "fp_paths.json").write_text(json.dumps(result, indent=1) + "\n")
    print(f"{args.protocol}, {args.policy}, {args.attempts} attempts; successes {result['successes']}")
    for name, row in result["against_here"].items():
        print(
            f"  {name:<20} vs here: identical {row['identical']}/{row['attempts']}, category flips "
            f"{row['category_flips']}, success flips {row['success_flips']} (+{row['successes_gained']} "
            f"-{row['successes_lost']})"
        )
    for name, row in result.get("against_baseline", {}).items():
        print(
            f"  {name:<20} vs baseline: identical {row['identical']}/{row['attempts']}, category flips "
            f"{row['category_flips']}, success flips {row['success_flips']}"
        )


if __name__ == "__main__":
    main()
