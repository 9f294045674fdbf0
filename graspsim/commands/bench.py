"""`graspsim bench`: the performance numbers of graspsim.studies.bench (per-phase wall time, the physics floor,
render times, worker start-up, memory, attempts per second) as a table or JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from graspsim.commands.backend_flags import add_backend_flags, ray_settings
from graspsim.commands.common import checked_policy, writable_out
from graspsim.commands.flags import (
    add_config_args,
    add_policy_args,
    add_seed,
    attempt_count_arg,
    config_from_flags,
    count_arg,
    policy_ref,
    worker_count_arg,
)

COMMANDS = (("bench", "time scene building and every phase of an attempt, in one process"),)


def register(sub: Any) -> None:
    """The `bench` subcommand."""
    bench = sub.add_parser("bench", description=COMMANDS[0][1])
    add_policy_args(bench, "oracle")
    add_config_args(bench, "bench")
    bench.add_argument(
        "--attempts",
        type=attempt_count_arg,
        default=20,
        metavar="N",
        help="attempts timed (phases, floor, worker memory)",
    )
    add_seed(bench, index=False)
    bench.add_argument(
        "--workers-max", type=worker_count_arg, default=2, metavar="N", help="attempts/s for 1, 2, 4, ... N workers"
    )
    bench.add_argument(
        "--workers-attempts",
        type=attempt_count_arg,
        default=100,
        metavar="N",
        help="attempts in each worker count's run (attempts/s over a whole run and its second half)",
    )
    bench.add_argument(
        "--render-repeats", type=count_arg, default=10, metavar="N", help="timed renders per camera, size and stage"
    )
    bench.add_argument(
        "--skip", default=None, metavar="A,B", help="sections to leave out: phases, floor, render, workers, machine"
    )
    bench.add_argument("--json", action="store_true", help="print the results as JSON instead of tables")
    add_backend_flags(bench, "the workers section's attempts (beside the local pool's; --ray-actors: the most)")
    bench.add_argument("--out", default=None, metavar="FILE.json", help="also write the results (JSON) here")
    bench.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    """The performance numbers (graspsim.studies.bench): per-phase wall time, the physics floor, render
    times, worker start-up, memory and attempts per second; a table, or --json, and --out keeps the JSON."""
    from graspsim.studies.bench import BenchRequest, format_bench, parse_skip, run_bench

    config = config_from_flags(args)
    ray = ray_settings(args)
    skip = parse_skip(args.skip)
    out = writable_out(Path(args.out), "--out", folder=False) if args.out else None
    ref = policy_ref(args)
    policy = checked_policy(ref, config)  # before any scene or worker: a broken policy fails in a second
    request = BenchRequest(
        config,
        ref,
        args.attempts,
        args.seed,
        args.workers_max,
        args.render_repeats,
        skip,
        workers_attempts=args.workers_attempts,
        ray=ray,
    )
    result = run_bench(request, policy, log=lambda line: print(line, file=sys.stderr, flush=True))
    text = json.dumps(result, indent=1)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
    print(text if args.json else format_bench(result))
    if out is not None and not args.json:
        print(f"\nwrote {out}")
    return 0
