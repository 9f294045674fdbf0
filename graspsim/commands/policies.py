"""`graspsim policies`: every registered policy (graspsim's and any installed package's), its paper and size;
--bench times each (graspsim.studies.policy_bench)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from graspsim.commands.flags import count_arg
from graspsim.registry import registered_policies

COMMANDS = (("policies", "list the registered policies, their papers and sizes; --bench times them"),)


def register(sub: Any) -> None:
    """The `policies` subcommand."""
    pol = sub.add_parser("policies", description=COMMANDS[0][1])
    pol.add_argument("--json", action="store_true", help="print the rows as JSON instead of a table")
    pol.add_argument(
        "--bench", action="store_true", help="also time each policy: median CPU ms per image, torch and ONNX Runtime"
    )
    pol.add_argument("--repeats", type=count_arg, default=20, help="timed predictions per policy with --bench")
    pol.set_defaults(func=cmd_policies)


def policy_rows() -> list[dict[str, Any]]:
    """Every registered policy (graspsim's and any installed package's), parameters counted without weights."""
    rows = []
    for entry in registered_policies().values():
        parts = entry.parameter_parts()  # builds the networks (on the meta device): once per entry
        rows.append(
            {
                "name": entry.name,
                "inputs": entry.inputs,
                "parameters": sum(parts.values()),
                "parameter_parts": parts,
                "checkpoint": str(entry.checkpoint) if entry.checkpoint_present() else None,
                "needs_checkpoint": entry.needs_checkpoint,
                "paper": entry.paper.citation() if entry.paper else None,
                "architecture": entry.architecture,
                "adapter": entry.adapter,
                "arguments": dict(entry.arguments),
                "description": entry.description,
            }
        )
    return rows


def cmd_policies(args: argparse.Namespace) -> int:
    rows = policy_rows()
    if args.bench:
        from graspsim.studies.policy_bench import bench_policies

        bench_policies(rows, args.repeats)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    bench = " cpu ms (1 thread)  onnx ms" if args.bench else ""
    print(f"{'name':<17}{'inputs':<14}{'parameters':>11}  {'checkpoint':<11}{bench}  paper / description")
    for r in rows:
        ckpt = "yes" if r["checkpoint"] else ("MISSING" if r["needs_checkpoint"] else "-")
        onnx = "-" if r.get("onnx_ms") is None else f"{r['onnx_ms']:.2f}"
        ms = f"{r['cpu_ms']:>17.2f}{onnx:>9}" if args.bench else ""
        about = r["paper"] or r["description"]
        print(f"{r['name']:<17}{r['inputs']:<14}{r['parameters']:>11,}  {ckpt:<11}{ms}  {about}")
    return 0
